// RMR's per-frame problem, built analytically, is the one the authors' code builds by probing (forward dynamics with
// every actuator off, then with each one at a unit value), on the scaled shoulder model at several poses and speeds,
// with and without a brace load at the elbow; for random activations and reserve controls its accelerations and
// glenohumeral reaction are those of forward dynamics with the muscles' tensions applied as forces along their paths;
// the cone's half-angle comes from the glenoid markers (the seed's 19.03°); the activation bounds follow the
// authors' formula; and bad input gives a status or an RmrError, never a NaN.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "cuffwatch/model/dynamics.hpp"
#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/millard_muscle.hpp"
#include "cuffwatch/model/model_file.hpp"
#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/rmr/activation_bounds.hpp"
#include "cuffwatch/rmr/frame_problem.hpp"
#include "cuffwatch/rmr/rmr_model.hpp"

using namespace cuffwatch;
using Eigen::Index;
using Eigen::VectorXd;
using model::ExternalForce;
using model::Vec3;

namespace {

const std::string kShared = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/";

const model::Model& scaled() {
  static const model::Model m = model::read_osim_file(kShared + "models/right_arm_GH_full_scaled_preservingMass_muscles.osim");
  return m;
}

struct Pose {
  Eigen::Vector3d q, qdot, qddot;   // plane_elv, shoulder_elv, axial_rot
};
// Poses across the GH ranges (plane_elv [-1.5, π], shoulder_elv [-0.78, 2.53], axial_rot [-π/2, π/2]), away from
// shoulder_elv = 0 where the Euler angles lock, with speeds and accelerations of an exercise's size.
const std::vector<Pose> kPoses = {
    {{0.3, 0.5, 0.2}, {0.4, -0.7, 1.1}, {1.0, -2.0, 0.5}},
    {{1.2, 1.4, -0.6}, {-0.3, 0.9, -0.5}, {-3.0, 1.5, 2.0}},
    {{-0.8, 0.9, 0.9}, {1.5, 0.2, 0.0}, {0.0, 4.0, -1.0}},
    {{2.0, 2.2, -1.2}, {0.0, -1.2, 0.8}, {2.0, 0.0, -4.0}},
    {{0.6, -0.5, 0.4}, {0.2, 0.3, -0.4}, {0.5, 0.5, 0.5}},
};

// The robot's brace just below the elbow, on the ulna: a force and a couple (in ground).
std::vector<ExternalForce> brace(const model::Model& m) {
  return {{m.body_index("ulna"), Vec3(0.0, -0.02, 0.01), Vec3(6.0, -20.0, 9.0), Vec3(0.4, -0.3, 0.6)}};
}

// Written here, apart from the library's RMR code: each muscle at the frame's state — its path nodes, length and
// lengthening speed (central differences of the nodes' ground positions along q̇, tangent points and path points
// fixed in their bodies, moving points following their functions: OpenSim's GeometryPath::getLengtheningSpeed),
// and its rigid-tendon force coefficients from the model core.
struct MuscleState {
  std::vector<model::PathNode> nodes;
  double length = 0, speed = 0, active = 0, passive = 0;
};

Vec3 node_ground(const model::Model& m, const model::Data& d, const model::GeometryPath& path, const model::PathNode& n, const VectorXd& q) {
  const Vec3 local = n.point >= 0 ? model::path_point_location(path.points[static_cast<std::size_t>(n.point)], q) : n.local;
  return d.body_pose[static_cast<std::size_t>(n.body)] * local;
}

std::vector<MuscleState> muscle_states(const model::Model& m, const VectorXd& q, const VectorXd& qdot) {
  model::Data d(m), dp(m), dm(m);
  model::forward_kinematics(m, d, q);
  const double h = 1e-6;
  const VectorXd qp = q + h * qdot, qm = q - h * qdot;
  model::forward_kinematics(m, dp, qp);
  model::forward_kinematics(m, dm, qm);
  std::vector<MuscleState> out;
  for (const model::Muscle& mu : m.muscles) {
    MuscleState s;
    model::compute_path(m, d, mu.path, q, s.nodes);
    s.length = model::path_nodes_length(s.nodes);
    for (std::size_t k = 0; k + 1 < s.nodes.size(); ++k) {
      const auto &a = s.nodes[k], &b = s.nodes[k + 1];
      if (a.wrap >= 0 && b.wrap == a.wrap) continue;   // along a wrap surface: its arc is rigid with the tangent points fixed
      const Vec3 u = (b.ground - a.ground).normalized();
      const Vec3 va = (node_ground(m, dp, mu.path, a, qp) - node_ground(m, dm, mu.path, a, qm)) / (2 * h);
      const Vec3 vb = (node_ground(m, dp, mu.path, b, qp) - node_ground(m, dm, mu.path, b, qm)) / (2 * h);
      s.speed += u.dot(vb - va);
    }
    const model::RigidTendonForce f = model::rigid_tendon_force(model::MillardMuscle::from(mu), s.length, s.speed);
    s.active = f.active, s.passive = f.passive;
    out.push_back(std::move(s));
  }
  return out;
}

// Tension T along every straight segment between nodes on different bodies: each end pulled towards the other, as
// point forces on the bodies, and for a MovingPathPoint end the work its own motion does, (∂p/∂q)ᵀ·force, as a
// generalised force on its coordinates (OpenSim's GeometryPath::addInEquivalentForces; ∂p/∂q by central differences).
void add_path_forces(const model::Model& m, const model::Data& d, const model::GeometryPath& path, const MuscleState& s, const VectorXd& q,
                     double tension, std::vector<ExternalForce>& out, VectorXd& tau) {
  auto own_motion_work = [&](const model::PathNode& n, const Vec3& force) {
    if (n.point < 0 || path.points[static_cast<std::size_t>(n.point)].kind != model::PathPointKind::moving) return;
    const model::PathPoint& p = path.points[static_cast<std::size_t>(n.point)];
    for (Index c = 0; c < q.size(); ++c) {
      const double h = 1e-6;
      VectorXd qp = q, qm = q;
      qp[c] += h, qm[c] -= h;
      const Vec3 dp = d.body_pose[static_cast<std::size_t>(n.body)].linear() *
                      (model::path_point_location(p, qp) - model::path_point_location(p, qm)) / (2 * h);
      tau[c] += dp.dot(force);
    }
  };
  for (std::size_t k = 0; k + 1 < s.nodes.size(); ++k) {
    const auto &a = s.nodes[k], &b = s.nodes[k + 1];
    if (a.body == b.body) continue;
    const Vec3 u = (b.ground - a.ground).normalized();
    const auto local = [&](const model::PathNode& n) { return Vec3(d.body_pose[static_cast<std::size_t>(n.body)].inverse() * n.ground); };
    out.push_back({a.body, local(a), tension * u});
    out.push_back({b.body, local(b), -tension * u});
    own_motion_work(a, tension * u);
    own_motion_work(b, -tension * u);
  }
}

// The authors' probe: forward dynamics with muscle tensions a·A + P applied along the paths and reserve controls c,
// the girdle locked; returns the free accelerations and the GH reaction on the parent (scapula) in ground.
struct Probe {
  Eigen::Vector3d qddot, force;
};
Probe probe(const rmr::RmrModel& rmr, const std::vector<MuscleState>& ms, const VectorXd& q, const VectorXd& qdot,
            const std::vector<ExternalForce>& load, const VectorXd& x) {
  const model::Model& m = rmr.model();
  model::Data d(m);
  model::forward_kinematics(m, d, q);
  std::vector<ExternalForce> ext = load;
  VectorXd tau = VectorXd::Zero(q.size());
  for (std::size_t i = 0; i < ms.size(); ++i)
    add_path_forces(m, d, m.muscles[i].path, ms[i], q, x[static_cast<Index>(i)] * ms[i].active + ms[i].passive, ext, tau);
  for (int k = 0; k < rmr.num_free(); ++k)
    tau[rmr.reserves()[static_cast<std::size_t>(k)].coordinate] += rmr.reserves()[static_cast<std::size_t>(k)].optimal_force * x[rmr.num_muscles() + k];
  const std::vector<model::CoordinateRole> roles = model::model_roles(m);
  VectorXd qdd(q.size());
  model::forward_dynamics(m, d, q, qdot, tau, roles, VectorXd(), ext, qdd);
  const model::JointReaction r = model::joint_reaction(m, d, rmr.joint(), q, qdot, qdd, ext, model::ReactionFrame::ground);
  Probe p;
  for (int k = 0; k < rmr.num_free(); ++k) p.qddot[k] = qdd[rmr.free_coordinates()[static_cast<std::size_t>(k)]];
  p.force = -r.force;
  return p;
}

VectorXd full_q(const rmr::RmrModel& rmr, const Eigen::Vector3d& free) {
  VectorXd q = rmr.default_coordinates();
  for (int k = 0; k < 3; ++k) q[rmr.free_coordinates()[static_cast<std::size_t>(k)]] = free[k];
  return q;
}
VectorXd full_rates(const rmr::RmrModel& rmr, const Eigen::Vector3d& free) {
  VectorXd v = VectorXd::Zero(static_cast<Index>(rmr.model().coordinates.size()));
  for (int k = 0; k < 3; ++k) v[rmr.free_coordinates()[static_cast<std::size_t>(k)]] = free[k];
  return v;
}

double rel(const Eigen::MatrixXd& got, const Eigen::MatrixXd& want) { return (got - want).cwiseAbs().maxCoeff() / std::max(1.0, want.cwiseAbs().maxCoeff()); }

}  // namespace

