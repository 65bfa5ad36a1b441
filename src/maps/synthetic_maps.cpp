#include "cuffwatch/maps/synthetic_maps.hpp"

#include <cmath>
#include <numbers>
#include <random>

#include "cuffwatch/common/error.hpp"

namespace cuffwatch::maps {

double GaussianMap::value(double pe, double se) const {
  double v = offset;
  for (const Gaussian2d& g : bumps) {
    const double x = (pe - g.centre_pe_deg) / g.sigma_pe_deg, y = (se - g.centre_se_deg) / g.sigma_se_deg;
    v += g.amplitude * std::exp(-0.5 * (x * x + y * y));
  }
  return v;
}

void GaussianMap::gradient(double pe, double se, double& d_pe, double& d_se) const {
  d_pe = d_se = 0.0;
  for (const Gaussian2d& g : bumps) {
    const double x = (pe - g.centre_pe_deg) / g.sigma_pe_deg, y = (se - g.centre_se_deg) / g.sigma_se_deg;
    const double v = g.amplitude * std::exp(-0.5 * (x * x + y * y));
    d_pe -= v * x / g.sigma_pe_deg;
    d_se -= v * y / g.sigma_se_deg;
  }
}

GaussianMap shared_control_map() { return {{{5.0, 40.0, 90.0, 35.0, 25.0}}, 0.0}; }

GaussianMap two_bump_map() { return {{{3.0, 10.0, 40.0, 18.0, 14.0}, {4.0, 110.0, 100.0, 20.0, 16.0}}, 0.0}; }

GaussianMap random_gaussian_map(std::uint32_t seed, int bumps, const SliceAxes& a) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> amp(0.5, 4.0), sigma(10.0, 40.0);
  std::uniform_real_distribution<double> pe(a.pe_start_deg, a.pe_start_deg + (a.pe_count - 1) * a.pe_step_deg);
  std::uniform_real_distribution<double> se(a.se_start_deg, a.se_start_deg + (a.se_count - 1) * a.se_step_deg);
  GaussianMap m;
  for (int k = 0; k < bumps; ++k) {
    Gaussian2d g;
    g.amplitude = amp(rng);
    g.centre_pe_deg = pe(rng);
    g.centre_se_deg = se(rng);
    g.sigma_pe_deg = sigma(rng);
    g.sigma_se_deg = sigma(rng);
    m.bumps.push_back(g);
  }
  return m;
}

MapSlice sample(const GaussianMap& map, const SliceAxes& axes) {
  MapSlice s = make_slice(axes);
  for (int i = 0; i < s.pe_count; ++i)
    for (int j = 0; j < s.se_count; ++j) s.values[static_cast<std::size_t>(i) * s.se_count + j] = map.value(s.pe_deg(i), s.se_deg(j));
  return s;
}

MapSlice flat_slice(double value, const SliceAxes& axes) {
  MapSlice s = make_slice(axes);
  std::fill(s.values.begin(), s.values.end(), value);
  return s;
}

MapSlice ridge_slice(double amplitude, double pe0, double se0, double angle_deg, double width_deg, const SliceAxes& axes) {
  MapSlice s = make_slice(axes);
  const double t = angle_deg * std::numbers::pi / 180.0, c = std::cos(t), sn = std::sin(t);
  for (int i = 0; i < s.pe_count; ++i)
    for (int j = 0; j < s.se_count; ++j) {
      const double d = -sn * (s.pe_deg(i) - pe0) + c * (s.se_deg(j) - se0);  // signed distance to the line
      s.values[static_cast<std::size_t>(i) * s.se_count + j] = amplitude * std::exp(-0.5 * d * d / (width_deg * width_deg));
    }
  return s;
}

std::vector<std::string> synthetic_map_names() { return {"shared_control", "two_bumps", "flat", "ridge"}; }

MapSlice synthetic_slice(std::string_view name, const SliceAxes& axes) {
  if (name == "shared_control") return sample(shared_control_map(), axes);
  if (name == "two_bumps") return sample(two_bump_map(), axes);
  if (name == "flat") return flat_slice(1.0, axes);
  if (name == "ridge") return ridge_slice(3.0, 70.0, 70.0, 30.0, 8.0, axes);
  std::string known;
  for (const auto& n : synthetic_map_names()) known += (known.empty() ? "" : ", ") + n;
  throw common::invalid_field("map", "unknown synthetic map '" + std::string(name) + "' (known: " + known + ")");
}

}  // namespace cuffwatch::maps
