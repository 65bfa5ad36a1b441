// rmr::RmrStream's live path on the scaled shoulder model (issue 6, "Interfaces" and "Kinematics preprocessing"):
// raw coordinates filtered causally and differentiated, with the lag docs/rmr.md states; the activation-dynamics
// chain across frames; the published rates; a pause in the stream; the stream equal to FrameSolver frame by frame.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include "cuffwatch/model/model_file.hpp"
#include "cuffwatch/rmr/activation_bounds.hpp"
#include "cuffwatch/rmr/frame_problem.hpp"
#include "cuffwatch/rmr/frame_solver.hpp"
#include "cuffwatch/rmr/rmr_model.hpp"
#include "cuffwatch/rmr/rmr_stream.hpp"

using namespace cuffwatch;
using Eigen::Vector3d;
using Eigen::VectorXd;

namespace {

const model::Model& scaled() {
  static const model::Model m = model::read_model_file(std::string(CUFFWATCH_SOURCE_DIR) +
                                                       "/../shared/models/right_arm_GH_full_scaled_preservingMass_muscles.osim");
  return m;
}

// Correctness, not speed, is tested here: a generous budget so that a loaded CI machine never turns a frame into
// time_limit (bench/ measures the 5 ms live budget).
rmr::StreamOptions untimed() {
  rmr::StreamOptions o;
  o.solver.socp.max_time = 1.0;
  return o;
}

// A slow elevation, 0.5 Hz: shoulder_elv = 0.9 + 0.4 sin(πt) rad, plane_elv 0.5, axial_rot 0.1 — well below the
// 3 Hz cutoff, so the filter passes it with unit gain and a delay of about its DC group delay.
Vector3d slow_q(double t) { return {0.5, 0.9 + 0.4 * std::sin(std::numbers::pi * t), 0.1}; }
Vector3d slow_qdot(double t) { return {0.0, 0.4 * std::numbers::pi * std::cos(std::numbers::pi * t), 0.0}; }

}  // namespace

// Raw coordinates at 100 Hz: after the filter has settled, q, q̇ and q̈ follow the true motion delayed by the
// filter's lag (2/(2π·3 Hz) ≈ 106 ms, docs/rmr.md), and every frame solves.
TEST(RmrStream, RawCoordinatesAreFilteredWithTheDocumentedLag) {
  const rmr::RmrModel rmr(scaled());
  rmr::RmrStream stream(rmr, untimed());
  const double lag = stream.raw_lag_seconds();
  EXPECT_NEAR(lag, 2.0 / (2 * std::numbers::pi * 3.0), 1e-12);
  const double dt = 0.01;
  int solved = 0, frames = 0;
  double worst_q = 0, worst_qdot = 0;
  for (int k = 0; k <= 300; ++k) {
    const double t = dt * k;
    const rmr::StreamFrame& f = stream.push_raw(t, slow_q(t));
    ++frames;
    solved += f.ok();
    ASSERT_TRUE(f.solution.activations.allFinite());
    if (t < 1.0) continue;   // the filter's start-up (it starts in the steady state of the first sample)
    // The lagged truth: q(t − lag), q̇(t − lag − dt/2) (the backward difference sits half a step back).
    worst_q = std::max(worst_q, (f.q - slow_q(t - lag)).cwiseAbs().maxCoeff());
    worst_qdot = std::max(worst_qdot, (f.qdot - slow_qdot(t - lag - dt / 2)).cwiseAbs().maxCoeff());
  }
  std::printf("[rmr stream] raw 0.5 Hz elevation through the causal 3 Hz filter: |q - q(t - %.1f ms)| <= %.2e rad, "
              "|qdot - qdot(t - lag - dt/2)| <= %.2e rad/s; %d of %d frames solved\n", lag * 1e3, worst_q, worst_qdot, solved, frames);
  // A pure delay is the filter's low-frequency model: at 0.5 Hz (1/6 of the cutoff) its phase departs from it by
  // under a millisecond of delay and its gain from 1 by under 0.1 % — about 1e-3 rad on this 0.4 rad motion
  // (measured: 2.5e-4 rad, 7.8e-4 rad/s). A wrong lag (e.g. the zero-phase filter's 0, or twice 106 ms) is off by
  // 0.13 rad.
  EXPECT_LT(worst_q, 1e-3);
  EXPECT_LT(worst_qdot, 3e-3);
  EXPECT_EQ(solved, frames);
}