TEST(RmrFrame, ModelHasThreeFreeCoordinatesTwentyTwoMusclesAndThreeReserves) {
  const rmr::RmrModel rmr(scaled());
  ASSERT_EQ(rmr.num_free(), 3);
  const model::Model& m = scaled();
  EXPECT_EQ(m.coordinates[static_cast<std::size_t>(rmr.free_coordinates()[0])].name, "plane_elv");
  EXPECT_EQ(m.coordinates[static_cast<std::size_t>(rmr.free_coordinates()[1])].name, "shoulder_elv");
  EXPECT_EQ(m.coordinates[static_cast<std::size_t>(rmr.free_coordinates()[2])].name, "axial_rot");
  EXPECT_EQ(rmr.num_muscles(), 22);
  EXPECT_EQ(rmr.num_variables(), 25);
  ASSERT_EQ(rmr.reserves().size(), 3u);
  for (const auto& r : rmr.reserves()) {
    EXPECT_GE(r.actuator, 0) << r.name;   // the file's own CoordinateActuators ...
    EXPECT_EQ(r.optimal_force, 1.0) << r.name;   // ... with optimal_force 1 (the .osim)
  }
  EXPECT_EQ(rmr.columns()[22], "plane_elv_actuator");
  EXPECT_EQ(m.joints[static_cast<std::size_t>(rmr.joint())].name, "GlenoHumeral");
  EXPECT_TRUE(rmr.outboard(m.body_index("humerus")));
  EXPECT_TRUE(rmr.outboard(m.body_index("ulna")));
  EXPECT_FALSE(rmr.outboard(m.body_index("scapula")));
  EXPECT_FALSE(rmr.outboard(m.body_index("thorax")));
}

