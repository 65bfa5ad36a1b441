// Rigid-body dynamics behaves as the physics says for the models cuffwatch loads: a pendulum and a planar double
// pendulum (small .osim documents written here) follow their closed-form equations of motion; on arm26, gait1018
// (spline-coupled knee) and the three shoulder models the mass matrix is symmetric positive definite and equals
// the kinetic energy of the bodies (moved by forward kinematics alone), C is the Lagrangian Ṁq̇ − ∂T/∂q, G is the
// slope of the potential energy of the mass centres; forward and inverse dynamics invert each other (with locked
// and prescribed coordinates); an external force acts as Jᵀ·F; a static arm's joints carry the weight below them;
// and a free swing keeps its energy. Finite differences appear only here, as independent checks.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "cuffwatch/model/dynamics.hpp"
#include "cuffwatch/model/joint_motion.hpp"
#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/osim_reader.hpp"

using namespace cuffwatch::model;

namespace {

const std::string kShared = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/";
const char* kArm26 = "opensim-reference/arm26/arm26.osim";
const char* kGait1018 = "opensim-reference/gait1018/walk_gait1018_subject01.osim";
const char* kGeneric = "models/ThoracoscapularShoulderModel.osim";
const char* kScaled = "models/right_arm_GH_full_scaled_preservingMass.osim";
const char* kScaledMuscles = "models/right_arm_GH_full_scaled_preservingMass_muscles.osim";
const std::vector<const char*> kAllModels = {kArm26, kGait1018, kGeneric, kScaled, kScaledMuscles};

const Model& shared_model(const char* file) {
  static std::map<std::string, Model> cache;
  auto it = cache.find(file);
  if (it == cache.end()) it = cache.emplace(file, read_osim_file(kShared + file)).first;
  return it->second;
}

// A pendulum: a 2 kg bob on a pin 1 m above the ground origin; the pin is 0.1 m above the bob's origin and its
// mass centre 0.3 m below, so the centre swings on l = 0.4 m. Gravity 9.81 (not OpenSim's default, to see it read).
const std::string kPendulum = R"(<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000">
  <Model name="pendulum">
    <gravity>0 -9.81 0</gravity>
    <Ground name="ground" />
    <BodySet>
      <objects>
        <Body name="bob">
          <mass>2</mass>
          <mass_center>0 -0.3 0</mass_center>
          <inertia>0.01 0.02 0.03 0 0 0</inertia>
        </Body>
      </objects>
    </BodySet>
    <JointSet>
      <objects>
        <PinJoint name="pivot">
          <socket_parent_frame>ground_offset</socket_parent_frame>
          <socket_child_frame>bob_offset</socket_child_frame>
          <coordinates>
            <Coordinate name="theta"><range>-3 3</range></Coordinate>
          </coordinates>
          <frames>
            <PhysicalOffsetFrame name="ground_offset">
              <socket_parent>/ground</socket_parent>
              <translation>0 1 0</translation>
            </PhysicalOffsetFrame>
            <PhysicalOffsetFrame name="bob_offset">
              <socket_parent>/bodyset/bob</socket_parent>
              <translation>0 0.1 0</translation>
            </PhysicalOffsetFrame>
          </frames>
        </PinJoint>
      </objects>
    </JointSet>
  </Model>
</OpenSimDocument>
)";

// A planar double pendulum hanging from the ground origin: link 1 (m1 1.5 kg, centre a1 = 0.25 m below the
// shoulder pin, I1 = 0.04 about z) carries at L1 = 0.6 m an elbow CustomJoint rotating about z (the relative
// angle φ), link 2 (m2 0.8 kg, a2 = 0.2 m, I2 = 0.01). The inertias have off-plane terms that a planar motion
// does not feel.
const std::string kDoublePendulum = R"(<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000">
  <Model name="double_pendulum">
    <Ground name="ground" />
    <BodySet>
      <objects>
        <Body name="upper">
          <mass>1.5</mass>
          <mass_center>0 -0.25 0</mass_center>
          <inertia>0.05 0.003 0.04 0 0.001 0</inertia>
        </Body>
        <Body name="lower">
          <mass>0.8</mass>
          <mass_center>0 -0.2 0</mass_center>
          <inertia>0.012 0.002 0.01 0.0005 0 0</inertia>
        </Body>
      </objects>
    </BodySet>
    <JointSet>
      <objects>
        <PinJoint name="shoulder">
          <socket_parent_frame>/ground</socket_parent_frame>
          <socket_child_frame>/bodyset/upper</socket_child_frame>
          <coordinates>
            <Coordinate name="theta"><range>-3 3</range></Coordinate>
          </coordinates>
        </PinJoint>
        <CustomJoint name="elbow">
          <socket_parent_frame>upper_offset</socket_parent_frame>
          <socket_child_frame>/bodyset/lower</socket_child_frame>
          <coordinates>
            <Coordinate name="phi"><range>-3 3</range></Coordinate>
          </coordinates>
          <SpatialTransform>
            <TransformAxis name="rotation1">
              <coordinates>phi</coordinates>
              <axis>0 0 1</axis>
              <function><LinearFunction><coefficients>1 0</coefficients></LinearFunction></function>
            </TransformAxis>
          </SpatialTransform>
          <frames>
            <PhysicalOffsetFrame name="upper_offset">
              <socket_parent>/bodyset/upper</socket_parent>
              <translation>0 -0.6 0</translation>
            </PhysicalOffsetFrame>
          </frames>
        </CustomJoint>
      </objects>
    </JointSet>
  </Model>
