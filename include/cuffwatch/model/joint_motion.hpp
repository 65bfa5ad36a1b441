// How each joint moves its child for the dynamics: the motion subspace (the velocity of the child-side frame M in
// the parent-side frame F per unit rate of each coordinate) and the velocity-product acceleration at given rates.
#pragma once

#include <Eigen/Core>

#include "cuffwatch/model/model.hpp"

namespace cuffwatch::model {

// A joint's velocity kinematics at (q, q̇), everything expressed in F. The generalised speeds are the
// coordinates' time derivatives q̇ (OpenSim's speeds for every joint type read here except the scapulothoracic
// ellipsoid, whose speeds are angular-velocity components: see docs/model.md, "Dynamics").
struct JointMotion {
  Transform x_fm = Transform::Identity();   // F ← M, as joint_transform gives it
  // Column k belongs to joint.coordinates[k]: the angular velocity of M in F, and the velocity of M's origin in
  // F, per unit rate of that coordinate.
  Eigen::Matrix<double, 3, Eigen::Dynamic, 0, 3, 6> angular, linear;
  // With q̈ = 0: dω/dt of M in F, and d²p/dt² of M's origin in F (the terms in q̇ᵢq̇ⱼ that Ṡ·q̇ contributes;
  // they need the coupling functions' second derivatives).
  Vec3 angular_bias = Vec3::Zero(), linear_bias = Vec3::Zero();
};

// Fills `out` for coordinates q and rates qdot (one entry per model coordinate). An empty qdot means rates of
// zero (positions and the motion subspace only). ModelError for a joint with more than six coordinates.
void joint_motion(const Joint& joint, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot, JointMotion& out);

}  // namespace cuffwatch::model