// (1) The authors' construction (utilsRMRsolver.constructAccelerationConstraint_GH): forward dynamics with x = 0,
// then x = e_i for each of the 25 columns; A_acc = q̈(e_i) − q̈(0), b = q̈ − q̈(0), A_F = F(e_i) − F(0), F0 = F(0).
TEST(RmrFrame, EqualsTheAuthorsProbingConstruction) {
  const rmr::RmrModel rmr(scaled());
  rmr::RmrData data(rmr);
  rmr::FrameProblem fp(rmr);
  const int nx = rmr.num_variables();
  double worst_a = 0, worst_b = 0, worst_af = 0, worst_f0 = 0, worst_len = 0, worst_speed = 0, worst_force = 0;
  for (bool loaded : {false, true}) {
    const std::vector<ExternalForce> load = loaded ? brace(scaled()) : std::vector<ExternalForce>{};
    for (const Pose& p : kPoses) {
      ASSERT_EQ(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, load, VectorXd(), 0.01, {}, fp), rmr::FrameStatus::ok) << fp.message;
      const VectorXd q = full_q(rmr, p.q), qdot = full_rates(rmr, p.qdot);
      const std::vector<MuscleState> ms = muscle_states(scaled(), q, qdot);
      for (int i = 0; i < rmr.num_muscles(); ++i) {
        worst_len = std::max(worst_len, std::abs(fp.muscle_length[i] - ms[static_cast<std::size_t>(i)].length));
        worst_speed = std::max(worst_speed, std::abs(fp.lengthening_speed[i] - ms[static_cast<std::size_t>(i)].speed));
        worst_force = std::max({worst_force, std::abs(fp.active_force[i] - ms[static_cast<std::size_t>(i)].active),
                                std::abs(fp.passive_force[i] - ms[static_cast<std::size_t>(i)].passive)});
      }
      const Probe off = probe(rmr, ms, q, qdot, load, VectorXd::Zero(nx));
      Eigen::MatrixXd a(3, nx), af(3, nx);
      for (int i = 0; i < nx; ++i) {
        const Probe on = probe(rmr, ms, q, qdot, load, VectorXd::Unit(nx, i));
        // (Fixed-size blocks: a dynamic column assigned from a 3-vector draws GCC 12's false -Warray-bounds with AVX.)
        a.block<3, 1>(0, i) = on.qddot - off.qddot;
        af.block<3, 1>(0, i) = on.force - off.force;
      }
      worst_a = std::max(worst_a, rel(fp.A_acc, a));
      worst_b = std::max(worst_b, rel(fp.b, p.qddot - off.qddot));
      worst_af = std::max(worst_af, rel(fp.A_F, af));
      worst_f0 = std::max(worst_f0, rel(fp.F0, off.force));
      EXPECT_LT(rel(fp.A_acc, a), 1e-9) << "pose " << p.q.transpose() << (loaded ? " loaded" : "");
      EXPECT_LT(rel(fp.b, p.qddot - off.qddot), 1e-9) << "pose " << p.q.transpose() << (loaded ? " loaded" : "");
      EXPECT_LT(rel(fp.A_F, af), 1e-9) << "pose " << p.q.transpose() << (loaded ? " loaded" : "");
      EXPECT_LT(rel(fp.F0, off.force), 1e-9) << "pose " << p.q.transpose() << (loaded ? " loaded" : "");
    }
  }
  // The muscles' state agrees with the independent path computation (length: the same compute_path; speed by
  // central differences, h = 1e-6 s: ~1e-10 m/s — OpenSim's getLengtheningSpeed, which counts the latissimus'
  // moving points on the thorax, unlike −r·q̇ of the applied moment arms).
  EXPECT_LT(worst_len, 1e-12);
  EXPECT_LT(worst_speed, 1e-8);
  EXPECT_LT(worst_force, 1e-5);   // N: f_V's slope times the speed's difference error
  std::printf("[rmr] vs probing: A_acc %.2e, b %.2e, A_F %.2e, F0 %.2e (relative to max|.|); length %.1e m, speed %.1e m/s, A/P %.1e N\n",
              worst_a, worst_b, worst_af, worst_f0, worst_len, worst_speed, worst_force);
}