</OpenSimDocument>
)";

const Model& pendulum() {
  static const Model m = read_osim_string(kPendulum, "pendulum.osim");
  return m;
}
const Model& double_pendulum() {
  static const Model m = read_osim_string(kDoublePendulum, "double_pendulum.osim");
  return m;
}

Eigen::VectorXd vec(std::initializer_list<double> v) {
  Eigen::VectorXd out(static_cast<Eigen::Index>(v.size()));
  Eigen::Index i = 0;
  for (double x : v) out[i++] = x;
  return out;
}

// Poses near the defaults (±0.4 rad, ±2 cm) and rates of up to 2 rad/s (0.3 m/s), reproducible.
struct State {
  Eigen::VectorXd q, qdot;
};
State random_state(const Model& m, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  State s{m.default_coordinates(), Eigen::VectorXd(m.default_coordinates().size())};
  for (std::size_t i = 0; i < m.coordinates.size(); ++i) {
    const bool trans = m.coordinates[i].motion_type == MotionType::translational;
    const auto k = static_cast<Eigen::Index>(i);
    s.q[k] += (trans ? 0.02 : 0.4) * u(rng);
    s.qdot[k] = (trans ? 0.3 : 2.0) * u(rng);
  }
  return s;
}

Vec3 vee(const Mat3& w) { return 0.5 * Vec3(w(2, 1) - w(1, 2), w(0, 2) - w(2, 0), w(1, 0) - w(0, 1)); }

// The bodies' mass-centre and angular-velocity Jacobians from central differences of forward kinematics alone
// (none of the dynamics code): column c is the motion per unit rate of coordinate c.
struct BodyJacobians {
  std::vector<Eigen::Matrix3Xd> com, angular;
};
BodyJacobians fd_body_jacobians(const Model& m, const Eigen::VectorXd& q) {
  const double h = 1e-6;
  const auto n = q.size();
  Data d0(m), dp(m), dm(m);
  forward_kinematics(m, d0, q);
  BodyJacobians j{std::vector<Eigen::Matrix3Xd>(m.bodies.size(), Eigen::Matrix3Xd::Zero(3, n)),
                  std::vector<Eigen::Matrix3Xd>(m.bodies.size(), Eigen::Matrix3Xd::Zero(3, n))};
  for (Eigen::Index c = 0; c < n; ++c) {
    Eigen::VectorXd qp = q, qm = q;
    qp[c] += h;
    qm[c] -= h;
    forward_kinematics(m, dp, qp);
    forward_kinematics(m, dm, qm);
    for (std::size_t b = 1; b < m.bodies.size(); ++b) {
      const Vec3& mc = m.bodies[b].mass_center;
      j.com[b].col(c) = (dp.body_pose[b] * mc - dm.body_pose[b] * mc) / (2 * h);
      const Mat3 rdot = (dp.body_pose[b].linear() - dm.body_pose[b].linear()) / (2 * h);
      j.angular[b].col(c) = vee(rdot * d0.body_pose[b].linear().transpose());
    }
  }
  return j;
}

// M = Σ_b m_b J_cᵀJ_c + J_ωᵀ Ī_b J_ω from those Jacobians: the kinetic energy's quadratic form.
Eigen::MatrixXd fd_mass_matrix(const Model& m, const Eigen::VectorXd& q) {
  const BodyJacobians j = fd_body_jacobians(m, q);
  Data d(m);
  forward_kinematics(m, d, q);
  Eigen::MatrixXd out = Eigen::MatrixXd::Zero(q.size(), q.size());
  for (std::size_t b = 1; b < m.bodies.size(); ++b) {
    const Mat3 r = d.body_pose[b].linear();
    out += m.bodies[b].mass * j.com[b].transpose() * j.com[b] + j.angular[b].transpose() * (r * m.bodies[b].inertia * r.transpose()) * j.angular[b];
  }
  return out;
}

// The ground-frame Jacobian of a body point from the kinematics' own joint derivatives (joint_point_derivative).
Eigen::Matrix3Xd point_jacobian(const Model& m, Data& d, const Eigen::VectorXd& q, int body, const Vec3& local) {
  forward_kinematics(m, d, q);
  const Vec3 x = d.body_pose[body] * local;
  Eigen::Matrix3Xd jac = Eigen::Matrix3Xd::Zero(3, q.size());
  for (int b = body; b != 0;) {
    const int ji = m.bodies[b].parent_joint;
    const Joint& j = m.joints[ji];
    const Vec3 y = d.joint_frame_inverse[ji] * x;
    for (int c : j.coordinates) jac.col(c) += d.joint_parent_frame[ji].linear() * joint_point_derivative(j, q, c, y);
    b = j.parent_body;
  }
  return jac;
}

