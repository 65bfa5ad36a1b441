// Millard2012EquilibriumMuscle as OpenSim defines it: its four curves at the points their parameters name
// (OpenSim's ActiveForceLengthCurve, FiberForceLengthCurve, TendonForceLengthCurve, ForceVelocityCurve and
// SmoothSegmentedFunctionFactory), smooth across every segment joint; the static equilibrium of the generic
// shoulder model's rotator cuff solved to 1e-9·F_iso; the rigid-tendon force affine in activation as OpenSim's
// muscle computes it; and arm26's Thelen2003Muscles read as Millard the way OpenSim's static-optimisation test
// reads them (../shared/opensim-reference/README.md).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <numbers>
#include <string>
#include <vector>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/millard_muscle.hpp"
#include "cuffwatch/model/osim_reader.hpp"

using namespace cuffwatch::model;

namespace {

const std::string kShared = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/";

const Model& generic_model() {
  static const Model m = read_osim_file(kShared + "models/ThoracoscapularShoulderModel.osim");
  return m;
}

const std::vector<std::string>& cuff_names() {
  static const std::vector<std::string> names{"Supraspinatus_A", "Supraspinatus_P", "Infraspinatus_S", "Infraspinatus_I",
                                              "TeresMinor",      "Subscapularis_S", "Subscapularis_M", "Subscapularis_I"};
  return names;
}

// A muscle with nothing but its type: every property at OpenSim's default.
MillardMuscle default_muscle(std::map<std::string, double> properties = {}) {
  Muscle mu;
  mu.name = "test";
  mu.type_name = "Millard2012EquilibriumMuscle";
  mu.properties = std::move(properties);
  return MillardMuscle::from(mu);
}

// Left and right limits of value and slope at x, from points 1e-7 (relative) either side. The corners' control
// points make the curvature vanish at every knot, so the slope differs by O(δ²) there when the curve is C1.
void expect_smooth_at(const SmoothCurve& c, double x, const char* name) {
  const double d = 1e-7 * std::max(1.0, std::abs(x));
  double sl, sr;
  const double vl = c.value(x - d, sl), vr = c.value(x + d, sr);
  const double slope = std::max({1.0, std::abs(sl), std::abs(sr)});
  EXPECT_NEAR(vl, vr, 2 * d * slope * 1.001 + 1e-13) << name << " value jumps at x = " << x;
  EXPECT_NEAR(sl, sr, 1e-6 * slope) << name << " slope jumps at x = " << x;
}

}  // namespace

// ---- curves at the points their parameters name --------------------------------------------------------------

TEST(Millard, ActiveForceLengthPeaksAtOneAtTheOptimalLength) {
  // ActiveForceLengthCurve: the plateau's knot is (1, 1) with slope 0; the ends (0.4441, 1.8123) at the floor,
  // which the damped model (OpenSim's default) sets to 0 and the classic model raises to 0.1.
  const MillardMuscle m = default_muscle();
  double slope;
  EXPECT_NEAR(m.active_force_length.value(1.0, slope), 1.0, 1e-12);
  EXPECT_NEAR(slope, 0.0, 1e-12);
  EXPECT_NEAR(m.active_force_length.value(0.4441), 0.0, 1e-12);
  EXPECT_NEAR(m.active_force_length.value(1.8123), 0.0, 1e-12);
  EXPECT_NEAR(m.active_force_length.value(0.3), 0.0, 1e-12);   // flat outside the domain
  EXPECT_LT(m.active_force_length.value(0.95), 1.0);
  EXPECT_LT(m.active_force_length.value(1.05), 1.0);
  const MillardMuscle classic = default_muscle({{"fiber_damping", 0.0}});
  EXPECT_NEAR(classic.active_force_length.value(0.3), 0.1, 1e-12);
  EXPECT_NEAR(classic.active_force_length.value(1.0), 1.0, 1e-12);
}