// (2) For random x: forward dynamics with the muscles' tensions a·A + P along their paths and the reserves' forces
// gives q̈ = q̈_passive + A_acc x, and the GH reaction (inverse dynamics at that q̈) is A_F x + F0.
TEST(RmrFrame, RandomControlsGiveTheAccelerationsAndReactionOfForwardDynamics) {
  const rmr::RmrModel rmr(scaled());
  rmr::RmrData data(rmr);
  rmr::FrameProblem fp(rmr);
  std::mt19937 rng(6);
  std::uniform_real_distribution<double> act(0.0, 1.0), res(-20.0, 20.0);
  double worst_q = 0, worst_f = 0;
  for (bool loaded : {false, true}) {
    const std::vector<ExternalForce> load = loaded ? brace(scaled()) : std::vector<ExternalForce>{};
    for (const Pose& p : kPoses) {
      ASSERT_EQ(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, load, VectorXd(), 0.01, {}, fp), rmr::FrameStatus::ok) << fp.message;
      const VectorXd q = full_q(rmr, p.q), qdot = full_rates(rmr, p.qdot);
      const std::vector<MuscleState> ms = muscle_states(scaled(), q, qdot);
      for (int trial = 0; trial < 4; ++trial) {
        VectorXd x(rmr.num_variables());
        for (int i = 0; i < rmr.num_muscles(); ++i) x[i] = act(rng);
        for (int k = 0; k < 3; ++k) x[rmr.num_muscles() + k] = res(rng);
        const Probe fd = probe(rmr, ms, q, qdot, load, x);
        const Eigen::Vector3d qdd = fp.qddot_passive + fp.A_acc * x;
        const double eq = (qdd - fd.qddot).cwiseAbs().maxCoeff() / std::max(1.0, fd.qddot.cwiseAbs().maxCoeff());
        const double ef = (fp.reaction(x) - fd.force).norm() / std::max(1.0, fd.force.norm());
        worst_q = std::max(worst_q, eq), worst_f = std::max(worst_f, ef);
        EXPECT_LT(eq, 1e-9);
        EXPECT_LT(ef, 1e-9);
        // The acceleration constraint as posed: A_acc x = b exactly when x produces the frame's q̈.
        EXPECT_NEAR((fp.A_acc * x - fp.b - (qdd - p.qddot)).cwiseAbs().maxCoeff(), 0.0, 1e-9 * std::max(1.0, qdd.cwiseAbs().maxCoeff()));
      }
    }
  }
  std::printf("[rmr] random x vs forward dynamics: q̈ %.2e, GH force %.2e (relative)\n", worst_q, worst_f);
}

