#include "cuffwatch/model/millard_curves.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace cuffwatch::model {

namespace {

// The Bézier polynomial with control points p in power form about u = 0: coefficient j is C(5, j) Δʲp₀ (forward
// differences). About u = 1 it is the reversed polygon's about w = 1 − u, so the signs alternate in u − 1.
std::array<double, 6> power_form_at0(const std::array<double, 6>& p) {
  static constexpr double binomial[6] = {1, 5, 10, 10, 5, 1};
  std::array<double, 6> d = p, c{};
  for (int j = 0; j < 6; ++j) {
    c[static_cast<std::size_t>(j)] = binomial[j] * d[0];
    for (int i = 0; i + j < 5; ++i) d[static_cast<std::size_t>(i)] = d[static_cast<std::size_t>(i) + 1] - d[static_cast<std::size_t>(i)];
  }
  return c;
}
std::array<double, 6> power_form_at1(const std::array<double, 6>& p) {
  std::array<double, 6> r{};
  for (std::size_t i = 0; i < 6; ++i) r[i] = p[5 - i];
  std::array<double, 6> c = power_form_at0(r);
  for (std::size_t j = 1; j < 6; j += 2) c[j] = -c[j];
  return c;
}

// Value and d/dt of Σ c[i] tⁱ (Horner, both at once).
inline double horner(const std::array<double, 6>& c, double t, double& d) {
  double v = c[5];
  d = 0;
  for (int i = 4; i >= 0; --i) {
    d = d * t + v;
    v = v * t + c[static_cast<std::size_t>(i)];
  }
  return v;
}

// The same by Estrin's scheme: pairs first, then in t², so the chain of dependent multiply-adds is 3 long instead
// of 5 (what a Newton iteration over the curves waits on). Equal to Horner's to a few ulps, not bit for bit.
inline double estrin(const std::array<double, 6>& c, double t, double& d) {
  const double t2 = t * t;
  const double a0 = c[0] + c[1] * t, a1 = c[2] + c[3] * t, a2 = c[4] + c[5] * t;
  const double b0 = c[1] + 2 * c[2] * t, b1 = 3 * c[3] + 4 * c[4] * t, b2 = 5 * c[5];
  d = b0 + t2 * (b1 + t2 * b2);
  return a0 + t2 * (a1 + t2 * a2);
}

// x(u) and dx/du (y(u) and dy/du) from the power form nearer to u, by either scheme. (Templates on the segment
// type, which is SmoothCurve's private own.)
template <bool kEstrin, class Segment>
inline double x_at(const Segment& s, double u, double& dxdu) {
  if constexpr (kEstrin) return u <= 0.5 ? estrin(s.x_at0, u, dxdu) : estrin(s.x_at1, u - 1, dxdu);
  return u <= 0.5 ? horner(s.x_at0, u, dxdu) : horner(s.x_at1, u - 1, dxdu);
}
template <bool kEstrin, class Segment>
inline double y_at(const Segment& s, double u, double& dydu) {
  if constexpr (kEstrin) return u <= 0.5 ? estrin(s.y_at0, u, dydu) : estrin(s.y_at1, u - 1, dydu);
  return u <= 0.5 ? horner(s.y_at0, u, dydu) : horner(s.y_at1, u - 1, dydu);
}

template <bool kEstrin, class Segment>
double invert(const Segment& s, double x, double guess, double* dxdu) {
  // x(u) increases on a valid corner: Newton from the guess, kept inside a shrinking bracket (bisection
  // whenever a step would leave it), to a few ulps of x.
  constexpr double eps = std::numeric_limits<double>::epsilon();
  const double tol = 8 * eps * std::max(1.0, std::abs(x));
  double lo = 0, hi = 1;
  double u = guess;
  if (dxdu) *dxdu = std::numeric_limits<double>::quiet_NaN();
  for (int i = 0; i < 64; ++i) {
    double d;
    const double f = x_at<kEstrin>(s, u, d) - x;
    if (std::abs(f) <= tol) {
      if (dxdu) *dxdu = d;   // at the u returned: the caller need not evaluate it again
      break;
    }
    (f < 0 ? lo : hi) = u;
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

}  // namespace

inline double SmoothCurve::x_of(const Segment& s, double u, double& dxdu) { return x_at<false>(s, u, dxdu); }
inline double SmoothCurve::y_of(const Segment& s, double u, double& dydu) { return y_at<false>(s, u, dydu); }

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
    s.x_at0 = power_form_at0(s.x), s.x_at1 = power_form_at1(s.x);
    s.y_at0 = power_form_at0(s.y), s.y_at1 = power_form_at1(s.y);
    for (int j = 0; j <= kGuesses; ++j) {
      const auto n = static_cast<std::size_t>(j);
      const double xj = s.x[0] + (s.x[5] - s.x[0]) * j / kGuesses;
      s.u_at[n] = solve_u(s, xj, static_cast<double>(j) / kGuesses, nullptr);
      double dxdu;
      x_of(s, s.u_at[n], dxdu);
      // dx/du > 0 on a corner (its control polygon's x never decreases); a flat spot would only cost the guess.
      s.dudx_at[n] = dxdu > 0 ? 1 / dxdu : 0;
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
  // Cubic Hermite interpolation of u(x) between the two samples around x (values and slopes).
  const double w = s.x[5] - s.x[0];
  const double t = std::clamp((x - s.x[0]) / w, 0.0, 1.0) * kGuesses;
  const int j = std::min(static_cast<int>(t), kGuesses - 1);
  const auto k = static_cast<std::size_t>(j);
  const double r = t - j, h = w / kGuesses, r1 = 1 - r;
  const double u = (1 + 2 * r) * r1 * r1 * s.u_at[k] + r * r1 * r1 * h * s.dudx_at[k] + r * r * (3 - 2 * r) * s.u_at[k + 1] -
                   r * r * r1 * h * s.dudx_at[k + 1];
  return u > 0 ? (u < 1 ? u : 1.0) : 0.0;
}

double SmoothCurve::solve_u(const Segment& s, double x, double guess, double* dxdu) { return invert<false>(s, x, guess, dxdu); }

double SmoothCurve::value(double x) const {
  if (x < x_min()) return y0_ + slope0_ * (x - x_min());
  if (x > x_max()) return y1_ + slope1_ * (x - x_max());
  const Segment& s = segment(x);
  double dydu;
  return y_of(s, solve_u(s, x, guess_u(s, x), nullptr), dydu);
}

double SmoothCurve::derivative(double x) const {
  double dydx;
  value(x, dydx);
  return dydx;
}

template <bool kEstrin>
double SmoothCurve::evaluate(double x, double& dydx) const {
  if (x < x_min()) return dydx = slope0_, y0_ + slope0_ * (x - x_min());
  if (x > x_max()) return dydx = slope1_, y1_ + slope1_ * (x - x_max());
  const Segment& s = segment(x);
  double dxdu, dydu;
  const double u = invert<kEstrin>(s, x, guess_u(s, x), &dxdu);
  if (std::isnan(dxdu)) x_at<kEstrin>(s, u, dxdu);
  const double y = y_at<kEstrin>(s, u, dydu);
  dydx = dydu / dxdu;
  return y;
}

double SmoothCurve::value(double x, double& dydx) const { return evaluate<false>(x, dydx); }
double SmoothCurve::value_estrin(double x, double& dydx) const { return evaluate<true>(x, dydx); }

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
