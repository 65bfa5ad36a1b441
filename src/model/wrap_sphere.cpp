// WrapSphere with OpenSim's semantics: wrap only when the straight segment crosses the sphere (whatever the
// quadrant), tangent points in the plane through the centre and both points, the shorter pair unless the
// quadrant forces the other side, and the arc on the great circle between the tangent points.
#include <cmath>
#include <numbers>

#include "cuffwatch/model/wrapping.hpp"

namespace cuffwatch::model {

namespace {

double sign_of(double x) { return x >= 0 ? 1.0 : -1.0; }   // zero counts as the positive side
Vec3 unit(const Vec3& v) {
  const double n = v.norm();
  return n < std::numeric_limits<double>::epsilon() ? Vec3::Zero() : Vec3(v / n);
}

}  // namespace

WrapResult wrap_sphere(const WrapObject& o, const Vec3& p1, const Vec3& p2) {
  WrapResult out;
  const double r = o.radius;
  if (p1.norm() < r || p2.norm() < r) {
    out.code = WrapCode::inside_radius;
    return out;
  }
  // The line X(t) = p2 + t (p1 − p2) must cross the sphere twice inside the segment.
  const Vec3 d = p1 - p2;
  const double a = d.dot(d), b = 2 * p2.dot(d), c = p2.dot(p2) - r * r;
  const double disc = b * b - 4 * a * c;
  if (disc < 0) return out;
  const double l1 = (-b + std::sqrt(disc)) / (2 * a), l2 = (-b - std::sqrt(disc)) / (2 * a);
  if (!(l1 > 0 && l1 < 1) || !(l2 > 0 && l2 < 1) || l1 < l2) return out;

  const Vec3 u = unit(d);
  const Vec3 h = u.cross(unit(p2));
  if (h.norm() < 1e-5) return out;   // through the centre: no defined wrapping plane (OpenSim yields no wrap)
  const Vec3 n = h.normalized();

  // Tangent candidates from each point, in the plane with normal n.
  auto tangents = [&](const Vec3& p, Vec3& ta, Vec3& tb) {
    const Vec3 y = -p / p.norm(), z = n.cross(y);
    const double alpha = std::asin(r / p.norm()), len = p.norm() * std::cos(alpha);
    ta = p + len * (std::cos(alpha) * y - std::sin(alpha) * z);
    tb = p + len * (std::cos(alpha) * y + std::sin(alpha) * z);
  };
  Vec3 r1a, r1b, r2a, r2b;
  tangents(p1, r1a, r1b);
  tangents(p2, r2a, r2b);
  const Vec3 u1a = unit(r1a), u1b = unit(r1b), u2a = unit(r2a), u2b = unit(r2b);
  const double j1 = u1a.dot(u2a), j2 = u1a.dot(u2b), j3 = u1b.dot(u2a), j4 = u1b.dot(u2b);
  Vec3 r1, r2;
  if (j1 > j2 && j1 > j3 && j1 > j4) r1 = r1a, r2 = r2a;
  else if (j2 > j3 && j2 > j4) r1 = r1a, r2 = r2b;
  else if (j3 > j4) r1 = r1b, r2 = r2a;
  else r1 = r1b, r2 = r2b;

  WrapCode code = WrapCode::wrapped;
  bool far_side = false;
  if (o.quadrant_axis >= 0) {
    const int ax = o.quadrant_axis;
    const double s = o.quadrant_sign;
    const bool in1 = sign_of(p1[ax]) == s, in2 = sign_of(p2[ax]) == s;
    if (in1 || in2) {
      // OpenSim compares tt, a distance in metres, with 1 here; kept as is.
      const double tt = p1.dot(u);
      const Vec3 m = p1 - tt * u;
      if (m.squaredNorm() < r * r && tt > 0 && tt < 1) code = WrapCode::mandatory;
      else if (sign_of(p1[ax]) != sign_of(p2[ax]) && sign_of(m[ax]) != s) code = WrapCode::wrapped;
      else return out;
    }
    if (!in1 || !in2) {
      const Vec3 w = s * Vec3::Unit(ax);
      const Vec3 mid = unit(-p1 - p2);
      Vec3 alt1, alt2;
      if (u1a.dot(mid) > u1b.dot(mid)) r1 = r1a, alt1 = r1b;
      else r1 = r1b, alt1 = r1a;
      if (u2a.dot(mid) > u2b.dot(mid)) r2 = r2a, alt2 = r2b;
      else r2 = r2b, alt2 = r2a;
      if (unit((r1 - p1) + (r2 - p2)).dot(w) < 0) r1 = alt1, r2 = alt2;
      if ((r1 + r2).dot((r1 - p1) + (r2 - p2)) < 0) far_side = true;
    }
  }
  double theta = std::acos(unit(r1).dot(unit(r2)));
  // The long way round: OpenSim stores it as a negative length, and so does this (it enters the total).
  if (far_side) theta = -(2 * std::numbers::pi - theta);
  out.code = code;
  out.r1 = r1;
  out.r2 = r2;
  out.length = r * theta;
  out.valid = std::isfinite(out.length);
  return out;
}

}  // namespace cuffwatch::model
