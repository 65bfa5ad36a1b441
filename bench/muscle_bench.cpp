// Millard muscle hot paths: the 8 rotator-cuff static equilibria live strain solves every 5 ms tick (generic
// model; from OpenSim's cold start and from each muscle's table of starts), and the 22 rigid-tendon force
// coefficients (A, P) static optimisation and RMR need per frame (scaled model). Path lengths and speeds are
// computed outside the timed loop. Run: build/bench/muscle_bench
#include <benchmark/benchmark.h>

#include <map>
#include <string>
#include <vector>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/millard_muscle.hpp"
#include "cuffwatch/model/osim_reader.hpp"

using namespace cuffwatch::model;

namespace {

const Model& shoulder(const std::string& file) {
  static std::map<std::string, Model> cache;
  auto it = cache.find(file);
  if (it == cache.end()) it = cache.emplace(file, read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/" + file)).first;
  return it->second;
}

// Poses along an abduction in the scapular plane with some rotation (degrees → radians), so the timed loop
// meets slack, toe-region and stretched tendons rather than one lucky case.
std::vector<Eigen::VectorXd> poses(const Model& m) {
  std::vector<Eigen::VectorXd> out;
  for (int k = 0; k < 32; ++k) {
    Eigen::VectorXd q = m.default_coordinates();
    q[m.coordinate_index("plane_elv")] = (10.0 + 3.0 * k) * 0.0174533;
    q[m.coordinate_index("shoulder_elv")] = (4.0 * k) * 0.0174533;
    q[m.coordinate_index("axial_rot")] = (-60.0 + 4.0 * k) * 0.0174533;
    out.push_back(q);
  }
  return out;
}

// With `table`, each solve starts from the muscle's EquilibriumStarts (as live strain and the maps solve), else
// from OpenSim's cold start.
void cuff_equilibria(benchmark::State& state, bool table) {
  const Model& m = shoulder("ThoracoscapularShoulderModel.osim");
  std::vector<MillardMuscle> muscles;
  std::vector<int> index;
  for (const char* n : {"Supraspinatus_A", "Supraspinatus_P", "Infraspinatus_S", "Infraspinatus_I", "TeresMinor", "Subscapularis_S",
                        "Subscapularis_M", "Subscapularis_I"}) {
    index.push_back(m.muscle_index(n));
    muscles.push_back(MillardMuscle::from(m.muscles[static_cast<std::size_t>(index.back())]));
  }
  std::vector<EquilibriumStarts> starts(muscles.size());
  if (table)
    for (std::size_t i = 0; i < muscles.size(); ++i) starts[i] = EquilibriumStarts(muscles[i]);
  Data d(m);
  std::vector<std::vector<double>> lengths;
  for (const auto& q : poses(m)) {
    forward_kinematics(m, d, q);
    std::vector<double> l;
    for (int i : index) l.push_back(path_length(m, d, m.muscles[static_cast<std::size_t>(i)].path, q));
    lengths.push_back(l);
  }
  const double activation = static_cast<double>(state.range(0)) / 100.0;
  std::size_t k = 0, iterations = 0, calls = 0;
  for (auto _ : state) {
    const auto& l = lengths[k++ % lengths.size()];
    double total = 0;
    for (std::size_t i = 0; i < muscles.size(); ++i) {
      const MuscleEquilibrium eq =
          table ? static_equilibrium(muscles[i], starts[i], l[i], activation) : static_equilibrium(muscles[i], l[i], activation);
      total += eq.tendon_strain;
      iterations += static_cast<std::size_t>(eq.iterations);
      ++calls;
    }
    benchmark::DoNotOptimize(total);
  }
  state.counters["newton_iterations_per_solve"] = calls ? static_cast<double>(iterations) / static_cast<double>(calls) : 0;
}
void BM_GenericRotatorCuff8StaticEquilibria(benchmark::State& state) { cuff_equilibria(state, false); }
void BM_GenericRotatorCuff8StaticEquilibriaFromTable(benchmark::State& state) { cuff_equilibria(state, true); }
// Activation in percent: 1 = the minimum (passive maps), 10 and 50 = active strain.
BENCHMARK(BM_GenericRotatorCuff8StaticEquilibria)->Arg(1)->Arg(10)->Arg(50)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_GenericRotatorCuff8StaticEquilibriaFromTable)->Arg(1)->Arg(10)->Arg(50)->Unit(benchmark::kMicrosecond);

void BM_ScaledShoulder22RigidTendonCoefficients(benchmark::State& state) {
  const Model& m = shoulder("right_arm_GH_full_scaled_preservingMass_muscles.osim");
  std::vector<MillardMuscle> muscles;
  for (const Muscle& mu : m.muscles) muscles.push_back(MillardMuscle::from(mu));
  Data d(m);
  Eigen::VectorXd qdot = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(m.coordinates.size()));
  qdot[m.coordinate_index("plane_elv")] = 0.3;
  qdot[m.coordinate_index("shoulder_elv")] = 0.6;
  qdot[m.coordinate_index("axial_rot")] = -0.4;
  Eigen::VectorXd dl(qdot.size());
  std::vector<std::vector<double>> lengths, speeds;
  for (const auto& q : poses(m)) {
    forward_kinematics(m, d, q);
    std::vector<double> l, v;
    for (const Muscle& mu : m.muscles) {
      l.push_back(path_length_derivative(m, d, mu.path, q, dl));
      v.push_back(dl.dot(qdot));
    }
    lengths.push_back(l), speeds.push_back(v);
  }
  std::size_t k = 0;
  for (auto _ : state) {
    const std::size_t j = k++ % lengths.size();
    double total = 0;
    for (std::size_t i = 0; i < muscles.size(); ++i) {
      const RigidTendonForce r = rigid_tendon_force(muscles[i], lengths[j][i], speeds[j][i]);
      total += r.active + r.passive;
    }
    benchmark::DoNotOptimize(total);
  }
  state.counters["muscles"] = static_cast<double>(muscles.size());
}
BENCHMARK(BM_ScaledShoulder22RigidTendonCoefficients)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