// (3) The cone from the markers: the seed (seed-002a §2.4, the authors' get_glenoid_status on this model) gives
// 19.03° with HH–GC 0.0343 m and glenoid radius 0.0112 m; the tolerances are half the seed's last digit.
TEST(RmrFrame, ConeHalfAngleFromTheGlenoidMarkersIsTheSeeds) {
  const rmr::RmrModel rmr(scaled());
  EXPECT_NEAR(rmr.theta_max() * 180.0 / M_PI, 19.03, 0.005);
  EXPECT_NEAR(rmr.head_to_glenoid_distance(), 0.0343, 0.00005);
  EXPECT_NEAR(rmr.glenoid_radius(), 0.0112, 0.00005);
  std::printf("[rmr] theta_max %.4f deg, |HH-GC| %.5f m, glenoid radius %.5f m\n", rmr.theta_max() * 180.0 / M_PI,
              rmr.head_to_glenoid_distance(), rmr.glenoid_radius());
  // The product's own model file (data/models, converted from the same .osim) gives the same cone.
  const model::Model shipped = model::read_model_file(std::string(CUFFWATCH_SOURCE_DIR) + "/data/models/right_arm_scaled_muscles.cwmodel.json");
  const rmr::RmrModel from_shipped(shipped);
  EXPECT_NEAR(from_shipped.theta_max(), rmr.theta_max(), 1e-12);
  EXPECT_EQ(from_shipped.num_variables(), 25);

  // The cone rows say what the angle says: ‖P F‖ = |F − (n·F) n| and eᵀx + f = tan θ_max · n·F, n = HH→GC at the pose.
  rmr::RmrData data(rmr);
  rmr::FrameProblem fp(rmr);
  const Pose& p = kPoses[1];
  ASSERT_EQ(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, brace(scaled()), VectorXd(), 0.01, {}, fp), rmr::FrameStatus::ok);
  const model::Model& m = scaled();
  model::Data d(m);
  model::forward_kinematics(m, d, full_q(rmr, p.q));
  auto at = [&](const char* name) {
    for (const auto& mk : m.markers)
      if (mk.name == name) return Vec3(d.body_pose[static_cast<std::size_t>(mk.body)] * mk.location);
    ADD_FAILURE() << name;
    return Vec3(Vec3::Zero());
  };
  const Vec3 n = (at("Glenoid_Center") - at("HumHead_Center")).normalized();
  EXPECT_LT((fp.axis - n).norm(), 1e-12);
  std::mt19937 rng(19);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int t = 0; t < 5; ++t) {
    VectorXd x = VectorXd::Zero(rmr.num_variables());
    for (int i = 0; i < rmr.num_muscles(); ++i) x[i] = u(rng);
    const Vec3 f = fp.reaction(x);
    const double perp = (f - f.dot(n) * n).norm();
    EXPECT_NEAR((fp.cone_C * x + fp.cone_d).norm(), perp, 1e-9 * f.norm());
    EXPECT_NEAR(fp.cone_e.dot(x) + fp.cone_f, std::tan(rmr.theta_max()) * f.dot(n), 1e-9 * f.norm());
    EXPECT_NEAR(fp.cone_angle(x), std::atan2(perp, f.dot(n)), 1e-12);
  }
}

