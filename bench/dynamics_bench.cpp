// Rigid-body dynamics hot path on the scaled shoulder model (the one RMR runs at 200 Hz): mass matrix, inverse
// dynamics with the robot's brace at the elbow, the glenohumeral reaction in the scapula frame, and forward
// dynamics. Each benchmark also counts heap allocations per iteration (malloc is interposed in this program; it
// sees Eigen's and operator new's allocations alike), since the control loop must not allocate.
// Run: build/bench/dynamics_bench
#include <benchmark/benchmark.h>

#include <atomic>
#include <cstddef>
#include <vector>

#include "cuffwatch/model/dynamics.hpp"
#include "cuffwatch/model/osim_reader.hpp"

#include "allocation_counter.hpp"

using namespace cuffwatch::model;

namespace {

const Model& scaled_shoulder() {
  static const Model m =
      read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/right_arm_GH_full_scaled_preservingMass_muscles.osim");
  return m;
}

// An abducted, moving arm (GH rates and accelerations; the girdle is locked in this model) braced at the elbow.
struct Inputs {
  Eigen::VectorXd q, qdot, qddot;
  std::vector<ExternalForce> brace;
  int gh = -1;
};
Inputs inputs(const Model& m) {
  Inputs in{m.default_coordinates(), Eigen::VectorXd::Zero(static_cast<Eigen::Index>(m.coordinates.size())),
            Eigen::VectorXd::Zero(static_cast<Eigen::Index>(m.coordinates.size())), {}, -1};
  const int pe = m.coordinate_index("plane_elv"), se = m.coordinate_index("shoulder_elv"), ar = m.coordinate_index("axial_rot");
  in.q[pe] = 0.5, in.q[se] = 0.9, in.q[ar] = 0.2;
  in.qdot[pe] = 0.3, in.qdot[se] = -0.5, in.qdot[ar] = 0.8;
  in.qddot[pe] = 1.0, in.qddot[se] = 2.0, in.qddot[ar] = -1.5;
  in.brace.push_back({m.body_index("ulna"), Vec3(0.0, -0.01, 0.0), Vec3(5.0, 20.0, -3.0)});
  for (std::size_t i = 0; i < m.joints.size(); ++i)
    if (m.joints[i].name == "GlenoHumeral") in.gh = static_cast<int>(i);
  return in;
}

void BM_ScaledShoulderMassMatrix(benchmark::State& state) {
  const Model& m = scaled_shoulder();
  const Inputs in = inputs(m);
  Data d(m);
  Eigen::MatrixXd mm(in.q.size(), in.q.size());
  timed(state, [&] {
    mass_matrix(m, d, in.q, mm);
    benchmark::DoNotOptimize(mm.data());
  });
}
BENCHMARK(BM_ScaledShoulderMassMatrix)->Unit(benchmark::kMicrosecond);

void BM_ScaledShoulderInverseDynamics(benchmark::State& state) {
  const Model& m = scaled_shoulder();
  const Inputs in = inputs(m);
  Data d(m);
  Eigen::VectorXd tau(in.q.size());
  timed(state, [&] {
    inverse_dynamics(m, d, in.q, in.qdot, in.qddot, in.brace, tau);
    benchmark::DoNotOptimize(tau.data());
  });
}
BENCHMARK(BM_ScaledShoulderInverseDynamics)->Unit(benchmark::kMicrosecond);

// What RMR needs per frame: M, τ (with the brace) and the glenohumeral reaction in the scapula frame.
void BM_ScaledShoulderMassMatrixInverseDynamicsGHReaction(benchmark::State& state) {
  const Model& m = scaled_shoulder();
  const Inputs in = inputs(m);
  Data d(m);
  Eigen::MatrixXd mm(in.q.size(), in.q.size());
  Eigen::VectorXd tau(in.q.size());
  timed(state, [&] {
    mass_matrix(m, d, in.q, mm);
    inverse_dynamics(m, d, in.q, in.qdot, in.qddot, in.brace, tau);
    const JointReaction r = joint_reaction(m, d, in.gh, ReactionFrame::parent);
    benchmark::DoNotOptimize(mm.data());
    benchmark::DoNotOptimize(tau.data());
    benchmark::DoNotOptimize(r);
  });
}
BENCHMARK(BM_ScaledShoulderMassMatrixInverseDynamicsGHReaction)->Unit(benchmark::kMicrosecond);

void BM_ScaledShoulderForwardDynamics(benchmark::State& state) {
  const Model& m = scaled_shoulder();
  const Inputs in = inputs(m);
  Data d(m);
  const std::vector<CoordinateRole> roles = model_roles(m);   // the girdle locked, the three GH coordinates free
  const Eigen::VectorXd tau = Eigen::VectorXd::Constant(in.q.size(), 0.5), none;
  Eigen::VectorXd qddot(in.q.size());
  timed(state, [&] {
    forward_dynamics(m, d, in.q, in.qdot, tau, roles, none, in.brace, qddot);
    benchmark::DoNotOptimize(qddot.data());
  });
}
BENCHMARK(BM_ScaledShoulderForwardDynamics)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
