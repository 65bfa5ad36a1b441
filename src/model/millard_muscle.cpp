#include "cuffwatch/model/millard_muscle.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace cuffwatch::model {

namespace {

double property(const Muscle& m, const char* name, double fallback) {
  auto it = m.properties.find(name);
  return it == m.properties.end() ? fallback : it->second;
}

const double kSignificantReal = std::pow(std::numeric_limits<double>::epsilon(), 7.0 / 8.0);

}  // namespace

MillardMuscle MillardMuscle::from(const Muscle& mu) {
  MillardMuscle m{.max_isometric_force = property(mu, "max_isometric_force", 1000),
                  .optimal_fiber_length = property(mu, "optimal_fiber_length", 0.1),
                  .tendon_slack_length = property(mu, "tendon_slack_length", 0.2),
                  .pennation_angle_at_optimal = property(mu, "pennation_angle_at_optimal", 0),
                  .minimum_activation = property(mu, "minimum_activation", 0.01),
                  .maximum_pennation_angle = property(mu, "maximum_pennation_angle", std::acos(0.1)),
                  .parallelogram_height = 0,
                  .min_fiber_length = 0,
                  .active_force_length = active_force_length_curve({}),
                  .fiber_force_length = fiber_force_length_curve({}),
                  .tendon_force_length = tendon_force_length_curve({})};
  ActiveForceLengthParams afl;
  afl.min_norm_active_fiber_length = property(mu, "ActiveForceLengthCurve.min_norm_active_fiber_length", afl.min_norm_active_fiber_length);
  afl.transition_norm_fiber_length = property(mu, "ActiveForceLengthCurve.transition_norm_fiber_length", afl.transition_norm_fiber_length);
  afl.max_norm_active_fiber_length = property(mu, "ActiveForceLengthCurve.max_norm_active_fiber_length", afl.max_norm_active_fiber_length);
  afl.shallow_ascending_slope = property(mu, "ActiveForceLengthCurve.shallow_ascending_slope", afl.shallow_ascending_slope);
  afl.minimum_value = property(mu, "ActiveForceLengthCurve.minimum_value", afl.minimum_value);
  // OpenSim's mode rule: with fibre damping (the default 0.1) the active curve's floor is set to 0; without it
  // (classic, elastic tendon) the floor is at least 0.1.
  const bool damped = property(mu, "fiber_damping", 0.1) >= 0.001;
  afl.minimum_value = damped ? 0.0 : std::max(afl.minimum_value, 0.1);
  m.active_force_length = active_force_length_curve(afl);
  FiberForceLengthParams ffl;
  ffl.strain_at_zero_force = property(mu, "FiberForceLengthCurve.strain_at_zero_force", ffl.strain_at_zero_force);
  ffl.strain_at_one_norm_force = property(mu, "FiberForceLengthCurve.strain_at_one_norm_force", ffl.strain_at_one_norm_force);
  ffl.stiffness_at_low_force = property(mu, "FiberForceLengthCurve.stiffness_at_low_force", -1);
  ffl.stiffness_at_one_norm_force = property(mu, "FiberForceLengthCurve.stiffness_at_one_norm_force", -1);
  ffl.curviness = property(mu, "FiberForceLengthCurve.curviness", -1);
  m.fiber_force_length = fiber_force_length_curve(ffl);
  TendonForceLengthParams tfl;
  tfl.strain_at_one_norm_force = property(mu, "TendonForceLengthCurve.strain_at_one_norm_force", tfl.strain_at_one_norm_force);
  tfl.stiffness_at_one_norm_force = property(mu, "TendonForceLengthCurve.stiffness_at_one_norm_force", -1);
  tfl.norm_force_at_toe_end = property(mu, "TendonForceLengthCurve.norm_force_at_toe_end", -1);
  tfl.curviness = property(mu, "TendonForceLengthCurve.curviness", -1);
  m.tendon_force_length = tendon_force_length_curve(tfl);

  m.parallelogram_height = m.optimal_fiber_length * std::sin(m.pennation_angle_at_optimal);
  const double pennation_min =
      m.maximum_pennation_angle > kSignificantReal ? m.parallelogram_height / std::sin(m.maximum_pennation_angle) : 0.01 * m.optimal_fiber_length;
  m.min_fiber_length = std::max({kSignificantReal, afl.min_norm_active_fiber_length * m.optimal_fiber_length, pennation_min});
  return m;
}

