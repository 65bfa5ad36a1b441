#include "cuffwatch/maps/map_slice.hpp"

#include <algorithm>
#include <cmath>

#include "cuffwatch/common/error.hpp"

namespace cuffwatch::maps {

namespace {

void check_axis(const std::string& what, const char* axis, double start, double step, int count) {
  const std::string f = what + "." + axis;
  if (count < 1) throw common::invalid_field(f + "_count", what + ": " + axis + " axis needs at least one node, got " + std::to_string(count));
  if (!std::isfinite(start)) throw common::invalid_field(f + "_start_deg", what + ": " + axis + " start is not finite");
  if (!(step > 0.0) || !std::isfinite(step))
    throw common::invalid_field(f + "_step_deg", what + ": " + axis + " step must be positive and finite, got " + std::to_string(step));
}

}  // namespace

MapSlice make_slice(const SliceAxes& a) {
  MapSlice s;
  s.pe_start_deg = a.pe_start_deg;
  s.pe_step_deg = a.pe_step_deg;
  s.pe_count = a.pe_count;
  s.se_start_deg = a.se_start_deg;
  s.se_step_deg = a.se_step_deg;
  s.se_count = a.se_count;
  check_axis("axes", "pe", s.pe_start_deg, s.pe_step_deg, s.pe_count);
  check_axis("axes", "se", s.se_start_deg, s.se_step_deg, s.se_count);
  s.values.assign(static_cast<std::size_t>(s.pe_count) * s.se_count, 0.0);
  return s;
}

SliceAxes axes_of(const MapSlice& s) {
  return {s.pe_start_deg, s.pe_step_deg, s.pe_count, s.se_start_deg, s.se_step_deg, s.se_count};
}

void validate_slice(const MapSlice& s, const std::string& what) {
  check_axis(what, "pe", s.pe_start_deg, s.pe_step_deg, s.pe_count);
  check_axis(what, "se", s.se_start_deg, s.se_step_deg, s.se_count);
  const std::size_t n = static_cast<std::size_t>(s.pe_count) * s.se_count;
  if (s.values.size() != n)
    throw common::invalid_field(what + ".values", what + ": " + std::to_string(s.values.size()) + " values for a " +
                                                      std::to_string(s.pe_count) + " x " + std::to_string(s.se_count) + " grid");
  for (int i = 0; i < s.pe_count; ++i)
    for (int j = 0; j < s.se_count; ++j)
      if (!std::isfinite(s.at(i, j)))
        throw common::invalid_field(what + ".values", what + ": value at PE " + std::to_string(s.pe_deg(i)) + " deg, SE " +
                                                          std::to_string(s.se_deg(j)) + " deg is not finite");
}

double value_at(const MapSlice& s, double pe_deg, double se_deg) {
  // Fractional node coordinates, clamped to the grid; a one-node axis has nothing to interpolate.
  auto locate = [](double x, double start, double step, int count, int& i0, double& f) {
    const double u = std::clamp((x - start) / step, 0.0, double(count - 1));
    i0 = std::min(static_cast<int>(std::floor(u)), std::max(count - 2, 0));
    f = count > 1 ? u - i0 : 0.0;
  };
  int i, j;
  double fi, fj;
  locate(pe_deg, s.pe_start_deg, s.pe_step_deg, s.pe_count, i, fi);
  locate(se_deg, s.se_start_deg, s.se_step_deg, s.se_count, j, fj);
  const int i1 = std::min(i + 1, s.pe_count - 1), j1 = std::min(j + 1, s.se_count - 1);
  return (1 - fi) * ((1 - fj) * s.at(i, j) + fj * s.at(i, j1)) + fi * ((1 - fj) * s.at(i1, j) + fj * s.at(i1, j1));
}

}  // namespace cuffwatch::maps
