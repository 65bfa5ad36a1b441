#include "cuffwatch/model/millard_muscle.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>

#include "cuffwatch/model/osim_reader.hpp"

namespace cuffwatch::model {

namespace {

double property(const Muscle& m, const std::string& name, double fallback) {
  auto it = m.properties.find(name);
  return it == m.properties.end() ? fallback : it->second;
}

constexpr double kEps = std::numeric_limits<double>::epsilon();
const double kSignificantReal = std::pow(kEps, 7.0 / 8.0);   // SimTK::SignificantReal
const double kSqrtEps = std::sqrt(kEps);

[[noreturn]] void refuse(const Muscle& mu, const std::string& why) {
  throw ModelError("muscle '" + mu.name + "' (" + mu.type_name + "): " + why);
}

// MuscleFixedWidthPennationModel: the fibre keeps the height h = l_opt·sin(α_opt) of its parallelogram.
double pennation_min_fiber_length(const MillardMuscle& m) {
  return m.maximum_pennation_angle > kSignificantReal ? m.parallelogram_height / std::sin(m.maximum_pennation_angle)
                                                      : 0.01 * m.optimal_fiber_length;
}

double pennation_angle(const MillardMuscle& m, double l) {
  if (m.pennation_angle_at_optimal <= kEps) return 0.0;
  if (l <= pennation_min_fiber_length(m)) return m.maximum_pennation_angle;
  const double s = m.parallelogram_height / l;
  return s < std::sin(m.maximum_pennation_angle) ? std::asin(s) : m.maximum_pennation_angle;
}

// The fibre length that leaves the tendon at l_t (below the pennation limit: that limit).
double fiber_length_for_tendon(const MillardMuscle& m, double l_mt, double l_t) {
  const double l_pen = pennation_min_fiber_length(m);
  const double along = l_mt - l_t;
  if (along >= l_pen * std::cos(m.maximum_pennation_angle)) return std::sqrt(m.parallelogram_height * m.parallelogram_height + along * along);
  return l_pen;
}

// What every trial of one equilibrium shares: the muscle, the clamped activation, the path length, and the
// pennation limits (computed once, not per trial).
struct Problem {
  const MillardMuscle& m;
  double a, l_mt, tol;
  bool pennate;           // pennation_angle_at_optimal > eps (else φ = 0)
  double l_pen, sin_max;  // below l_pen, or where h/l reaches sin(φ_max), φ = φ_max
};

Problem problem(const MillardMuscle& m, double l_mt, double activation) {
  return {m,
          std::clamp(activation, m.minimum_activation, 1.0),
          l_mt,
          std::max(1e-8 * m.max_isometric_force, 10 * kSignificantReal),
          m.pennation_angle_at_optimal > kEps,
          pennation_min_fiber_length(m),
          std::sin(m.maximum_pennation_angle)};
}

// One point of the equilibrium iteration: position-level quantities, the residual and its slope. The pennation
// angle is kept as its sine and cosine (sin φ = h/l, cos φ = √(1 − sin²φ): no trigonometry per trial); φ itself
// only for the answer (angle()).
struct Trial {
  double l, sin_phi, cos_phi, lt, fm, ft, err, slope;
  bool at_max_pennation;
};

double angle(const Problem& p, const Trial& t) {
  if (!p.pennate) return 0.0;
  return t.at_max_pennation ? p.m.maximum_pennation_angle : std::asin(t.sin_phi);
}

// kEstrin: the curves by SmoothCurve::value_estrin (the table-started solves), else by value (OpenSim's cold start,
// reproduced as before bit for bit).
template <bool kEstrin = false>
Trial evaluate(const Problem& p, double l) {
  const MillardMuscle& m = p.m;
  const double f_iso = m.max_isometric_force, l_opt = m.optimal_fiber_length, l_ts = m.tendon_slack_length, h = m.parallelogram_height;
  Trial t{};
  t.l = l;
  // pennation_angle(m, l), as sine and cosine.
  bool phi_below_max = m.maximum_pennation_angle > 0;   // φ = 0 < φ_max
  if (!p.pennate) {
    t.sin_phi = 0, t.cos_phi = 1;
  } else if (l > p.l_pen && h / l < p.sin_max) {
    t.sin_phi = h / l, t.cos_phi = std::sqrt(1 - t.sin_phi * t.sin_phi);
    phi_below_max = true;
  } else {
    t.at_max_pennation = true;
    t.sin_phi = p.sin_max, t.cos_phi = std::cos(m.maximum_pennation_angle);
    phi_below_max = false;
  }
  const double c = t.cos_phi, s = t.sin_phi;
  t.lt = p.l_mt - l * c;
  double dfal, dfpe, dfse;
  double fal, fpe, fse;
  if constexpr (kEstrin) {
    fal = m.active_force_length.value_estrin(l / l_opt, dfal);
    fpe = m.fiber_force_length.value_estrin(l / l_opt, dfpe);
    fse = m.tendon_force_length.value_estrin(t.lt / l_ts, dfse);
  } else {
    fal = m.active_force_length.value(l / l_opt, dfal);
    fpe = m.fiber_force_length.value(l / l_opt, dfpe);
    fse = m.tendon_force_length.value(t.lt / l_ts, dfse);
  }
  // Fibre velocity 0: f_V = 1 and no damping force.
  t.fm = f_iso * (p.a * fal + fpe);
  t.ft = f_iso * fse;
  t.err = t.fm * c - t.ft;
  // d(err)/dl with the pennation angle following l (OpenSim's partials: calcFiberStiffness,
  // calc_DFiberForceAT_DFiberLength, calc_DTendonForce_DFiberLength).
  double dphi = 0;
  if (h > 0 && phi_below_max) dphi = (-(h / l) / l) / std::sqrt(1 - (h / l) * (h / l));
  const double dfm = f_iso * (p.a * dfal + dfpe) / l_opt;
  const double dfm_along = dfm * c - t.fm * s * dphi;
  const double dft = dfse * (f_iso / l_ts) * (l * s * dphi - c);
  t.slope = dfm_along - dft;
  return t;
}

// OpenSim's estimateMuscleFiberState with a static solution from fibre length l_start: Newton on the residual,
// each step halved until the residual shrinks, the fibre clamped at its minimum length, 200 iterations,
// 1e-8·F_iso; then polished to rounding.
template <bool kEstrin = false>
MuscleEquilibrium solve(const Problem& p, double l_start, double* last_slope = nullptr) {
  const MillardMuscle& m = p.m;
  const double l_min = m.min_fiber_length, tol = p.tol;
  Trial t = evaluate<kEstrin>(p, std::max(l_start, l_min));
  int iter = 0;
  while (std::abs(t.err) > tol && iter < 200) {
    const Trial prev = t;
    double h = 1;
    do {
      const double delta = -h * prev.err / prev.slope;
      double l;
      if (std::abs(delta) > kSignificantReal) {
        l = prev.l + delta;
      } else {
        // Stalled: approach from the other side, as OpenSim does.
        l = prev.l - (delta >= 0 ? 1 : -1) * kSqrtEps;
        h = 0;
      }
      t = evaluate<kEstrin>(p, std::max(l, l_min));
      if (h <= kSqrtEps) break;
      h *= 0.5;
    } while (std::abs(t.err) >= std::abs(prev.err));
    ++iter;
  }
  MuscleEquilibrium out;
  out.iterations = iter;
  if (std::abs(t.err) <= tol && t.l > l_min) {
    // OpenSim stops at 1e-8·F_iso. A few more plain Newton steps from its answer (quadratic convergence, kept
    // only while the residual shrinks) bring the residual to rounding: same root, strain no longer set by the
    // tolerance.
    for (int k = 0; k < 4 && std::abs(t.err) > 1e-13 * m.max_isometric_force && t.slope != 0; ++k) {
      const Trial next = evaluate<kEstrin>(p, std::max(t.l - t.err / t.slope, l_min));
      if (!(std::abs(next.err) < std::abs(t.err))) break;
      t = next;
    }
  }
  if (t.l <= l_min) {
    // The fibre at its minimum length (converged there, or pushed there by the iteration: OpenSim's
    // Warning_FiberAtLowerBound). The tendon takes the rest of the path; it is slack.
    if (t.l != l_min) t = evaluate<kEstrin>(p, l_min);
    out.at_lower_bound = true;
  } else if (std::abs(t.err) > tol) {
    out.converged = false;   // OpenSim: MuscleCannotEquilibrate
  }
  out.fiber_length = t.l;
  out.pennation = angle(p, t);
  out.tendon_length = t.lt;
  out.tendon_strain = t.lt / m.tendon_slack_length - 1;
  out.tendon_force = t.ft;
  out.residual = t.err;
  if (last_slope) *last_slope = t.slope;
  return out;
}

double cold_start(const MillardMuscle& m, double l_mt) { return fiber_length_for_tendon(m, l_mt, 1.01 * m.tendon_slack_length); }

}  // namespace

MillardMuscle MillardMuscle::from(const Muscle& mu, Types types) {
  if (types == Types::millard_only && mu.type_name != "Millard2012EquilibriumMuscle")
    refuse(mu, "is not a Millard2012EquilibriumMuscle (read it as one with MillardMuscle::Types::rename_to_millard)");
  MillardMuscle m{.max_isometric_force = property(mu, "max_isometric_force", 1000),
                  .optimal_fiber_length = property(mu, "optimal_fiber_length", 0.1),
                  .tendon_slack_length = property(mu, "tendon_slack_length", 0.2),
                  .pennation_angle_at_optimal = property(mu, "pennation_angle_at_optimal", 0),
                  .max_contraction_velocity = property(mu, "max_contraction_velocity", 10),
                  .minimum_activation = property(mu, "minimum_activation", 0.01),
                  .maximum_pennation_angle = property(mu, "maximum_pennation_angle", std::acos(0.1)),
                  .fiber_damping = property(mu, "fiber_damping", 0.1),
                  .ignore_tendon_compliance = property(mu, "ignore_tendon_compliance", 0) != 0,
                  .parallelogram_height = 0,
                  .min_fiber_length = 0,
                  .active_force_length = active_force_length_curve({}),
                  .fiber_force_length = fiber_force_length_curve({}),
                  .tendon_force_length = tendon_force_length_curve({}),
                  .force_velocity = force_velocity_curve({})};
  if (!(m.max_isometric_force > 0)) refuse(mu, "max_isometric_force must be positive");
  if (!(m.optimal_fiber_length > 0)) refuse(mu, "optimal_fiber_length must be positive");
  if (!(m.tendon_slack_length > 0)) refuse(mu, "tendon_slack_length must be positive");
  if (!(m.max_contraction_velocity > 0)) refuse(mu, "max_contraction_velocity must be positive");
  if (!(m.pennation_angle_at_optimal >= 0 && m.pennation_angle_at_optimal <= std::numbers::pi / 2 - kSignificantReal))
    refuse(mu, "pennation_angle_at_optimal must be in [0, pi/2)");
  if (!(m.maximum_pennation_angle >= 0 && m.maximum_pennation_angle <= std::numbers::pi / 2))
    refuse(mu, "maximum_pennation_angle must be in [0, pi/2]");
  if (!(m.fiber_damping >= 0)) refuse(mu, "fiber_damping must not be negative");

  ActiveForceLengthParams afl;
  afl.min_norm_active_fiber_length = property(mu, "ActiveForceLengthCurve.min_norm_active_fiber_length", afl.min_norm_active_fiber_length);
  afl.transition_norm_fiber_length = property(mu, "ActiveForceLengthCurve.transition_norm_fiber_length", afl.transition_norm_fiber_length);
  afl.max_norm_active_fiber_length = property(mu, "ActiveForceLengthCurve.max_norm_active_fiber_length", afl.max_norm_active_fiber_length);
  afl.shallow_ascending_slope = property(mu, "ActiveForceLengthCurve.shallow_ascending_slope", afl.shallow_ascending_slope);
  afl.minimum_value = property(mu, "ActiveForceLengthCurve.minimum_value", afl.minimum_value);
  ForceVelocityParams fv;
  const std::string f = "ForceVelocityCurve.";
  fv.concentric_slope_at_vmax = property(mu, f + "concentric_slope_at_vmax", fv.concentric_slope_at_vmax);
  fv.concentric_slope_near_vmax = property(mu, f + "concentric_slope_near_vmax", fv.concentric_slope_near_vmax);
  fv.isometric_slope = property(mu, f + "isometric_slope", fv.isometric_slope);
  fv.eccentric_slope_at_vmax = property(mu, f + "eccentric_slope_at_vmax", fv.eccentric_slope_at_vmax);
  fv.eccentric_slope_near_vmax = property(mu, f + "eccentric_slope_near_vmax", fv.eccentric_slope_near_vmax);
  fv.max_eccentric_velocity_force_multiplier =
      property(mu, f + "max_eccentric_velocity_force_multiplier", fv.max_eccentric_velocity_force_multiplier);
  fv.concentric_curviness = property(mu, f + "concentric_curviness", fv.concentric_curviness);
  fv.eccentric_curviness = property(mu, f + "eccentric_curviness", fv.eccentric_curviness);

  // OpenSim's Millard2012EquilibriumMuscle::extendFinalizeFromProperties. A damping below 0.001 means none.
  // The classic Hill model (elastic tendon, no damping) must keep its state derivative finite: activation
  // ≥ 0.01, an active floor ≥ 0.1, and force-velocity slopes at v_max ≥ half those near it. Otherwise (damped,
  // or rigid tendon) the singularities are gone: floor 0 and zero slopes at v_max.
  if (m.fiber_damping < 0.001) m.fiber_damping = 0;
  if (fv.concentric_slope_near_vmax < kSqrtEps) refuse(mu, "ForceVelocityCurve.concentric_slope_near_vmax must be at least sqrt(eps)");
  if (fv.eccentric_slope_near_vmax < kSqrtEps) refuse(mu, "ForceVelocityCurve.eccentric_slope_near_vmax must be at least sqrt(eps)");
  const bool classic = !m.ignore_tendon_compliance && m.fiber_damping == 0;
  if (classic) {
    if (m.minimum_activation < 0.01) refuse(mu, "minimum_activation must be at least 0.01 with an elastic tendon and no fiber_damping");
    afl.minimum_value = std::max(afl.minimum_value, 0.1);
    fv.concentric_slope_at_vmax = std::max(fv.concentric_slope_at_vmax, 0.5 * fv.concentric_slope_near_vmax);
    fv.eccentric_slope_at_vmax = std::max(fv.eccentric_slope_at_vmax, 0.5 * fv.eccentric_slope_near_vmax);
  } else {
    if (m.minimum_activation < 0) refuse(mu, "minimum_activation must not be negative");
    m.minimum_activation = std::min(m.minimum_activation, 1.0);
    afl.minimum_value = 0;
    fv.concentric_slope_at_vmax = std::min(fv.concentric_slope_at_vmax, 0.0);
    fv.eccentric_slope_at_vmax = std::min(fv.eccentric_slope_at_vmax, 0.0);
  }

  FiberForceLengthParams ffl;
  ffl.strain_at_zero_force = property(mu, "FiberForceLengthCurve.strain_at_zero_force", ffl.strain_at_zero_force);
  ffl.strain_at_one_norm_force = property(mu, "FiberForceLengthCurve.strain_at_one_norm_force", ffl.strain_at_one_norm_force);
  ffl.stiffness_at_low_force = property(mu, "FiberForceLengthCurve.stiffness_at_low_force", -1);
  ffl.stiffness_at_one_norm_force = property(mu, "FiberForceLengthCurve.stiffness_at_one_norm_force", -1);
  ffl.curviness = property(mu, "FiberForceLengthCurve.curviness", -1);
  TendonForceLengthParams tfl;
  tfl.strain_at_one_norm_force = property(mu, "TendonForceLengthCurve.strain_at_one_norm_force", tfl.strain_at_one_norm_force);
  tfl.stiffness_at_one_norm_force = property(mu, "TendonForceLengthCurve.stiffness_at_one_norm_force", -1);
  tfl.norm_force_at_toe_end = property(mu, "TendonForceLengthCurve.norm_force_at_toe_end", -1);
  tfl.curviness = property(mu, "TendonForceLengthCurve.curviness", -1);
  try {
    m.active_force_length = active_force_length_curve(afl);
    m.fiber_force_length = fiber_force_length_curve(ffl);
    m.tendon_force_length = tendon_force_length_curve(tfl);
    m.force_velocity = force_velocity_curve(fv);
  } catch (const std::invalid_argument& e) {
    refuse(mu, e.what());
  }

  m.parallelogram_height = m.optimal_fiber_length * std::sin(m.pennation_angle_at_optimal);
  m.min_fiber_length = std::max({kSignificantReal, afl.min_norm_active_fiber_length * m.optimal_fiber_length, pennation_min_fiber_length(m)});
  return m;
}

MuscleEquilibrium static_equilibrium(const MillardMuscle& m, double l_mt, double activation) {
  return solve(problem(m, l_mt, activation), cold_start(m, l_mt));
}

namespace {
// The table: path lengths from where the tendon goes slack at the minimum fibre length (below it every solve ends
// there) to l_TS + 2.5·l_opt (beyond the shoulder grid's longest cuff paths, ≤ l_TS + 1.9·l_opt), activations from
// the minimum to 1, evenly. Bilinear starts land within ~1e-4 of the root (17 activations left ~3.9 trials at low
// activation, 33 ~3.0); finer tables do not save another trial (one Newton step and the polish remain until the
// start is within ~1e-8).
constexpr int kStartLengths = 160, kStartActivations = 33;
constexpr double kStartSpanOptimal = 2.5;
// The largest strain ambiguity (pp) left by the polish's stopping rule at which a table start is accepted.
constexpr double kMaxAmbiguityPp = 3e-12;
}  // namespace

EquilibriumStarts::EquilibriumStarts(const MillardMuscle& m) {
  l0_ = m.tendon_slack_length + m.min_fiber_length * std::cos(pennation_angle(m, m.min_fiber_length));
  const double l1 = m.tendon_slack_length + kStartSpanOptimal * m.optimal_fiber_length;
  a0_ = m.minimum_activation;
  if (!(l1 > l0_) || !(1 - a0_ > 1e-3)) return;   // no table: every solve starts cold
  n_l_ = kStartLengths, n_a_ = kStartActivations;
  const double dl = (l1 - l0_) / (n_l_ - 1), da = (1 - a0_) / (n_a_ - 1);
  inv_dl_ = 1 / dl, inv_da_ = 1 / da;
  root_.resize(static_cast<std::size_t>(n_l_) * static_cast<std::size_t>(n_a_));
  for (int i = 0; i < n_l_; ++i)
    for (int j = 0; j < n_a_; ++j) {
      const MuscleEquilibrium eq = static_equilibrium(m, l0_ + dl * i, j + 1 == n_a_ ? 1.0 : a0_ + da * j);
      root_[static_cast<std::size_t>(i * n_a_ + j)] =
          eq.converged && !eq.at_lower_bound ? eq.fiber_length : std::numeric_limits<double>::quiet_NaN();
    }
}

double EquilibriumStarts::start(double l_mt, double activation) const {
  const double tl = (l_mt - l0_) * inv_dl_, ta = (activation - a0_) * inv_da_;
  if (!(tl >= 0 && tl < n_l_ - 1 && ta >= 0)) return std::numeric_limits<double>::quiet_NaN();   // also: no table
  const int i = static_cast<int>(tl), j = std::min(static_cast<int>(ta), n_a_ - 2);
  const double fl = tl - i, fa = ta - j;
  const double* r = &root_[static_cast<std::size_t>(i * n_a_ + j)];
  // NaN at any of the four nodes makes the start NaN: such cells are solved cold.
  return (1 - fl) * ((1 - fa) * r[0] + fa * r[1]) + fl * ((1 - fa) * r[n_a_] + fa * r[n_a_ + 1]);
}

MuscleEquilibrium static_equilibrium(const MillardMuscle& m, const EquilibriumStarts& starts, double l_mt, double activation) {
  const Problem p = problem(m, l_mt, activation);
  if (const double l_start = starts.start(l_mt, p.a); !std::isnan(l_start)) {
    double slope = 0;
    MuscleEquilibrium eq = solve<true>(p, l_start, &slope);
    // Kept only where the two starts can differ by no more than the polish's residual floor, and that floor is
    // worth ≤ 3e-12 pp: converged above the minimum fibre length (the cold start's flags there; checked against
    // it over 1.28 M equilibria, docs/performance.md "Strain"), at a well-conditioned root.
    if (eq.converged && !eq.at_lower_bound &&
        100 * 1e-13 * m.max_isometric_force <= kMaxAmbiguityPp * std::abs(slope) * m.tendon_slack_length)
      return eq;
  }
  return solve(p, cold_start(m, l_mt));
}

RigidTendonForce rigid_tendon_force(const MillardMuscle& m, double l_mt, double v_mt) {
  // Millard2012EquilibriumMuscle with ignore_tendon_compliance: calcMuscleLengthInfo, calcFiberVelocityInfo
  // (rigid branch) and calcMuscleDynamicsInfo.
  const double f_iso = m.max_isometric_force, l_opt = m.optimal_fiber_length, l_ts = m.tendon_slack_length;
  RigidTendonForce r;
  r.fiber_length = std::max(fiber_length_for_tendon(m, l_mt, l_ts), m.min_fiber_length);
  r.pennation = pennation_angle(m, r.fiber_length);
  const double c = std::cos(r.pennation);
  const double l_t = l_mt - r.fiber_length * c;
  // A buckling tendon (the path shorter than the shortest fibre plus the slack tendon) takes the motion.
  const double v_fiber = l_t < l_ts - kSignificantReal ? 0.0 : v_mt * c;
  r.norm_fiber_velocity = v_fiber / (l_opt * m.max_contraction_velocity);
  r.clamped = (r.fiber_length <= m.min_fiber_length && r.norm_fiber_velocity <= 0) || r.fiber_length < m.min_fiber_length;
  if (r.clamped) {
    r.norm_fiber_velocity = 0;
    return r;
  }
  const double lN = r.fiber_length / l_opt;
  const double fv = m.force_velocity.value(r.norm_fiber_velocity);   // exactly 1 at 0 (a knot)
  r.active = f_iso * m.active_force_length.value(lN) * fv * c;
  r.passive = f_iso * (m.fiber_force_length.value(lN) + m.fiber_damping * r.norm_fiber_velocity) * c;
  return r;
}

double rigid_tendon_tension(const MillardMuscle& m, double l_mt, double v_mt, double activation) {
  const RigidTendonForce r = rigid_tendon_force(m, l_mt, v_mt);
  if (r.clamped) return 0.0;
  const double a = std::clamp(activation, m.minimum_activation, 1.0);
  const double lN = r.fiber_length / m.optimal_fiber_length;
  const double fiber = m.max_isometric_force * (a * m.active_force_length.value(lN) * m.force_velocity.value(r.norm_fiber_velocity) +
                                                m.fiber_force_length.value(lN) + m.fiber_damping * r.norm_fiber_velocity);
  return std::max(fiber, 0.0) * std::cos(r.pennation);
}

double static_optimization_capacity(const MillardMuscle& m, double l_mt, double v_mt) {
  // calcInextensibleTendonActiveFiberForce(s, 1) → calcActiveFiberForceAlongTendon(1, l, v): the fibre
  // length from a rigid tendon (not clamped), zero force at or below the minimum fibre length.
  const double l_opt = m.optimal_fiber_length;
  const double l = fiber_length_for_tendon(m, l_mt, m.tendon_slack_length);
  if (l <= m.min_fiber_length) return 0.0;
  const double v_norm = v_mt * std::cos(pennation_angle(m, l)) / (l_opt * m.max_contraction_velocity);
  const double lN = l / l_opt;
  // OpenSim 4.x evaluates this pennation angle at l/l_opt (calcPennationAngle(lceN)); kept to match its numbers.
  const double cos_quirk = std::cos(pennation_angle(m, lN));
  return m.max_isometric_force * m.active_force_length.value(lN) * m.force_velocity.value(v_norm) * cos_quirk;
}

}  // namespace cuffwatch::model
