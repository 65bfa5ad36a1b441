// OpenSim's own standard for static optimisation: arm26 through arm26_InverseKinematics.mot with the settings of
// arm26_Setup_StaticOptimization.xml (AnalyzeTool 0.25 .. 0.75 s, coordinates low-pass filtered at 6 Hz, model
// force set, activation exponent 2, muscle physiology on), the Thelen2003Muscles read as
// Millard2012EquilibriumMuscles as OpenSim's testStaticOptimization.cpp reads them, against
// std_Millard2012EquilibriumMuscle_arm26_StaticOptimization_activation.sto / _force.sto. OpenSim's pass criterion
// (the same test, CHECK_STORAGE_AGAINST_STANDARD in OpenSim/Auxiliary/auxiliaryTestFunctions.h, which compares
// Storage::compareWithStandard's per-column RMS error with the tolerance): each activation column's RMS difference
// below 0.04 and each force column's below 5 N. The largest per-frame differences are printed too (they are not
// OpenSim's criterion, and do not all stay inside 0.04 / 5 N: docs/model.md, "Static optimisation").
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "cuffwatch/model/dynamics.hpp"
#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/model/static_optimization.hpp"

using namespace cuffwatch::model;

namespace {

const std::string kRef = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/opensim-reference/arm26/";

StaticOptimizationRun arm26_setup() {
  StaticOptimizationRun run;   // arm26_Setup_StaticOptimization.xml
  run.start_time = 0.25;
  run.end_time = 0.75;
  run.preprocessing.lowpass_cutoff_hz = 6.0;
  run.options.activation_exponent = 2.0;
  run.options.use_muscle_physiology = true;
  run.options.muscle_types = MillardMuscle::Types::rename_to_millard;
  return run;
}

struct ColumnDifference {
  double rms = 0, worst = 0, at = 0;
};

// Per column: the RMS of ours − OpenSim over the standard's frames (OpenSim's measure) and the largest |ours − OpenSim|
// with its time, printed.
std::vector<ColumnDifference> compare(const char* what, const std::vector<std::string>& columns, const Eigen::MatrixXd& ours,
                                      const MotionTable& standard) {
  std::vector<ColumnDifference> out;
  for (std::size_t c = 0; c < standard.columns.size(); ++c) {
    const auto col = static_cast<Eigen::Index>(c);
    ColumnDifference d;
    double sq = 0;
    for (Eigen::Index f = 0; f < standard.values.rows(); ++f) {
      const double e = ours(f, col) - standard.values(f, col);
      sq += e * e;
      if (!(std::abs(e) <= d.worst)) d.worst = std::abs(e), d.at = standard.time[static_cast<std::size_t>(f)];
    }
    d.rms = std::sqrt(sq / static_cast<double>(standard.values.rows()));
    std::printf("arm26 static optimisation, %s %-8s: RMS |ours - OpenSim| %.4g, largest %.4g at t = %.4f s\n", what, columns[c].c_str(),
                d.rms, d.worst, d.at);
    out.push_back(d);
  }
  return out;
}

}  // namespace

