// RMR's per-frame problem (issue 6) built from the scaled shoulder model along a synthetic 100 Hz abduction with a
// 2 kg load at the elbow brace: time per frame (median and p99 over the motion, one core) and heap allocations per
// frame after the first call, which must be 0 (the benchmark fails otherwise: RMR runs in the live session).
// For scale, the authors' construction — forward dynamics with every actuator off and then with each of the 25 at
// a unit value — is timed on the same frames (BM_RmrProbingConstruction).
// The solve (issue 6, must-show 5): FrameSolver on the same frames, warm-started along the motion, and the whole
// live path (RmrStream::push: build + solve) — median and p99 per frame, solver iterations, outcomes, allocations.
// Run: build/bench/rmr_bench
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <vector>

#include "cuffwatch/model/dynamics.hpp"
#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/model/static_optimization.hpp"
#include "cuffwatch/rmr/frame_problem.hpp"
#include "cuffwatch/rmr/frame_solver.hpp"
#include "cuffwatch/rmr/rmr_stream.hpp"

#include "allocation_counter.hpp"

using namespace cuffwatch;

namespace {

const model::Model& scaled() {
  static const model::Model m =
      model::read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/right_arm_GH_full_scaled_preservingMass_muscles.osim");
  return m;
}

// The motion: abduction in the scapular plane region, plane_elv 0.35 rad and axial_rot 0 held, shoulder_elv raised
// from 0.2 to 1.8 rad and lowered again as 0.2 + 0.8·(1 − cos 2πt/T), T = 4 s, q̇ and q̈ its exact derivatives;
// 10 s at 100 Hz (1,000 frames, 2.5 repetitions). The load: 2 kg held at the brace, 19.6 N down at the ulna.
struct Frame {
  Eigen::Vector3d q, qdot, qddot;
};
std::vector<Frame> abduction() {
  std::vector<Frame> f;
  const double period = 4.0, w = 2 * M_PI / period;
  for (int k = 0; k < 1000; ++k) {
    const double t = 0.01 * k;
    f.push_back({{0.35, 0.2 + 0.8 * (1 - std::cos(w * t)), 0.0}, {0.0, 0.8 * w * std::sin(w * t), 0.0}, {0.0, 0.8 * w * w * std::cos(w * t), 0.0}});
  }
  return f;
}
std::vector<model::ExternalForce> load() { return {{scaled().body_index("ulna"), model::Vec3(0, -0.02, 0), model::Vec3(0, -2 * 9.80665, 0)}}; }

double percentile(std::vector<double> v, double p) {
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(std::min<double>(static_cast<double>(v.size() - 1), std::floor(p * static_cast<double>(v.size()))))];
}

void BM_RmrBuildFrame(benchmark::State& state) {
  const rmr::RmrModel rmr(scaled());
  rmr::RmrData data(rmr);
  rmr::FrameProblem fp(rmr);
  const std::vector<Frame> motion = abduction();
  const std::vector<model::ExternalForce> brace = load();
  const Eigen::VectorXd previous = Eigen::VectorXd::Constant(rmr.num_muscles(), 0.05);
  const rmr::FrameOptions options;
  // The first call may size what it grows (path node lists); every later one must not allocate.
  rmr::build_frame(rmr, data, motion[0].q, motion[0].qdot, motion[0].qddot, brace, previous, 0.01, options, fp);
  std::vector<double> us;
  us.reserve(1 << 20);
  std::size_t k = 0, failed = 0;
  const long before = g_allocations.load();
  for (auto _ : state) {
    const Frame& f = motion[k++ % motion.size()];
    const auto t0 = std::chrono::steady_clock::now();
    const rmr::FrameStatus s = rmr::build_frame(rmr, data, f.q, f.qdot, f.qddot, brace, previous, 0.01, options, fp);
    const auto t1 = std::chrono::steady_clock::now();
    if (us.size() < us.capacity()) us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
    failed += s != rmr::FrameStatus::ok;
    benchmark::DoNotOptimize(fp.A_acc.data());
  }
  const long allocations = g_allocations.load() - before;
  state.counters["allocations_per_frame"] = static_cast<double>(allocations) / static_cast<double>(std::max<benchmark::IterationCount>(1, state.iterations()));
  state.counters["median_us"] = percentile(us, 0.5);
  state.counters["p99_us"] = percentile(us, 0.99);
  state.counters["failed_frames"] = static_cast<double>(failed);
  if (allocations != 0) state.SkipWithError("build_frame allocated on the heap after its first call");
  if (failed != 0) state.SkipWithError("a frame of the abduction was refused");
}
BENCHMARK(BM_RmrBuildFrame)->Unit(benchmark::kMicrosecond);

