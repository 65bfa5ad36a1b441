#include "cuffwatch/model/kinematics.hpp"

#include <algorithm>

#include "cuffwatch/common/error.hpp"

namespace cuffwatch::model {

namespace {

double axis_amount(const TransformAxis& a, const Eigen::VectorXd& q) {
  return a.function.value(a.coordinate >= 0 ? q[a.coordinate] : 0.0);
}

}  // namespace

Transform joint_transform(const Model&, const Joint& j, const Eigen::VectorXd& q) {
  Transform x = Transform::Identity();
  switch (j.type) {
    case JointType::weld:
    case JointType::free_of_kinematics:
      break;
    case JointType::pin:
      x.linear() = Eigen::AngleAxisd(q[j.coordinates.at(0)], Vec3::UnitZ()).toRotationMatrix();
      break;
    case JointType::custom: {
      Mat3 r = Mat3::Identity();
      for (const auto& a : j.rotations) r = r * Eigen::AngleAxisd(axis_amount(a, q), a.axis).toRotationMatrix();
      Vec3 p = Vec3::Zero();
      for (const auto& a : j.translations) p += axis_amount(a, q) * a.axis;
      x.linear() = r;
      x.translation() = p;
      break;
    }
  }
  return x;
}

void forward_kinematics(const Model& model, Data& data, const Eigen::VectorXd& q) {
  data.body_pose[0] = Transform::Identity();
  for (const auto& j : model.joints)
    data.body_pose[j.child_body] =
        data.body_pose[j.parent_body] * j.parent_offset * joint_transform(model, j, q) * j.child_offset.inverse();
}

bool path_point_active(const PathPoint& p, const Eigen::VectorXd& q) {
  if (p.kind != PathPointKind::conditional) return true;
  // OpenSim includes the range ends with a 1e-5 tolerance.
  constexpr double kTolerance = 1e-5;
  const double v = q[p.coordinate];
  return v >= p.range_min - kTolerance && v <= p.range_max + kTolerance;
}

Vec3 path_point_location(const PathPoint& p, const Eigen::VectorXd& q) {
  if (p.kind != PathPointKind::moving) return p.location;
  Vec3 r = p.location;
  // OpenSim evaluates a moving point with its coordinate clamped to the coordinate's range.
  for (int k = 0; k < 3; ++k)
    if (p.moving_location[k]) {
      const int c = p.moving_coordinate[k];
      r[k] = p.moving_location[k]->value(c >= 0 ? std::clamp(q[c], p.moving_range_min[k], p.moving_range_max[k]) : 0.0);
    }
  return r;
}

double path_length(const Model& model, const Data& data, const GeometryPath& path, const Eigen::VectorXd& q) {
  for (const auto& w : path.wraps)
    if (model.wrap_objects[w.wrap_object].active)
      throw common::Error(common::ErrorKind::invalid_input, "unsupported",
                          "path wrapping (" + model.wrap_objects[w.wrap_object].name + ") is not implemented yet");
  double length = 0.0;
  bool have_previous = false;
  Vec3 previous;
  for (const auto& p : path.points) {
    if (!path_point_active(p, q)) continue;
    const Vec3 g = data.body_pose[p.body] * path_point_location(p, q);
    if (have_previous) length += (g - previous).norm();
    previous = g;
    have_previous = true;
  }
  return length;
}

}  // namespace cuffwatch::model