TEST(Arm26StaticOptimization, ActivationsAndForcesMatchOpenSimsStandard) {
  const Model model = read_osim_file(kRef + "arm26.osim");
  const MotionTable motion = read_motion_file(kRef + "arm26_InverseKinematics.mot");
  const MotionTable act_std = read_motion_file(kRef + "std_Millard2012EquilibriumMuscle_arm26_StaticOptimization_activation.sto");
  const MotionTable force_std = read_motion_file(kRef + "std_Millard2012EquilibriumMuscle_arm26_StaticOptimization_force.sto");
  const std::vector<std::string> muscles{"TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA"};
  ASSERT_EQ(act_std.columns, muscles);
  ASSERT_EQ(force_std.columns, muscles);

  std::vector<std::string> missing;
  const StaticOptimizationResult ours = static_optimization_over_motion(model, motion, arm26_setup(), &missing);
  EXPECT_TRUE(missing.empty());
  ASSERT_EQ(ours.columns, muscles);   // OpenSim's labels, in the model's force-set order

  // The standard's frames: the padded, filtered grid from the frame at or before 0.25 s (0.2499997) to the one at
  // or before 0.75 s (0.7499995), 61 frames, stamps equal to the 20 digits the standard prints.
  ASSERT_EQ(ours.time.size(), act_std.time.size());
  for (std::size_t f = 0; f < ours.time.size(); ++f) ASSERT_NEAR(ours.time[f], act_std.time[f], 1e-15) << "frame " << f;

  int iterations = 0;
  double slowest = 0, violation = 0;
  for (std::size_t f = 0; f < ours.frames.size(); ++f) {
    const StaticOptimizationFrame& fr = ours.frames[f];
    EXPECT_TRUE(fr.converged()) << "t = " << ours.time[f] << ": " << to_string(fr.status) << " " << fr.message;
    iterations = std::max(iterations, fr.iterations);
    slowest = std::max(slowest, fr.solve_seconds);
    violation = std::max(violation, fr.constraint_violation);
  }
  EXPECT_EQ(ours.failed_frames(), 0);
  std::printf("arm26 static optimisation: %zu frames, at most %d iterations, largest |Σ r F − τ| %.3g N·m\n", ours.frames.size(),
              iterations, violation);

  int outside = 0;
  double last_outside = -1;
  for (Eigen::Index k = 0; k < act_std.values.rows(); ++k) {
    const double da = (ours.activations.row(k) - act_std.values.row(k)).cwiseAbs().maxCoeff();
    const double df = (ours.forces.row(k) - force_std.values.row(k)).cwiseAbs().maxCoeff();
    if (da > 0.04 || df > 5.0) ++outside, last_outside = act_std.time[static_cast<std::size_t>(k)];
  }
  std::printf("arm26 static optimisation: %d of %lld frames with a difference above 0.04 or 5 N (the last at t = %.4f s; OpenSim's criterion is the RMS below)\n", outside,
              static_cast<long long>(act_std.values.rows()), last_outside);
  const std::vector<ColumnDifference> a = compare("activation", muscles, ours.activations, act_std);
  const std::vector<ColumnDifference> f = compare("force     ", muscles, ours.forces, force_std);
  for (std::size_t c = 0; c < muscles.size(); ++c) {
    RecordProperty(muscles[c] + "_activation_rms", std::to_string(a[c].rms));
    RecordProperty(muscles[c] + "_force_rms_N", std::to_string(f[c].rms));
    EXPECT_LT(a[c].rms, 0.04) << muscles[c];   // OpenSim's testStaticOptimization tolerance (Millard2012EquilibriumMuscle)
    EXPECT_LT(f[c].rms, 5.0) << muscles[c];    // idem, N
  }
}

// OpenSim's standard forces meet this library's constraints: with the applied moment arms (applied_moment_arms) and
// the inverse dynamics of the preprocessed motion, Σ r·F_OpenSim = τ at both coordinates within 1e-3 N·m at every
// frame (measured: ≤ 1e-4, the 20-digit standard's own solver tolerance). This holds whatever muscle model made the
// standard, so it checks the geometry and dynamics half of the problem on its own. With −dl/dq instead, the shoulder
// row misses by 0.016 .. 0.024 N·m (BIClong's ellipsoid wrap), which is why OpenSim's force application is used.
TEST(Arm26StaticOptimization, OpenSimsForcesMeetTheConstraints) {
  const Model model = read_osim_file(kRef + "arm26.osim");
  const MotionTable motion = read_motion_file(kRef + "arm26_InverseKinematics.mot");
  const MotionTable force_std = read_motion_file(kRef + "std_Millard2012EquilibriumMuscle_arm26_StaticOptimization_force.sto");
  const Eigen::MatrixXd q = coordinates_from_motion(model, motion);
  CoordinatePreprocessing pp;
  pp.lowpass_cutoff_hz = 6.0;
  const CoordinateTrajectories st = preprocess_coordinates(motion.time, q, pp);
  Data data(model);
  Eigen::VectorXd tau(2), r(2), sum(2);
  double worst = 0;
  for (std::size_t f = 0; f < force_std.time.size(); ++f) {
    const auto k = static_cast<Eigen::Index>(frame_at_or_before(st.time, force_std.time[f]));
    ASSERT_NEAR(st.time[static_cast<std::size_t>(k)], force_std.time[f], 1e-15);
    const Eigen::VectorXd qf = st.q.row(k).transpose(), uf = st.qdot.row(k).transpose(), af = st.qddot.row(k).transpose();
    inverse_dynamics(model, data, qf, uf, af, {}, tau);
    forward_kinematics(model, data, qf);
    sum.setZero();
    for (std::size_t i = 0; i < model.muscles.size(); ++i) {
      applied_moment_arms(model, data, model.muscles[i].path, qf, uf, r);
      sum += r * force_std.values(static_cast<Eigen::Index>(f), static_cast<Eigen::Index>(i));
    }
    worst = std::max(worst, (sum - tau).cwiseAbs().maxCoeff());
  }
  std::printf("arm26: OpenSim's static-optimisation forces meet Σ r F = τ here within %.3g N·m\n", worst);
  EXPECT_LT(worst, 1e-3);
}

