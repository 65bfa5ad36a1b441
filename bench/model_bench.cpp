// Musculoskeletal core hot paths: forward kinematics, and lengths + moment arms of muscles at one pose.
// Targets (issue: model core 1/2): all 22 muscles of the scaled shoulder model ≤ 20 µs; the 8 rotator-cuff
// elements of the generic model ≤ 10 µs. Run: build/bench/model_bench
#include <benchmark/benchmark.h>

#include <map>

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
  Data d(m);
  const Eigen::VectorXd q = abducted(m);
  Eigen::VectorXd dl(q.size());
  for (auto _ : state) {
    forward_kinematics(m, d, q);
    double total = 0;
    for (const auto& mu : m.muscles) total += path_length_derivative(m, d, mu.path, q, dl);
    benchmark::DoNotOptimize(total);
  }
  state.counters["muscles"] = static_cast<double>(m.muscles.size());
}
BENCHMARK(BM_ScaledShoulder22LengthsAndMomentArms)->Unit(benchmark::kMicrosecond);

void BM_GenericRotatorCuff8LengthsAndMomentArms(benchmark::State& state) {
  const Model& m = shoulder("ThoracoscapularShoulderModel.osim");
  Data d(m);
  const Eigen::VectorXd q = abducted(m);
  Eigen::VectorXd dl(q.size());
  const std::vector<int> cuff = rotator_cuff(m);
  for (auto _ : state) {
    forward_kinematics(m, d, q);
    double total = 0;
    for (int i : cuff) total += path_length_derivative(m, d, m.muscles[static_cast<std::size_t>(i)].path, q, dl);
    benchmark::DoNotOptimize(total);
  }
}
BENCHMARK(BM_GenericRotatorCuff8LengthsAndMomentArms)->Unit(benchmark::kMicrosecond);

void BM_GenericRotatorCuff8LengthsOnly(benchmark::State& state) {
  const Model& m = shoulder("ThoracoscapularShoulderModel.osim");
  Data d(m);
  const Eigen::VectorXd q = abducted(m);
  const std::vector<int> cuff = rotator_cuff(m);
  for (auto _ : state) {
    forward_kinematics(m, d, q);
    double total = 0;
    for (int i : cuff) total += path_length(m, d, m.muscles[static_cast<std::size_t>(i)].path, q);
    benchmark::DoNotOptimize(total);
  }
}
BENCHMARK(BM_GenericRotatorCuff8LengthsOnly)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
