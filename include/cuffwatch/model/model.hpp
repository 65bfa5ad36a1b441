// The immutable musculoskeletal model (Pinocchio-style Model; per-thread state lives in model::Data):
// bodies, joints with their frames and coordinate-driven transforms, coordinates, muscle paths, markers.
// Loaded from OpenSim 3.x/4.x documents by osim_reader; all lengths in metres, angles in radians.
#pragma once

#include <array>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "cuffwatch/model/function.hpp"

namespace cuffwatch::model {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Transform = Eigen::Isometry3d;

struct Body {
  std::string name;
  double mass = 0.0;
  Vec3 mass_center = Vec3::Zero();
  Mat3 inertia = Mat3::Zero();   // about the mass centre, in the body frame
  int parent_joint = -1;         // the joint whose child this body is (-1 for ground)
};

enum class MotionType { rotational, translational, coupled };

struct Coordinate {
  std::string name;
  MotionType motion_type = MotionType::rotational;
  double default_value = 0.0;
  double range_min = 0.0, range_max = 0.0;
  bool clamped = false, locked = false;
  int joint = -1;
};

// One axis of a CustomJoint's SpatialTransform: the amount f(q) along `axis`, f of one coordinate
// (or a constant when no coordinate drives it).
struct TransformAxis {
  Vec3 axis = Vec3::UnitX();     // unit length
  int coordinate = -1;           // -1: f is evaluated at 0 (a constant offset)
  Function function = Function::constant(0.0);
};

enum class JointType { weld, pin, custom, scapulothoracic, free_of_kinematics /* reserved */ };

struct Joint {
  std::string name;
  std::string type_name;         // the OpenSim element name (CustomJoint, PinJoint, ...)
  JointType type = JointType::weld;
  int parent_body = 0;
  int child_body = 0;
  Transform parent_offset = Transform::Identity();   // joint frame F in the parent body
  Transform child_offset = Transform::Identity();    // joint frame M in the child body
  std::vector<int> coordinates;
  // CustomJoint: rotations 1..3 applied in order, each about its axis in the frame rotated so far;
  // then translations 1..3 along their axes in the parent-side frame F.
  std::array<TransformAxis, 3> rotations;
  std::array<TransformAxis, 3> translations;
  // ScapulothoracicJoint (coordinates: abduction, elevation, upward rotation, winging): the scapula frame M
  // slides on the thoracic ellipsoid (Simbody's ellipsoid mobilizer, whose origin is at r ⊙ n for the rotated
  // z axis n — not the nearest surface point) and wings about an axis in the xy-plane. In F:
  //   R_e = Ry(q0)·Rx(−q1)·Rz(q2), p_e = r ⊙ R_e·ẑ, R_w = Rot(u, q3), u = (−sin d, cos d, 0), o = (o_x, o_y, 0),
  //   X_FM = (R_e·R_w, p_e + R_e·(o − R_w·o)).
  // (OpenSim builds this from an ellipsoid mobilizer with radii (r_y, r_x, r_z) between frames turned +π/2 about
  // z, then a pin; the conjugations cancel into the form above.)
  Vec3 ellipsoid_radii = Vec3::Ones();
  Vec3 winging_origin = Vec3::Zero();
  Vec3 winging_axis = Vec3::UnitY();
};

enum class PathPointKind { fixed, conditional, moving };

struct PathPoint {
  std::string name;
  PathPointKind kind = PathPointKind::fixed;
  int body = 0;
  Vec3 location = Vec3::Zero();
  // conditional: active while range_min <= q[coordinate] <= range_max
  int coordinate = -1;
  double range_min = 0.0, range_max = 0.0;
  // moving: location components are functions of coordinates
  std::array<std::optional<Function>, 3> moving_location;
  std::array<int, 3> moving_coordinate{-1, -1, -1};
  std::array<double, 3> moving_range_min{}, moving_range_max{};   // the coordinate's range (clamped to)
};

enum class WrapShape { sphere, cylinder, ellipsoid, torus };

// A wrap surface fixed in a body (WrapSphere, WrapCylinder, WrapEllipsoid, WrapTorus).
struct WrapObject {
  std::string name;
  WrapShape shape = WrapShape::sphere;
  int body = 0;
  Transform pose = Transform::Identity();   // surface frame in the body (xyz_body_rotation, translation)
  double radius = 0.0;                      // sphere, cylinder; torus: inner radius
  double length = 0.0;                      // cylinder
  double outer_radius = 0.0;                // torus
  Vec3 dimensions = Vec3::Zero();           // ellipsoid semi-axes
  int quadrant_axis = -1;                   // -1: all; else 0, 1, 2 for x, y, z
  int quadrant_sign = 1;                    // +1 or -1
  bool active = true;
};

// One wrap of a path: the object, the method, and the range of path points it applies to (1-based, -1 = all).
struct PathWrap {
  int wrap_object = -1;
  std::string method = "hybrid";
  int range_begin = -1, range_end = -1;
};

struct GeometryPath {
  std::vector<PathPoint> points;
  std::vector<PathWrap> wraps;   // in the order OpenSim resolves them
};

struct Muscle {
  std::string name;
  std::string type_name;                    // e.g. Millard2012EquilibriumMuscle
  GeometryPath path;
  std::map<std::string, double> properties; // scalar properties as read (max_isometric_force, ...)
};

// A CoordinateActuator: a generalised force optimal_force·control on one coordinate (reserves, residuals).
struct CoordinateActuator {
  std::string name;
  int coordinate = -1;
  double optimal_force = 1.0;
  double min_control = -std::numeric_limits<double>::infinity();
  double max_control = std::numeric_limits<double>::infinity();
  bool applies_force = true;
};

struct Marker {
  std::string name;
  int body = 0;
  Vec3 location = Vec3::Zero();
};

struct Model {
  std::string name;
  std::string source_file;
  int version = 0;                 // OpenSimDocument Version
  std::vector<Body> bodies;        // bodies[0] is ground
  std::vector<Joint> joints;       // ordered so that a joint's parent body is placed before its child
  std::vector<Coordinate> coordinates;
  std::vector<Muscle> muscles;
  std::vector<CoordinateActuator> actuators;
  std::vector<Marker> markers;
  Vec3 gravity = Vec3(0, -9.80665, 0);   // in ground (OpenSim's default when the file gives none)
  std::vector<WrapObject> wrap_objects;
  struct Constraint {
    std::string name, type_name;   // PointConstraint, CoordinateCouplerConstraint, ...
    bool enforced = true;
  };
  std::vector<Constraint> constraints;
  std::vector<std::string> warnings;  // components read but ignored (display-only, etc.)