TEST(Millard, TendonForceIsOneAtItsStrainAtOneNormForce) {
  // TendonForceLengthCurve defaults: strain 0.049 at F_iso, stiffness there 1.375/0.049; slack below l_TS.
  const MillardMuscle m = default_muscle();
  double slope;
  EXPECT_NEAR(m.tendon_force_length.value(1.049, slope), 1.0, 1e-12);
  EXPECT_NEAR(slope, 1.375 / 0.049, 1e-9);
  EXPECT_NEAR(m.tendon_force_length.value(1.0, slope), 0.0, 1e-15);
  EXPECT_NEAR(slope, 0.0, 1e-12);
  EXPECT_EQ(m.tendon_force_length.value(0.97), 0.0);
  EXPECT_NEAR(m.tendon_force_length.value(1.06), 1.0 + 1.375 / 0.049 * 0.011, 1e-12);   // linear past the toe
  // The file's parameters override the defaults.
  const MillardMuscle stiff = default_muscle({{"TendonForceLengthCurve.strain_at_one_norm_force", 0.033}});
  EXPECT_NEAR(stiff.tendon_force_length.value(1.033, slope), 1.0, 1e-12);
  EXPECT_NEAR(slope, 1.375 / 0.033, 1e-9);
}

TEST(Millard, PassiveFiberForceIsOneAtStrainPointSeven) {
  // FiberForceLengthCurve defaults: 0 at strain 0 with slope 0, 1 at strain 0.7 with stiffness 2/0.7.
  const MillardMuscle m = default_muscle();
  double slope;
  EXPECT_NEAR(m.fiber_force_length.value(1.7, slope), 1.0, 1e-12);
  EXPECT_NEAR(slope, 2.0 / 0.7, 1e-9);
  EXPECT_NEAR(m.fiber_force_length.value(1.0, slope), 0.0, 1e-15);
  EXPECT_NEAR(slope, 0.0, 1e-12);
  EXPECT_EQ(m.fiber_force_length.value(0.8), 0.0);
}

TEST(Millard, ForceVelocityIsOneWithSlopeFiveWhenIsometric) {
  // ForceVelocityCurve defaults (OpenSim 4.x): isometric_slope 5, max_eccentric_velocity_force_multiplier 1.4,
  // slopes near v_max 0.25 / 0.15 at ±0.9, slopes at v_max 0 (the damped model forces them to 0).
  const MillardMuscle m = default_muscle();
  const SmoothCurve& fv = m.force_velocity;
  double slope;
  EXPECT_EQ(fv.value(0.0, slope), 1.0);
  EXPECT_NEAR(slope, 5.0, 1e-12);
  EXPECT_NEAR(fv.value(-1.0, slope), 0.0, 1e-15);   // no force when shortening at v_max
  EXPECT_NEAR(slope, 0.0, 1e-12);
  EXPECT_NEAR(fv.value(-1.5), 0.0, 1e-15);
  EXPECT_NEAR(fv.value(1.0, slope), 1.4, 1e-15);     // the eccentric asymptote
  EXPECT_NEAR(slope, 0.0, 1e-12);
  EXPECT_NEAR(fv.value(3.0), 1.4, 1e-15);
  // The knots near v_max sit on the mean of the two slopes: 0.5·(0.25 + 0)·0.1 and 1.4 − 0.5·(0.15 + 0)·0.1.
  EXPECT_NEAR(fv.value(-0.9, slope), 0.0125, 1e-14);
  EXPECT_NEAR(slope, 0.25, 1e-12);
  EXPECT_NEAR(fv.value(0.9, slope), 1.3925, 1e-14);
  EXPECT_NEAR(slope, 0.15, 1e-12);
  // Monotone between the asymptotes, approaching 1.4 from below.
  double previous = -1;
  for (double v = -1.2; v <= 1.2; v += 0.001) {
    const double f = fv.value(v);
    EXPECT_GE(f, previous) << v;
    EXPECT_LE(f, 1.4 + 1e-15) << v;
    previous = f;
  }
  EXPECT_LT(fv.value(0.99), 1.4);
  // Classic Hill (elastic tendon, no damping): slopes at v_max raised to half those near it, so the curve keeps
  // falling past −v_max: 0 − 0.125·0.1.
  const MillardMuscle classic = default_muscle({{"fiber_damping", 0.0}});
  EXPECT_NEAR(classic.force_velocity.value(-1.1, slope), -0.0125, 1e-14);
  EXPECT_NEAR(slope, 0.125, 1e-12);
  EXPECT_NEAR(classic.force_velocity.value(1.1), 1.4 + 0.075 * 0.1, 1e-14);
}

