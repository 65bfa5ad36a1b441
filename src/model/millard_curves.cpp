#include "cuffwatch/model/millard_curves.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace cuffwatch::model {

namespace {

// Bernstein form with the powers multiplied out (no pow): exact at u = 0 and u = 1, so every curve passes
// through its knots to the last bit.
struct Basis {
  double b5[6], b4[5];
  explicit Basis(double u) {
    const double t = 1 - u, u2 = u * u, u3 = u2 * u, u4 = u3 * u, t2 = t * t, t3 = t2 * t, t4 = t3 * t;
    b4[0] = t4, b4[1] = 4 * t3 * u, b4[2] = 6 * t2 * u2, b4[3] = 4 * t * u3, b4[4] = u4;
    b5[0] = t4 * t, b5[1] = 5 * t4 * u, b5[2] = 10 * t3 * u2, b5[3] = 10 * t2 * u3, b5[4] = 5 * t * u4, b5[5] = u4 * u;
  }
  double value(const std::array<double, 6>& p) const {
    double v = 0;
    for (int i = 0; i < 6; ++i) v += b5[i] * p[i];
    return v;
  }
  // d/du of a quintic Bézier: 5 Σ B_{i,4}(u) (p_{i+1} − p_i).
  double derivative(const std::array<double, 6>& p) const {
    double v = 0;
    for (int i = 0; i < 5; ++i) v += b4[i] * (p[i + 1] - p[i]);
    return 5 * v;
  }
};

}  // namespace

SmoothCurve::SmoothCurve(const std::vector<Knot>& k, double curviness)
    : SmoothCurve(k, std::vector<double>(k.empty() ? 0 : k.size() - 1, curviness)) {}

SmoothCurve::SmoothCurve(const std::vector<Knot>& k, const std::vector<double>& curviness) {
  if (k.size() < 2) throw std::invalid_argument("a smooth curve needs two knots");
  if (curviness.size() != k.size() - 1) throw std::invalid_argument("a smooth curve needs one curviness per segment");
  for (std::size_t i = 0; i + 1 < k.size(); ++i) {
    if (!(k[i + 1].x > k[i].x)) throw std::invalid_argument("a smooth curve's knots must increase in x");
    const double c = 0.1 + 0.8 * curviness[i];
    const Knot &a = k[i], &b = k[i + 1];
    // The corner: where the two tangent lines meet; control points pulled toward it by c.
    double xc = 0.5 * (a.x + b.x);
    if (std::abs(a.slope - b.slope) > std::sqrt(std::numeric_limits<double>::epsilon()))
      xc = (b.y - a.y - b.x * b.slope + a.x * a.slope) / (a.slope - b.slope);
    const double yc = (xc - b.x) * b.slope + b.y;
    Segment s;
    s.x = {a.x, a.x + c * (xc - a.x), a.x + c * (xc - a.x), b.x + c * (xc - b.x), b.x + c * (xc - b.x), b.x};
    s.y = {a.y, a.y + c * (yc - a.y), a.y + c * (yc - a.y), b.y + c * (yc - b.y), b.y + c * (yc - b.y), b.y};
    for (int j = 0; j <= kGuesses; ++j) {
      const double xj = s.x[0] + (s.x[5] - s.x[0]) * j / kGuesses;
      s.u_at[static_cast<std::size_t>(j)] = solve_u(s, xj, static_cast<double>(j) / kGuesses);
    }
    segments_.push_back(s);
  }
  for (const auto& knot : k) knot_x_.push_back(knot.x);
  y0_ = k.front().y, slope0_ = k.front().slope, y1_ = k.back().y, slope1_ = k.back().slope;
}

std::vector<double> SmoothCurve::knots() const { return knot_x_; }

const SmoothCurve::Segment& SmoothCurve::segment(double x) const {
  for (std::size_t i = 0; i + 1 < segments_.size(); ++i)
    if (x < knot_x_[i + 1]) return segments_[i];
  return segments_.back();
}

double SmoothCurve::guess_u(const Segment& s, double x) {
  const double t = std::clamp((x - s.x[0]) / (s.x[5] - s.x[0]), 0.0, 1.0) * kGuesses;
  const int j = std::min(static_cast<int>(t), kGuesses - 1);
  const auto k = static_cast<std::size_t>(j);
  return s.u_at[k] + (t - j) * (s.u_at[k + 1] - s.u_at[k]);
}

