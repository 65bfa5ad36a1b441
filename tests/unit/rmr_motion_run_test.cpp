// RMR over a motion (rmr::run_motion) and the frame export: frames chain (each frame's activations within the
// activation-dynamics bounds of the previous one, Δt from the time column), degrees are converted, the load is
// interpolated linearly and must cover the motion, a non-finite sample refuses its frame only, a missing free
// coordinate is an error naming it; frame_json's numbers read back bit for bit. The CLI and the SciPy cross-check:
// tests/integration/rmr_cli.test.mjs.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/rmr/activation_bounds.hpp"
#include "cuffwatch/rmr/frame_export.hpp"
#include "cuffwatch/rmr/motion_run.hpp"

using namespace cuffwatch;
using Eigen::Index;

namespace {

const model::Model& scaled() {
  static const model::Model m =
      model::read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/right_arm_GH_full_scaled_preservingMass_muscles.osim");
  return m;
}

// Abduction, 1 s at 100 Hz, in degrees: plane_elv 20°, shoulder_elv 20° → 80° (half a cosine), axial_rot 0.
model::MotionTable abduction(int frames = 100) {
  model::MotionTable t;
  t.name = "abduction";
  t.columns = {"plane_elv", "shoulder_elv", "axial_rot"};
  t.in_degrees = true;
  t.values.resize(frames, 3);
  for (int k = 0; k < frames; ++k) {
    const double s = 0.01 * k;
    t.time.push_back(s);
    t.values.row(k) << 20.0, 20.0 + 30.0 * (1 - std::cos(std::numbers::pi * s)), 0.0;
  }
  return t;
}

model::MotionTable brace_table(double until, double step) {
  model::MotionTable t;
  t.columns = {"force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z"};
  for (int k = 0; k * step <= until + 1e-12; ++k) t.time.push_back(k * step);
  t.values.resize(static_cast<Index>(t.time.size()), 6);
  for (std::size_t k = 0; k < t.time.size(); ++k) t.values.row(static_cast<Index>(k)) << 0.0, -10.0 - 10.0 * t.time[k], 0.0, 0.0, 0.0, 0.1 * t.time[k];
  return t;
}

}  // namespace

TEST(RmrMotionRun, FramesChainThroughTheActivationBoundsAndDegreesAreConverted) {
  const rmr::RmrModel rmr(scaled());
  const model::MotionTable motion = abduction();
  const rmr::LoadTrack load = rmr::load_track_from_table(scaled(), brace_table(1.0, 0.05), "ulna", "brace");
  rmr::MotionRunOptions options;
  options.lowpass_cutoff_hz = -1;   // the samples as given, so the frames' q can be compared with the file's
  const rmr::MotionRunResult r = rmr::run_motion(rmr, motion, &load, options);
  ASSERT_EQ(r.time.size(), 100u);
  ASSERT_EQ(r.muscles.size(), 22u);
  ASSERT_EQ(r.reserves.size(), 3u);
  EXPECT_EQ(r.converged_frames(), 100);
  for (std::size_t k = 0; k < r.frames.size(); ++k) EXPECT_TRUE(r.frames[k].outcome == rmr::SolveOutcome::solved || r.frames[k].outcome == rmr::SolveOutcome::solved_retry) << "frame " << k << ": " << r.frames[k].message;
  for (Index k = 0; k < 100; ++k) EXPECT_NEAR(r.q(k, 1), motion.values(k, 1) * std::numbers::pi / 180.0, 1e-15);
  const double minimum = rmr.muscles()[0].minimum_activation;
  for (Index k = 1; k < 100; ++k)
    for (Index i = 0; i < 22; ++i) {
      const rmr::ActivationBounds b = rmr::activation_bounds(r.activations(k - 1, i), r.time[k] - r.time[k - 1], 0.01, 0.04,
                                                             rmr.muscles()[static_cast<std::size_t>(i)].minimum_activation);
      EXPECT_GE(r.activations(k, i), b.lower - 1e-9) << "frame " << k << " muscle " << r.muscles[i];
      EXPECT_LE(r.activations(k, i), b.upper + 1e-9) << "frame " << k << " muscle " << r.muscles[i];
    }
  EXPECT_GT(minimum, 0.0);
  EXPECT_TRUE(r.activations.allFinite() && r.gh_force.allFinite() && r.reserve_controls.allFinite());
}