TEST(Millard, EveryCurveIsContinuousInValueAndSlopeAcrossItsJoints) {
  const MillardMuscle damped = default_muscle(), classic = default_muscle({{"fiber_damping", 0.0}});
  const MillardMuscle tuned = default_muscle({{"ActiveForceLengthCurve.min_norm_active_fiber_length", 0.25},
                                              {"ActiveForceLengthCurve.transition_norm_fiber_length", 0.77},
                                              {"ActiveForceLengthCurve.max_norm_active_fiber_length", 1.9},
                                              {"ActiveForceLengthCurve.shallow_ascending_slope", 0.75},
                                              {"FiberForceLengthCurve.strain_at_zero_force", -0.18},
                                              {"FiberForceLengthCurve.strain_at_one_norm_force", 0.5},
                                              {"ForceVelocityCurve.concentric_curviness", 0.2},
                                              {"ForceVelocityCurve.eccentric_curviness", 1.0}});
  int joints = 0;
  for (const MillardMuscle* m : {&damped, &classic, &tuned}) {
    const std::pair<const SmoothCurve*, const char*> curves[] = {{&m->active_force_length, "active force-length"},
                                                                 {&m->fiber_force_length, "passive force-length"},
                                                                 {&m->tendon_force_length, "tendon force-length"},
                                                                 {&m->force_velocity, "force-velocity"}};
    for (const auto& [curve, name] : curves)
      for (double x : curve->knots()) {   // interior joints and the two ends, where the linear extensions join
        expect_smooth_at(*curve, x, name);
        ++joints;
      }
  }
  EXPECT_EQ(joints, 3 * (6 + 3 + 3 + 5));
}

// ---- static equilibrium ----------------------------------------------------------------------------------------