double max_abs(const Eigen::MatrixXd& a) { return a.cwiseAbs().maxCoeff(); }

}  // namespace

// ---- the joints' motion subspaces ---------------------------------------------------------------

TEST(DynamicsJointMotion, SubspaceAndVelocityProductMatchTheJointTransforms) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-0.3, 0.3);
  for (const char* file : kAllModels) {
    const Model& m = shared_model(file);
    for (int trial = 0; trial < 3; ++trial) {
      const State s = random_state(m, rng);
      for (const Joint& j : m.joints) {
        JointMotion jm;
        joint_motion(j, s.q, s.qdot, jm);
        const Transform x = joint_transform(m, j, s.q);
        EXPECT_LT((jm.x_fm.matrix() - x.matrix()).norm(), 1e-14) << file << " " << j.name;
        // The velocity of a point y of M in F per unit rate: V_k + W_k × (R·y), against the kinematics' derivative.
        for (const Vec3& y : {Vec3::Zero().eval(), Vec3(u(rng), u(rng), u(rng))})
          for (std::size_t k = 0; k < j.coordinates.size(); ++k) {
            const auto kk = static_cast<Eigen::Index>(k);
            const Vec3 mine = jm.linear.col(kk) + Vec3(jm.angular.col(kk)).cross(x.linear() * y);
            const Vec3 theirs = joint_point_derivative(j, s.q, j.coordinates[k], y);
            EXPECT_LT((mine - theirs).norm(), 1e-12 * (1.0 + theirs.norm())) << file << " " << j.name << " coordinate " << k;
          }
        // The velocity-product terms are the rates of ω = W·q̇ and ṗ = V·q̇ along q(t) = q + t·q̇ (q̈ = 0).
        const double h = 1e-6;
        JointMotion plus, minus;
        joint_motion(j, s.q + h * s.qdot, {}, plus);
        joint_motion(j, s.q - h * s.qdot, {}, minus);
        Eigen::VectorXd rates(static_cast<Eigen::Index>(j.coordinates.size()));
        for (std::size_t k = 0; k < j.coordinates.size(); ++k) rates[static_cast<Eigen::Index>(k)] = s.qdot[j.coordinates[k]];
        const Vec3 alpha = (plus.angular * rates - minus.angular * rates) / (2 * h);
        const Vec3 accel = (plus.linear * rates - minus.linear * rates) / (2 * h);
        EXPECT_LT((jm.angular_bias - alpha).norm(), 1e-7 * (1.0 + alpha.norm())) << file << " " << j.name;
        EXPECT_LT((jm.linear_bias - accel).norm(), 1e-7 * (1.0 + accel.norm())) << file << " " << j.name;
      }
    }
  }
}

TEST(DynamicsJointMotion, LeavesTheKinematicsAsForwardKinematicsDoes) {
  // Path lengths and moment arms read the poses in Data; after a dynamics call they are those of q.
  std::mt19937 rng(13);
  for (const char* file : kAllModels) {
    const Model& m = shared_model(file);
    Data d(m), fk(m);
    const State s = random_state(m, rng);
    forward_kinematics(m, fk, s.q);
    inverse_dynamics(m, d, s.q, s.qdot, s.qdot);
    // Equal up to rounding (the scapulothoracic rotation is multiplied out in another order).
    for (std::size_t b = 0; b < m.bodies.size(); ++b)
      EXPECT_LT((d.body_pose[b].matrix() - fk.body_pose[b].matrix()).norm(), 1e-14) << file << " body " << b;
    for (std::size_t i = 0; i < m.joints.size(); ++i) {
      EXPECT_LT((d.joint_parent_frame[i].matrix() - fk.joint_parent_frame[i].matrix()).norm(), 1e-14) << file;
      EXPECT_LT((d.joint_frame_inverse[i].matrix() - fk.joint_frame_inverse[i].matrix()).norm(), 1e-14) << file;
    }
  }
}

// ---- closed forms -------------------------------------------------------------------------------

TEST(DynamicsPendulum, FollowsItsEquationOfMotion) {
  const Model& m = pendulum();
  Data d(m);
  const double mass = 2.0, l = 0.4, izz = 0.03, g = 9.81;
  for (double theta : {0.0, 0.4, -1.1, 2.5})
    for (double rate : {0.0, 1.7}) {
      const double acc = -0.8;
      const Eigen::VectorXd q = vec({theta}), qd = vec({rate}), qdd = vec({acc});
      EXPECT_NEAR(mass_matrix(m, d, q)(0, 0), izz + mass * l * l, 1e-14);
      EXPECT_NEAR(coriolis_forces(m, d, q, qd)[0], 0.0, 1e-14);
      EXPECT_NEAR(generalized_gravity(m, d, q)[0], mass * g * l * std::sin(theta), 1e-13);
      EXPECT_NEAR(inverse_dynamics(m, d, q, qd, qdd)[0], (izz + mass * l * l) * acc + mass * g * l * std::sin(theta), 1e-13);
      // Free swing: θ̈ = −m g l sin θ / (I + m l²).
      EXPECT_NEAR(forward_dynamics(m, d, q, qd, vec({0.0}))[0], -mass * g * l * std::sin(theta) / (izz + mass * l * l), 1e-13);

      // What the pin exerts on the bob: m(a_c − g) at the pin, and the torque τ about z (Simbody's reaction
      // includes the mobility force); in the ground frame, the parent.
      const Vec3 ac(l * (acc * std::cos(theta) - rate * rate * std::sin(theta)), l * (acc * std::sin(theta) + rate * rate * std::cos(theta)), 0);
      const JointReaction r = joint_reaction(m, d, 0, q, qd, qdd);
      const Vec3 f = mass * (ac - Vec3(0, -g, 0));
      EXPECT_LT((r.force - f).norm(), 1e-12) << theta;
      EXPECT_NEAR(r.moment.z(), (izz + mass * l * l) * acc + mass * g * l * std::sin(theta), 1e-12);
      EXPECT_NEAR(r.moment.x(), 0.0, 1e-12);
      EXPECT_NEAR(r.moment.y(), 0.0, 1e-12);
      EXPECT_LT((r.point - Vec3(0, 1, 0)).norm(), 1e-15);
    }
}

