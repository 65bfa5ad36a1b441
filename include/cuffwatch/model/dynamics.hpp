// Rigid-body dynamics of the model's open chain: mass matrix, Coriolis/centrifugal and gravity terms, inverse and
// forward dynamics (locked and prescribed coordinates), joint reactions, and external forces at points of bodies.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include <Eigen/Core>

#include "cuffwatch/model/model.hpp"

namespace cuffwatch::model {

// Conventions (docs/model.md, "Dynamics"): generalised forces per coordinate in the model's coordinate order,
// N·m for rotational and N for translational coordinates, conjugate to the rates q̇; the equations of motion are
//   M(q)·q̈ + C(q, q̇) + G(q) = τ + Σ Jᵀ(q)·F_ext,
// so inverse dynamics returns τ = M q̈ + C + G − Σ Jᵀ F_ext — OpenSim's InverseDynamicsSolver with gravity as the
// only model force (G(q) = ∂V/∂q is what holds the model still against gravity). Constraints are ignored, as
// OpenSim's inverse dynamics ignores them. Every function runs the kinematics at q itself (Data is updated as
// forward_kinematics(q) leaves it).

// A force and torque applied to a body (e.g. the robot's brace at the elbow): `force_in_ground` acts at the point
// `point_in_body` (body frame); `torque_in_ground` is a free couple.
struct ExternalForce {
  int body;
  Vec3 point_in_body;
  Vec3 force_in_ground;
  Vec3 torque_in_ground = Vec3::Zero();
};

// M(q), n×n, symmetric positive definite (composite rigid bodies).
Eigen::MatrixXd mass_matrix(const Model& model, Data& data, const Eigen::VectorXd& q);
void mass_matrix(const Model& model, Data& data, const Eigen::VectorXd& q, Eigen::Ref<Eigen::MatrixXd> m_out);

// C(q, q̇): the Coriolis, centrifugal and gyroscopic generalised forces (τ at q̈ = 0 without gravity).
Eigen::VectorXd coriolis_forces(const Model& model, Data& data, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot);
void coriolis_forces(const Model& model, Data& data, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot,
                     Eigen::Ref<Eigen::VectorXd> c_out);

// G(q) = ∂V/∂q, V the potential energy of the bodies in Model::gravity: the generalised forces that hold the
// model at rest (the force gravity itself exerts is −G).
Eigen::VectorXd generalized_gravity(const Model& model, Data& data, const Eigen::VectorXd& q);
void generalized_gravity(const Model& model, Data& data, const Eigen::VectorXd& q, Eigen::Ref<Eigen::VectorXd> g_out);

// τ = M q̈ + C + G − Σ Jᵀ F_ext (recursive Newton–Euler). Leaves each joint's transmitted wrench in `data` for
// joint_reaction(model, data, joint, frame).
Eigen::VectorXd inverse_dynamics(const Model& model, Data& data, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot,
                                 const Eigen::VectorXd& qddot, std::span<const ExternalForce> external = {});
void inverse_dynamics(const Model& model, Data& data, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot,
                      const Eigen::VectorXd& qddot, std::span<const ExternalForce> external, Eigen::Ref<Eigen::VectorXd> tau_out);

// Σ Jᵀ F_ext: the generalised forces the external forces produce (what inverse dynamics subtracts).
Eigen::VectorXd external_generalized_forces(const Model& model, Data& data, const Eigen::VectorXd& q,
                                            std::span<const ExternalForce> external);

// What a coordinate does in forward dynamics.
enum class CoordinateRole : std::uint8_t {
  free,         // q̈ follows from the equations of motion
  locked,       // held: q̈ = 0
  prescribed,   // q̈ given
};
// The roles the model file declares: its locked coordinates locked, every other one free.
std::vector<CoordinateRole> model_roles(const Model& model);

// q̈ under applied generalised forces τ (and external forces): the free coordinates' accelerations solve
// M_ff q̈_f = τ_f − (C + G − Σ JᵀF)_f − M_fh q̈_h, h the held (locked/prescribed) coordinates, whose q̈ is 0 or
// prescribed_qddot[i]. τ at held coordinates does not change q̈; afterwards data.dynamics.holding holds the
// generalised forces the locks and prescriptions supply on top of τ (zero at free coordinates).
// `prescribed_qddot` may be empty when no coordinate is prescribed. ModelError when the free coordinates' block
// of M is not positive definite (a free coordinate that moves no mass).
void forward_dynamics(const Model& model, Data& data, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot,
                      const Eigen::VectorXd& tau, std::span<const CoordinateRole> roles, const Eigen::VectorXd& prescribed_qddot,
                      std::span<const ExternalForce> external, Eigen::Ref<Eigen::VectorXd> qddot_out);
// With the model's roles (model_roles) and nothing prescribed.
Eigen::VectorXd forward_dynamics(const Model& model, Data& data, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot,
                                 const Eigen::VectorXd& tau, std::span<const ExternalForce> external = {});

// The frame a joint reaction is expressed in (OpenSim JointReaction's express_in_frame, for the joint's own
// bodies or ground).
enum class ReactionFrame : std::uint8_t { ground, parent, child };

// The load a joint transmits, as OpenSim's JointReaction reports it with apply_on_bodies = child: what the parent
// exerts on the child through the joint, moment taken about the origin of the joint's child-side frame M, both
// expressed in `frame`; `point` is M's origin in that frame (OpenSim's _px, _py, _pz). As in Simbody, the load
// includes the generalised forces τ acting along the joint's own coordinates (it is everything the joint
// transmits); muscle forces are loads on the bodies, so pass them as external forces to see them balanced.
struct JointReaction {
  Vec3 force = Vec3::Zero();
  Vec3 moment = Vec3::Zero();
  Vec3 point = Vec3::Zero();
};
// From the last inverse_dynamics run on `data` (its q, q̇, q̈ and external forces).
JointReaction joint_reaction(const Model& model, const Data& data, int joint, ReactionFrame frame = ReactionFrame::parent);
// Runs inverse dynamics at (q, q̇, q̈) first.
JointReaction joint_reaction(const Model& model, Data& data, int joint, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot,
                             const Eigen::VectorXd& qddot, std::span<const ExternalForce> external = {},
                             ReactionFrame frame = ReactionFrame::parent);

// Kinetic energy ½ q̇ᵀ M q̇ from the bodies' velocities, and the potential energy −Σ m_b g·c_b of the bodies' mass
// centres c_b in Model::gravity (zero at the ground origin).
double kinetic_energy(const Model& model, Data& data, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot);
double potential_energy(const Model& model, Data& data, const Eigen::VectorXd& q);

}  // namespace cuffwatch::model