// Per-frame time of one motion pass, frame after frame as a live session runs them. Each benchmark iteration is one
// frame; at the end of the 1,000 frames the stream starts over (first frame cold again), as a new session would.
struct FrameTimes {
  std::vector<double> us;
  std::size_t frames = 0, solved = 0, retried = 0, kept = 0, iterations = 0;
  FrameTimes() { us.reserve(1 << 20); }
  void add(double seconds, const rmr::FrameSolution& s) {
    if (us.size() < us.capacity()) us.push_back(seconds * 1e6);
    ++frames, iterations += static_cast<std::size_t>(s.iterations);
    solved += s.outcome == rmr::SolveOutcome::solved, retried += s.outcome == rmr::SolveOutcome::solved_retry;
    kept += s.outcome == rmr::SolveOutcome::kept_previous || s.outcome == rmr::SolveOutcome::refused;
  }
  void report(benchmark::State& state, long allocations) const {
    state.counters["median_us"] = percentile(us, 0.5);
    state.counters["p99_us"] = percentile(us, 0.99);
    state.counters["max_us"] = *std::max_element(us.begin(), us.end());
    state.counters["iterations_per_frame"] = static_cast<double>(iterations) / static_cast<double>(std::max<std::size_t>(frames, 1));
    state.counters["retried_frames"] = static_cast<double>(retried);
    state.counters["failed_frames"] = static_cast<double>(kept);
    state.counters["allocations_per_frame"] = static_cast<double>(allocations) / static_cast<double>(std::max<std::size_t>(frames, 1));
    state.counters["frames"] = static_cast<double>(frames);
  }
};

// The solve alone (the frame built outside the timed part): dense SOCP with the cone, warm-started frame to frame.
void BM_RmrSolveWarm(benchmark::State& state) {
  const bool cone = state.range(0) != 0;
  const rmr::RmrModel rmr(scaled());
  rmr::RmrData data(rmr);
  rmr::FrameProblem fp(rmr);
  rmr::FrameSolverOptions so;
  so.cone = cone;
  rmr::FrameSolver solver(rmr, so);
  rmr::FrameSolution sol(rmr);
  const std::vector<Frame> motion = abduction();
  const std::vector<model::ExternalForce> brace = load();
  Eigen::VectorXd previous(rmr.num_muscles()), none;
  FrameTimes times;
  std::size_t k = 0;
  long allocations = 0;
  for (auto _ : state) {
    const std::size_t i = k++ % motion.size();
    if (i == 0) solver.reset();
    const Frame& f = motion[i];
    rmr::build_frame(rmr, data, f.q, f.qdot, f.qddot, brace, i == 0 ? none : previous, 0.01, {}, fp);
    const long before = g_allocations.load();
    const auto t0 = std::chrono::steady_clock::now();
    solver.solve(fp, sol);
    const auto t1 = std::chrono::steady_clock::now();
    if (k > motion.size()) allocations += g_allocations.load() - before;   // the first pass may size what grows
    previous = sol.activations;
    times.add(std::chrono::duration<double>(t1 - t0).count(), sol);
    benchmark::DoNotOptimize(sol.x.data());
  }
  times.report(state, allocations);
}
BENCHMARK(BM_RmrSolveWarm)->Arg(1)->Arg(0)->ArgName("cone")->Unit(benchmark::kMicrosecond)->Iterations(3000);