TEST(DynamicsDoublePendulum, MatchesTheClosedFormEquationsOfMotion) {
  const Model& m = double_pendulum();
  Data d(m);
  const double m1 = 1.5, a1 = 0.25, i1 = 0.04, l1 = 0.6, m2 = 0.8, a2 = 0.2, i2 = 0.01, g = 9.80665;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-2.5, 2.5);
  for (int trial = 0; trial < 20; ++trial) {
    const double t1 = u(rng), t2 = u(rng), w1 = u(rng), w2 = u(rng);
    const Eigen::VectorXd q = vec({t1, t2}), qd = vec({w1, w2}), qdd = vec({u(rng), u(rng)});
    Eigen::Matrix2d mm;
    mm(0, 0) = i1 + i2 + m1 * a1 * a1 + m2 * (l1 * l1 + a2 * a2 + 2 * l1 * a2 * std::cos(t2));
    mm(0, 1) = mm(1, 0) = i2 + m2 * (a2 * a2 + l1 * a2 * std::cos(t2));
    mm(1, 1) = i2 + m2 * a2 * a2;
    const double hh = m2 * l1 * a2 * std::sin(t2);
    const Eigen::Vector2d c(-hh * (2 * w1 * w2 + w2 * w2), hh * w1 * w1);
    const Eigen::Vector2d gg(g * ((m1 * a1 + m2 * l1) * std::sin(t1) + m2 * a2 * std::sin(t1 + t2)), g * m2 * a2 * std::sin(t1 + t2));
    EXPECT_LT((mass_matrix(m, d, q) - mm).norm(), 1e-13) << trial;
    EXPECT_LT((coriolis_forces(m, d, q, qd) - c).norm(), 1e-12) << trial;
    EXPECT_LT((generalized_gravity(m, d, q) - gg).norm(), 1e-12) << trial;
    EXPECT_LT((inverse_dynamics(m, d, q, qd, qdd) - (mm * qdd + c + gg)).norm(), 1e-12) << trial;
    const Eigen::Vector2d tau(u(rng), u(rng));
    const Eigen::Vector2d expected = mm.ldlt().solve(tau - c - gg);
    EXPECT_LT((forward_dynamics(m, d, q, qd, tau) - expected).norm(), 1e-11) << trial;
  }
}

// ---- properties on the real models --------------------------------------------------------------

TEST(DynamicsModels, MassMatrixIsSymmetricPositiveDefinite) {
  std::mt19937 rng(11);
  for (const char* file : kAllModels) {
    const Model& m = shared_model(file);
    Data d(m);
    for (int trial = 0; trial < 5; ++trial) {
      const Eigen::MatrixXd mm = mass_matrix(m, d, random_state(m, rng).q);
      EXPECT_LT(max_abs(mm - mm.transpose()), 1e-15 * max_abs(mm)) << file;
      const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(mm);
      EXPECT_GT(eig.eigenvalues().minCoeff(), 0.0) << file << " smallest eigenvalue";
      EXPECT_EQ(Eigen::LLT<Eigen::MatrixXd>(mm).info(), Eigen::Success) << file;
    }
  }
}

TEST(DynamicsModels, MassMatrixIsTheBodiesKineticEnergy) {
  std::mt19937 rng(5);
  for (const char* file : kAllModels) {
    const Model& m = shared_model(file);
    Data d(m);
    for (int trial = 0; trial < 2; ++trial) {
      const State s = random_state(m, rng);
      const Eigen::MatrixXd mm = mass_matrix(m, d, s.q), fd = fd_mass_matrix(m, s.q);
      EXPECT_LT(max_abs(mm - fd), 1e-7 * max_abs(fd)) << file << "\n" << mm << "\nvs\n" << fd;
      EXPECT_NEAR(kinetic_energy(m, d, s.q, s.qdot), 0.5 * s.qdot.dot(fd * s.qdot), 1e-7 * (1.0 + s.qdot.dot(fd * s.qdot))) << file;
    }
  }
}

