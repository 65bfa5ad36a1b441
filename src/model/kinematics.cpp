#include "cuffwatch/model/kinematics.hpp"

#include <algorithm>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/model/joint_motion.hpp"

namespace cuffwatch::model {

namespace {

double axis_amount(const TransformAxis& a, const Eigen::VectorXd& q) {
  return a.function.value(a.coordinate >= 0 ? q[a.coordinate] : 0.0);
}

// The ellipsoid part's axes: R_e = Rot(ŷ, q0)·Rot(−x̂, q1)·Rot(ẑ, q2).
const std::array<Vec3, 3> kScapulothoracicAxes = {Vec3::UnitY(), -Vec3::UnitX(), Vec3::UnitZ()};

Mat3 scapulothoracic_rotation(double q0, double q1, double q2) {
  return (Eigen::AngleAxisd(q0, kScapulothoracicAxes[0]) * Eigen::AngleAxisd(q1, kScapulothoracicAxes[1]) *
          Eigen::AngleAxisd(q2, kScapulothoracicAxes[2]))
      .toRotationMatrix();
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
    case JointType::scapulothoracic: {
      const auto& c = j.coordinates;
      const Mat3 re = scapulothoracic_rotation(q[c[0]], q[c[1]], q[c[2]]);
      const Mat3 rw = Eigen::AngleAxisd(q[c[3]], j.winging_axis).toRotationMatrix();
      x.linear() = re * rw;
      x.translation() = j.ellipsoid_radii.cwiseProduct(re.col(2)) + re * (j.winging_origin - rw * j.winging_origin);
      break;
    }
    case JointType::custom: {
      Mat3 r = Mat3::Identity();
      for (const auto& a : j.rotations) {
        // A zero angle (mostly a constant axis: the shoulder models' elbow and forearm have two each) turns nothing.
        const double angle = axis_amount(a, q);
        if (angle != 0.0) r = r * Eigen::AngleAxisd(angle, a.axis).toRotationMatrix();
      }
      Vec3 p = Vec3::Zero();
      for (const auto& a : j.translations) p += axis_amount(a, q) * a.axis;
      x.linear() = r;
      x.translation() = p;
      break;
    }
  }
  return x;
}

namespace {

void place_joint(const Model& model, Data& data, const Eigen::VectorXd& q, std::size_t i) {
  const auto& j = model.joints[i];
  data.joint_parent_frame[i] = data.body_pose[j.parent_body] * j.parent_offset;
  data.joint_motion[i] = joint_transform(model, j, q);
  const Transform ground_m = data.joint_parent_frame[i] * data.joint_motion[i];
  data.joint_frame_inverse[i] = ground_m.inverse();
  data.body_pose[j.child_body] = ground_m * j.child_offset.inverse();
}

bool drives(const Joint& j, std::span<const int> coordinates) {
  auto in = [&](int c) { return c >= 0 && std::find(coordinates.begin(), coordinates.end(), c) != coordinates.end(); };
  if (std::any_of(j.coordinates.begin(), j.coordinates.end(), in)) return true;
  // A transform axis may be a function of a coordinate another joint owns.
  for (const auto* axes : {&j.rotations, &j.translations})
    for (const auto& a : *axes)
      if (in(a.coordinate)) return true;
  return false;
}

}  // namespace

std::vector<int> joints_to_update(const Model& model, std::span<const int> coordinates, std::span<const int> bodies) {
  const std::size_t n = model.joints.size();
  std::vector<char> moved(n, 0), read(n, 0);
  for (std::size_t i = 0; i < n; ++i) {   // parents come first, so a joint's parent joint is already decided
    const auto& j = model.joints[i];
    const int above = model.bodies[static_cast<std::size_t>(j.parent_body)].parent_joint;
    moved[i] = drives(j, coordinates) || (above >= 0 && moved[static_cast<std::size_t>(above)]);
  }
  for (int b : bodies)
    for (int ji = model.bodies.at(static_cast<std::size_t>(b)).parent_joint; ji >= 0;
         ji = model.bodies[static_cast<std::size_t>(model.joints[static_cast<std::size_t>(ji)].parent_body)].parent_joint)
      read[static_cast<std::size_t>(ji)] = 1;
  std::vector<int> out;
  for (std::size_t i = 0; i < n; ++i)
    if (moved[i] && read[i]) out.push_back(static_cast<int>(i));
  return out;
}

void forward_kinematics(const Model& model, Data& data, const Eigen::VectorXd& q) {
  ++data.kinematics_stamp;   // the point-Jacobian maps of the previous pose are stale
  data.body_pose[0] = Transform::Identity();
  for (std::size_t i = 0; i < model.joints.size(); ++i) place_joint(model, data, q, i);
}

void update_kinematics(const Model& model, Data& data, const Eigen::VectorXd& q, std::span<const int> joints) {
  ++data.kinematics_stamp;
  for (int i : joints) place_joint(model, data, q, static_cast<std::size_t>(i));
}

namespace {
Mat3 skew(const Vec3& a) {
  Mat3 s;
  s << 0, -a.z(), a.y(), a.z(), 0, -a.x(), -a.y(), a.x(), 0;
  return s;
}
}  // namespace

Vec3 joint_point_derivative(const Joint& j, const Eigen::VectorXd& q, int c, const Vec3& y) {
  switch (j.type) {
    case JointType::weld:
    case JointType::free_of_kinematics:
      return Vec3::Zero();
    case JointType::pin:
      if (j.coordinates[0] != c) return Vec3::Zero();
      return Eigen::AngleAxisd(q[c], Vec3::UnitZ()).toRotationMatrix() * Vec3::UnitZ().cross(y);
    case JointType::scapulothoracic: {
      const auto& cs = j.coordinates;
      const Mat3 rw = Eigen::AngleAxisd(q[cs[3]], j.winging_axis).toRotationMatrix();
      const Vec3 z = rw * (y - j.winging_origin) + j.winging_origin;   // F-position = R_e·z + r ⊙ R_e·ẑ
      if (c == cs[3]) return scapulothoracic_rotation(q[cs[0]], q[cs[1]], q[cs[2]]) * j.winging_axis.cross(rw * (y - j.winging_origin));
      for (int i = 0; i < 3; ++i) {
        if (c != cs[i]) continue;
        std::array<Mat3, 3> r;
        for (int k = 0; k < 3; ++k) r[k] = Eigen::AngleAxisd(q[cs[k]], kScapulothoracicAxes[k]).toRotationMatrix();
        Mat3 before = Mat3::Identity(), after = Mat3::Identity();
        for (int k = 0; k < i; ++k) before = before * r[k];
        for (int k = i; k < 3; ++k) after = after * r[k];
        const Mat3 d = before * skew(kScapulothoracicAxes[i]) * after;
        return d * z + j.ellipsoid_radii.cwiseProduct(d.col(2));
      }
      return Vec3::Zero();
    }
    case JointType::custom: {
      // R = R1·R2·R3 with R_i = Rot(a_i, f_i): dR/dq = Σ_i R1..R_{i-1} · f_i' [a_i]x · R_i..R3; dp/dq = Σ f_k' a_k.
      std::array<Mat3, 3> r;
      for (int i = 0; i < 3; ++i) r[i] = Eigen::AngleAxisd(axis_amount(j.rotations[i], q), j.rotations[i].axis).toRotationMatrix();
      Vec3 v = Vec3::Zero();
      for (int i = 0; i < 3; ++i) {
        const auto& a = j.rotations[i];
        if (a.coordinate != c) continue;
        Mat3 before = Mat3::Identity(), after = Mat3::Identity();
        for (int k = 0; k < i; ++k) before = before * r[k];
        for (int k = i; k < 3; ++k) after = after * r[k];
        v += a.function.derivative(q[c]) * (before * skew(a.axis) * after * y);
      }
      for (const auto& a : j.translations)
        if (a.coordinate == c) v += a.function.derivative(q[c]) * a.axis;
      return v;
    }
  }
  return Vec3::Zero();
}

namespace {

bool coordinate_motion_current(const Data& data, const Eigen::VectorXd& q) {
  return data.coordinate_motion_stamp == data.kinematics_stamp && data.coordinate_motion_q.size() == q.size() &&
         data.coordinate_motion_q == q;
}

// Makes the maps those of q, none of the joints filled yet (when they are not already q's). False when the maps
// cannot be used: the Data is not this model's, or a coordinate is shared between joints, or a joint has more
// coordinates than a joint moves in (body_point_jacobian then takes its general path).
bool start_coordinate_motion(const Model& model, Data& data, const Eigen::VectorXd& q) {
  if (coordinate_motion_current(data, q)) return true;
  data.coordinate_motion_stamp = ~0ULL;
  if (data.coordinate_motion.size() != model.coordinates.size() || data.coordinate_motion_q.size() != q.size() ||
      data.coordinate_motion_filled.size() != model.joints.size())
    return false;
  for (std::size_t ji = 0; ji < model.joints.size(); ++ji) {
    const Joint& j = model.joints[ji];
    if (j.coordinates.size() > 6) return false;
    for (int c : j.coordinates)
      if (model.coordinates[static_cast<std::size_t>(c)].joint != static_cast<int>(ji)) return false;
  }
  for (std::size_t ji = 0; ji < model.joints.size(); ++ji)   // (a joint without coordinates has nothing to fill)
    data.coordinate_motion_filled[ji] = model.joints[ji].coordinates.empty() ? 1 : 0;
  std::fill(data.wrap_frame_filled.begin(), data.wrap_frame_filled.end(), 0);   // (Data::wrap_frame: this pose's too)
  data.coordinate_motion_q = q;
  data.coordinate_motion_stamp = data.kinematics_stamp;
  return true;
}

// One joint's maps, for the q start_coordinate_motion took.
void fill_joint_coordinate_motion(const Model& model, Data& data, const Eigen::VectorXd& q, std::size_t ji) {
  const Joint& j = model.joints[ji];
  data.coordinate_motion_filled[ji] = 1;
  if (j.coordinates.empty()) return;
  // The joint's motion subspace (joint_motion.hpp, the dynamics' own): per unit rate of coordinate k the child
  // side turns at ω_k and M's origin moves at v_k, both in F. A point g fixed on the child side then moves in
  // ground at ω × (g − g_M) + R_F·v_k with ω = R_F·ω_k and g_M M's origin in ground: [ω]× | R_F·v_k − ω × g_M.
  // (Two matrix-vector products per coordinate, where differentiating the rotation chain took several 3×3 ones.)
  JointMotion motion;
  joint_motion(j, q, Eigen::VectorXd(), motion);
  const Transform& ground_f = data.joint_parent_frame[ji];
  const Mat3 rf = ground_f.linear();
  const Vec3 origin = ground_f * data.joint_motion[ji].translation();
  for (std::size_t k = 0; k < j.coordinates.size(); ++k) {
    auto& m = data.coordinate_motion[static_cast<std::size_t>(j.coordinates[k])];
    const Vec3 w = rf * motion.angular.col(static_cast<Eigen::Index>(k));
    m.leftCols<3>() = skew(w);
    m.col(3) = rf * motion.linear.col(static_cast<Eigen::Index>(k)) - w.cross(origin);
  }
}

}  // namespace

bool coordinate_motion_ready(const Model& model, const Data& data, const Eigen::VectorXd& q, int body, int stop_body) {
  if (!coordinate_motion_current(data, q)) return false;
  for (int b = body; b != stop_body && b != 0;) {
    const auto ji = static_cast<std::size_t>(model.bodies[static_cast<std::size_t>(b)].parent_joint);
    if (!data.coordinate_motion_filled[ji]) return false;
    b = model.joints[ji].parent_body;
  }
  return true;
}

bool update_coordinate_motion(const Model& model, Data& data, const Eigen::VectorXd& q) {
  if (!start_coordinate_motion(model, data, q)) return false;
  for (std::size_t ji = 0; ji < model.joints.size(); ++ji)
    if (!data.coordinate_motion_filled[ji]) fill_joint_coordinate_motion(model, data, q, ji);
  return true;
}

bool update_coordinate_motion(const Model& model, Data& data, const Eigen::VectorXd& q, const PathColumns& columns) {
  if (columns.count < 0) return update_coordinate_motion(model, data, q);
  if (!start_coordinate_motion(model, data, q)) return false;
  for (int k = 0; k < columns.count; ++k) {
    const int ji = model.coordinates[static_cast<std::size_t>(columns.index[static_cast<std::size_t>(k)])].joint;
    if (ji >= 0 && !data.coordinate_motion_filled[static_cast<std::size_t>(ji)])
      fill_joint_coordinate_motion(model, data, q, static_cast<std::size_t>(ji));
  }
  return true;
}

namespace {
// Zeroes what a point Jacobian's caller reads: the listed columns, or all of it.
void zero_read(Eigen::Matrix<double, 3, Eigen::Dynamic>& out, const PathColumns* read) {
  if (!read || read->count < 0) {
    out.setZero();
    return;
  }
  for (int k = 0; k < read->count; ++k) out.col(static_cast<Eigen::Index>(read->index[static_cast<std::size_t>(k)])).setZero();
}
}  // namespace

void body_point_jacobian(const Model& model, const Data& data, int body, const Vec3& ground_point, const Eigen::VectorXd& q,
                         Eigen::Matrix<double, 3, Eigen::Dynamic>& out, int stop_body, const PathColumns* read) {
  zero_read(out, read);
  if (body == stop_body) return;   // nothing to walk (e.g. a path's points on the body all its others lie below)
  if (coordinate_motion_ready(model, data, q, body, stop_body)) {
    for (int b = body; b != stop_body && b != 0;) {
      const Joint& j = model.joints[static_cast<std::size_t>(model.bodies[static_cast<std::size_t>(b)].parent_joint)];
      for (int c : j.coordinates) {
        const auto& m = data.coordinate_motion[static_cast<std::size_t>(c)];
        out.col(c).noalias() += m.leftCols<3>() * ground_point + m.col(3);
      }
      b = j.parent_body;
    }
    return;
  }
  for (int b = body; b != stop_body && b != 0;) {
    const int ji = model.bodies[static_cast<std::size_t>(b)].parent_joint;
    const Joint& j = model.joints[static_cast<std::size_t>(ji)];
    const Transform& ground_f = data.joint_parent_frame[static_cast<std::size_t>(ji)];
    const Vec3 y = data.joint_frame_inverse[static_cast<std::size_t>(ji)] * ground_point;   // the point in this joint's M frame
    for (int c : j.coordinates) out.col(c) += ground_f.linear() * joint_point_derivative(j, q, c, y);
    b = j.parent_body;
  }
}

void body_point_jacobians(const Model& model, const Data& data, int body, const Vec3* ground_points, int count,
                          const Eigen::VectorXd& q, Eigen::Matrix<double, 3, Eigen::Dynamic>* const* out, int stop_body,
                          const PathColumns* read) {
  if (body == stop_body || !coordinate_motion_ready(model, data, q, body, stop_body)) {
    for (int k = 0; k < count; ++k) body_point_jacobian(model, data, body, ground_points[k], q, *out[k], stop_body, read);
    return;
  }
  body_point_jacobians_by_maps(model, data, body, ground_points, count, out, stop_body, read);
}

void body_point_jacobians_by_maps(const Model& model, const Data& data, int body, const Vec3* ground_points, int count,
                                  Eigen::Matrix<double, 3, Eigen::Dynamic>* const* out, int stop_body, const PathColumns* read) {
  for (int k = 0; k < count; ++k) zero_read(*out[k], read);
  for (int b = body; b != stop_body && b != 0;) {
    const Joint& j = model.joints[static_cast<std::size_t>(model.bodies[static_cast<std::size_t>(b)].parent_joint)];
    for (int c : j.coordinates) {
      const auto& m = data.coordinate_motion[static_cast<std::size_t>(c)];
      for (int k = 0; k < count; ++k) {   // (written out: Eigen's column expression here was a call per point)
        const Vec3& x = ground_points[k];
        double* o = out[k]->col(c).data();
        for (int r = 0; r < 3; ++r) o[r] += m(r, 0) * x[0] + m(r, 1) * x[1] + m(r, 2) * x[2] + m(r, 3);
      }
    }
    b = j.parent_body;
  }
}

void add_moving_point_jacobian(const Data& data, const PathPoint& p, const Eigen::VectorXd& q, Eigen::Matrix<double, 3, Eigen::Dynamic>& out) {
  if (p.kind != PathPointKind::moving) return;
  for (int k = 0; k < 3; ++k) {
    const int c = p.moving_coordinate[static_cast<std::size_t>(k)];
    if (!p.moving_location[static_cast<std::size_t>(k)] || c < 0 || q[c] < p.moving_range_min[static_cast<std::size_t>(k)] ||
        q[c] > p.moving_range_max[static_cast<std::size_t>(k)])
      continue;   // clamped: flat
    out.col(c) += data.body_pose[static_cast<std::size_t>(p.body)].linear().col(k) * p.moving_location[static_cast<std::size_t>(k)]->derivative(q[c]);
  }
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

double path_length(const Model& model, Data& data, const GeometryPath& path, const Eigen::VectorXd& q) {
  compute_path(model, data, path, q, data.path_nodes);
  return path_nodes_length(data.path_nodes);
}

}  // namespace cuffwatch::model