// End to end, what a live session pays per tick: RmrStream::push (build the frame from the model, then solve).
void BM_RmrStreamEndToEnd(benchmark::State& state) {
  const rmr::RmrModel rmr(scaled());
  rmr::RmrStream stream(rmr);
  const std::vector<Frame> motion = abduction();
  const std::vector<model::ExternalForce> brace = load();
  FrameTimes times;
  std::size_t k = 0;
  long allocations = 0;
  for (auto _ : state) {
    const std::size_t i = k++ % motion.size();
    if (i == 0) stream.reset();
    const Frame& f = motion[i];
    const long before = g_allocations.load();
    const rmr::StreamFrame& out = stream.push(0.01 * static_cast<double>(i), f.q, f.qdot, f.qddot, brace);
    if (k > motion.size()) allocations += g_allocations.load() - before;
    times.add(out.compute_seconds, out.solution);
    benchmark::DoNotOptimize(out.solution.x.data());
  }
  times.report(state, allocations);
  if (allocations != 0) state.SkipWithError("RmrStream::push allocated on the heap after the first pass");
}
BENCHMARK(BM_RmrStreamEndToEnd)->Unit(benchmark::kMicrosecond)->Iterations(3000);

// The authors' way to the same matrices: 26 forward dynamics and joint reactions (x = 0, then each unit column), the
// muscles' tensions as generalised forces r·T (moment arms and rigid-tendon coefficients computed once per frame, as
// theirs are; the coefficients taken from build_frame, whose time is included).
void BM_RmrProbingConstruction(benchmark::State& state) {
  const model::Model& m = scaled();
  const rmr::RmrModel rmr(m);
  rmr::RmrData data(rmr);
  rmr::FrameProblem fp(rmr);
  const std::vector<Frame> motion = abduction();
  const std::vector<model::ExternalForce> brace = load();
  const std::vector<model::CoordinateRole> roles = model::model_roles(m);
  model::Data d(m);
  const auto nc = static_cast<Eigen::Index>(m.coordinates.size());
  const int nm = rmr.num_muscles(), nx = rmr.num_variables();
  Eigen::MatrixXd r(nc, nm);
  Eigen::VectorXd q = rmr.default_coordinates(), qdot = Eigen::VectorXd::Zero(nc), tau(nc), qdd(nc), col(nc);
  std::size_t k = 0;
  for (auto _ : state) {
    const Frame& f = motion[k++ % motion.size()];
    rmr::build_frame(rmr, data, f.q, f.qdot, f.qddot, brace, Eigen::VectorXd(), 0.01, {}, fp);   // for A and P only
    for (int j = 0; j < 3; ++j) q[rmr.free_coordinates()[j]] = f.q[j], qdot[rmr.free_coordinates()[j]] = f.qdot[j];
    model::forward_kinematics(m, d, q);
    for (int i = 0; i < nm; ++i) model::applied_moment_arms(m, d, m.muscles[static_cast<std::size_t>(i)].path, q, qdot, col), r.col(i) = col;
    for (int i = -1; i < nx; ++i) {
      tau = r * fp.passive_force;
      if (i >= 0 && i < nm) tau += r.col(i) * fp.active_force[i];
      if (i >= nm) tau[rmr.reserves()[static_cast<std::size_t>(i - nm)].coordinate] += rmr.reserves()[static_cast<std::size_t>(i - nm)].optimal_force;
      model::forward_dynamics(m, d, q, qdot, tau, roles, Eigen::VectorXd(), brace, qdd);
      // and the reaction there (timing only: with the tensions as generalised forces it is not the GH reaction
      // the muscles' lines of action give; the unit test builds that one with body forces)
      const model::JointReaction jr = model::joint_reaction(m, d, rmr.joint(), q, qdot, qdd, brace, model::ReactionFrame::ground);
      benchmark::DoNotOptimize(jr.force.data());
    }
  }
}
BENCHMARK(BM_RmrProbingConstruction)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
