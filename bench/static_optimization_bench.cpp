// Static optimisation per frame on OpenSim's arm26 (6 muscles, 2 coordinates; arm26_Setup_StaticOptimization.xml's
// settings): the moment arms and capacities of the frame, then one Ipopt solve. Warm: consecutive frames of the
// motion in turn, each started from the previous frame's solution (how static_optimization_over_motion runs);
// cold: each started from zero, as OpenSim starts every frame.
// Run: build/bench/static_optimization_bench
#include <benchmark/benchmark.h>

#include <string>
#include <vector>

#include "cuffwatch/model/dynamics.hpp"
#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/model/static_optimization.hpp"

using namespace cuffwatch::model;

namespace {

struct Frames {
  Model model;
  std::vector<Eigen::VectorXd> q, qdot, tau;
};

// The standard's frames 0.25 .. 0.75 s of arm26_InverseKinematics.mot, preprocessed as the analysis does.
const Frames& arm26_frames() {
  static const Frames frames = [] {
    const std::string ref = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/opensim-reference/arm26/";
    Frames f{read_osim_file(ref + "arm26.osim"), {}, {}, {}};
    const MotionTable motion = read_motion_file(ref + "arm26_InverseKinematics.mot");
    CoordinatePreprocessing pp;
    pp.lowpass_cutoff_hz = 6.0;
    const CoordinateTrajectories st = preprocess_coordinates(motion.time, coordinates_from_motion(f.model, motion), pp);
    Data data(f.model);
    for (auto k = frame_at_or_before(st.time, 0.25); k <= frame_at_or_before(st.time, 0.75); ++k) {
      const auto row = static_cast<Eigen::Index>(k);
      f.q.push_back(st.q.row(row).transpose());
      f.qdot.push_back(st.qdot.row(row).transpose());
      f.tau.push_back(inverse_dynamics(f.model, data, f.q.back(), f.qdot.back(), st.qddot.row(row).transpose()));
    }
    return f;
  }();
  return frames;
}

void run(benchmark::State& state, bool warm) {
  const Frames& f = arm26_frames();
  StaticOptimizationOptions o;
  o.muscle_types = MillardMuscle::Types::rename_to_millard;
  o.warm_start = warm;
  StaticOptimizationSolver solver(f.model, o);
  Eigen::VectorXd x(6), force(6);
  std::size_t k = 0;
  long iterations = 0, solves = 0, failed = 0;
  for (auto _ : state) {
    const StaticOptimizationFrame fr = solver.solve(f.q[k], f.qdot[k], f.tau[k], x, force);
    benchmark::DoNotOptimize(x.data());
    iterations += fr.iterations, ++solves, failed += fr.converged() ? 0 : 1;
    if (++k == f.q.size()) k = 0, solver.reset();   // the motion again from its first frame
  }
  state.counters["ipopt_iterations_per_frame"] = static_cast<double>(iterations) / static_cast<double>(solves);
  state.counters["failed_frames"] = static_cast<double>(failed);
}

void BM_Arm26StaticOptimizationFrameWarm(benchmark::State& state) { run(state, true); }
void BM_Arm26StaticOptimizationFrameCold(benchmark::State& state) { run(state, false); }

}  // namespace

BENCHMARK(BM_Arm26StaticOptimizationFrameWarm)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Arm26StaticOptimizationFrameCold)->Unit(benchmark::kMicrosecond);

BENCHMARK_MAIN();
