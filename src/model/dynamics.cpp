#include "cuffwatch/model/dynamics.hpp"

#include <string>

#include <Eigen/Cholesky>

#include "cuffwatch/model/joint_motion.hpp"
#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/osim_reader.hpp"

namespace cuffwatch::model {

// Spatial algebra in ground coordinates (Featherstone's notation): a twist (ω; v) has v the velocity of the
// body-fixed point at the ground origin, a wrench (n; f) has n the moment about the ground origin. Working in one
// frame makes the backward pass a plain sum and lets the mass matrix use each coordinate's axis as it stands.

namespace {

const Eigen::VectorXd kNoRates;

Mat3 skew(const Vec3& a) {
  Mat3 s;
  s << 0, -a.z(), a.y(), a.z(), 0, -a.x(), -a.y(), a.x(), 0;
  return s;
}

// v ×m: how a twist carried by a frame with twist v changes.
Vec6 cross_motion(const Vec6& v, const Vec6& m) {
  Vec6 out;
  out.head<3>() = v.head<3>().cross(m.head<3>());
  out.tail<3>() = v.head<3>().cross(m.tail<3>()) + v.tail<3>().cross(m.head<3>());
  return out;
}

// v ×f: the dual, for momenta and wrenches.
Vec6 cross_force(const Vec6& v, const Vec6& f) {
  Vec6 out;
  out.head<3>() = v.head<3>().cross(f.head<3>()) + v.tail<3>().cross(f.tail<3>());
  out.tail<3>() = v.head<3>().cross(f.tail<3>());
  return out;
}

// The body's spatial inertia about the ground origin: [[Ī + m c̃c̃ᵀ, m c̃], [m c̃ᵀ, m 1]], c the mass centre in ground.
Mat6 spatial_inertia(const Body& b, const Transform& pose) {
  const Vec3 c = pose * b.mass_center;
  const Mat3 cx = skew(c);
  const Mat3& r = pose.linear();
  Mat6 i;
  i.topLeftCorner<3, 3>() = r * b.inertia * r.transpose() + b.mass * cx * cx.transpose();
  i.topRightCorner<3, 3>() = b.mass * cx;
  i.bottomLeftCorner<3, 3>() = b.mass * cx.transpose();
  i.bottomRightCorner<3, 3>() = b.mass * Mat3::Identity();
  return i;
}

void check_size(const char* function, const char* argument, Eigen::Index got, const Model& m) {
  const auto n = static_cast<Eigen::Index>(m.coordinates.size());
  if (got != n)
    throw ModelError(std::string(function) + ": " + argument + " has " + std::to_string(got) + " entries; model '" + m.name + "' has " +
                     std::to_string(n) + " coordinates");
}

void check_external(const char* function, const Model& m, std::span<const ExternalForce> external) {
  for (const auto& e : external)
    if (e.body < 0 || e.body >= static_cast<int>(m.bodies.size()))
      throw ModelError(std::string(function) + ": an external force names body " + std::to_string(e.body) + "; model '" + m.name + "' has " +
                       std::to_string(m.bodies.size()) + " bodies (0 = ground)");
}

// Forward kinematics (Data filled as forward_kinematics fills it, from the same joint transforms), then each
// coordinate's axis in ground: s_c = (R_GF·W_c; R_GF·V_c + x_M × ω_c), W_c and V_c the joint's motion subspace in
// F (joint_motion), x_M the ground position of M's origin. With rates, also each body's twist and acceleration;
// with gravity as the base's acceleration −g, so inertial wrenches include weight.
void forward_pass(const Model& m, Data& d, const Eigen::VectorXd& q, const Eigen::VectorXd* qdot, const Eigen::VectorXd* qddot,
                  bool gravity) {
  auto& w = d.dynamics;
  d.body_pose[0] = Transform::Identity();
  w.velocity[0].setZero();
  w.acceleration[0].setZero();
  if (gravity) w.acceleration[0].tail<3>() = -m.gravity;
  JointMotion jm;
  for (std::size_t i = 0; i < m.joints.size(); ++i) {
    const Joint& j = m.joints[i];
    joint_motion(j, q, qdot ? *qdot : kNoRates, jm);
    d.joint_parent_frame[i] = d.body_pose[j.parent_body] * j.parent_offset;
    d.joint_motion[i] = jm.x_fm;
    const Transform ground_m = d.joint_parent_frame[i] * jm.x_fm;
    d.joint_frame_inverse[i] = ground_m.inverse();
    d.body_pose[j.child_body] = ground_m * j.child_offset.inverse();
    const Transform& xf = d.joint_parent_frame[i];
    const Mat3& r = xf.linear();
    const Vec3 xm = xf * jm.x_fm.translation();
    Vec6 vj = Vec6::Zero(), aj = Vec6::Zero();
    Vec3 omega_rel = Vec3::Zero(), pdot = Vec3::Zero();
    for (std::size_t k = 0; k < j.coordinates.size(); ++k) {
      const int c = j.coordinates[k];
      const auto kk = static_cast<Eigen::Index>(k);
      const Vec3 omega = r * jm.angular.col(kk);
      auto s = w.axis.col(c);
      s.head<3>() = omega;
      s.tail<3>() = r * jm.linear.col(kk) + xm.cross(omega);
      if (qdot) {
        vj += s * (*qdot)[c];
        omega_rel += jm.angular.col(kk) * (*qdot)[c];
        pdot += jm.linear.col(kk) * (*qdot)[c];
      }
      if (qddot) aj += s * (*qddot)[c];
    }
    const int p = j.parent_body, b = j.child_body;
    w.inertia[b] = spatial_inertia(m.bodies[b], d.body_pose[b]);
    if (!qdot && !qddot && !gravity) continue;   // positions only (mass matrix, external forces)
    Vec6 cj = Vec6::Zero();
    if (qdot) {
      // Ṡq̇: the relative twist of M in F at F's origin is (ω; ṗ + p × ω); its rate with q̈ = 0 is
      // (α_b; p̈_b + ṗ × ω + p × α_b). Carried to ground, plus the parent's motion turning the axes: v_P ×m v_J.
      const Vec3& pm = jm.x_fm.translation();
      const Vec3 alpha = r * jm.angular_bias;
      const Vec3 lin = r * (jm.linear_bias + pdot.cross(omega_rel) + pm.cross(jm.angular_bias));
      cj.head<3>() = alpha;
      cj.tail<3>() = lin + xf.translation().cross(alpha);
      cj += cross_motion(w.velocity[p], vj);
    }
    w.velocity[b] = w.velocity[p] + vj;
    w.acceleration[b] = w.acceleration[p] + aj + cj;
  }
}

// Each body's inertial wrench I·A + v ×f (I·v) (the wrench the body needs to move as it does).
void body_wrenches(const Model& m, Data& d) {
  auto& w = d.dynamics;
  w.force[0].setZero();
  for (std::size_t b = 1; b < m.bodies.size(); ++b)
    w.force[b] = w.inertia[b] * w.acceleration[b] + cross_force(w.velocity[b], w.inertia[b] * w.velocity[b]);
}

// The external forces as wrenches about the ground origin, added with `sign` to their bodies' wrenches.
void add_external(const Model&, Data& d, std::span<const ExternalForce> external, double sign) {
  auto& w = d.dynamics;
  for (const auto& e : external) {
    const Vec3 x = d.body_pose[e.body] * e.point_in_body;
    w.force[e.body].head<3>() += sign * (e.torque_in_ground + x.cross(e.force_in_ground));
    w.force[e.body].tail<3>() += sign * e.force_in_ground;
  }
}

// Children before parents: each body's wrench becomes its subtree's, i.e. what its inboard joint transmits; the
// joint's generalised forces are its axes paired with it (virtual power).
void backward_pass(const Model& m, Data& d, Eigen::Ref<Eigen::VectorXd> tau) {
  auto& w = d.dynamics;
  for (std::size_t i = m.joints.size(); i-- > 0;) {
    const Joint& j = m.joints[i];
    const Vec6& f = w.force[j.child_body];
    for (int c : j.coordinates) tau[c] = w.axis.col(c).dot(f);
    w.force[j.parent_body] += f;
  }
}

}  // namespace

void mass_matrix(const Model& m, Data& d, const Eigen::VectorXd& q, Eigen::Ref<Eigen::MatrixXd> out) {
  check_size("mass_matrix", "q", q.size(), m);
  const auto n = static_cast<Eigen::Index>(m.coordinates.size());
  if (out.rows() != n || out.cols() != n) check_size("mass_matrix", "the output matrix (rows and columns)", out.rows() == n ? out.cols() : out.rows(), m);
  forward_pass(m, d, q, nullptr, nullptr, false);
  auto& w = d.dynamics;
  // Composite rigid bodies: each body's subtree inertia; then M_ab = s_aᵀ·I^c·s_b for b's joint at or below a's.
  for (std::size_t b = 0; b < m.bodies.size(); ++b) w.composite[b] = w.inertia[b];
  for (std::size_t i = m.joints.size(); i-- > 0;) w.composite[m.joints[i].parent_body] += w.composite[m.joints[i].child_body];
  out.setZero();
  for (std::size_t i = 0; i < m.joints.size(); ++i) {
    const Joint& j = m.joints[i];
    for (int c : j.coordinates) {
      const Vec6 f = w.composite[j.child_body] * w.axis.col(c);
      for (int c2 : j.coordinates) out(c2, c) = w.axis.col(c2).dot(f);
      for (int b = j.parent_body; b != 0;) {
        const Joint& up = m.joints[static_cast<std::size_t>(m.bodies[b].parent_joint)];
        for (int c2 : up.coordinates) out(c2, c) = out(c, c2) = w.axis.col(c2).dot(f);
        b = up.parent_body;
      }
    }
  }
}

Eigen::MatrixXd mass_matrix(const Model& m, Data& d, const Eigen::VectorXd& q) {
  Eigen::MatrixXd out(q.size(), q.size());
  mass_matrix(m, d, q, out);
  return out;
}

void inverse_dynamics(const Model& m, Data& d, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot, const Eigen::VectorXd& qddot,
                      std::span<const ExternalForce> external, Eigen::Ref<Eigen::VectorXd> tau) {
  check_size("inverse_dynamics", "q", q.size(), m);
  check_size("inverse_dynamics", "qdot", qdot.size(), m);
  check_size("inverse_dynamics", "qddot", qddot.size(), m);
  check_size("inverse_dynamics", "the output tau", tau.size(), m);
  check_external("inverse_dynamics", m, external);
  forward_pass(m, d, q, &qdot, &qddot, true);
  body_wrenches(m, d);
  add_external(m, d, external, -1.0);
  backward_pass(m, d, tau);
}

Eigen::VectorXd inverse_dynamics(const Model& m, Data& d, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot,
                                 const Eigen::VectorXd& qddot, std::span<const ExternalForce> external) {
  Eigen::VectorXd tau(q.size());
  inverse_dynamics(m, d, q, qdot, qddot, external, tau);
  return tau;
}

void coriolis_forces(const Model& m, Data& d, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot, Eigen::Ref<Eigen::VectorXd> out) {
  check_size("coriolis_forces", "q", q.size(), m);
  check_size("coriolis_forces", "qdot", qdot.size(), m);
  check_size("coriolis_forces", "the output", out.size(), m);
  forward_pass(m, d, q, &qdot, nullptr, false);
  body_wrenches(m, d);
  backward_pass(m, d, out);
}

Eigen::VectorXd coriolis_forces(const Model& m, Data& d, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot) {
  Eigen::VectorXd out(q.size());
  coriolis_forces(m, d, q, qdot, out);
  return out;
}

void generalized_gravity(const Model& m, Data& d, const Eigen::VectorXd& q, Eigen::Ref<Eigen::VectorXd> out) {
  check_size("generalized_gravity", "q", q.size(), m);
  check_size("generalized_gravity", "the output", out.size(), m);
  forward_pass(m, d, q, nullptr, nullptr, true);
  body_wrenches(m, d);
  backward_pass(m, d, out);
}

Eigen::VectorXd generalized_gravity(const Model& m, Data& d, const Eigen::VectorXd& q) {
  Eigen::VectorXd out(q.size());
  generalized_gravity(m, d, q, out);
  return out;
}

Eigen::VectorXd external_generalized_forces(const Model& m, Data& d, const Eigen::VectorXd& q, std::span<const ExternalForce> external) {
  check_size("external_generalized_forces", "q", q.size(), m);
  check_external("external_generalized_forces", m, external);
  forward_pass(m, d, q, nullptr, nullptr, false);
  for (auto& f : d.dynamics.force) f.setZero();
  add_external(m, d, external, 1.0);
  Eigen::VectorXd out(q.size());
  backward_pass(m, d, out);
  return out;
}

std::vector<CoordinateRole> model_roles(const Model& m) {
  std::vector<CoordinateRole> roles(m.coordinates.size(), CoordinateRole::free);
  for (std::size_t i = 0; i < roles.size(); ++i)
    if (m.coordinates[i].locked) roles[i] = CoordinateRole::locked;
  return roles;
}

void forward_dynamics(const Model& m, Data& d, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot, const Eigen::VectorXd& tau,
                      std::span<const CoordinateRole> roles, const Eigen::VectorXd& prescribed_qddot,
                      std::span<const ExternalForce> external, Eigen::Ref<Eigen::VectorXd> qddot) {
  check_size("forward_dynamics", "q", q.size(), m);
  check_size("forward_dynamics", "qdot", qdot.size(), m);
  check_size("forward_dynamics", "tau", tau.size(), m);
  check_size("forward_dynamics", "roles", static_cast<Eigen::Index>(roles.size()), m);
  check_size("forward_dynamics", "the output qddot", qddot.size(), m);
  const auto n = static_cast<Eigen::Index>(m.coordinates.size());
  auto& w = d.dynamics;
  // The held coordinates' accelerations are known: q̈ = 0 (locked) or given (prescribed).
  for (Eigen::Index i = 0; i < n; ++i) {
    w.qddot[i] = 0.0;
    if (roles[static_cast<std::size_t>(i)] != CoordinateRole::prescribed) continue;
    if (prescribed_qddot.size() != n)
      throw ModelError("forward_dynamics: coordinate '" + m.coordinates[static_cast<std::size_t>(i)].name + "' is prescribed, but prescribed_qddot has " +
                       std::to_string(prescribed_qddot.size()) + " entries; model '" + m.name + "' has " + std::to_string(n) + " coordinates");
    w.qddot[i] = prescribed_qddot[i];
  }
  mass_matrix(m, d, q, w.mass_matrix);
  // h = C + G − ΣJᵀF + M·q̈_held: what the free coordinates' τ must overcome besides M_ff·q̈_f.
  inverse_dynamics(m, d, q, qdot, w.qddot, external, w.rhs);
  Eigen::Index nf = 0;
  for (Eigen::Index i = 0; i < n; ++i)
    if (roles[static_cast<std::size_t>(i)] == CoordinateRole::free) w.free_index[static_cast<std::size_t>(nf++)] = static_cast<int>(i);
  qddot = w.qddot;
  if (nf > 0) {
    for (Eigen::Index a = 0; a < nf; ++a) {
      const int fa = w.free_index[static_cast<std::size_t>(a)];
      w.tau[a] = tau[fa] - w.rhs[fa];
      for (Eigen::Index b = 0; b < nf; ++b) w.reduced(a, b) = w.mass_matrix(fa, w.free_index[static_cast<std::size_t>(b)]);
    }
    Eigen::Ref<Eigen::MatrixXd> block = w.reduced.topLeftCorner(nf, nf);
    Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>> llt(block);
    if (llt.info() != Eigen::Success)
      throw ModelError("forward_dynamics: the mass matrix of model '" + m.name +
                       "' is not positive definite over the free coordinates (a free coordinate that moves no mass?)");
    auto x = w.tau.head(nf);
    llt.solveInPlace(x);
    for (Eigen::Index a = 0; a < nf; ++a) qddot[w.free_index[static_cast<std::size_t>(a)]] = x[a];
  }
  // What the locks and prescriptions supply: M·(q̈ − q̈_held) + h − τ at the held coordinates.
  for (Eigen::Index i = 0; i < n; ++i) {
    if (roles[static_cast<std::size_t>(i)] == CoordinateRole::free) {
      w.holding[i] = 0.0;
      continue;
    }
    double s = w.rhs[i] - tau[i];
    for (Eigen::Index a = 0; a < nf; ++a) {
      const int fa = w.free_index[static_cast<std::size_t>(a)];
      s += w.mass_matrix(i, fa) * qddot[fa];
    }
    w.holding[i] = s;
  }
}

Eigen::VectorXd forward_dynamics(const Model& m, Data& d, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot, const Eigen::VectorXd& tau,
                                 std::span<const ExternalForce> external) {
  const std::vector<CoordinateRole> roles = model_roles(m);
  Eigen::VectorXd qddot(q.size());
  forward_dynamics(m, d, q, qdot, tau, roles, Eigen::VectorXd(), external, qddot);
  return qddot;
}

JointReaction joint_reaction(const Model& m, const Data& d, int joint, ReactionFrame frame) {
  if (joint < 0 || joint >= static_cast<int>(m.joints.size()))
    throw ModelError("joint_reaction: joint " + std::to_string(joint) + " does not exist; model '" + m.name + "' has " +
                     std::to_string(m.joints.size()) + " joints");
  const auto ji = static_cast<std::size_t>(joint);
  const Joint& j = m.joints[ji];
  const Vec6& f = d.dynamics.force[j.child_body];
  const Vec3 xm = d.joint_parent_frame[ji] * d.joint_motion[ji].translation();
  const Vec3 force = f.tail<3>();
  const Vec3 moment = f.head<3>() - xm.cross(force);   // about M's origin instead of the ground origin
  Transform pose = Transform::Identity();
  if (frame == ReactionFrame::parent) pose = d.body_pose[j.parent_body];
  if (frame == ReactionFrame::child) pose = d.body_pose[j.child_body];
  JointReaction r;
  r.force = pose.linear().transpose() * force;
  r.moment = pose.linear().transpose() * moment;
  r.point = pose.inverse() * xm;
  return r;
}

JointReaction joint_reaction(const Model& m, Data& d, int joint, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot,
                             const Eigen::VectorXd& qddot, std::span<const ExternalForce> external, ReactionFrame frame) {
  inverse_dynamics(m, d, q, qdot, qddot, external, d.dynamics.tau);
  return joint_reaction(m, d, joint, frame);
}

double kinetic_energy(const Model& m, Data& d, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot) {
  check_size("kinetic_energy", "q", q.size(), m);
  check_size("kinetic_energy", "qdot", qdot.size(), m);
  forward_pass(m, d, q, &qdot, nullptr, false);
  double t = 0.0;
  for (std::size_t b = 1; b < m.bodies.size(); ++b) t += 0.5 * d.dynamics.velocity[b].dot(d.dynamics.inertia[b] * d.dynamics.velocity[b]);
  return t;
}

double potential_energy(const Model& m, Data& d, const Eigen::VectorXd& q) {
  check_size("potential_energy", "q", q.size(), m);
  forward_kinematics(m, d, q);
  double v = 0.0;
  for (std::size_t b = 1; b < m.bodies.size(); ++b) v -= m.bodies[b].mass * m.gravity.dot(d.body_pose[b] * m.bodies[b].mass_center);
  return v;
}

}  // namespace cuffwatch::model