  int body_index(const std::string& name) const;        // -1 when absent
  int coordinate_index(const std::string& name) const;  // -1 when absent
  int muscle_index(const std::string& name) const;
  int wrap_object_index(const std::string& name) const;
  Eigen::VectorXd default_coordinates() const;
};

// One point of a path as computed at a pose: an active path point, or a tangent point a wrap inserted
// (fixed, for derivatives, in the wrap object's body — OpenSim's PathWrapPoint).
struct PathNode {
  int body = 0;
  Vec3 local = Vec3::Zero();       // in the body frame
  Vec3 ground = Vec3::Zero();
  int point = -1;                  // index into GeometryPath::points, or -1 for a tangent point
  int wrap = -1;                   // index into GeometryPath::wraps for tangent points
  int wrap_object = -1;            // index into Model::wrap_objects for tangent points
  double wrap_length = 0.0;        // on the second tangent point: the length on the surface from the first
  int slot = -1;                   // its row in Data::node_jacobians when derivatives are computed
  int wrap_discrete = 0;           // on the second tangent point: the wrap's discrete choices (BasicWrapResult::discrete)
};

// The columns of dl/dq a muscle path can have (geometry_path.cpp's path_columns): the coordinates of the joints
// between its bodies and their deepest common ancestor (the point Jacobians walk no further), and those its moving
// points follow; every other column is zero. A fact of the model alone, the same at every pose.
struct PathColumns {
  int stop_body = 0;   // the common ancestor
  int count = 0;       // -1: too many to list, every column
  std::array<int, 24> index{};

