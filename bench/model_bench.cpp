// Musculoskeletal core hot paths: forward kinematics, and lengths + exact moment arms of every muscle of a
// model at one pose. Targets (issue: model core 1/2): all 22 muscles of the scaled shoulder model ≤ 20 µs,
// the 8 rotator-cuff elements of the generic model ≤ 10 µs — both need wrapping, not built yet; until then
// the gait1018 figure (18 muscles, no wrapping) is what is measured. Run: build/bench/model_bench
#include <benchmark/benchmark.h>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/osim_reader.hpp"

using namespace cuffwatch::model;

namespace {

const Model& gait1018() {
  static const Model m = read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/opensim-reference/gait1018/walk_gait1018_subject01.osim");
  return m;
}

void BM_Gait1018ForwardKinematics(benchmark::State& state) {
  const Model& m = gait1018();
  Data d(m);
  const Eigen::VectorXd q = m.default_coordinates().array() + 0.1;
  for (auto _ : state) {
    forward_kinematics(m, d, q);
    benchmark::DoNotOptimize(d.body_pose.data());
  }
}
BENCHMARK(BM_Gait1018ForwardKinematics)->Unit(benchmark::kMicrosecond);

void BM_Gait1018LengthsAndMomentArms(benchmark::State& state) {
  const Model& m = gait1018();
  Data d(m);
  const Eigen::VectorXd q = m.default_coordinates().array() + 0.1;
  Eigen::VectorXd dl(q.size());
  for (auto _ : state) {
    forward_kinematics(m, d, q);
    double total = 0;
    for (const auto& mu : m.muscles) total += path_length_derivative(m, d, mu.path, q, dl);
    benchmark::DoNotOptimize(total);
  }
  state.counters["muscles"] = static_cast<double>(m.muscles.size());
}
BENCHMARK(BM_Gait1018LengthsAndMomentArms)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
