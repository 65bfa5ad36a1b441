// WrapCylinder with OpenSim's semantics: the axis is the wrap frame's z axis; tangent points in the plane
// perpendicular to it, slid along the axis to the plane through both path points and an apex on the surface,
// then a helix between them. With several wraps on the path OpenSim slides both tangent points along the axis
// until the straight parts meet the helix tangentially (within 0.1°, at most 100 steps); the converged path is
// the geodesic, which has a closed form (unrolled, it is one straight line), computed here instead: equal to
// OpenSim's within its tolerance, smooth, and stationary, so its moment arms are exact. A quadrant-restricted
// cylinder wraps the long way round when both points lie on the other side.
#include <cmath>
#include <numbers>
#include <optional>

#include "cuffwatch/model/wrapping.hpp"

namespace cuffwatch::model {

namespace {

constexpr double kLineEpsilon = 1e-5;
constexpr double kRoundoff = 2e-13;

template <typename S>
double sign_of(const S& x) { return scalar_value(x) >= 0 ? 1.0 : -1.0; }
template <typename S>
WrapVec3<S> unit(const WrapVec3<S>& v) {
  const S n = v.norm();
  return scalar_value(n) < std::numeric_limits<double>::epsilon() ? WrapVec3<S>(WrapVec3<S>::Zero()) : WrapVec3<S>(v / n);
}
template <typename S>
S angle_between(const WrapVec3<S>& a, const WrapVec3<S>& b) {
  using std::acos;
  return acos(unit<S>(a).dot(unit<S>(b)));
}

// Closest points of two infinite lines p1→p2 and p3→p4; s, t as fractions along each. False when parallel.
template <typename S>
bool intersect_lines(const WrapVec3<S>& p1, const WrapVec3<S>& p2, const WrapVec3<S>& p3, const WrapVec3<S>& p4, WrapVec3<S>& q1,
                     S& s, WrapVec3<S>& q2, S& t) {
  using V = WrapVec3<S>;
  const V d1 = p2 - p1, d2 = p4 - p3;
  const S m1 = d1.norm(), m2 = d2.norm();
  const V u1 = unit<S>(d1), u2 = unit<S>(d2);
  const V c = u1.cross(u2);
  const S denom = c.squaredNorm();
  if (denom <= kRoundoff) {
    s = t = S(std::numeric_limits<double>::quiet_NaN());
    return false;
  }
  Eigen::Matrix<S, 3, 3> m;
  m << (p3 - p1).transpose(), u1.transpose(), c.transpose();
  t = m.determinant() / denom;
  q2 = p3 + t * u2;
  m << (p3 - p1).transpose(), u2.transpose(), c.transpose();
  s = m.determinant() / denom;
  q1 = p1 + s * u1;
  s /= m1;
  t /= m2;
  return true;
}

template <typename S>
std::optional<WrapVec3<S>> intersect_segment_plane(const WrapVec3<S>& a, const WrapVec3<S>& b, const WrapVec3<S>& n, const S& d) {
  using std::abs;
  const WrapVec3<S> v = b - a;
  const S delta = v.dot(n);
  if (abs(delta) < kLineEpsilon) return std::nullopt;
  const S tau = (-d - n.dot(a)) / delta;
  if (tau < -kLineEpsilon || tau > 1 + kLineEpsilon) return std::nullopt;
  return WrapVec3<S>(a + tau * v);
}

}  // namespace

template <typename S>
BasicWrapResult<S> wrap_cylinder(const WrapObject& o, const WrapVec3<S>& p1, const WrapVec3<S>& p2, bool single_wrap) {
  using std::acos, std::sqrt;
  using V = WrapVec3<S>;
  BasicWrapResult<S> out;
  const double R = o.radius, half = o.length / 2;
  auto rho2 = [](const V& p) -> S { return p.x() * p.x() + p.y() * p.y(); };
  if (rho2(p1) < R * R || rho2(p2) < R * R) {
    out.code = WrapCode::inside_radius;
    return out;
  }
  // Quantities that only decide (which candidates, whether the path hits) are computed on the values: for dual
  // numbers their derivatives would be thrown away.
  auto values = [](const V& x) { return Vec3(scalar_value(x[0]), scalar_value(x[1]), scalar_value(x[2])); };
  const Vec3 p1v = values(p1), p2v = values(p2);
  // NaN when the path is parallel to the axis (no closest approach): then nothing below counts as a hit.
  Vec3 near12 = Vec3::Constant(std::numeric_limits<double>::quiet_NaN()), near00 = near12;
  double t12 = 0.0, t00 = 0.0;
  const bool crosses = intersect_lines<double>(p1v, p2v, Vec3(0.0, 0.0, -half), Vec3(0.0, 0.0, half), near12, t12, near00, t00);
  const bool hit = crosses && (near12 - near00).squaredNorm() < R * R && t12 > 0 && t12 < 1;
  WrapCode code = WrapCode::wrapped;
  const int k = o.quadrant_axis;
  const double s = o.quadrant_sign;
  const bool constrained = k >= 0;
  if (!constrained) {
    if (!hit) return out;
    code = WrapCode::mandatory;
  }

  // Tangent candidates at each point's height: a turns counter-clockwise about +z from the point's azimuth.
  const V p11(S(0.0), S(0.0), p1.z()), p22(S(0.0), S(0.0), p2.z());
  auto candidates = [&](const V& p, const V& axis_point, V& ta, V& tb) {
    const S rho = sqrt(rho2(p));
    const V e(p.x() / rho, p.y() / rho, S(0.0));
    const V pp = axis_point + (R * R / rho) * e;
    const S h = sqrt(R * R - R * R * R * R / (rho * rho));
    const V u(-e.y(), e.x(), S(0.0));
    ta = pp + h * u;
    tb = pp - h * u;
  };
  V r1a, r1b, r2a, r2b;
  candidates(p1, p11, r1a, r1b);
  candidates(p2, p22, r2a, r2b);
  V r1, r2;
  bool far_side = false, long_wrap = false;
  if (!constrained) {
    const Vec3 p11v = values(p11), p22v = values(p22);
    const Vec3 a1a = unit<double>(Vec3(values(r1a) - p11v)), a1b = unit<double>(Vec3(values(r1b) - p11v)),
               a2a = unit<double>(Vec3(values(r2a) - p22v)), a2b = unit<double>(Vec3(values(r2b) - p22v));
    const double d1 = a1a.dot(a2a), d2 = a1a.dot(a2b), d3 = a1b.dot(a2a), d4 = a1b.dot(a2b);
    if (d1 > d2 && d1 > d3 && d1 > d4) r1 = r1a, r2 = r2a;
    else if (d2 > d3 && d2 > d4) r1 = r1a, r2 = r2b;
    else if (d3 > d4) r1 = r1b, r2 = r2a;
    else r1 = r1b, r2 = r2b;
  } else {
    auto in_q = [&](const auto& x) { return sign_of(x[k]) == s; };
    if (in_q(p1) || in_q(p2)) {
      if (hit) code = WrapCode::mandatory;
      else if (sign_of(p1[k]) != sign_of(p2[k]) && !in_q(near12)) code = WrapCode::wrapped;
      else return out;
    }
    const Vec3 p11v = values(p11), p22v = values(p22);
    const double alpha = angle_between<double>(Vec3(values(r1a) - p11v), Vec3(values(r2b) - p22v)),
                 beta = angle_between<double>(Vec3(values(r1b) - p11v), Vec3(values(r2a) - p22v));
    const bool alpha_bigger = alpha > beta;
    auto ccw = [&](bool far) { r1 = r1a, r2 = r2b, far_side = far; };
    auto cw = [&](bool far) { r1 = r1b, r2 = r2a, far_side = far; };
    if (in_q(r1a) && in_q(r1b)) {
      if (in_q(r2a)) cw(!alpha_bigger);
      else ccw(alpha_bigger);
    } else if (in_q(r1a)) {
      ccw(alpha_bigger);
    } else if (in_q(r1b)) {
      cw(!alpha_bigger);
    } else if (in_q(r2a)) {
      cw(!alpha_bigger);
    } else if (in_q(r2b)) {
      ccw(alpha_bigger);
    } else if (alpha_bigger) {
      ccw(true);
    } else {
      cw(true);
    }
    const Vec3 r1v = values(r1), r2v = values(r2);
    long_wrap = ((r1v - p11v) + (r2v - p22v)).dot((r1v - p1v) + (r2v - p2v)) < 0;
  }

  // Slide the tangent points along the axis onto the plane through p1, p2 and an apex on the surface.
  {
    const S rho1 = sqrt(rho2(p1)), rho2v = sqrt(rho2(p2));
    const V mpt = p1 + rho1 / (rho1 + rho2v) * (p2 - p1);
    const V axispt(S(0.0), S(0.0), mpt.z());
    const V n0 = unit<S>(V(unit<S>(V(p1 - axispt)).cross(unit<S>(V(p2 - axispt)))));
    const V v1 = unit<S>(V(V::UnitZ().cross(n0)));
    const V apex1 = axispt + R * v1, apex2 = axispt - R * v1;
    const S dd1 = (mpt - apex1).squaredNorm(), dd2 = (mpt - apex2).squaredNorm();
    const V apex = far_side ? (dd1 < dd2 ? apex2 : apex1) : (dd1 < dd2 ? apex1 : apex2);
    const V n = unit<S>(V(unit<S>(V(p1 - apex)).cross(unit<S>(V(p2 - apex)))));
    const S d = -p1.dot(n);
    const V ten = 10 * V::UnitZ();
    const auto r1p = intersect_segment_plane<S>(V(r1 - ten), V(r1 + ten), n, d);
    const auto r2p = intersect_segment_plane<S>(V(r2 - ten), V(r2 + ten), n, d);
    // OpenSim projects onto the line through p11 with direction p22 (a position used as a direction): when that
    // direction is zero the projection is p11 itself and the point never slides. Reproduced.
    // (These tests only decide: on the values.)
    auto closest_on_line = [](const Vec3& pt, const Vec3& a, const Vec3& dir) -> Vec3 {
      const Vec3 u = unit<double>(dir);
      return a + (pt - a).dot(u) * u;
    };
    const Vec3 p11v = values(p11), p22v = values(p22);
    if (r1p) {
      const Vec3 qq = closest_on_line(values(*r1p), p11v, p22v);
      if ((qq - p22v).squaredNorm() < (p11v - p22v).squaredNorm()) r1 = *r1p;
    }
    if (r2p) {
      const Vec3 qq = closest_on_line(values(*r2p), p11v, p22v);   // OpenSim uses the same line for both points
      if ((qq - p11v).squaredNorm() < (p22v - p11v).squaredNorm()) r2 = *r2p;
    }
  }
  // The cylinder's finite length matters only here.
  if ((r1.z() < -half || r1.z() > half) && (r2.z() < -half || r2.z() > half)) return out;

  // The helix from r1 to r2 over the angle between them (the long way when long_wrap): length √((Rθ)² + Δz²).
  const V u(r1.x() / R, r1.y() / R, S(0.0)), v(r2.x() / R, r2.y() / R, S(0.0));
  S theta = acos(u.dot(v) / (u.norm() * v.norm()));
  if (long_wrap) theta = 2 * std::numbers::pi - theta;
  if (!single_wrap) {
    // The geodesic OpenSim's iteration converges to: unrolled, p1 → r1 → helix → r2 → p2 is one straight line, so
    // the tangent heights divide the rise from p1 to p2 in proportion to the distances across.
    const S across1 = sqrt((p1.x() - r1.x()) * (p1.x() - r1.x()) + (p1.y() - r1.y()) * (p1.y() - r1.y()));
    const S across2 = sqrt((p2.x() - r2.x()) * (p2.x() - r2.x()) + (p2.y() - r2.y()) * (p2.y() - r2.y()));
    const S across = across1 + R * theta + across2, rise = p2.z() - p1.z();
    r1.z() = p1.z() + rise * across1 / across;
    r2.z() = p1.z() + rise * (across1 + R * theta) / across;
  }
  const S axial = r2.z() - r1.z();
  const S length = sqrt(R * theta * R * theta + axial * axial);
  out.code = code;
  out.r1 = r1;
  out.r2 = r2;
  out.length = length;
  out.valid = std::isfinite(scalar_value(length));
  return out;
}

template BasicWrapResult<double> wrap_cylinder(const WrapObject&, const WrapVec3<double>&, const WrapVec3<double>&, bool);
template BasicWrapResult<WrapDual> wrap_cylinder(const WrapObject&, const WrapVec3<WrapDual>&, const WrapVec3<WrapDual>&, bool);

}  // namespace cuffwatch::model