// Over the generic model's rotator cuff: muscle-tendon lengths from below the slack-tendon limit to beyond the
// longest path over the pose grid, activations from the minimum to 1.
TEST(Millard, StaticEquilibriumResidualIsBelowOneBillionthOfIsometricForce) {
  const Model& model = generic_model();
  Data d(model);
  const int pe = model.coordinate_index("plane_elv"), se = model.coordinate_index("shoulder_elv"), ar = model.coordinate_index("axial_rot");
  constexpr double deg = std::numbers::pi / 180;
  for (const std::string& name : cuff_names()) {
    const Muscle& mu = model.muscles[static_cast<std::size_t>(model.muscle_index(name))];
    const MillardMuscle m = MillardMuscle::from(mu);
    // The path lengths the strain maps meet (16° grid over the maps' axes).
    double l_lo = 1e9, l_hi = 0;
    for (double a = -90; a < 102; a += 16)
      for (double p = -20; p < 160; p += 16)
        for (double s = 0; s < 144; s += 16) {
          Eigen::VectorXd q = model.default_coordinates();
          q[ar] = a * deg, q[pe] = p * deg, q[se] = s * deg;
          forward_kinematics(model, d, q);
          const double l = path_length(model, d, mu.path, q);
          l_lo = std::min(l_lo, l), l_hi = std::max(l_hi, l);
        }
    const double l_slack_limit = m.tendon_slack_length + m.min_fiber_length * std::cos(std::asin(std::min(1.0, m.parallelogram_height / m.min_fiber_length)));
    l_lo = std::min(0.95 * l_lo, 0.97 * l_slack_limit), l_hi *= 1.05;
    int solved = 0, slack = 0, max_iterations = 0;
    double worst = 0;
    const double f_iso = m.max_isometric_force;
    for (double act : {0.0, 0.01, 0.05, 0.1, 0.25, 0.5, 0.75, 1.0})
      for (int i = 0; i <= 300; ++i) {
        const double l_mt = l_lo + (l_hi - l_lo) * i / 300.0;
        const MuscleEquilibrium eq = static_equilibrium(m, l_mt, act);
        ASSERT_TRUE(eq.converged) << name << " l_mt " << l_mt << " a " << act;
        max_iterations = std::max(max_iterations, eq.iterations);
        // Recompute the balance from the reported state with the curves themselves.
        const double a = std::max(act, m.minimum_activation), l = eq.fiber_length, c = std::cos(eq.pennation);
        const double lN = l / m.optimal_fiber_length;
        EXPECT_NEAR(eq.tendon_length, l_mt - l * c, 1e-15);
        EXPECT_NEAR(eq.tendon_strain, eq.tendon_length / m.tendon_slack_length - 1, 1e-14);
        if (m.parallelogram_height > 0 && !eq.at_lower_bound) {
          EXPECT_NEAR(l * std::sin(eq.pennation), m.parallelogram_height, 1e-15);   // fixed-width pennation
        }
        const double tendon = f_iso * m.tendon_force_length.value(eq.tendon_length / m.tendon_slack_length);
        const double fiber = f_iso * (a * m.active_force_length.value(lN) + m.fiber_force_length.value(lN)) * c;
        EXPECT_NEAR(eq.tendon_force, tendon, 1e-12 * f_iso);
        if (!eq.at_lower_bound) {
          ++solved;
          EXPECT_LE(std::abs(fiber - tendon), 1e-9 * f_iso) << name << " l_mt " << l_mt << " a " << act;
          EXPECT_GT(l, m.min_fiber_length);
          worst = std::max(worst, std::abs(fiber - tendon) / f_iso);
        } else {
          // The slack-tendon branch: the fibre is as short as it can be, and even there it pulls at least as
          // hard as the tendon (so no longer fibre balances it). With the damped model's active floor of 0 the
          // fibre is force-free there, so the tendon is slack.
          ++slack;
          EXPECT_EQ(l, m.min_fiber_length);
          EXPECT_GE(fiber - tendon, -1e-9 * f_iso) << name << " l_mt " << l_mt << " a " << act;
          EXPECT_LE(eq.tendon_strain, 0.0);
          EXPECT_EQ(eq.tendon_force, 0.0);
        }
      }
    std::printf("%-16s l_mt %.4f..%.4f m: %d solved (max |residual| %.1e F_iso), %d at the minimum fibre length, <= %d iterations\n",
                name.c_str(), l_lo, l_hi, solved, worst, slack, max_iterations);
    EXPECT_GT(solved, 1000) << name;
    EXPECT_GT(slack, 0) << name;
  }
}

TEST(Millard, StaticEquilibriumStrainRisesWithPathLengthAndActivation) {
  // What a strain map shows: at fixed activation the tendon strain rises with the path length, and at fixed
  // path length it rises with activation.
  const Model& model = generic_model();
  const MillardMuscle m = MillardMuscle::from(model.muscles[static_cast<std::size_t>(model.muscle_index("Supraspinatus_A"))]);
  const double l0 = m.tendon_slack_length + m.optimal_fiber_length;
  double previous = -1;
  for (double l = 0.9 * l0; l < 1.3 * l0; l += 0.001 * l0) {
    const double e = static_equilibrium(m, l, 0.01).tendon_strain;
    EXPECT_GE(e, previous - 1e-12) << l;
    previous = e;
  }
  double prev_a = -1;
  for (double a = 0.01; a <= 1.0; a += 0.01) {
    const double e = static_equilibrium(m, l0, a).tendon_strain;
    EXPECT_GT(e, prev_a) << a;
    prev_a = e;
  }
}

// ---- rigid tendon ---------------------------------------------------------------------------------------------