TEST(DynamicsModels, CoriolisIsTheLagrangianOfTheKineticEnergy) {
  // C = Ṁq̇ − ∂T/∂q with T = ½ q̇ᵀM(q)q̇: where the spline-coupled knee (gait1018) and the scapulothoracic
  // ellipsoid (generic shoulder) put second derivatives of their couplings into C.
  std::mt19937 rng(17);
  for (const char* file : {kGait1018, kGeneric, kScaledMuscles, kArm26}) {
    const Model& m = shared_model(file);
    Data d(m);
    for (int trial = 0; trial < 3; ++trial) {
      const State s = random_state(m, rng);
      const double h = 1e-5;
      const auto n = s.q.size();
      Eigen::VectorXd lagrangian = (mass_matrix(m, d, s.q + h * s.qdot) - mass_matrix(m, d, s.q - h * s.qdot)) * s.qdot / (2 * h);
      for (Eigen::Index i = 0; i < n; ++i) {
        Eigen::VectorXd qp = s.q, qm = s.q;
        qp[i] += h;
        qm[i] -= h;
        lagrangian[i] -= 0.5 * s.qdot.dot((mass_matrix(m, d, qp) - mass_matrix(m, d, qm)) * s.qdot) / (2 * h);
      }
      const Eigen::VectorXd c = coriolis_forces(m, d, s.q, s.qdot);
      const double scale = max_abs(mass_matrix(m, d, s.q)) * s.qdot.squaredNorm();
      EXPECT_LT((c - lagrangian).cwiseAbs().maxCoeff(), 1e-7 * scale) << file << "\nC  " << c.transpose() << "\nfd " << lagrangian.transpose();
      EXPECT_GT(c.cwiseAbs().maxCoeff(), 1e-4 * scale) << file << ": the velocity terms are not negligible here";
    }
  }
}

TEST(DynamicsModels, GravityIsTheSlopeOfThePotentialEnergy) {
  std::mt19937 rng(23);
  for (const char* file : kAllModels) {
    const Model& m = shared_model(file);
    Data d(m);
    for (int trial = 0; trial < 3; ++trial) {
      const Eigen::VectorXd q = random_state(m, rng).q;
      const double h = 1e-6;
      Eigen::VectorXd slope(q.size());
      for (Eigen::Index i = 0; i < q.size(); ++i) {
        Eigen::VectorXd qp = q, qm = q;
        qp[i] += h;
        qm[i] -= h;
        slope[i] = (potential_energy(m, d, qp) - potential_energy(m, d, qm)) / (2 * h);
      }
      const Eigen::VectorXd g = generalized_gravity(m, d, q);
      const double scale = 1.0 + slope.cwiseAbs().maxCoeff();
      EXPECT_LT((g - slope).cwiseAbs().maxCoeff(), 1e-7 * scale) << file << "\nG " << g.transpose() << "\ndV/dq " << slope.transpose();
      const Eigen::VectorXd zero = Eigen::VectorXd::Zero(q.size());
      EXPECT_LT((inverse_dynamics(m, d, q, zero, zero) - g).cwiseAbs().maxCoeff(), 1e-12 * scale) << file;
    }
  }
}

TEST(DynamicsModels, InverseDynamicsUndoesForwardDynamics) {
  std::mt19937 rng(29);
  std::uniform_real_distribution<double> u(-5.0, 5.0);
  for (const char* file : kAllModels) {
    const Model& m = shared_model(file);
    Data d(m);
    const auto n = static_cast<Eigen::Index>(m.coordinates.size());
    const std::vector<CoordinateRole> all_free(m.coordinates.size(), CoordinateRole::free);
    for (int trial = 0; trial < 3; ++trial) {
      const State s = random_state(m, rng);
      Eigen::VectorXd tau(n);
      for (Eigen::Index i = 0; i < n; ++i) tau[i] = u(rng);
      const std::vector<ExternalForce> brace = {{static_cast<int>(m.bodies.size()) - 1, Vec3(0.01, -0.02, 0.03), Vec3(3, -7, 2), Vec3(0.1, 0, -0.2)}};
      Eigen::VectorXd qdd(n);
      forward_dynamics(m, d, s.q, s.qdot, tau, all_free, {}, brace, qdd);
      const Eigen::VectorXd back = inverse_dynamics(m, d, s.q, s.qdot, qdd, brace);
      EXPECT_LT((back - tau).cwiseAbs().maxCoeff(), 1e-9 * (1.0 + tau.cwiseAbs().maxCoeff())) << file;
      EXPECT_EQ(d.dynamics.holding.cwiseAbs().maxCoeff(), 0.0) << file << ": nothing is held";
    }
  }
}