MuscleEquilibrium static_equilibrium(const MillardMuscle& m, double l_mt, double activation) {
  const double a = std::clamp(activation, m.minimum_activation, 1.0);
  const double f_iso = m.max_isometric_force, l_opt = m.optimal_fiber_length, l_ts = m.tendon_slack_length, h = m.parallelogram_height;
  const double eps = std::numeric_limits<double>::epsilon();
  auto pennation = [&](double l) {
    if (m.pennation_angle_at_optimal <= eps) return 0.0;
    if (l > h / std::sin(m.maximum_pennation_angle)) return std::min(std::asin(h / l), m.maximum_pennation_angle);
    return m.maximum_pennation_angle;
  };
  struct State {
    double l, phi, lt, fm, ft, err;
  };
  auto evaluate = [&](double l) {
    State s{l, pennation(l), 0, 0, 0, 0};
    s.lt = l_mt - l * std::cos(s.phi);
    s.fm = f_iso * (a * m.active_force_length.value(l / l_opt) + m.fiber_force_length.value(l / l_opt));
    s.ft = f_iso * m.tendon_force_length.value(s.lt / l_ts);
    s.err = s.fm * std::cos(s.phi) - s.ft;
    return s;
  };
  auto slope = [&](const State& s) {
    const double dfm = f_iso * (a * m.active_force_length.derivative(s.l / l_opt) + m.fiber_force_length.derivative(s.l / l_opt)) / l_opt;
    double dphi = 0;
    if (h > 0 && s.phi < m.maximum_pennation_angle) dphi = (-(h / s.l) / s.l) / std::sqrt(1 - (h / s.l) * (h / s.l));
    const double dfm_at = dfm * std::cos(s.phi) - s.fm * std::sin(s.phi) * dphi;
    const double dft = m.tendon_force_length.derivative(s.lt / l_ts) * (f_iso / l_ts) * (s.l * std::sin(s.phi) * dphi - std::cos(s.phi));
    return dfm_at - dft;
  };
  // Initial guess: the tendon 1 % beyond slack.
  double l0;
  {
    const double lat = l_mt - 1.01 * l_ts;
    const double l_pen_min = m.maximum_pennation_angle > 0 ? h / std::sin(m.maximum_pennation_angle) : 0;
    l0 = lat >= l_pen_min * std::cos(m.maximum_pennation_angle) ? std::sqrt(h * h + lat * lat) : l_pen_min;
    l0 = std::max(l0, m.min_fiber_length);
  }
  const double tol = std::max(1e-8 * f_iso, 10 * kSignificantReal);
  State s = evaluate(l0), prev = s;
  double d = slope(s);
  int iter = 0;
  while (std::abs(s.err) > tol && iter < 200) {
    double step_scale = 1;
    do {
      const double delta = -step_scale * prev.err / d;
      double l;
      if (std::abs(delta) > kSignificantReal) l = prev.l + delta;
      else l = prev.l - (delta >= 0 ? 1 : -1) * std::sqrt(eps), step_scale = 0;
      l = std::max(l, m.min_fiber_length);
      s = evaluate(l);
      if (step_scale <= std::sqrt(eps)) break;
      step_scale *= 0.5;
    } while (std::abs(s.err) >= std::abs(prev.err));
    prev = s;
    d = slope(s);
    ++iter;
  }
  MuscleEquilibrium out;
  out.iterations = iter;
  if (s.l <= m.min_fiber_length) {
    s = evaluate(m.min_fiber_length);
    out.at_lower_bound = true;
  }
  out.fiber_length = s.l;
  out.pennation = s.phi;
  out.tendon_length = s.lt;
  out.tendon_strain = s.lt / l_ts - 1;
  out.tendon_force = s.ft;
  return out;
}

}  // namespace cuffwatch::model