TEST(Millard, RigidTendonForceIsExactlyAffineInActivation) {
  const Model& model = generic_model();
  int checked = 0, saturated = 0;
  for (const std::string& name : cuff_names()) {
    const MillardMuscle m = MillardMuscle::from(model.muscles[static_cast<std::size_t>(model.muscle_index(name))]);
    const double f_iso = m.max_isometric_force, v_max = m.max_contraction_velocity * m.optimal_fiber_length;
    const double l0 = m.tendon_slack_length + m.optimal_fiber_length;
    for (double l_mt = 0.5 * l0; l_mt <= 1.5 * l0; l_mt += 0.01 * l0)
      for (double v = -1.5 * v_max; v <= 1.5 * v_max; v += 0.1 * v_max) {
        const RigidTendonForce r = rigid_tendon_force(m, l_mt, v);
        EXPECT_GE(r.active, -1e-15 * f_iso);   // f_V is 0 at −v_max up to rounding in its corner
        for (double a = m.minimum_activation; a <= 1.0; a += 0.033) {
          const double t = rigid_tendon_tension(m, l_mt, v, a);
          if (r.affine(a) < 0) {
            // Fast shortening with little activation: damping would make the fibre push; OpenSim saturates.
            EXPECT_EQ(t, 0.0);
            ++saturated;
          } else {
            EXPECT_NEAR(t, r.affine(a), 1e-12 * f_iso) << name << " l_mt " << l_mt << " v " << v << " a " << a;
            ++checked;
          }
        }
        // Below the minimum activation OpenSim uses the minimum.
        EXPECT_EQ(rigid_tendon_tension(m, l_mt, v, 0.0), rigid_tendon_tension(m, l_mt, v, m.minimum_activation));
      }
  }
  EXPECT_GT(checked, 10000);
  EXPECT_GT(saturated, 0);
}

TEST(Millard, RigidTendonForceAtKnownStates) {
  // A straight muscle with OpenSim's defaults (F_iso 1000 N, l_opt 0.1 m, l_TS 0.2 m, v_max 10 l_opt/s,
  // damping 0.1): the fibre is the path minus the slack tendon.
  const MillardMuscle m = default_muscle();
  RigidTendonForce r = rigid_tendon_force(m, 0.3, 0.0);   // optimal length, isometric
  EXPECT_NEAR(r.active, 1000.0, 1e-9);
  EXPECT_NEAR(r.passive, 0.0, 1e-12);
  EXPECT_NEAR(r.fiber_length, 0.1, 1e-15);
  r = rigid_tendon_force(m, 0.2 + 0.17, 0.0);              // passive strain 0.7: passive force F_iso
  EXPECT_NEAR(r.passive, 1000.0, 1e-9);
  r = rigid_tendon_force(m, 0.3, -1.0);                    // shortening at v_max: no active force, damping −0.1·F_iso
  EXPECT_NEAR(r.norm_fiber_velocity, -1.0, 1e-15);
  EXPECT_NEAR(r.active, 0.0, 1e-12);
  EXPECT_NEAR(r.passive, -100.0, 1e-9);
  EXPECT_EQ(rigid_tendon_tension(m, 0.3, -1.0, 1.0), 0.0);
  r = rigid_tendon_force(m, 0.3, 2.0);                     // lengthening at twice v_max: 1.4·F_iso, damping +0.2·F_iso
  EXPECT_NEAR(r.active, 1400.0, 1e-9);
  EXPECT_NEAR(r.passive, 200.0, 1e-9);
  r = rigid_tendon_force(m, 0.2 + 0.03, -0.1);             // fibre below its minimum (0.4441 l_opt): the tendon buckles
  EXPECT_TRUE(r.clamped);
  EXPECT_EQ(r.affine(1.0), 0.0);
  EXPECT_NEAR(r.fiber_length, 0.04441, 1e-15);
  // Without damping (fiber_damping below 0.001 is none) the passive force is elastic only.
  const MillardMuscle undamped = default_muscle({{"fiber_damping", 0.0005}, {"ignore_tendon_compliance", 1}});
  EXPECT_EQ(undamped.fiber_damping, 0.0);
  EXPECT_NEAR(rigid_tendon_force(undamped, 0.3, -0.5).passive, 0.0, 1e-12);
}

