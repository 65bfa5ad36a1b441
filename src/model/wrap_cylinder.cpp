// WrapCylinder with OpenSim's semantics: the axis is the wrap frame's z axis; tangent points in the plane
// perpendicular to it, slid along the axis to the plane through both path points and an apex on the surface,
// then a helix between them (iteratively adjusted when the path has several wraps). A quadrant-restricted
// cylinder wraps the long way round when both points lie on the other side.
#include <cmath>
#include <numbers>
#include <optional>

#include "cuffwatch/model/wrapping.hpp"

namespace cuffwatch::model {

namespace {

constexpr double kTangencyThreshold = 0.1 * std::numbers::pi / 180.0;   // 0.1 degree
constexpr double kLineEpsilon = 1e-5;
constexpr double kRoundoff = 2e-13;
constexpr int kMaxIterations = 100;

double sign_of(double x) { return x >= 0 ? 1.0 : -1.0; }
Vec3 unit(const Vec3& v) {
  const double n = v.norm();
  return n < std::numeric_limits<double>::epsilon() ? Vec3::Zero() : Vec3(v / n);
}
double angle_between(const Vec3& a, const Vec3& b) { return std::acos(unit(a).dot(unit(b))); }

// Closest points of two infinite lines p1→p2 and p3→p4; s, t as fractions along each. False when parallel.
bool intersect_lines(const Vec3& p1, const Vec3& p2, const Vec3& p3, const Vec3& p4, Vec3& q1, double& s, Vec3& q2, double& t) {
  const Vec3 d1 = p2 - p1, d2 = p4 - p3;
  const double m1 = d1.norm(), m2 = d2.norm();
  const Vec3 u1 = unit(d1), u2 = unit(d2);
  const Vec3 c = u1.cross(u2);
  const double denom = c.squaredNorm();
  if (denom <= kRoundoff) {
    s = t = std::numeric_limits<double>::quiet_NaN();
    return false;
  }
  Eigen::Matrix3d m;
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

std::optional<Vec3> intersect_segment_plane(const Vec3& a, const Vec3& b, const Vec3& n, double d) {
  const Vec3 v = b - a;
  const double delta = v.dot(n);
  if (std::abs(delta) < kLineEpsilon) return std::nullopt;
  const double tau = (-d - n.dot(a)) / delta;
  if (tau < -kLineEpsilon || tau > 1 + kLineEpsilon) return std::nullopt;
  return a + tau * v;
}

struct Spiral {
  Vec3 c1, a, axis, u;
  double theta = 0, sense = 1, radius = 0;
  Vec3 at(double tau) const {
    return c1 + radius * (Eigen::AngleAxisd(sense * tau * theta, axis) * u) + tau * a;
  }
};

// Moves r along the axis when the path's direction there and the helix's differ by more than 0.1°.
bool adjust(const Vec3& pt, Vec3& r, const Vec3& w) {
  const double alpha = std::acos(unit(r - pt).dot(Vec3::UnitZ())), omega = std::acos(unit(w - r).dot(Vec3::UnitZ()));
  if (std::abs(alpha - omega) <= kTangencyThreshold) return false;
  const Vec3 pa(r.x(), r.y(), pt.z()), wa(r.x(), r.y(), w.z());
  Vec3 q1, q2;
  double s, t;
  if (!intersect_lines(pt, w, pa, wa, q1, s, q2, t)) return false;
  r += 1.5 * (q2 - r);
  return true;
}

}  // namespace

WrapResult wrap_cylinder(const WrapObject& o, const Vec3& p1, const Vec3& p2, bool single_wrap) {
  WrapResult out;
  const double R = o.radius, half = o.length / 2;
  auto rho2 = [](const Vec3& p) { return p.x() * p.x() + p.y() * p.y(); };
  if (rho2(p1) < R * R || rho2(p2) < R * R) {
    out.code = WrapCode::inside_radius;
    return out;
  }
  // NaN when the path is parallel to the axis (no closest approach): then nothing below counts as a hit.
  Vec3 near12 = Vec3::Constant(std::numeric_limits<double>::quiet_NaN()), near00 = near12;
  double t12 = 0, t00 = 0;
  const bool crosses = intersect_lines(p1, p2, Vec3(0, 0, -half), Vec3(0, 0, half), near12, t12, near00, t00);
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
  const Vec3 p11(0, 0, p1.z()), p22(0, 0, p2.z());
  auto candidates = [&](const Vec3& p, const Vec3& axis_point, Vec3& ta, Vec3& tb) {
    const double rho = std::sqrt(rho2(p));
    const Vec3 e(p.x() / rho, p.y() / rho, 0);
    const Vec3 pp = axis_point + (R * R / rho) * e;
    const double h = std::sqrt(R * R - R * R * R * R / (rho * rho));
    const Vec3 u(-e.y(), e.x(), 0);
    ta = pp + h * u;
    tb = pp - h * u;
  };
  Vec3 r1a, r1b, r2a, r2b;
  candidates(p1, p11, r1a, r1b);
  candidates(p2, p22, r2a, r2b);
  Vec3 r1, r2;
  bool far_side = false, long_wrap = false;
  if (!constrained) {
    const Vec3 a1a = unit(r1a - p11), a1b = unit(r1b - p11), a2a = unit(r2a - p22), a2b = unit(r2b - p22);
    const double d1 = a1a.dot(a2a), d2 = a1a.dot(a2b), d3 = a1b.dot(a2a), d4 = a1b.dot(a2b);
    if (d1 > d2 && d1 > d3 && d1 > d4) r1 = r1a, r2 = r2a;
    else if (d2 > d3 && d2 > d4) r1 = r1a, r2 = r2b;
    else if (d3 > d4) r1 = r1b, r2 = r2a;
    else r1 = r1b, r2 = r2b;
  } else {
    auto in_q = [&](const Vec3& x) { return sign_of(x[k]) == s; };
    if (in_q(p1) || in_q(p2)) {
      if (hit) code = WrapCode::mandatory;
      else if (sign_of(p1[k]) != sign_of(p2[k]) && !in_q(near12)) code = WrapCode::wrapped;
      else return out;
    }
    const double alpha = angle_between(r1a - p11, r2b - p22), beta = angle_between(r1b - p11, r2a - p22);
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
    long_wrap = ((r1 - p11) + (r2 - p22)).dot((r1 - p1) + (r2 - p2)) < 0;
  }

  // Slide the tangent points along the axis onto the plane through p1, p2 and an apex on the surface.
  {
    const double rho1 = std::sqrt(rho2(p1)), rho2v = std::sqrt(rho2(p2));
    const Vec3 mpt = p1 + rho1 / (rho1 + rho2v) * (p2 - p1);
    const Vec3 axispt(0, 0, mpt.z());
    const Vec3 n0 = unit(unit(p1 - axispt).cross(unit(p2 - axispt)));
    const Vec3 v1 = unit(Vec3::UnitZ().cross(n0));
    const Vec3 apex1 = axispt + R * v1, apex2 = axispt - R * v1;
    const double dd1 = (mpt - apex1).squaredNorm(), dd2 = (mpt - apex2).squaredNorm();
    const Vec3 apex = far_side ? (dd1 < dd2 ? apex2 : apex1) : (dd1 < dd2 ? apex1 : apex2);
    const Vec3 n = unit(unit(p1 - apex).cross(unit(p2 - apex)));
    const double d = -p1.dot(n);
    const auto r1p = intersect_segment_plane(r1 - 10 * Vec3::UnitZ(), r1 + 10 * Vec3::UnitZ(), n, d);
    const auto r2p = intersect_segment_plane(r2 - 10 * Vec3::UnitZ(), r2 + 10 * Vec3::UnitZ(), n, d);
    // OpenSim projects onto the line through p11 with direction p22 (a position used as a direction): when that
    // direction is zero the projection is p11 itself and the point never slides. Reproduced.
    auto closest_on_line = [](const Vec3& pt, const Vec3& a, const Vec3& dir) -> Vec3 {
      const Vec3 u = unit(dir);
      return a + (pt - a).dot(u) * u;
    };
    if (r1p) {
      const Vec3 qq = closest_on_line(*r1p, p11, p22);
      if ((qq - p22).squaredNorm() < (p11 - p22).squaredNorm()) r1 = *r1p;
    }
    if (r2p) {
      const Vec3 qq = closest_on_line(*r2p, p11, p22);   // OpenSim uses the same line for both points
      if ((qq - p11).squaredNorm() < (p22 - p11).squaredNorm()) r2 = *r2p;
    }
  }
  // The cylinder's finite length matters only here.
  if ((r1.z() < -half || r1.z() > half) && (r2.z() < -half || r2.z() > half)) return out;

  // The helix from r1 to r2 (and, with several wraps, OpenSim's iterative adjustment of both ends).
  double length = 0;
  for (int iterations = 0;; ) {
    Spiral sp;
    sp.radius = R;
    sp.sense = long_wrap ? -1 : 1;
    sp.c1 = Vec3(0, 0, r1.z());
    const Vec3 c2(0, 0, r2.z());
    sp.a = c2 - sp.c1;
    sp.u = (r1 - sp.c1) / R;
    const Vec3 v = (r2 - c2) / R;
    sp.theta = std::acos(sp.u.dot(v) / (sp.u.norm() * v.norm()));
    if (long_wrap) sp.theta = 2 * std::numbers::pi - sp.theta;
    length = std::sqrt(R * sp.theta * R * sp.theta + sp.a.squaredNorm());
    sp.axis = unit(sp.u.cross(v));
    if (single_wrap) break;
    const int n = std::max(1, static_cast<int>(length / 0.002));
    if (n < 2 || iterations >= kMaxIterations) break;
    const Vec3 w1 = sp.at(1.0 / n), w2 = sp.at(1.0 - 1.0 / n);
    const bool moved1 = adjust(p1, r1, w1);
    const bool moved2 = adjust(p2, r2, w2);
    if (!(moved1 || moved2)) break;
    ++iterations;
  }
  out.code = code;
  out.r1 = r1;
  out.r2 = r2;
  out.length = length;
  out.valid = std::isfinite(length);
  return out;
}

}  // namespace cuffwatch::model