TEST(RmrMotionRun, TheLoadIsInterpolatedLinearlyAndMustCoverTheMotion) {
  const rmr::LoadTrack load = rmr::load_track_from_table(scaled(), brace_table(1.0, 0.05), "ulna", "brace");
  const model::ExternalForce mid = load.at(0.125);   // between the samples at 0.1 and 0.15 s
  EXPECT_NEAR(mid.force_in_ground.y(), -10.0 - 1.25, 1e-12);
  EXPECT_NEAR(mid.torque_in_ground.z(), 0.0125, 1e-12);
  EXPECT_EQ(mid.point_in_body, model::Vec3::Zero());   // no point columns: the body origin
  EXPECT_EQ(mid.body, scaled().body_index("ulna"));

  const rmr::RmrModel rmr(scaled());
  const rmr::LoadTrack short_load = rmr::load_track_from_table(scaled(), brace_table(0.5, 0.05), "ulna", "brace.sto");
  try {
    rmr::run_motion(rmr, abduction(), &short_load);
    FAIL() << "a load covering 0 .. 0.5 s was accepted for a motion of 0 .. 0.99 s";
  } catch (const rmr::RmrError& e) {
    EXPECT_NE(std::string(e.what()).find("brace.sto: the load covers t = 0 .. 0.5 s, the motion t = 0 .. 0.99 s"), std::string::npos) << e.what();
  }
  model::MotionTable no_force = brace_table(1.0, 0.05);
  no_force.columns[1] = "fy";
  EXPECT_THROW(rmr::load_track_from_table(scaled(), no_force, "ulna", "x.sto"), rmr::RmrError);
  EXPECT_THROW(rmr::load_track_from_table(scaled(), brace_table(1.0, 0.05), "ground", "x.sto"), rmr::RmrError);
}

TEST(RmrMotionRun, ANonFiniteSampleRefusesItsFrameAndTheRunGoesOn) {
  const rmr::RmrModel rmr(scaled());
  model::MotionTable motion = abduction();
  motion.values(40, 0) = std::numeric_limits<double>::quiet_NaN();
  const rmr::MotionRunResult r = rmr::run_motion(rmr, motion, nullptr);   // with the 3 Hz filter
  ASSERT_EQ(r.frames.size(), 100u);
  for (std::size_t k = 0; k < 100; ++k) {
    if (k == 40) {
      EXPECT_EQ(r.frames[k].frame_status, rmr::FrameStatus::invalid_state);
      EXPECT_EQ(r.frames[k].outcome, rmr::SolveOutcome::refused);
      EXPECT_NE(r.frames[k].message.find("plane_elv"), std::string::npos) << r.frames[k].message;
    } else {
      EXPECT_TRUE(r.frames[k].outcome == rmr::SolveOutcome::solved || r.frames[k].outcome == rmr::SolveOutcome::solved_retry)
          << "frame " << k << ": " << r.frames[k].message;
    }
  }
  // The refused frame keeps the previous frame's solution: finite, no NaN anywhere.
  EXPECT_TRUE(r.activations.allFinite() && r.gh_force.allFinite() && r.reserve_controls.allFinite() && r.cone_angle.allFinite());
  EXPECT_EQ(r.activations.row(40), r.activations.row(39));
}

TEST(RmrMotionRun, AMissingFreeCoordinateIsAnErrorNamingIt) {
  const rmr::RmrModel rmr(scaled());
  model::MotionTable motion = abduction();
  motion.columns[2] = "elbow_flexion";
  rmr::MotionRunOptions options;
  options.motion_source = "m.sto";
  try {
    rmr::run_motion(rmr, motion, nullptr, options);
    FAIL() << "accepted a motion without axial_rot";
  } catch (const rmr::RmrError& e) {
    EXPECT_NE(std::string(e.what()).find("m.sto: no column for the free coordinate 'axial_rot'"), std::string::npos) << e.what();
  }
}

TEST(RmrFrameExport, NumbersReadBackBitForBit) {
  const rmr::RmrModel rmr(scaled());
  std::vector<std::string> lines;
  rmr::MotionRunOptions options;
  const rmr::FrameExportContext context{options.solver.cone, options.solver.retry_band, options.frame.acceleration_band};
  std::vector<Eigen::MatrixXd> A_acc, A_F;
  std::vector<Eigen::VectorXd> x;
  rmr::run_motion(rmr, abduction(12), nullptr, [] { rmr::MotionRunOptions o; o.lowpass_cutoff_hz = -1; return o; }(),
                  [&](std::size_t k, double t, const rmr::FrameProblem& p, const rmr::FrameSolution& s) {
                    lines.push_back(rmr::frame_json(rmr, k, t, p, s, context));
                    A_acc.push_back(p.A_acc), A_F.push_back(p.A_F), x.push_back(s.x);
                  });
  ASSERT_EQ(lines.size(), 12u);
  for (std::size_t k = 0; k < lines.size(); ++k) {
    EXPECT_EQ(lines[k].find('\n'), std::string::npos);
    const nlohmann::json j = nlohmann::json::parse(lines[k]);
    EXPECT_EQ(j["frame"], k);
    EXPECT_EQ(j["status"], "ok");
    EXPECT_EQ(j["columns"].size(), 25u);
    for (Index r = 0; r < 3; ++r)
      for (Index c = 0; c < 25; ++c) {
        EXPECT_EQ(j["A_acc"][r][c].get<double>(), A_acc[k](r, c));
        EXPECT_EQ(j["A_F"][r][c].get<double>(), A_F[k](r, c));
      }
    for (Index i = 0; i < 25; ++i) EXPECT_EQ(j["ours"]["x"][i].get<double>(), x[k][i]);
    for (const char* key : {"weights", "b", "acc_lower", "acc_upper", "lower", "upper", "F0", "cone_axis", "normal_plane", "theta_max"})
      EXPECT_TRUE(j.contains(key)) << key;
  }
}
