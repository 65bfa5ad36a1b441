// Forward kinematics and muscle path geometry (no wrapping yet): where every body is for given
// coordinates, and the length of each muscle's path through its active points.
#pragma once

#include <Eigen/Core>

#include "cuffwatch/model/model.hpp"

namespace cuffwatch::model {

// Body poses for coordinates q (radians/metres, one entry per model coordinate).
void forward_kinematics(const Model& model, Data& data, const Eigen::VectorXd& q);

// The joint's mobilizer transform F ← M for coordinates q.
Transform joint_transform(const Model& model, const Joint& joint, const Eigen::VectorXd& q);

// Whether a path point takes part at q (conditional points outside their range do not).
bool path_point_active(const PathPoint& p, const Eigen::VectorXd& q);
// The point's location in its body frame at q (moving points follow their functions).
Vec3 path_point_location(const PathPoint& p, const Eigen::VectorXd& q);

// Path length at q; `data` must hold forward_kinematics(q).
double path_length(const Model& model, const Data& data, const GeometryPath& path, const Eigen::VectorXd& q);

}  // namespace cuffwatch::model