double SmoothCurve::solve_u(const Segment& s, double x, double guess) {
  // x(u) increases on a valid corner: Newton from the guess, kept inside a shrinking bracket (bisection
  // whenever a step would leave it), to a few ulps of x.
  constexpr double eps = std::numeric_limits<double>::epsilon();
  const double tol = 8 * eps * std::max(1.0, std::abs(x));
  double lo = 0, hi = 1;
  double u = guess;
  for (int i = 0; i < 64; ++i) {
    const Basis b(u);
    const double f = b.value(s.x) - x;
    if (std::abs(f) <= tol) break;
    (f < 0 ? lo : hi) = u;
    const double d = b.derivative(s.x);
    const double newton = d > 0 ? u - f / d : -1;
    if (!(newton > lo && newton < hi)) {
      u = 0.5 * (lo + hi);
      continue;
    }
    // A Newton step this small leaves an error of order its square: take it and stop (saves an evaluation).
    const bool last = std::abs(newton - u) <= 1e-9;
    u = newton;
    if (last) break;
  }
  return u;
}

double SmoothCurve::value(double x) const {
  if (x < x_min()) return y0_ + slope0_ * (x - x_min());
  if (x > x_max()) return y1_ + slope1_ * (x - x_max());
  const Segment& s = segment(x);
  return Basis(solve_u(s, x, guess_u(s, x))).value(s.y);
}

double SmoothCurve::derivative(double x) const {
  double dydx;
  value(x, dydx);
  return dydx;
}

double SmoothCurve::value(double x, double& dydx) const {
  if (x < x_min()) return dydx = slope0_, y0_ + slope0_ * (x - x_min());
  if (x > x_max()) return dydx = slope1_, y1_ + slope1_ * (x - x_max());
  const Segment& s = segment(x);
  const Basis b(solve_u(s, x, guess_u(s, x)));
  dydx = b.derivative(s.y) / b.derivative(s.x);
  return b.value(s.y);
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

namespace cuffwatch::model {

SmoothCurve force_velocity_curve(const ForceVelocityParams& p) {
  // OpenSim's checks (SmoothSegmentedFunctionFactory::createFiberForceVelocityCurve), by property name.
  const double fmax = p.max_eccentric_velocity_force_multiplier, dC = p.concentric_slope_at_vmax,
               dNearC = p.concentric_slope_near_vmax, dIso = p.isometric_slope, dE = p.eccentric_slope_at_vmax,
               dNearE = p.eccentric_slope_near_vmax;
  auto require = [](bool ok, const char* what) {
    if (!ok) throw std::invalid_argument(std::string("ForceVelocityCurve: ") + what);
  };
  require(fmax > 1, "max_eccentric_velocity_force_multiplier must be greater than 1");
  require(dC >= 0 && dC < 1, "concentric_slope_at_vmax must be in [0, 1)");
  require(dNearC > dC && dNearC <= 1, "concentric_slope_near_vmax must be greater than concentric_slope_at_vmax and at most 1");
  require(dIso > 1, "isometric_slope must be greater than 1");
  require(dE >= 0 && dE < fmax - 1, "eccentric_slope_at_vmax must be in [0, max_eccentric_velocity_force_multiplier - 1)");
  require(dNearE >= dE && dNearE < fmax - 1,
          "eccentric_slope_near_vmax must be at least eccentric_slope_at_vmax and less than max_eccentric_velocity_force_multiplier - 1");
  require(p.concentric_curviness >= 0 && p.concentric_curviness <= 1, "concentric_curviness must be in [0, 1]");
  require(p.eccentric_curviness >= 0 && p.eccentric_curviness <= 1, "eccentric_curviness must be in [0, 1]");
  // The knots "near vmax" sit at ±0.9 on the line that averages the two slopes there.
  const double y_near_c = 0.5 * dNearC * 0.1 + 0.5 * dC * 0.1;
  const double y_near_e = fmax - 0.5 * dNearE * 0.1 - 0.5 * dE * 0.1;
  return SmoothCurve({{-1, 0, dC}, {-0.9, y_near_c, dNearC}, {0, 1, dIso}, {0.9, y_near_e, dNearE}, {1, fmax, dE}},
                     std::vector<double>{p.concentric_curviness, p.concentric_curviness, p.eccentric_curviness, p.eccentric_curviness});
}

}  // namespace cuffwatch::model