TEST(Millard, StaticOptimizationCapacityIsOpenSimsInextensibleTendonActiveForce) {
  // OpenSim's StaticOptimizationTarget (use_muscle_physiology) takes calcInextensibleTendonActiveFiberForce(s, 1):
  // the rigid-tendon active force without passive forces. A straight muscle: the rigid model's A.
  const MillardMuscle m = default_muscle();
  for (double l_mt : {0.26, 0.3, 0.33})
    for (double v : {-0.5, 0.0, 0.4}) EXPECT_NEAR(static_optimization_capacity(m, l_mt, v), rigid_tendon_force(m, l_mt, v).active, 1e-9);
  EXPECT_EQ(static_optimization_capacity(m, 0.2 + 0.04, 0.0), 0.0);   // fibre shorter than its minimum
  // A pennated muscle (arm26 TRIlong: l_opt 0.134 m, α_opt 0.20943951): OpenSim 4.x takes cos φ at the
  // normalised fibre length (calcPennationAngle(lceN)), so at l = l_opt the capacity is F_iso·cos(asin(h/1)),
  // h = l_opt·sin α_opt in metres, where the muscle itself applies F_iso·cos α_opt.
  const double alpha = 0.20943951, l_opt = 0.134;
  const MillardMuscle tri = default_muscle({{"max_isometric_force", 798.52}, {"optimal_fiber_length", l_opt},
                                            {"tendon_slack_length", 0.143}, {"pennation_angle_at_optimal", alpha}});
  const double l_mt = 0.143 + l_opt * std::cos(alpha);
  EXPECT_NEAR(rigid_tendon_force(tri, l_mt, 0).active, 798.52 * std::cos(alpha), 1e-9);
  EXPECT_NEAR(static_optimization_capacity(tri, l_mt, 0), 798.52 * std::cos(std::asin(l_opt * std::sin(alpha))), 1e-9);
}

// ---- reading muscles -------------------------------------------------------------------------------------------

TEST(Millard, Arm26ThelenMusclesReadAsMillardKeepTheSharedProperties) {
  // ../shared/opensim-reference/README.md: OpenSim's testStaticOptimization renames arm26's Thelen2003Muscle to
  // Millard2012EquilibriumMuscle; the properties both types name alike are kept, the rest are Millard's defaults.
  const Model arm = read_osim_file(kShared + "opensim-reference/arm26/arm26.osim");
  const Muscle& tri = arm.muscles[static_cast<std::size_t>(arm.muscle_index("TRIlong"))];
  ASSERT_EQ(tri.type_name, "Thelen2003Muscle");
  EXPECT_THROW(MillardMuscle::from(tri), ModelError);   // not silently: the rename is asked for
  const MillardMuscle m = MillardMuscle::from(tri, MillardMuscle::Types::rename_to_millard);
  // Numbers from arm26.osim's <Thelen2003Muscle name="TRIlong">.
  EXPECT_EQ(m.max_isometric_force, 798.52);
  EXPECT_EQ(m.optimal_fiber_length, 0.134);
  EXPECT_EQ(m.tendon_slack_length, 0.143);
  EXPECT_EQ(m.pennation_angle_at_optimal, 0.20943951);
  EXPECT_EQ(m.max_contraction_velocity, 10.0);
  EXPECT_EQ(m.minimum_activation, 0.0);   // <minimum_activation> 0.0: Millard has a property of that name too
  // Millard's defaults for the rest: Thelen's FmaxTendonStrain 0.033 does not become the tendon's strain at F_iso.
  EXPECT_EQ(m.fiber_damping, 0.1);
  EXPECT_FALSE(m.ignore_tendon_compliance);
  EXPECT_NEAR(m.maximum_pennation_angle, std::acos(0.1), 1e-15);
  EXPECT_NEAR(m.tendon_force_length.value(1.049), 1.0, 1e-12);
  EXPECT_NEAR(m.fiber_force_length.value(1.7), 1.0, 1e-12);   // not Thelen's FmaxMuscleStrain 0.6
  EXPECT_NEAR(m.force_velocity.value(1.0), 1.4, 1e-15);
  EXPECT_NEAR(m.min_fiber_length, std::max(0.4441 * 0.134, 0.134 * std::sin(0.20943951) / std::sin(std::acos(0.1))), 1e-15);
  // Every arm26 muscle, with the file's own numbers.
  struct Expected {
    const char* name;
    double f_iso, l_opt, l_ts, alpha;
  };
  for (const Expected& e : {Expected{"TRIlong", 798.52, 0.134, 0.143, 0.20943951}, Expected{"TRIlat", 624.3, 0.1138, 0.098, 0.15707963},
                            Expected{"TRImed", 624.3, 0.1138, 0.0908, 0.15707963}, Expected{"BIClong", 624.3, 0.1157, 0.2723, 0.0},
                            Expected{"BICshort", 435.56, 0.1321, 0.1923, 0.0}, Expected{"BRA", 987.26, 0.0858, 0.0535, 0.0}}) {
    const MillardMuscle mm =
        MillardMuscle::from(arm.muscles[static_cast<std::size_t>(arm.muscle_index(e.name))], MillardMuscle::Types::rename_to_millard);
    EXPECT_EQ(mm.max_isometric_force, e.f_iso) << e.name;
    EXPECT_EQ(mm.optimal_fiber_length, e.l_opt) << e.name;
    EXPECT_EQ(mm.tendon_slack_length, e.l_ts) << e.name;
    EXPECT_EQ(mm.pennation_angle_at_optimal, e.alpha) << e.name;
    EXPECT_EQ(mm.max_contraction_velocity, 10.0) << e.name;
  }
}

