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

// The path at q as OpenSim builds it: the active points, then each PathWrap applied in turn (its range of
// points, the first segment that must wrap or else the candidate that lengthens the path least), repeated
// until the length changes by less than 0.5 mm (at most 8 passes; one when there is a single wrap).
// `data` must hold forward_kinematics(q); the result is written to `nodes`.
void compute_path(const Model& model, const Data& data, const GeometryPath& path, const Eigen::VectorXd& q,
                  std::vector<PathNode>& nodes);
// Straight distances between consecutive nodes, and the surface length between a wrap's two tangent points.
double path_nodes_length(const std::vector<PathNode>& nodes);

// Path length at q; `data` must hold forward_kinematics(q).
double path_length(const Model& model, Data& data, const GeometryPath& path, const Eigen::VectorXd& q);

// Path length and its exact derivative dl/dq (chain rule through the joints' transforms and the moving
// points' functions; no finite differences). The moment arm about coordinate i is -dl_dq[i] (OpenSim's sign).
// `dl_dq` must have one entry per coordinate.
// With wrapping, the tangent points are held fixed on their wrap body (OpenSim's moment-arm solver does the
// same): exact for a geodesic wrap, since sliding a tangent point along the surface does not change the length
// to first order.
double path_length_derivative(const Model& model, Data& data, const GeometryPath& path, const Eigen::VectorXd& q,
                              Eigen::Ref<Eigen::VectorXd> dl_dq);

// d(X_FM)/dq_c applied to a point y given in M: the velocity of y in F per unit rate of coordinate c.
Vec3 joint_point_derivative(const Joint& joint, const Eigen::VectorXd& q, int coordinate, const Vec3& y_in_m);

}  // namespace cuffwatch::model