// (4) The activation-rate bounds (seed-002a eq. 2.5, the authors' RMRsolver.py) by hand, τ_act 0.01 s, τ_deact 0.04 s.
TEST(RmrFrame, ActivationBoundsFollowTheAuthorsFormulaAndAreClipped) {
  // a = 0.2, Δt = 1 ms: rate ½ + 3/2·0.2 = 0.8; lower 0.2 − 0.2·0.8·0.025 = 0.196; upper 0.2 + 0.8·0.1/0.8 = 0.3.
  auto b = rmr::activation_bounds(0.2, 0.001, 0.01, 0.04, 0.01);
  EXPECT_NEAR(b.lower, 0.196, 1e-15);
  EXPECT_NEAR(b.upper, 0.3, 1e-15);
  // a = 0.5, Δt = 10 ms: rate 1.25; lower 0.5 − 0.5·1.25·0.25 = 0.34375; upper 0.5 + 0.5·1/1.25 = 0.9.
  b = rmr::activation_bounds(0.5, 0.01, 0.01, 0.04, 0.01);
  EXPECT_NEAR(b.lower, 0.34375, 1e-15);
  EXPECT_NEAR(b.upper, 0.9, 1e-15);
  // a = 0.2, Δt = 10 ms: upper 0.2 + 0.8·1/0.8 = 1.2 → clipped to 1.
  EXPECT_EQ(rmr::activation_bounds(0.2, 0.01, 0.01, 0.04, 0.01).upper, 1.0);
  // a = 0: lower 0 → clipped to the minimum activation 0.01; upper 1·0.1/0.5 = 0.2 (Δt 1 ms).
  b = rmr::activation_bounds(0.0, 0.001, 0.01, 0.04, 0.01);
  EXPECT_EQ(b.lower, 0.01);
  EXPECT_NEAR(b.upper, 0.2, 1e-15);
  // a = 1: rate 2, lower 1 − 2·0.025 = 0.95 (Δt 1 ms), upper 1.
  b = rmr::activation_bounds(1.0, 0.001, 0.01, 0.04, 0.01);
  EXPECT_NEAR(b.lower, 0.95, 1e-15);
  EXPECT_EQ(b.upper, 1.0);
  // A long step: deactivation can reach the minimum.
  EXPECT_EQ(rmr::activation_bounds(0.3, 1.0, 0.01, 0.04, 0.01).lower, 0.01);

  // In the frame: the muscles' bounds from the previous activations, reserves ±600, weights 1 and 10.
  const rmr::RmrModel rmr(scaled());
  rmr::RmrData data(rmr);
  rmr::FrameProblem fp(rmr);
  const Pose& p = kPoses[0];
  VectorXd prev = VectorXd::Constant(rmr.num_muscles(), 0.2);
  prev[3] = 0.5, prev[7] = 0.0;
  ASSERT_EQ(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, {}, prev, 0.001, {}, fp), rmr::FrameStatus::ok);
  EXPECT_NEAR(fp.lower[0], 0.196, 1e-15);
  EXPECT_NEAR(fp.upper[0], 0.3, 1e-15);
  EXPECT_NEAR(fp.lower[3], 0.5 - 0.5 * 1.25 * 0.025, 1e-15);
  EXPECT_EQ(fp.lower[7], 0.01);
  for (int k = 22; k < 25; ++k) {
    EXPECT_EQ(fp.lower[k], -600.0);
    EXPECT_EQ(fp.upper[k], 600.0);
    EXPECT_EQ(fp.weights[k], 10.0);
  }
  EXPECT_EQ(fp.weights[0], 1.0);
  // A first frame (no previous activations), or the rate bounds off: [minimum activation, 1].
  ASSERT_EQ(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, {}, VectorXd(), 0.01, {}, fp), rmr::FrameStatus::ok);
  EXPECT_EQ(fp.lower[0], 0.01);
  EXPECT_EQ(fp.upper[0], 1.0);
  rmr::FrameOptions off;
  off.activation_dynamics = false;
  ASSERT_EQ(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, {}, prev, 0.001, off, fp), rmr::FrameStatus::ok);
  EXPECT_EQ(fp.lower[0], 0.01);
  EXPECT_EQ(fp.upper[0], 1.0);
  // The equality band of the authors' addTolerance: b(1 ∓ 0.001), swapped for negative b.
  for (int j = 0; j < 3; ++j) {
    EXPECT_NEAR(fp.acc_lower[j], std::min(fp.b[j] * 0.999, fp.b[j] * 1.001), 1e-15 * std::abs(fp.b[j]));
    EXPECT_NEAR(fp.acc_upper[j], std::max(fp.b[j] * 0.999, fp.b[j] * 1.001), 1e-15 * std::abs(fp.b[j]));
  }
}

