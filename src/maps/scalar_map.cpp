#include "cuffwatch/maps/scalar_map.hpp"

#include <algorithm>
#include <cmath>

namespace cuffwatch::maps {

std::vector<double> default_activation_levels() {
  std::vector<double> levels(100);
  for (int i = 0; i < 100; ++i) levels[i] = i / 200.0;
  return levels;
}

ScalarMap::ScalarMap(common::PoseGrid g, std::vector<double> levels, MapInfo map_info)
    : grid(g), activation_levels(std::move(levels)), info(std::move(map_info)) {
  validate("new map", false);
  values.assign(expected_size(), std::numeric_limits<double>::quiet_NaN());
}

std::size_t ScalarMap::index(int i_ar, int j_pe, int k_se) const {
  if (is_active())
    throw MapError("map " + info.element + " has " + std::to_string(activation_levels.size()) +
                   " activation levels: give the level index as the fourth index");
  return index(i_ar, j_pe, k_se, 0);
}

std::size_t ScalarMap::index(int i_ar, int j_pe, int k_se, int l_activation) const {
  const std::size_t levels = level_count();
  if (l_activation < 0 || static_cast<std::size_t>(l_activation) >= levels)
    throw MapError("activation level index " + std::to_string(l_activation) + " outside 0.." + std::to_string(levels - 1));
  std::size_t node;
  try {
    node = grid.index(i_ar, j_pe, k_se);
  } catch (const common::Error& e) {
    throw MapError(e.what());
  }
  const std::size_t at = node * levels + l_activation;
  if (at >= values.size())
    throw MapError("map " + info.element + " holds " + std::to_string(values.size()) + " values, expected " +
                   std::to_string(expected_size()));
  return at;
}

namespace {

bool is_lower_hex64(const std::string& s) {
  return s.size() == 64 && std::all_of(s.begin(), s.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

}  // namespace

void ScalarMap::validate(const std::string& where, bool require_finite) const {
  try {
    grid.validate();
  } catch (const common::Error& e) {
    throw MapError(where + ": " + e.what(), e.field());
  }
  for (std::size_t l = 0; l < activation_levels.size(); ++l) {
    if (!std::isfinite(activation_levels[l]))
      throw MapError(where + ": activation level " + std::to_string(l) + " is not finite", "activation_levels");
    if (l > 0 && !(activation_levels[l] > activation_levels[l - 1]))
      throw MapError(where + ": activation levels must be strictly increasing (level " + std::to_string(l) + ")",
                     "activation_levels");
  }
  if (info.quantity.empty()) throw MapError(where + ": info.quantity is empty", "quantity");
  if (info.units.empty()) throw MapError(where + ": info.units is empty", "units");
  if (info.element.empty()) throw MapError(where + ": info.element is empty", "element");
  if (info.aggregate != "element" && info.aggregate != "max" && info.aggregate != "sum")
    throw MapError(where + ": info.aggregate must be \"element\", \"max\" or \"sum\" (got \"" + info.aggregate + "\")",
                   "aggregate");
  if (!info.model_sha256.empty() && !is_lower_hex64(info.model_sha256))
    throw MapError(where + ": info.model_sha256 must be 64 lower-case hex digits or empty", "model_sha256");
  if (values.size() != expected_size() && !(values.empty() && !require_finite))
    throw MapError(where + ": holds " + std::to_string(values.size()) + " values, the grid and levels need " +
                       std::to_string(expected_size()),
                   "values");
  if (require_finite)
    for (std::size_t n = 0; n < values.size(); ++n)
      if (!std::isfinite(values[n]))
        throw MapError(where + ": value " + std::to_string(n) + " is not finite (" + std::to_string(values[n]) + ")",
                       "values");
}

namespace {

// Where x lies along one axis: the lower node of its cell, the fraction t ∈ [0, 1] across the cell, and the
// derivative scale (1/step, or 0 when clamped, since the clamped value does not change with x).
struct AxisPlace {
  int i;
  double t, d;
};

inline AxisPlace place(const common::PoseAxis& a, double x, bool& clamped) {
  const double u = (x - a.start_deg) / a.step_deg;
  const double inv = 1.0 / a.step_deg;
  const double top = a.count - 1;
  if (u > 0 && u < top) {
    const int i = static_cast<int>(u);
    return {i, u - i, inv};
  }
  if (std::isnan(u)) throw MapError("map lookup: a pose angle is NaN", "pose");
  if (u <= 0) {
    if (u < 0) clamped = true;
    return {0, 0.0, u < 0 ? 0.0 : inv};
  }
  if (u > top) clamped = true;
  return {a.count - 2, 1.0, u > top ? 0.0 : inv};
}

// (1−t)·a + t·b: exactly a at t = 0 and exactly b at t = 1, so a lookup at a node returns the stored value.
inline double lerp(double a, double b, double t) { return (1.0 - t) * a + t * b; }

struct Tri {
  double v, g_ar, g_pe, g_se;
};

// The trilinear interpolant in one activation level and its derivatives in the cell coordinates.
inline Tri trilinear(const double* p, std::size_t s_ar, std::size_t s_pe, std::size_t s_se, double ti, double tj, double tk) {
  const double c000 = p[0], c001 = p[s_se], c010 = p[s_pe], c011 = p[s_pe + s_se];
  const double c100 = p[s_ar], c101 = p[s_ar + s_se], c110 = p[s_ar + s_pe], c111 = p[s_ar + s_pe + s_se];
  const double c00 = lerp(c000, c001, tk), c01 = lerp(c010, c011, tk);
  const double c10 = lerp(c100, c101, tk), c11 = lerp(c110, c111, tk);
  const double c0 = lerp(c00, c01, tj), c1 = lerp(c10, c11, tj);
  Tri r;
  r.v = lerp(c0, c1, ti);
  r.g_ar = c1 - c0;
  r.g_pe = lerp(c01 - c00, c11 - c10, ti);
  r.g_se = lerp(lerp(c001 - c000, c011 - c010, tj), lerp(c101 - c100, c111 - c110, tj), ti);
  return r;
}

}  // namespace

MapSample ScalarMap::sample(double ar_deg, double pe_deg, double se_deg, double activation) const {
  const std::size_t levels = level_count();
  if (values.size() != grid.size() * levels)
    throw MapError("map lookup: map " + info.element + " holds " + std::to_string(values.size()) + " values, expected " +
                   std::to_string(grid.size() * levels));
  MapSample s;
  const AxisPlace a = place(grid.ar, ar_deg, s.clamped);
  const AxisPlace b = place(grid.pe, pe_deg, s.clamped);
  const AxisPlace c = place(grid.se, se_deg, s.clamped);
  const std::size_t s_se = levels, s_pe = s_se * grid.se.count, s_ar = s_pe * grid.pe.count;
  const double* base = values.data() + a.i * s_ar + b.i * s_pe + c.i * s_se;

  if (!is_active()) {
    const Tri t = trilinear(base, s_ar, s_pe, s_se, a.t, b.t, c.t);
    s.value = t.v;
    s.gradient = {t.g_ar * a.d, t.g_pe * b.d, t.g_se * c.d};
    return s;
  }

  if (std::isnan(activation))
    throw MapError("map lookup: map " + info.element + " is active (" + std::to_string(levels) +
                       " levels): give an activation",
                   "activation");
  const std::vector<double>& lv = activation_levels;
  if (levels == 1) {   // one level: nothing to interpolate; any other activation is clamped to it
    if (activation != lv[0]) s.clamped = true;
    const Tri t = trilinear(base, s_ar, s_pe, s_se, a.t, b.t, c.t);
    s.value = t.v;
    s.gradient = {t.g_ar * a.d, t.g_pe * b.d, t.g_se * c.d};
    return s;
  }
  std::size_t l;
  double w, dw;
  if (activation <= lv.front()) {
    if (activation < lv.front()) s.clamped = true;
    l = 0, w = 0, dw = activation < lv.front() ? 0.0 : 1.0 / (lv[1] - lv[0]);
  } else if (activation >= lv.back()) {
    if (activation > lv.back()) s.clamped = true;
    l = levels - 2, w = 1, dw = activation > lv.back() ? 0.0 : 1.0 / (lv[l + 1] - lv[l]);
  } else {
    // The l with lv[l] ≤ activation < lv[l + 1], from a guess that is exact or one off on evenly spaced levels
    // (the default ones): a binary search over 100 levels mispredicts a few branches per random activation.
    const double guess = (activation - lv.front()) * static_cast<double>(levels - 1) / (lv.back() - lv.front());
    l = guess < static_cast<double>(levels - 2) ? static_cast<std::size_t>(guess) : levels - 2;
    while (l > 0 && lv[l] > activation) --l;
    while (lv[l + 1] <= activation) ++l;
    dw = 1.0 / (lv[l + 1] - lv[l]);
    w = (activation - lv[l]) * dw;
  }
  const Tri t0 = trilinear(base + l, s_ar, s_pe, s_se, a.t, b.t, c.t);
  const Tri t1 = trilinear(base + l + 1, s_ar, s_pe, s_se, a.t, b.t, c.t);
  s.value = lerp(t0.v, t1.v, w);
  s.gradient = {lerp(t0.g_ar, t1.g_ar, w) * a.d, lerp(t0.g_pe, t1.g_pe, w) * b.d, lerp(t0.g_se, t1.g_se, w) * c.d};
  s.d_activation = (t1.v - t0.v) * dw;
  return s;
}

}  // namespace cuffwatch::maps
