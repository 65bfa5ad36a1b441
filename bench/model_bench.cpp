// Musculoskeletal core hot paths: forward kinematics, and lengths + moment arms of muscles at one pose.
// Targets (issue: model core 1/2): all 22 muscles of the scaled shoulder model ≤ 20 µs; the 8 rotator-cuff
// elements of the generic model ≤ 10 µs. Run: build/bench/model_bench
#include <benchmark/benchmark.h>

#include <algorithm>
#include <map>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/osim_reader.hpp"

#include "allocation_counter.hpp"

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

// The timed loop every path benchmark shares: kinematics once, then each listed muscle's length (and, when
// asked, its moment arms) at pose q.
void time_paths(benchmark::State& state, const Model& m, const Eigen::VectorXd& q, const std::vector<int>& muscles, bool moment_arms) {
  Data d(m);
  Eigen::VectorXd dl(q.size());
  const long before = g_allocations.load();
  for (auto _ : state) {
    forward_kinematics(m, d, q);
    double total = 0;
    for (int i : muscles) {
      const auto& path = m.muscles[static_cast<std::size_t>(i)].path;
      total += moment_arms ? path_length_derivative(m, d, path, q, dl) : path_length(m, d, path, q);
    }
    benchmark::DoNotOptimize(total);
  }
  state.counters["muscles"] = static_cast<double>(muscles.size());
  state.counters["allocations_per_iteration"] =
      static_cast<double>(g_allocations.load() - before) / static_cast<double>(std::max<benchmark::IterationCount>(1, state.iterations()));
}

std::vector<int> all_muscles(const Model& m) {
  std::vector<int> all(m.muscles.size());
  for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int>(i);
  return all;
}

void BM_Gait1018LengthsAndMomentArms(benchmark::State& state) {
  const Model& m = gait1018();
  time_paths(state, m, m.default_coordinates().array() + 0.1, all_muscles(m), true);
}
BENCHMARK(BM_Gait1018LengthsAndMomentArms)->Unit(benchmark::kMicrosecond);

const Model& shoulder(const char* file) {
  static std::map<std::string, Model> cache;
  auto it = cache.find(file);
  if (it == cache.end()) it = cache.emplace(file, read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/" + file)).first;
  return it->second;
}

Eigen::VectorXd abducted(const Model& m) {
  Eigen::VectorXd q = m.default_coordinates();
  q[m.coordinate_index("plane_elv")] = 0.5;
  q[m.coordinate_index("shoulder_elv")] = 0.9;
  q[m.coordinate_index("axial_rot")] = 0.2;
  return q;
}

// The eight rotator-cuff elements, in the vocabulary of the strain maps.
std::vector<int> rotator_cuff(const Model& m) {
  std::vector<int> cuff;
  for (const char* n : {"Supraspinatus_A", "Supraspinatus_P", "Infraspinatus_S", "Infraspinatus_I", "TeresMinor", "Subscapularis_S",
                        "Subscapularis_M", "Subscapularis_I"})
    cuff.push_back(m.muscle_index(n));
  return cuff;
}

void BM_ScaledShoulder22LengthsAndMomentArms(benchmark::State& state) {
  const Model& m = shoulder("right_arm_GH_full_scaled_preservingMass_muscles.osim");
  time_paths(state, m, abducted(m), all_muscles(m), true);
}
BENCHMARK(BM_ScaledShoulder22LengthsAndMomentArms)->Unit(benchmark::kMicrosecond);

void BM_GenericRotatorCuff8LengthsAndMomentArms(benchmark::State& state) {
  const Model& m = shoulder("ThoracoscapularShoulderModel.osim");
  time_paths(state, m, abducted(m), rotator_cuff(m), true);
}
BENCHMARK(BM_GenericRotatorCuff8LengthsAndMomentArms)->Unit(benchmark::kMicrosecond);

void BM_GenericRotatorCuff8LengthsOnly(benchmark::State& state) {
  const Model& m = shoulder("ThoracoscapularShoulderModel.osim");
  time_paths(state, m, abducted(m), rotator_cuff(m), false);
}
BENCHMARK(BM_GenericRotatorCuff8LengthsOnly)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
