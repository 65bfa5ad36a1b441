#include "cuffwatch/model/millard_curves.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace cuffwatch::model {

namespace {

constexpr double kBinomial[6] = {1, 5, 10, 10, 5, 1};

double bezier(const std::array<double, 6>& p, double u) {
  double v = 0;
  for (int i = 0; i < 6; ++i) v += kBinomial[i] * std::pow(1 - u, 5 - i) * std::pow(u, i) * p[i];
  return v;
}
double bezier_du(const std::array<double, 6>& p, double u) {
  // Derivative of a quintic Bézier: 5 Σ B_{i,4}(u) (p_{i+1} − p_i).
  constexpr double b4[5] = {1, 4, 6, 4, 1};
  double v = 0;
  for (int i = 0; i < 5; ++i) v += 5 * b4[i] * std::pow(1 - u, 4 - i) * std::pow(u, i) * (p[i + 1] - p[i]);
  return v;
}

}  // namespace

SmoothCurve::SmoothCurve(const std::vector<Knot>& k, double curviness) {
  if (k.size() < 2) throw std::invalid_argument("a smooth curve needs two knots");
  const double c = 0.1 + 0.8 * curviness;
  for (std::size_t i = 0; i + 1 < k.size(); ++i) {
    const Knot &a = k[i], &b = k[i + 1];
    // The corner: where the two tangent lines meet; control points pulled toward it by c.
    double xc = 0.5 * (a.x + b.x);
    if (std::abs(a.slope - b.slope) > std::sqrt(std::numeric_limits<double>::epsilon()))
      xc = (b.y - a.y - b.x * b.slope + a.x * a.slope) / (a.slope - b.slope);
    const double yc = (xc - b.x) * b.slope + b.y;
    Segment s;
    s.x = {a.x, a.x + c * (xc - a.x), a.x + c * (xc - a.x), b.x + c * (xc - b.x), b.x + c * (xc - b.x), b.x};
    s.y = {a.y, a.y + c * (yc - a.y), a.y + c * (yc - a.y), b.y + c * (yc - b.y), b.y + c * (yc - b.y), b.y};
    segments_.push_back(s);
  }
  y0_ = k.front().y, slope0_ = k.front().slope, y1_ = k.back().y, slope1_ = k.back().slope;
}

double SmoothCurve::solve_u(const Segment& s, double x) const {
  // x(u) is monotone on a valid corner: bisection to a bracket, then Newton to ~1e-14.
  double lo = 0, hi = 1;
  for (int i = 0; i < 30; ++i) {
    const double mid = 0.5 * (lo + hi);
    (bezier(s.x, mid) < x ? lo : hi) = mid;
  }
  double u = 0.5 * (lo + hi);
  for (int i = 0; i < 20; ++i) {
    const double f = bezier(s.x, u) - x;
    if (std::abs(f) <= 100 * std::numeric_limits<double>::epsilon()) break;
    const double d = bezier_du(s.x, u);
    if (d == 0) break;
    u = std::clamp(u - f / d, 0.0, 1.0);
  }
  return u;
}

double SmoothCurve::value(double x) const {
  if (x < x_min()) return y0_ + slope0_ * (x - x_min());
  if (x > x_max()) return y1_ + slope1_ * (x - x_max());
  for (const auto& s : segments_)
    if (x < s.x[5] || &s == &segments_.back()) return bezier(s.y, solve_u(s, x));
  return y1_;
}

double SmoothCurve::derivative(double x) const {
  if (x < x_min()) return slope0_;
  if (x > x_max()) return slope1_;
  for (const auto& s : segments_)
    if (x < s.x[5] || &s == &segments_.back()) {
      const double u = solve_u(s, x);
      return bezier_du(s.y, u) / bezier_du(s.x, u);
    }
  return slope1_;
}

SmoothCurve active_force_length_curve(const ActiveForceLengthParams& p) {
  const double x0 = p.min_norm_active_fiber_length, x1 = p.transition_norm_fiber_length, x2 = 1.0,
               x3 = p.max_norm_active_fiber_length, ylow = p.minimum_value, dydx = p.shallow_ascending_slope;
  const double xd = 0.05 * x2, xs = x2 - xd;
  const double y1 = 1 - dydx * (xs - x1);
  const double x01 = x0 + 0.5 * (x1 - x0), y01 = 0.5 * y1, dydx01 = 1.25 * y1 / (x1 - x0);
  const double x1s = x1 + 0.5 * (xs - x1), y1s = y1 + 0.5 * (1 - y1);
  const double x23 = (x2 + xd) + 0.5 * (x3 - (x2 + xd)), y23 = 0.5, dydx23 = -1 / ((x3 - xd) - (x2 + xd));
  return SmoothCurve({{x0, ylow, 0}, {x01, y01, dydx01}, {x1s, y1s, dydx}, {x2, 1, 0}, {x23, y23, dydx23}, {x3, ylow, 0}}, 1.0);
}

SmoothCurve fiber_force_length_curve(const FiberForceLengthParams& p) {
  const double e0 = p.strain_at_zero_force, e1 = p.strain_at_one_norm_force;
  const double k_iso = p.stiffness_at_one_norm_force > 0 ? p.stiffness_at_one_norm_force : 2.0 / (e1 - e0);
  const double k_low = p.stiffness_at_low_force > 0 ? p.stiffness_at_low_force : 0.2;
  const double curviness = p.curviness >= 0 ? p.curviness : 0.75;
  const double x_zero = 1 + e0, x_iso = 1 + e1;
  const double dx = std::min(0.1 / k_iso, 0.1 * (x_iso - x_zero));
  const double x_low = x_zero + dx, x_foot = x_zero + 0.5 * dx, y_low = k_low * (x_low - x_foot);
  // Left of the domain the passive force is 0 with zero slope (the first knot's slope is 0).
  return SmoothCurve({{x_zero, 0, 0}, {x_low, y_low, k_low}, {x_iso, 1, k_iso}}, curviness);
}

SmoothCurve tendon_force_length_curve(const TendonForceLengthParams& p) {
  const double e_iso = p.strain_at_one_norm_force;
  const double k_iso = p.stiffness_at_one_norm_force > 0 ? p.stiffness_at_one_norm_force : 1.375 / e_iso;
  const double f_toe = p.norm_force_at_toe_end > 0 ? p.norm_force_at_toe_end : 2.0 / 3.0;
  const double curviness = p.curviness >= 0 ? p.curviness : 0.5;
  const double x_iso = 1 + e_iso;
  const double x_toe = (f_toe - 1) / k_iso + x_iso;
  const double x_foot = 1 + (x_toe - 1) / 10;
  const double y_toe_mid = f_toe / 2, x_toe_mid = (y_toe_mid - 1) / k_iso + x_iso;
  const double s_mid = y_toe_mid / (x_toe_mid - x_foot);
  const double x_toe_ctrl = x_foot + 0.5 * (x_toe_mid - x_foot), y_toe_ctrl = s_mid * (x_toe_ctrl - x_foot);
  return SmoothCurve({{1, 0, 0}, {x_toe_ctrl, y_toe_ctrl, s_mid}, {x_toe, f_toe, k_iso}}, curviness);
}

}  // namespace cuffwatch::model