  void add(int c) {
    if (count < 0) return;
    for (int k = 0; k < count; ++k)
      if (index[static_cast<std::size_t>(k)] == c) return;
    if (count == static_cast<int>(index.size())) {
      count = -1;
      return;
    }
    index[static_cast<std::size_t>(count++)] = c;
  }
};

// path_columns of a path in `model` (its bodies' and wrap objects' places in the tree). Data holds those of the
// model's muscles; the derivative code calls this for any other path.
PathColumns path_columns(const Model& model, const GeometryPath& path);

using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;

// Workspaces of the rigid-body dynamics (dynamics.hpp), sized once so that its hot paths do not allocate.
// Spatial vectors are in ground coordinates, (angular; linear) with the linear part taken at the ground origin.
struct DynamicsWorkspace {
  explicit DynamicsWorkspace(const Model& m)
      : axis(6, static_cast<Eigen::Index>(m.coordinates.size())), velocity(m.bodies.size(), Vec6::Zero()),
        acceleration(m.bodies.size(), Vec6::Zero()), force(m.bodies.size(), Vec6::Zero()),
        inertia(m.bodies.size(), Mat6::Zero()), composite(m.bodies.size(), Mat6::Zero()),
        mass_matrix(static_cast<Eigen::Index>(m.coordinates.size()), static_cast<Eigen::Index>(m.coordinates.size())),
        reduced(mass_matrix.rows(), mass_matrix.cols()), tau(mass_matrix.rows()), qddot(mass_matrix.rows()),
        rhs(mass_matrix.rows()), holding(mass_matrix.rows()), free_index(m.coordinates.size(), 0) {}
  Eigen::Matrix<double, 6, Eigen::Dynamic> axis;   // per coordinate: its joint's motion axis (twist per unit rate)
  std::vector<Vec6> velocity, acceleration;        // per body: twist, and its time derivative (gravity as base acceleration)
  std::vector<Vec6> force;                         // per body: the wrench its inboard joint transmits (last inverse dynamics)
  std::vector<Mat6> inertia, composite;            // per body: spatial inertia; that of its subtree (mass matrix)
  Eigen::MatrixXd mass_matrix, reduced;            // M, and the free coordinates' block of it (forward dynamics)
  Eigen::VectorXd tau, qddot, rhs;                 // scratch of forward dynamics
  Eigen::VectorXd holding;                         // after forward dynamics: generalised forces the locks/prescriptions supply
  std::vector<int> free_index;
};

// Per-thread mutable state for the algorithms: one Data per thread, created once.
struct Data {
  explicit Data(const Model& m)
      : body_pose(m.bodies.size(), Transform::Identity()), joint_parent_frame(m.joints.size(), Transform::Identity()),
        joint_motion(m.joints.size(), Transform::Identity()), joint_frame_inverse(m.joints.size(), Transform::Identity()),
        point_jacobian_a(3, static_cast<Eigen::Index>(m.coordinates.size())),
        point_jacobian_b(3, static_cast<Eigen::Index>(m.coordinates.size())),
        wrap_frame(m.wrap_objects.size(), Transform::Identity()), wrap_frame_inverse(m.wrap_objects.size(), Transform::Identity()),
        wrap_frame_filled(m.wrap_objects.size(), 0), dynamics(m) {
    size_path_workspaces(m);
  }
  std::vector<Transform> body_pose;            // ground ← body
  std::vector<Transform> joint_parent_frame;   // ground ← F (each joint's parent-side frame)
  std::vector<Transform> joint_motion;         // F ← M (each joint's mobilizer transform)
  std::vector<Transform> joint_frame_inverse;  // M ← ground (for the moment-arm chain rule)
  std::vector<PathNode> path_nodes;            // workspace of compute_path
  Eigen::Matrix<double, 3, Eigen::Dynamic> point_jacobian_a, point_jacobian_b;   // workspace of path_length_derivative
  // Derivative mode of compute_path: d(ground position)/dq of every node (slot: path point i → i, the tangent
  // points of wrap w → points + 2w, +1), and d(surface length)/dq of each wrap. compute_path_with_jacobians
  // leaves them whole; path_length_derivative, which reads only the path's columns (PathColumns), writes only
  // those (a narrow path: column k of its PathColumns in column k, geometry_path.cpp's lanes), and the other
  // columns keep what earlier paths left.
  std::vector<Eigen::Matrix<double, 3, Eigen::Dynamic>> node_jacobians;
  std::vector<Eigen::RowVectorXd> arc_gradients;
  // Per coordinate c: the velocity per unit q̇_c of a ground point g fixed on its joint's child side is
  // [A | b]·(g, 1) — computed once per pose for the point Jacobians (kinematics.cpp), valid while
  // kinematics_stamp (bumped by forward_kinematics) and q are those it was computed for.
  std::vector<Eigen::Matrix<double, 3, 4>> coordinate_motion;
  Eigen::VectorXd coordinate_motion_q;
  unsigned long long kinematics_stamp = 0, coordinate_motion_stamp = ~0ULL;
  // Per joint: whether its coordinates' entries are filled for that pose yet. A path's derivatives fill only the
  // joints of its own columns (the rotator cuff's: the glenohumeral joint alone of the shoulder model's six).
  std::vector<unsigned char> coordinate_motion_filled;
  // Per wrap object: its frame in ground and the inverse at that pose too, found by the first path derivative that
  // wraps over it (wrap_frame_filled, cleared with coordinate_motion_filled): the rotator cuff's eight paths share
  // four wrap objects, and a path with two wraps solves each of them in two passes.
  std::vector<Transform> wrap_frame, wrap_frame_inverse;
  std::vector<unsigned char> wrap_frame_filled;
  // path_columns of each muscle of the model this Data was made from, found once here rather than at every
  // derivative call (like Pinocchio's Data, which keeps the model's Jacobian sparsity: derived from the Model,
  // sized with the workspaces). `columns_muscles` is that model's muscle array: the derivative code uses these only
  // for a path at &muscles[i].path of a model whose muscles are still there, and finds any other path's itself.
  std::vector<PathColumns> muscle_path_columns;
  const Muscle* columns_muscles = nullptr;
  DynamicsWorkspace dynamics;                  // workspace of dynamics.hpp

 private:
  void size_path_workspaces(const Model& m);
};

}  // namespace cuffwatch::model