TEST(Millard, ModelPropertiesReachTheMuscle) {
  // The generic shoulder model writes every ForceVelocityCurve property; the scaled model has rigid tendons.
  const Model& model = generic_model();
  const Muscle& mu = model.muscles[static_cast<std::size_t>(model.muscle_index("Supraspinatus_A"))];
  EXPECT_EQ(mu.properties.at("ForceVelocityCurve.concentric_slope_near_vmax"), 0.25);
  EXPECT_EQ(mu.properties.at("ignore_tendon_compliance"), 0.0);
  const MillardMuscle m = MillardMuscle::from(mu);
  EXPECT_EQ(m.max_contraction_velocity, 10.0);
  EXPECT_NEAR(m.force_velocity.value(-0.9), 0.0125, 1e-14);
  const Model scaled = read_osim_file(kShared + "models/right_arm_GH_full_scaled_preservingMass_muscles.osim");
  int rigid = 0;
  for (const Muscle& s : scaled.muscles) rigid += MillardMuscle::from(s).ignore_tendon_compliance;
  EXPECT_EQ(rigid, 5);   // 5 of the 22 muscles write <ignore_tendon_compliance>true
  // Changed curve properties change the curve.
  const MillardMuscle slow = default_muscle({{"ForceVelocityCurve.max_eccentric_velocity_force_multiplier", 1.8},
                                             {"max_contraction_velocity", 5.0}});
  EXPECT_NEAR(slow.force_velocity.value(1.0), 1.8, 1e-15);
  EXPECT_NEAR(rigid_tendon_force(slow, 0.3, 0.5).norm_fiber_velocity, 1.0, 1e-15);
}

TEST(Millard, OutOfRangePropertiesAreRefusedNamingTheMuscle) {
  auto message = [](std::map<std::string, double> properties) {
    try {
      default_muscle(std::move(properties));
    } catch (const ModelError& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_NE(message({{"ForceVelocityCurve.isometric_slope", 0.5}}).find("isometric_slope"), std::string::npos);
  EXPECT_NE(message({{"ForceVelocityCurve.max_eccentric_velocity_force_multiplier", 1.0}}).find("'test'"), std::string::npos);
  EXPECT_NE(message({{"ForceVelocityCurve.concentric_slope_near_vmax", 0.0}}).find("concentric_slope_near_vmax"), std::string::npos);
  EXPECT_NE(message({{"optimal_fiber_length", 0.0}}).find("optimal_fiber_length"), std::string::npos);
  EXPECT_NE(message({{"fiber_damping", 0.0}, {"minimum_activation", 0.0}}).find("minimum_activation"), std::string::npos);
  EXPECT_EQ(message({{"fiber_damping", 0.0}, {"minimum_activation", 0.0}, {"ignore_tendon_compliance", 1}}), "accepted");
}