// (5) Bad input: a status naming the input (the frame's numbers untouched, never NaN), or an RmrError for a
// caller's mistake; the next good frame builds as before.
TEST(RmrFrame, BadInputGivesAStatusOrAnErrorNeverNaN) {
  const rmr::RmrModel rmr(scaled());
  rmr::RmrData data(rmr);
  rmr::FrameProblem fp(rmr);
  const Pose& p = kPoses[0];
  ASSERT_EQ(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, {}, VectorXd(), 0.01, {}, fp), rmr::FrameStatus::ok);
  const Eigen::MatrixXd good = fp.A_acc;
  auto expect_clean = [&] {
    EXPECT_TRUE(fp.A_acc.allFinite() && fp.b.allFinite() && fp.A_F.allFinite() && fp.F0.allFinite() && fp.cone_C.allFinite() &&
                fp.cone_e.allFinite() && fp.lower.allFinite() && fp.upper.allFinite());
  };

  Eigen::Vector3d q = p.q;
  q[1] = std::nan("");
  EXPECT_EQ(rmr::build_frame(rmr, data, q, p.qdot, p.qddot, {}, VectorXd(), 0.01, {}, fp), rmr::FrameStatus::invalid_state);
  EXPECT_NE(fp.message.find("shoulder_elv"), std::string::npos) << fp.message;
  expect_clean();
  Eigen::Vector3d v = p.qdot;
  v[2] = INFINITY;
  EXPECT_EQ(rmr::build_frame(rmr, data, p.q, v, p.qddot, {}, VectorXd(), 0.01, {}, fp), rmr::FrameStatus::invalid_state);
  EXPECT_NE(fp.message.find("axial_rot"), std::string::npos) << fp.message;
  q = p.q;
  q[2] = 2.0;   // axial_rot's range is [−π/2, π/2]
  EXPECT_EQ(rmr::build_frame(rmr, data, q, p.qdot, p.qddot, {}, VectorXd(), 0.01, {}, fp), rmr::FrameStatus::out_of_range);
  EXPECT_NE(fp.message.find("axial_rot"), std::string::npos) << fp.message;
  expect_clean();

  std::vector<ExternalForce> load = brace(scaled());
  load[0].force_in_ground = Vec3(0, -1e6, 0);   // a meganewton at the elbow
  EXPECT_EQ(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, load, VectorXd(), 0.01, {}, fp), rmr::FrameStatus::invalid_load);
  EXPECT_NE(fp.message.find("ulna"), std::string::npos) << fp.message;
  load[0].force_in_ground = Vec3(0, std::nan(""), 0);
  EXPECT_EQ(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, load, VectorXd(), 0.01, {}, fp), rmr::FrameStatus::invalid_load);
  expect_clean();

  VectorXd prev = VectorXd::Constant(22, 0.1);
  prev[5] = 1.5;
  EXPECT_EQ(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, {}, prev, 0.01, {}, fp), rmr::FrameStatus::invalid_previous);
  EXPECT_NE(fp.message.find(rmr.columns()[5]), std::string::npos) << fp.message;
  prev[5] = 0.1;
  EXPECT_EQ(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, {}, prev, 0.0, {}, fp), rmr::FrameStatus::invalid_previous);
  EXPECT_EQ(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, {}, prev, std::nan(""), {}, fp), rmr::FrameStatus::invalid_previous);
  expect_clean();

  // The caller's mistakes.
  EXPECT_THROW(rmr::build_frame(rmr, data, VectorXd::Zero(4), p.qdot, p.qddot, {}, VectorXd(), 0.01, {}, fp), rmr::RmrError);
  EXPECT_THROW(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, {}, VectorXd::Zero(21), 0.01, {}, fp), rmr::RmrError);
  std::vector<ExternalForce> nowhere = {{99, Vec3::Zero(), Vec3(1, 0, 0)}};
  EXPECT_THROW(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, nowhere, VectorXd(), 0.01, {}, fp), rmr::RmrError);
  rmr::FrameOptions bad;
  bad.tau_act = 0;
  EXPECT_THROW(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, {}, VectorXd(), 0.01, bad, fp), rmr::RmrError);

  // At shoulder_elv = 0 the Euler angles lock (plane_elv and axial_rot turn about one axis): refused or finite.
  q = p.q;
  q[1] = 0.0;
  const rmr::FrameStatus s = rmr::build_frame(rmr, data, q, p.qdot, p.qddot, {}, VectorXd(), 0.01, {}, fp);
  EXPECT_TRUE(s == rmr::FrameStatus::ok || s == rmr::FrameStatus::numerical_failure) << rmr::to_string(s);
  std::printf("[rmr] at shoulder_elv = 0: %s, max |A_acc| %.3g\n", std::string(rmr::to_string(s)).c_str(), fp.A_acc.cwiseAbs().maxCoeff());
  expect_clean();

  // And the next good frame is as before.
  ASSERT_EQ(rmr::build_frame(rmr, data, p.q, p.qdot, p.qddot, {}, VectorXd(), 0.01, {}, fp), rmr::FrameStatus::ok);
  EXPECT_EQ(fp.A_acc, good);
  EXPECT_TRUE(fp.message.empty());
}

TEST(RmrFrame, ModelWithoutTheJointOrMarkersIsRefused) {
  const model::Model arm26 = model::read_osim_file(kShared + "opensim-reference/arm26/arm26.osim");
  try {
    const rmr::RmrModel rmr(arm26);
    FAIL() << "arm26 has no GlenoHumeral joint";
  } catch (const rmr::RmrError& e) {
    EXPECT_NE(std::string(e.what()).find("GlenoHumeral"), std::string::npos) << e.what();
  }
  model::Model no_marker = scaled();
  no_marker.markers.pop_back();
  try {
    const rmr::RmrModel rmr(no_marker);
    FAIL() << "no Glenoid_Edge marker";
  } catch (const rmr::RmrError& e) {
    EXPECT_NE(std::string(e.what()).find("Glenoid_Edge"), std::string::npos) << e.what();
  }
}
