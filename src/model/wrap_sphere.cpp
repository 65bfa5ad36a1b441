// WrapSphere with OpenSim's semantics: wrap only when the straight segment crosses the sphere (whatever the
// quadrant), tangent points in the plane through the centre and both points, the shorter pair unless the
// quadrant forces the other side, and the arc on the great circle between the tangent points.
#include <cmath>
#include <numbers>

#include "cuffwatch/model/wrapping.hpp"

namespace cuffwatch::model {

namespace {

template <typename S>
double sign_of(const S& x) { return scalar_value(x) >= 0 ? 1.0 : -1.0; }   // zero counts as the positive side
template <typename S>
WrapVec3<S> unit(const WrapVec3<S>& v) {
  const S n = v.norm();
  return scalar_value(n) < std::numeric_limits<double>::epsilon() ? WrapVec3<S>(WrapVec3<S>::Zero()) : WrapVec3<S>(v / n);
}

}  // namespace

template <typename S>
BasicWrapResult<S> wrap_sphere(const WrapObject& o, const WrapVec3<S>& p1, const WrapVec3<S>& p2) {
  using std::acos, std::asin, std::cos, std::sin, std::sqrt;
  using V = WrapVec3<S>;
  BasicWrapResult<S> out;
  const double r = o.radius;
  if (p1.norm() < r || p2.norm() < r) {
    out.code = WrapCode::inside_radius;
    return out;
  }
  // The line X(t) = p2 + t (p1 − p2) must cross the sphere twice inside the segment.
  const V d = p1 - p2;
  const S a = d.dot(d), b = 2 * p2.dot(d), c = p2.dot(p2) - r * r;
  const S disc = b * b - 4 * a * c;
  if (disc < 0) return out;
  const S l1 = (-b + sqrt(disc)) / (2 * a), l2 = (-b - sqrt(disc)) / (2 * a);
  if (!(l1 > 0 && l1 < 1) || !(l2 > 0 && l2 < 1) || l1 < l2) return out;

  const V u = unit<S>(d);
  const V h = u.cross(unit<S>(p2));
  if (h.norm() < 1e-5) return out;   // through the centre: no defined wrapping plane (OpenSim yields no wrap)
  const V n = h / h.norm();

  // Tangent candidates from each point, in the plane with normal n.
  auto tangents = [&](const V& p, V& ta, V& tb) {
    const V y = -p / p.norm(), z = n.cross(y);
    const S alpha = asin(r / p.norm()), len = p.norm() * cos(alpha);
    ta = p + len * (cos(alpha) * y - sin(alpha) * z);
    tb = p + len * (cos(alpha) * y + sin(alpha) * z);
  };
  V r1a, r1b, r2a, r2b;
  tangents(p1, r1a, r1b);
  tangents(p2, r2a, r2b);
  const V u1a = unit<S>(r1a), u1b = unit<S>(r1b), u2a = unit<S>(r2a), u2b = unit<S>(r2b);
  const S j1 = u1a.dot(u2a), j2 = u1a.dot(u2b), j3 = u1b.dot(u2a), j4 = u1b.dot(u2b);
  V r1, r2;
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
      const S tt = p1.dot(u);
      const V m = p1 - tt * u;
      if (m.squaredNorm() < r * r && tt > 0 && tt < 1) code = WrapCode::mandatory;
      else if (sign_of(p1[ax]) != sign_of(p2[ax]) && sign_of(m[ax]) != s) code = WrapCode::wrapped;
      else return out;
    }
    if (!in1 || !in2) {
      const V w = s * V::Unit(ax);
      const V mid = unit<S>(V(-p1 - p2));
      V alt1, alt2;
      if (u1a.dot(mid) > u1b.dot(mid)) r1 = r1a, alt1 = r1b;
      else r1 = r1b, alt1 = r1a;
      if (u2a.dot(mid) > u2b.dot(mid)) r2 = r2a, alt2 = r2b;
      else r2 = r2b, alt2 = r2a;
      if (unit<S>(V((r1 - p1) + (r2 - p2))).dot(w) < 0) r1 = alt1, r2 = alt2;
      if ((r1 + r2).dot((r1 - p1) + (r2 - p2)) < 0) far_side = true;
    }
  }
  S theta = acos(unit<S>(r1).dot(unit<S>(r2)));
  // The long way round: OpenSim stores it as a negative length, and so does this (it enters the total).
  if (far_side) theta = -(2 * std::numbers::pi - theta);
  out.code = code;
  out.r1 = r1;
  out.r2 = r2;
  out.length = r * theta;
  out.valid = std::isfinite(scalar_value(out.length));
  return out;
}

template BasicWrapResult<double> wrap_sphere(const WrapObject&, const WrapVec3<double>&, const WrapVec3<double>&);
template BasicWrapResult<WrapDual> wrap_sphere(const WrapObject&, const WrapVec3<WrapDual>&, const WrapVec3<WrapDual>&);
template BasicWrapResult<WrapDualN<4>> wrap_sphere(const WrapObject&, const WrapVec3<WrapDualN<4>>&, const WrapVec3<WrapDualN<4>>&);

}  // namespace cuffwatch::model
