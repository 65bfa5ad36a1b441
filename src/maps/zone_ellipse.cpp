#include "cuffwatch/maps/zone_ellipse.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>

#include "cuffwatch/common/error.hpp"

namespace cuffwatch::maps {

namespace {

constexpr double deg = std::numbers::pi / 180.0;

void check(const ZoneEllipse& e) {
  auto bad = [](double v) { return !(v > 0.0) || !std::isfinite(v); };
  if (bad(e.semi_axis_a_deg) || bad(e.semi_axis_b_deg))
    throw common::invalid_field("ellipse", "zone ellipse: semi-axes must be positive and finite, got " +
                                               std::to_string(e.semi_axis_a_deg) + " x " + std::to_string(e.semi_axis_b_deg));
  if (!std::isfinite(e.centre_pe_deg) || !std::isfinite(e.centre_se_deg) || !std::isfinite(e.angle_deg))
    throw common::invalid_field("ellipse", "zone ellipse: centre and angle must be finite");
}

// Root of Eberly's secular equation ("Distance from a point to an ellipse") for z ≥ 0 in the first quadrant,
// r0 ≥ r1, written in w = t + r1² so that a point near the major axis (root next to the pole w = 0) keeps
// full relative precision: F(w) = (r0·z0/(w + r0² − r1²))² + (r1·z1/w)² − 1 on [r1·z1, |(r0·z0, r1·z1)|].
// F is strictly decreasing and convex there, so Newton's method started at the left end (F ≥ 0) climbs
// monotonically to the unique root without overshooting; bisection finishes should rounding stall it.
double secular_root(double r0, double r1, double z0, double z1) {
  const double n0 = r0 * z0, n1 = r1 * z1, d = r0 * r0 - r1 * r1;
  double lo = n1, hi = std::hypot(n0, n1);
  auto F = [&](double w) {
    const double g0 = n0 / (w + d), g1 = n1 / w;
    return g0 * g0 + g1 * g1 - 1.0;
  };
  double w = lo;
  for (int it = 0; it < 100; ++it) {
    const double q0 = w + d;
    const double g0 = n0 / q0, g1 = n1 / w;
    const double f = g0 * g0 + g1 * g1 - 1.0;
    if (f <= 0) {
      if (f == 0) return w;
      hi = std::min(hi, w);
      break;
    }
    lo = w;
    const double df = -2.0 * (g0 * g0 / q0 + g1 * g1 / w);
    const double next = std::min(w - f / df, hi);
    if (!(next > w)) return w;
    w = next;
  }
  for (int it = 0; it < 200; ++it) {
    const double mid = 0.5 * (lo + hi);
    if (mid <= lo || mid >= hi) break;
    const double f = F(mid);
    if (f > 0) lo = mid; else if (f < 0) hi = mid; else return mid;
  }
  return 0.5 * (lo + hi);
}

}  // namespace

double ellipse_level(const ZoneEllipse& e, double pe_deg, double se_deg) {
  const double c = std::cos(e.angle_deg * deg), s = std::sin(e.angle_deg * deg);
  const double dx = pe_deg - e.centre_pe_deg, dy = se_deg - e.centre_se_deg;
  const double u = (c * dx + s * dy) / e.semi_axis_a_deg, v = (-s * dx + c * dy) / e.semi_axis_b_deg;
  return u * u + v * v;
}

ZoneEllipse normalised(ZoneEllipse e) {
  if (e.semi_axis_b_deg > e.semi_axis_a_deg) {
    std::swap(e.semi_axis_a_deg, e.semi_axis_b_deg);
    e.angle_deg += 90.0;
  }
  e.angle_deg = std::fmod(e.angle_deg, 180.0);
  if (e.angle_deg <= -90.0) e.angle_deg += 180.0;
  if (e.angle_deg > 90.0) e.angle_deg -= 180.0;
  return e;
}

ContourPoint closest_contour_point(const ZoneEllipse& ellipse, double pe_deg, double se_deg) {
  check(ellipse);
  const ZoneEllipse e = normalised(ellipse);
  const double c = std::cos(e.angle_deg * deg), s = std::sin(e.angle_deg * deg);
  const double dx = pe_deg - e.centre_pe_deg, dy = se_deg - e.centre_se_deg;
  const double u = c * dx + s * dy, v = -s * dx + c * dy;  // ellipse frame, u along the major axis
  const double r0 = e.semi_axis_a_deg, r1 = e.semi_axis_b_deg;
  // Fold into the first quadrant; a coordinate of exactly 0 unfolds to + (a point on the contour either way).
  const double su = u < 0 ? -1.0 : 1.0, sv = v < 0 ? -1.0 : 1.0;
  const double z0 = std::abs(u), z1 = std::abs(v);
  double x0, x1;
  if (z1 > 0) {
    if (z0 > 0) {
      const double w = secular_root(r0, r1, z0, z1);
      x0 = r0 * r0 * z0 / (w + r0 * r0 - r1 * r1);
      x1 = r1 * r1 * z1 / w;
    } else {
      x0 = 0;
      x1 = r1;
    }
  } else {
    // On the major axis: inside the evolute's cusp the nearest points are off the axis (a mirrored pair).
    const double denom = r0 * r0 - r1 * r1;
    if (z0 < denom / r0) {
      x0 = r0 * r0 * z0 / denom;
      x1 = r1 * std::sqrt(std::max(0.0, 1.0 - (x0 / r0) * (x0 / r0)));
    } else {
      x0 = r0;
      x1 = 0;
    }
  }
  const double pu = su * x0, pv = sv * x1;
  const double d = std::hypot(pu - u, pv - v);
  ContourPoint p;
  p.pe_deg = e.centre_pe_deg + c * pu - s * pv;
  p.se_deg = e.centre_se_deg + s * pu + c * pv;
  p.signed_distance_deg = (u / r0) * (u / r0) + (v / r1) * (v / r1) < 1.0 ? -d : d;
  return p;
}

}  // namespace cuffwatch::maps
