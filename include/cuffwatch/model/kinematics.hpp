// Forward kinematics and muscle path geometry: where every body is for given coordinates, each muscle's path
// through its active points and over its wrap surfaces, its length and the exact derivative of that length.
#pragma once

#include <span>
#include <vector>

#include <Eigen/Core>

#include "cuffwatch/model/model.hpp"

namespace cuffwatch::model {

// Body poses for coordinates q (radians/metres, one entry per model coordinate).
void forward_kinematics(const Model& model, Data& data, const Eigen::VectorXd& q);

// A partial forward kinematics, for callers that move a few coordinates and read a few bodies (live strain moves
// the glenohumeral ones and reads the scapula and humerus): the joints to recompute when only `coordinates`
// change and only the poses of `bodies` are read — the joints on the way from ground to those bodies at or below
// a joint any of the coordinates drives — in model order.
std::vector<int> joints_to_update(const Model& model, std::span<const int> coordinates, std::span<const int> bodies);
// forward_kinematics of `joints` alone (from joints_to_update). `data` must hold forward_kinematics of coordinates
// that differ from q only in those joints_to_update was given; afterwards the bodies it was given, and every body
// above them, are at q (bit for bit as forward_kinematics(q) puts them), the others are left as they were.
void update_kinematics(const Model& model, Data& data, const Eigen::VectorXd& q, std::span<const int> joints);

// The joint's mobilizer transform F ← M for coordinates q.
Transform joint_transform(const Model& model, const Joint& joint, const Eigen::VectorXd& q);

// Whether a path point takes part at q (conditional points outside their range do not).
bool path_point_active(const PathPoint& p, const Eigen::VectorXd& q);
// The point's location in its body frame at q (moving points follow their functions).
Vec3 path_point_location(const PathPoint& p, const Eigen::VectorXd& q);

// The path at q as OpenSim builds it: the active points, then each PathWrap applied in turn (its range of
// points, the first segment that must wrap or else the candidate that lengthens the path least), repeated
// until the length changes by less than 0.5 mm (at most 8 passes; one when there is a single wrap).
// `data` must hold forward_kinematics(q); the result is written to `nodes`. Returns the passes made: where that
// number changes between neighbouring poses the length steps (by up to the 0.5 mm tolerance, more where the
// wraps interact strongly), exactly as OpenSim's does.
int compute_path(const Model& model, const Data& data, const GeometryPath& path, const Eigen::VectorXd& q,
                  std::vector<PathNode>& nodes);
// Straight distances between consecutive nodes, and the surface length between a wrap's two tangent points.
double path_nodes_length(const std::vector<PathNode>& nodes);

// Path length at q; `data` must hold forward_kinematics(q).
double path_length(const Model& model, Data& data, const GeometryPath& path, const Eigen::VectorXd& q);

// compute_path into data.path_nodes, and with it d(ground position)/dq of every node (data.node_jacobians) and
// d(surface length)/dq of every wrap (data.arc_gradients): the chain rule through the joints, the moving points'
// functions, and each wrap algorithm as computed (dual numbers through its steps, wrapping.hpp). The joints above
// the deepest body all of the path's bodies lie on or below move the whole path rigidly: their coordinates' columns
// hold only the moving points' own motion (that rigid motion changes no length, so it is left out).
int compute_path_with_jacobians(const Model& model, Data& data, const GeometryPath& path, const Eigen::VectorXd& q);

// Path length and its exact derivative dl/dq: the derivative of the length this library computes, wraps and
// all (no finite differences). The moment arm about coordinate i is -dl_dq[i] (OpenSim's sign). `dl_dq` must have
// one entry per coordinate; about a coordinate that moves the whole path rigidly it is exactly 0. For geodesic
// wraps (sphere; cylinder on a multi-wrap path) this equals OpenSim's moment-arm solver, which holds the tangent
// points fixed on the wrap body; for ellipsoids and single-wrap cylinders, whose OpenSim paths are not geodesics,
// it also counts how the wrapping plane turns.
double path_length_derivative(const Model& model, Data& data, const GeometryPath& path, const Eigen::VectorXd& q,
                              Eigen::Ref<Eigen::VectorXd> dl_dq);

// d(position)/dq of a point fixed in `body` that is at `ground_point` now (3 × coordinates, written to `out`).
// Fast (a 3×4 map per coordinate) once update_coordinate_motion(q) has run since the last forward_kinematics;
// otherwise it walks the joints' derivatives itself. Same numbers either way (to rounding).
// `stop_body` (an ancestor of `body`; else the walk goes to ground): only the joints between the two are walked, the
// other columns left zero — those give one rigid motion of everything below stop_body, which changes no path length.
// `read` (optional, listing every coordinate the walk meets, as a path's PathColumns do): the caller reads only
// those columns, so only they are zeroed first and the others keep what they held (a whole 3 × nq zeroing per
// point was ~2 % of the rotator cuff's moment-arm time); the numbers in them are the same.
void body_point_jacobian(const Model& model, const Data& data, int body, const Vec3& ground_point, const Eigen::VectorXd& q,
                         Eigen::Matrix<double, 3, Eigen::Dynamic>& out, int stop_body = 0, const PathColumns* read = nullptr);
// body_point_jacobian of `count` points fixed in one body (ground positions `ground_points`, into *out[k]): one
// walk of the body's joints for all of them.
void body_point_jacobians(const Model& model, const Data& data, int body, const Vec3* ground_points, int count,
                          const Eigen::VectorXd& q, Eigen::Matrix<double, 3, Eigen::Dynamic>* const* out, int stop_body = 0,
                          const PathColumns* read = nullptr);
// body_point_jacobians by the coordinate maps alone, for a caller that has found coordinate_motion_ready(body,
// stop_body) at q since: the same numbers, without that check at every call (a path's derivatives make it once per
// path, for all its points' and tangent points' Jacobians).
void body_point_jacobians_by_maps(const Model& model, const Data& data, int body, const Vec3* ground_points, int count,
                                  Eigen::Matrix<double, 3, Eigen::Dynamic>* const* out, int stop_body = 0,
                                  const PathColumns* read = nullptr);
// Gathers every joint's point derivative at q into data.coordinate_motion (a no-op when already current);
// `data` must hold forward_kinematics(q). False when the maps cannot be used (the Data is not this model's, or a
// coordinate is shared between joints): the point Jacobians then take their general path.
bool update_coordinate_motion(const Model& model, Data& data, const Eigen::VectorXd& q);
// The same for the joints of a path's columns alone (every joint when it could not list them): what
// compute_path_with_jacobians calls, so that a rotator cuff path does not pay for the shoulder girdle's and the
// forearm's joints. A point Jacobian walking a joint not filled yet takes its general path (the same to rounding).
// True: coordinate_motion_ready at q for every body whose walk to columns.stop_body meets only those joints.
bool update_coordinate_motion(const Model& model, Data& data, const Eigen::VectorXd& q, const PathColumns& columns);
// Whether body_point_jacobian(body, …, stop_body) at q takes the fast way: the maps hold q's for every joint it walks.
bool coordinate_motion_ready(const Model& model, const Data& data, const Eigen::VectorXd& q, int body, int stop_body);
// Adds a MovingPathPoint's own motion (its location functions; flat where its coordinate is clamped) to `out`.
void add_moving_point_jacobian(const Data& data, const PathPoint& p, const Eigen::VectorXd& q, Eigen::Matrix<double, 3, Eigen::Dynamic>& out);

// d(X_FM)/dq_c applied to a point y given in M: the velocity of y in F per unit rate of coordinate c.
Vec3 joint_point_derivative(const Joint& joint, const Eigen::VectorXd& q, int coordinate, const Vec3& y_in_m);

}  // namespace cuffwatch::model