// The stream is FrameSolver frame by frame, with the previous frame's activations bounding the next (Δt from the
// frames' times), and publishes its rates.
TEST(RmrStream, ChainsActivationBoundsAndMatchesTheFrameSolver) {
  const rmr::RmrModel rmr(scaled());
  const rmr::StreamOptions options = untimed();
  rmr::RmrStream stream(rmr, options);
  rmr::RmrData data(rmr);
  rmr::FrameProblem frame(rmr);
  rmr::FrameSolver solver(rmr, options.solver);
  rmr::FrameSolution sol(rmr);
  VectorXd previous;
  int frames_at_step_bound = 0;
  const double dt = 0.005;   // 200 Hz
  for (int k = 0; k < 60; ++k) {
    const double t = 2.0 + dt * k;
    const Vector3d q = slow_q(t), qd = slow_qdot(t), qdd(0.0, -0.4 * std::numbers::pi * std::numbers::pi * std::sin(std::numbers::pi * t), 0.0);
    const rmr::StreamFrame& f = stream.push(t, q, qd, qdd);
    rmr::build_frame(rmr, data, q, qd, qdd, {}, previous, dt, options.frame, frame);
    solver.solve(frame, sol);
    ASSERT_TRUE(f.ok()) << f.solution.message;
    // At the solver's resolution, not at rounding: the stream's time step is t − t_prev, equal to 0.005 only to
    // rounding, so the two solve problems a bit apart and the solver resolves x to its tolerances (gap 1e-10,
    // feasibility 1e-9), not to 1e-12. Still a sharp check: where a time-step bound binds (frames 1–4 here), a
    // time step 0.1 % off moves x by about 9e-7, and bounds from the frame before the previous one by about 8e-4.
    EXPECT_LE((f.solution.x - sol.x).cwiseAbs().maxCoeff(), 1e-9) << "frame " << k;
    if (k > 0) {
      // Every activation within the activation-dynamics bounds from the previous frame (seed-002a eq. 2.5).
      bool at_step_bound = false;   // a bound that depends on the time step (not the floor a_min)
      for (int i = 0; i < rmr.num_muscles(); ++i) {
        const rmr::ActivationBounds b = rmr::activation_bounds(previous[i], dt, 0.01, 0.04, 0.01);
        const double a = f.solution.activations[i];
        EXPECT_GE(a, b.lower - 1e-9) << "frame " << k << " muscle " << i;
        EXPECT_LE(a, b.upper + 1e-9) << "frame " << k << " muscle " << i;
        const double a_min = rmr.muscles()[static_cast<std::size_t>(i)].minimum_activation;
        at_step_bound = at_step_bound || a > b.upper - 1e-7 || (b.lower > a_min + 1e-12 && a < b.lower + 1e-7);
      }
      frames_at_step_bound += at_step_bound;
    }
    previous = sol.activations;
    EXPECT_GT(f.compute_seconds, 0.0);
    EXPECT_GE(f.compute_seconds, f.build_seconds);
  }
  // The agreement above tests the time step and the chained bounds only where such a bound binds.
  EXPECT_GT(frames_at_step_bound, 0);
  EXPECT_NEAR(stream.last().input_rate_hz, 200.0, 1e-6);   // frames 5 ms apart
  EXPECT_GT(stream.last().sustainable_rate_hz, 0.0);
}

// A pause longer than the filter can bridge (> 1/(2·3 Hz)) restarts filter and differences: no spike of speed or
// acceleration from the jump, and the stream goes on.
TEST(RmrStream, APauseRestartsTheFilterWithoutASpike) {
  const rmr::RmrModel rmr(scaled());
  rmr::RmrStream stream(rmr, untimed());
  for (int k = 0; k < 50; ++k) stream.push_raw(0.01 * k, slow_q(0.01 * k));
  const Vector3d moved(0.6, 1.2, 0.0);   // the arm moved during a 2 s pause
  const rmr::StreamFrame& f = stream.push_raw(2.5, moved);
  EXPECT_TRUE(f.ok()) << f.solution.message;
  EXPECT_LE((f.q - moved).cwiseAbs().maxCoeff(), 1e-12);   // restarted: the first sample passes unchanged
  EXPECT_EQ(f.qdot.cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ(f.qddot.cwiseAbs().maxCoeff(), 0.0);
  const rmr::StreamFrame& g = stream.push_raw(2.51, moved);
  EXPECT_TRUE(g.ok()) << g.solution.message;
  EXPECT_LE(g.qdot.cwiseAbs().maxCoeff(), 1e-9);   // holding still after the restart
}