TEST(DynamicsModels, LockedCoordinatesStayAndPrescribedOnesFollow) {
  // The generic shoulder with its file's locks (thorax translations, elbow, forearm), and the scapula's
  // upward rotation and the elbow prescribed instead: q̈ there is 0 or as given, and inverse dynamics at the
  // result gives back τ plus what the locks and prescriptions supplied.
  std::mt19937 rng(31);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  const Model& m = shared_model(kGeneric);
  Data d(m);
  const auto n = static_cast<Eigen::Index>(m.coordinates.size());
  std::vector<CoordinateRole> roles = model_roles(m);
  int locked = 0;
  for (auto r : roles) locked += r == CoordinateRole::locked;
  EXPECT_EQ(locked, 5);   // ground_thorax_tx/ty/tz, elbow_flexion, pro_sup (the file's <locked>true</locked>)
  const int upward = m.coordinate_index("scapula_upward_rot"), elbow = m.coordinate_index("elbow_flexion");
  roles[static_cast<std::size_t>(upward)] = CoordinateRole::prescribed;
  roles[static_cast<std::size_t>(elbow)] = CoordinateRole::prescribed;
  Eigen::VectorXd prescribed = Eigen::VectorXd::Constant(n, 1e9);   // only the prescribed entries may be read
  prescribed[upward] = 0.7;
  prescribed[elbow] = -1.3;
  State s = random_state(m, rng);
  for (Eigen::Index i = 0; i < n; ++i)
    if (roles[static_cast<std::size_t>(i)] == CoordinateRole::locked) s.qdot[i] = 0.0;
  Eigen::VectorXd tau(n);
  for (Eigen::Index i = 0; i < n; ++i) tau[i] = u(rng);
  Eigen::VectorXd qdd(n);
  forward_dynamics(m, d, s.q, s.qdot, tau, roles, prescribed, {}, qdd);
  const Eigen::VectorXd holding = d.dynamics.holding;
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto r = roles[static_cast<std::size_t>(i)];
    if (r == CoordinateRole::locked) {
      EXPECT_EQ(qdd[i], 0.0) << m.coordinates[static_cast<std::size_t>(i)].name;
    }
    if (r == CoordinateRole::prescribed) {
      EXPECT_EQ(qdd[i], prescribed[i]) << m.coordinates[static_cast<std::size_t>(i)].name;
    }
    if (r == CoordinateRole::free) {
      EXPECT_EQ(holding[i], 0.0);
    }
  }
  EXPECT_GT(holding.cwiseAbs().maxCoeff(), 1e-3);   // holding the elbow and the thorax takes force
  const Eigen::VectorXd back = inverse_dynamics(m, d, s.q, s.qdot, qdd);
  EXPECT_LT((back - (tau + holding)).cwiseAbs().maxCoeff(), 1e-9 * (1.0 + tau.cwiseAbs().maxCoeff()));
}

TEST(DynamicsModels, ExternalForceActsAsJacobianTransposeTimesForce) {
  // The robot's brace at the elbow: a force at a point of the ulna and a couple, on both shoulder models
  // (the generic one moves the scapula too). Jᵀ·F from the kinematics' point derivatives; the couple's
  // share from the ulna's angular-velocity Jacobian (differences of its rotation).
  std::mt19937 rng(37);
  for (const char* file : {kScaledMuscles, kGeneric}) {
    const Model& m = shared_model(file);
    Data d(m);
    const int ulna = m.body_index("ulna");
    ASSERT_GE(ulna, 0);
    const State s = random_state(m, rng);
    const Eigen::VectorXd qdd = Eigen::VectorXd::Constant(s.q.size(), 0.3);
    const Vec3 point(0.005, -0.01, 0.02), force(12.0, -30.0, 8.0), couple(0.4, -0.1, 0.9);
    const Eigen::Matrix3Xd jp = point_jacobian(m, d, s.q, ulna, point);
    const Eigen::Matrix3Xd jw = fd_body_jacobians(m, s.q).angular[static_cast<std::size_t>(ulna)];
    const Eigen::VectorXd jtf = jp.transpose() * force + jw.transpose() * couple;
    const std::vector<ExternalForce> brace = {{ulna, point, force, couple}};
    const Eigen::VectorXd with = inverse_dynamics(m, d, s.q, s.qdot, qdd, brace), without = inverse_dynamics(m, d, s.q, s.qdot, qdd);
    const double scale = jtf.cwiseAbs().maxCoeff();
    ASSERT_GT(scale, 1.0);
    EXPECT_LT((without - with - jtf).cwiseAbs().maxCoeff(), 1e-7 * scale) << file;
    EXPECT_LT((external_generalized_forces(m, d, s.q, brace) - jtf).cwiseAbs().maxCoeff(), 1e-7 * scale) << file;
  }
}

// ---- joint reactions ----------------------------------------------------------------------------

