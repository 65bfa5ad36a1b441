#include "cuffwatch/model/joint_motion.hpp"

#include <string>

#include "cuffwatch/model/osim_reader.hpp"

namespace cuffwatch::model {

namespace {

// The position of global coordinate c among the joint's own coordinates (-1 when it is not one of them).
int local_index(const Joint& j, int c) {
  for (std::size_t k = 0; k < j.coordinates.size(); ++k)
    if (j.coordinates[k] == c) return static_cast<int>(k);
  return -1;
}

// A chain of body-fixed rotations R = R1·R2·…, R_i = Rot(a_i, f_i(q_{c_i})), walked once: each axis in F is
// u_i = R1…R_{i-1}·a_i, so ω = Σ u_i ḟ_i and, with q̈ = 0, dω/dt = Σ (ω_{<i} × u_i) ḟ_i + u_i f_i''·q̇², where
// ω_{<i} is the angular velocity of the frame rotated so far (u_i turns with it).
struct RotationChain {
  Mat3 r = Mat3::Identity();
  Vec3 omega = Vec3::Zero(), alpha = Vec3::Zero();

  void step(const Vec3& axis, double f, double df, double ddf, double rate, int k, JointMotion& out) {
    const Vec3 u = r * axis;
    if (k >= 0) out.angular.col(k) += df * u;
    const double fdot = df * rate;
    alpha += fdot * omega.cross(u) + (ddf * rate * rate) * u;
    omega += fdot * u;
    if (f != 0.0) r = r * Eigen::AngleAxisd(f, axis).toRotationMatrix();   // (a zero angle turns nothing: as joint_transform)
  }
};

// The ellipsoid part's axes of the ScapulothoracicJoint: R_e = Rot(ŷ, q0)·Rot(−x̂, q1)·Rot(ẑ, q2) (model.hpp).
const Vec3 kScapulothoracicAxes[3] = {Vec3::UnitY(), -Vec3::UnitX(), Vec3::UnitZ()};

}  // namespace

void joint_motion(const Joint& j, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot, JointMotion& out) {
  const auto nc = static_cast<Eigen::Index>(j.coordinates.size());
  if (nc > 6) throw ModelError("joint '" + j.name + "': " + std::to_string(nc) + " coordinates; a joint moves in at most six");
  out.angular.setZero(3, nc);
  out.linear.setZero(3, nc);
  out.angular_bias.setZero();
  out.linear_bias.setZero();
  out.x_fm = Transform::Identity();
  const bool moving = qdot.size() > 0;
  auto rate = [&](int c) { return moving && c >= 0 ? qdot[c] : 0.0; };

  switch (j.type) {
    case JointType::weld:
    case JointType::free_of_kinematics:
      return;
    case JointType::pin:
      out.x_fm.linear() = Eigen::AngleAxisd(q[j.coordinates[0]], Vec3::UnitZ()).toRotationMatrix();
      out.angular.col(0) = Vec3::UnitZ();
      return;
    case JointType::custom: {
      RotationChain chain;
      for (const auto& a : j.rotations) {
        const double x = a.coordinate >= 0 ? q[a.coordinate] : 0.0;
        const bool driven = a.coordinate >= 0;
        chain.step(a.axis, a.function.value(x), driven ? a.function.derivative(x) : 0.0,
                   driven ? a.function.second_derivative(x) : 0.0, rate(a.coordinate), driven ? local_index(j, a.coordinate) : -1, out);
      }
      // Translations along fixed axes of F: p = Σ f_k a_k, so ṗ = Σ f_k' q̇ a_k and (q̈ = 0) p̈ = Σ f_k'' q̇² a_k.
      Vec3 p = Vec3::Zero();
      for (const auto& a : j.translations) {
        const double x = a.coordinate >= 0 ? q[a.coordinate] : 0.0;
        p += a.function.value(x) * a.axis;
        if (a.coordinate < 0) continue;
        out.linear.col(local_index(j, a.coordinate)) += a.function.derivative(x) * a.axis;
        const double v = rate(a.coordinate);
        out.linear_bias += (a.function.second_derivative(x) * v * v) * a.axis;
      }
      out.x_fm.linear() = chain.r;
      out.x_fm.translation() = p;
      out.angular_bias = chain.alpha;
      return;
    }
    case JointType::scapulothoracic: {
      // X_FM = (R_e·R_w, r ⊙ (R_e ẑ) + R_e·o − R·o) with R = R_e·R_w (model.hpp). The rotation is a chain of four
      // unit-rate rotations; the translation's rates follow from d(R_e·y)/dt = ω_e × R_e·y for y fixed.
      const auto& c = j.coordinates;
      RotationChain chain;
      for (int i = 0; i < 3; ++i) chain.step(kScapulothoracicAxes[i], q[c[i]], 1.0, 0.0, rate(c[i]), i, out);
      const Mat3 re = chain.r;
      const Vec3 omega_e = chain.omega, alpha_e = chain.alpha;
      chain.step(j.winging_axis, q[c[3]], 1.0, 0.0, rate(c[3]), 3, out);
      const Mat3& r = chain.r;
      const Vec3& omega = chain.omega;
      const Vec3& alpha = chain.alpha;
      const Vec3& radii = j.ellipsoid_radii;
      const Vec3 e = re.col(2), ro_e = re * j.winging_origin, ro = r * j.winging_origin;
      for (int k = 0; k < 4; ++k) {
        const Vec3 we = k < 3 ? Vec3(out.angular.col(k)) : Vec3::Zero();   // winging does not turn R_e
        out.linear.col(k) = radii.cwiseProduct(we.cross(e)) + we.cross(ro_e) - Vec3(out.angular.col(k)).cross(ro);
      }
      out.linear_bias = radii.cwiseProduct(alpha_e.cross(e) + omega_e.cross(omega_e.cross(e))) + alpha_e.cross(ro_e) +
                        omega_e.cross(omega_e.cross(ro_e)) - alpha.cross(ro) - omega.cross(omega.cross(ro));
      out.angular_bias = alpha;
      out.x_fm.linear() = r;
      out.x_fm.translation() = radii.cwiseProduct(e) + ro_e - ro;
      return;
    }
  }
}

}  // namespace cuffwatch::model