// The muscles reproduce the generalised forces inverse dynamics asks for, within the solver's tolerance, and every
// activation stays inside arm26's control bounds [0.00001, 1] (its min_control/max_control).
TEST(Arm26StaticOptimization, MusclesMeetInverseDynamicsWithinBounds) {
  const Model model = read_osim_file(kRef + "arm26.osim");
  const MotionTable motion = read_motion_file(kRef + "arm26_InverseKinematics.mot");
  const StaticOptimizationResult ours = static_optimization_over_motion(model, motion, arm26_setup());
  for (std::size_t f = 0; f < ours.frames.size(); ++f) {
    EXPECT_LT(ours.frames[f].constraint_violation, 1e-3) << "t = " << ours.time[f];   // N·m; τ here reaches ≈ 10 N·m
  }
  EXPECT_GE(ours.activations.minCoeff(), 0.00001 - 1e-12);
  EXPECT_LE(ours.activations.maxCoeff(), 1.0 + 1e-12);
}

// Warm starts change how fast a frame is solved, not what it converges to: solved tightly (tolerance 1e-9), the same
// frames started cold from 0 (as OpenSim starts them) agree to 1e-6. (At OpenSim's tolerance 1e-4, the default, they
// differ by up to 4e-3: that is the tolerance, not the start; docs/model.md.)
TEST(Arm26StaticOptimization, WarmStartGivesTheColdStartSolution) {
  const Model model = read_osim_file(kRef + "arm26.osim");
  const MotionTable motion = read_motion_file(kRef + "arm26_InverseKinematics.mot");
  StaticOptimizationRun warm = arm26_setup(), cold = arm26_setup();
  warm.options.convergence_tolerance = cold.options.convergence_tolerance = 1e-9;
  cold.options.warm_start = false;
  const StaticOptimizationResult w = static_optimization_over_motion(model, motion, warm);
  const StaticOptimizationResult c = static_optimization_over_motion(model, motion, cold);
  ASSERT_EQ(w.activations.rows(), c.activations.rows());
  const double d = (w.activations - c.activations).cwiseAbs().maxCoeff();
  std::printf("arm26: warm- and cold-started activations differ by at most %.3g\n", d);
  EXPECT_LT(d, 1e-6);
}

TEST(Arm26StaticOptimization, RefusesThelenMusclesUnlessRenamedAndBadExponents) {
  const Model model = read_osim_file(kRef + "arm26.osim");
  StaticOptimizationOptions o;
  try {
    StaticOptimizationSolver s(model, o);
    FAIL() << "Thelen2003Muscle accepted without rename_to_millard";
  } catch (const ModelError& e) {
    EXPECT_NE(std::string(e.what()).find("TRIlong"), std::string::npos) << e.what();
  }
  o.muscle_types = MillardMuscle::Types::rename_to_millard;
  o.activation_exponent = 0.5;
  try {
    StaticOptimizationSolver s(model, o);
    FAIL() << "exponent 0.5 accepted";
  } catch (const ModelError& e) {
    EXPECT_NE(std::string(e.what()).find("exponent 0.5"), std::string::npos) << e.what();
  }
}