TEST(DynamicsJointReaction, StaticArmCarriesTheWeightBelowEachJoint) {
  // At rest, what a joint exerts on its child balances the weight of every body below it: force −Σm·g, and
  // about the joint centre the moment of that weight's lever, Σ m_b (c_b − x_M) × (−g). Expressed in the
  // parent body's frame (the glenohumeral reaction in the scapula frame, as the RMR stability cone takes it).
  std::mt19937 rng(41);
  struct Case {
    const char* file;
    const char* joint;
    std::vector<const char*> below;
  };
  for (const Case& c : {Case{kArm26, "r_shoulder", {"r_humerus", "r_ulna_radius_hand"}}, Case{kArm26, "r_elbow", {"r_ulna_radius_hand"}},
                        Case{kScaledMuscles, "GlenoHumeral", {"humerus", "ulna", "radius", "hand"}},
                        Case{kGeneric, "GlenoHumeral", {"humerus", "ulna", "radius", "hand"}}}) {
    const Model& m = shared_model(c.file);
    Data d(m);
    int ji = -1;
    for (std::size_t i = 0; i < m.joints.size(); ++i)
      if (m.joints[i].name == c.joint) ji = static_cast<int>(i);
    ASSERT_GE(ji, 0) << c.joint;
    const Joint& j = m.joints[static_cast<std::size_t>(ji)];
    const Eigen::VectorXd q = random_state(m, rng).q, zero = Eigen::VectorXd::Zero(q.size());
    const JointReaction r = joint_reaction(m, d, ji, q, zero, zero);   // leaves the kinematics at q in d
    const Vec3 xm = (d.joint_parent_frame[static_cast<std::size_t>(ji)] * d.joint_motion[static_cast<std::size_t>(ji)]).translation();
    Vec3 force = Vec3::Zero(), moment = Vec3::Zero();
    double mass = 0.0;
    for (const char* name : c.below) {
      const int b = m.body_index(name);
      ASSERT_GE(b, 0) << name;
      const auto& body = m.bodies[static_cast<std::size_t>(b)];
      mass += body.mass;
      force -= body.mass * m.gravity;
      moment += body.mass * (d.body_pose[b] * body.mass_center - xm).cross(-m.gravity);
    }
    ASSERT_GT(mass, 1.0);
    const Mat3 rp = d.body_pose[j.parent_body].linear();
    EXPECT_LT((r.force - rp.transpose() * force).norm(), 1e-10 * force.norm()) << c.file << " " << c.joint;
    EXPECT_LT((r.moment - rp.transpose() * moment).norm(), 1e-10 * (1.0 + moment.norm())) << c.file << " " << c.joint;
    EXPECT_NEAR(r.force.norm(), mass * m.gravity.norm(), 1e-10 * mass);   // the weight, whatever the frame
    EXPECT_LT((d.body_pose[j.parent_body] * r.point - xm).norm(), 1e-12);
    // The same load in ground and in the child's frame.
    const JointReaction rg = joint_reaction(m, d, ji, ReactionFrame::ground), rc = joint_reaction(m, d, ji, ReactionFrame::child);
    EXPECT_LT((rg.force - force).norm(), 1e-10 * force.norm());
    EXPECT_LT((rc.force - d.body_pose[j.child_body].linear().transpose() * force).norm(), 1e-10 * force.norm());
  }
}

TEST(DynamicsJointReaction, SupportUnderTheArmsMassCentreUnloadsTheShoulder) {
  // Holding the arm up by its weight, applied under its mass centre, leaves nothing for the glenohumeral joint.
  const Model& m = shared_model(kScaledMuscles);
  Data d(m);
  const int gh = [&] {
    for (std::size_t i = 0; i < m.joints.size(); ++i)
      if (m.joints[i].name == "GlenoHumeral") return static_cast<int>(i);
    return -1;
  }();
  ASSERT_GE(gh, 0);
  double mass = 0.0;
  Vec3 weighted_com = Vec3::Zero();
  const Eigen::VectorXd q = m.default_coordinates(), zero = Eigen::VectorXd::Zero(q.size());
  forward_kinematics(m, d, q);
  for (const char* name : {"humerus", "ulna", "radius", "hand"}) {
    const int b = m.body_index(name);
    mass += m.bodies[static_cast<std::size_t>(b)].mass;
    weighted_com += m.bodies[static_cast<std::size_t>(b)].mass * (d.body_pose[b] * m.bodies[static_cast<std::size_t>(b)].mass_center);
  }
  // Support the whole arm at its mass centre (expressed on the humerus): no force or moment is left for the joint.
  const int humerus = m.body_index("humerus");
  const Vec3 com_in_humerus = d.body_pose[humerus].inverse() * (weighted_com / mass);
  const std::vector<ExternalForce> brace = {{humerus, com_in_humerus, -mass * m.gravity}};
  const JointReaction r = joint_reaction(m, d, gh, q, zero, zero, brace);
  EXPECT_LT(r.force.norm(), 1e-10);
  EXPECT_LT(r.moment.norm(), 1e-10);
  EXPECT_LT(inverse_dynamics(m, d, q, zero, zero, brace).cwiseAbs().tail(3).maxCoeff(), 1e-10);   // nothing for the GH coordinates to hold
}

// ---- integration --------------------------------------------------------------------------------

TEST(DynamicsIntegration, FreeSwingKeepsItsEnergy) {
  // RK4 at 1 ms for 0.3 s without applied forces: T + V stays put (the step's error is far below the
  // tolerance, so a wrong C or G — which does work — shows). The shoulder starts raised (shoulder_elv 1.4 rad)
  // so that it stays clear of the Y–X–Y gimbal lock at elevation 0, where the GH coordinates' M is singular.
  for (const char* which : {"double_pendulum", kScaledMuscles, kArm26}) {
    const Model& m = std::string(which) == "double_pendulum" ? double_pendulum() : shared_model(which);
    Data d(m);
    const auto n = static_cast<Eigen::Index>(m.coordinates.size());
    const std::vector<CoordinateRole> roles = model_roles(m);
    Eigen::VectorXd q = m.default_coordinates(), v = Eigen::VectorXd::Zero(n);
    for (Eigen::Index i = 0; i < n; ++i)
      if (roles[static_cast<std::size_t>(i)] == CoordinateRole::free) {
        q[i] += 0.6;
        v[i] = 1.5;
      }
    const int elevation = m.coordinate_index("shoulder_elv");
    if (elevation >= 0) q[elevation] = 1.4;
    double lowest = 10.0;
    const Eigen::VectorXd zero = Eigen::VectorXd::Zero(n);
    auto accel = [&](const Eigen::VectorXd& qq, const Eigen::VectorXd& vv) {
      Eigen::VectorXd a(n);
      forward_dynamics(m, d, qq, vv, zero, roles, {}, {}, a);
      return a;
    };
    auto energy = [&] { return kinetic_energy(m, d, q, v) + potential_energy(m, d, q); };
    const double e0 = energy(), t0 = kinetic_energy(m, d, q, v);
    const double dt = 1e-3;
    double travelled = 0.0;
    for (int step = 0; step < 300; ++step) {
      const Eigen::VectorXd k1q = v, k1v = accel(q, v);
      const Eigen::VectorXd k2q = v + 0.5 * dt * k1v, k2v = accel(q + 0.5 * dt * k1q, k2q);
      const Eigen::VectorXd k3q = v + 0.5 * dt * k2v, k3v = accel(q + 0.5 * dt * k2q, k3q);
      const Eigen::VectorXd k4q = v + dt * k3v, k4v = accel(q + dt * k3q, k4q);
      const Eigen::VectorXd dq = dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q);
      travelled += dq.norm();
      q += dq;
      v += dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
      if (elevation >= 0) lowest = std::min(lowest, q[elevation]);
    }
    EXPECT_GT(travelled, 0.3) << which << ": it swings";
    if (elevation >= 0) {
      EXPECT_GT(lowest, 0.3) << which << ": clear of the gimbal lock";
    }
    EXPECT_NEAR(energy(), e0, 1e-8 * t0) << which;
    for (Eigen::Index i = 0; i < n; ++i) {
      if (roles[static_cast<std::size_t>(i)] == CoordinateRole::locked) {
        EXPECT_EQ(v[i], 0.0) << which << " locked coordinate moved";
      }
    }
  }
}

// ---- errors -------------------------------------------------------------------------------------

TEST(DynamicsErrors, WrongSizesAndIndicesAreNamed) {
  const Model& m = double_pendulum();
  Data d(m);
  const Eigen::VectorXd two = vec({0.1, 0.2}), three = vec({0.1, 0.2, 0.3});
  auto message = [](auto&& f) -> std::string {
    try {
      f();
    } catch (const ModelError& e) {
      return e.what();
    }
    return "no ModelError";
  };
  EXPECT_EQ(message([&] { inverse_dynamics(m, d, two, three, two); }),
            "inverse_dynamics: qdot has 3 entries; model 'double_pendulum' has 2 coordinates");
  EXPECT_EQ(message([&] { mass_matrix(m, d, three); }), "mass_matrix: q has 3 entries; model 'double_pendulum' has 2 coordinates");
  const std::vector<ExternalForce> on_nothing = {{5, Vec3::Zero(), Vec3::UnitX()}};
  EXPECT_EQ(message([&] { inverse_dynamics(m, d, two, two, two, on_nothing); }),
            "inverse_dynamics: an external force names body 5; model 'double_pendulum' has 3 bodies (0 = ground)");
  EXPECT_EQ(message([&] { joint_reaction(m, d, 2, two, two, two); }), "joint_reaction: joint 2 does not exist; model 'double_pendulum' has 2 joints");
  const std::vector<CoordinateRole> roles = {CoordinateRole::free, CoordinateRole::prescribed};
  Eigen::VectorXd out(2);
  EXPECT_EQ(message([&] { forward_dynamics(m, d, two, two, two, roles, Eigen::VectorXd(), {}, out); }),
            "forward_dynamics: coordinate 'phi' is prescribed, but prescribed_qddot has 0 entries; model 'double_pendulum' has 2 coordinates");
}

TEST(DynamicsErrors, AFreeCoordinateThatMovesNoMassIsRefused) {
  // A massless link on its own pin: M is singular there, and forward dynamics says so instead of dividing by 0.
  std::string xml = kPendulum;
  xml.replace(xml.find("<mass>2</mass>"), 14, "<mass>0</mass>");
  xml.replace(xml.find("0.01 0.02 0.03 0 0 0"), 20, "0 0 0 0 0 0");
  const Model m = read_osim_string(xml, "massless.osim");
  Data d(m);
  try {
    forward_dynamics(m, d, vec({0.1}), vec({0.0}), vec({1.0}));
    FAIL() << "no error";
  } catch (const ModelError& e) {
    EXPECT_NE(std::string(e.what()).find("not positive definite"), std::string::npos) << e.what();
  }
}
