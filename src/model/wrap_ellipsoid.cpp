// WrapEllipsoid with OpenSim's semantics. An ellipsoid wraps only a segment that passes through it; the
// wrapping plane goes through both points and a surface point c1 chosen by the PathWrap's method (midpoint,
// axial, or the hybrid blend of the axial "Frans" point and a fan of closest points); the tangent points solve a
// damped least-squares system in that plane; the surface path is a polyline of rays from a centre in the plane.
// OpenSim's iterations are reproduced step by step (its tolerances are loose, so an exact solver would differ).
#include <array>
#include <cmath>
#include <limits>
#include <numbers>

#include <Eigen/LU>

#include "cuffwatch/model/wrapping.hpp"

namespace cuffwatch::model {

namespace {

constexpr double kRoundoff = 2e-13;
constexpr double kSurfaceTolerance = 1e-4;
constexpr double kMinMu = 0.7073, kMaxMu = 0.9, kBoundaryBlend = 0.3;
constexpr int kFanSamples = 300;

double sign_of(double x) { return x >= 0 ? 1.0 : -1.0; }
bool near_zero(double x) { return std::abs(x) <= kRoundoff; }
Vec3 unit(const Vec3& v) {
  const double n = v.norm();
  return n < std::numeric_limits<double>::epsilon() ? Vec3::Zero() : Vec3(v / n);
}

// Closest point on the ellipse x²/a² + y²/b² = 1 to (u, v) (Eberly).
void closest_point_on_ellipse(double a, double b, double u, double v, double& x, double& y) {
  if (near_zero(u) && near_zero(v)) {
    if (a < b) x = u < 0 ? -a : a, y = v;
    else x = u, y = v < 0 ? -b : b;
    return;
  }
  if (near_zero(u)) {
    if (a >= b || std::abs(v) >= b - a * a / b) {
      x = u, y = v >= 0 ? b : -b;
    } else {
      y = b * b * v / (b * b - a * a);
      x = a * std::sqrt(std::abs(1 - (y / b) * (y / b)));
    }
    return;
  }
  if (near_zero(v)) {
    if (b >= a || std::abs(u) >= a - b * b / a) {
      x = u >= 0 ? a : -a, y = v;
    } else {
      x = a * a * u / (a * a - b * b);
      y = b * std::sqrt(std::abs(1 - (x / a) * (x / a)));
    }
    return;
  }
  const bool inside = (u / a) * (u / a) + (v / b) * (v / b) < 1;
  double t = inside ? 0 : std::max(a, b) * std::hypot(u, v);
  double P = 0, Q = 0;
  for (int i = 0; i < 64; ++i) {
    P = t + a * a, Q = t + b * b;
    const double F = P * P * Q * Q - a * a * u * u * Q * Q - b * b * v * v * P * P;
    if (std::abs(F) < 1e-9) break;
    const double dF = 2 * (P * Q * (P + Q) - a * a * u * u * Q - b * b * v * v * P);
    t -= F / dF;
  }
  x = a * a * u / P, y = b * b * v / Q;
}

// Closest point on the ellipsoid (semi-axes s) to p; `axis` (-1: choose) names a coordinate treated as zero.
// Returns false (leaving `out` untouched) when the Newton iteration does not converge, as OpenSim does.
bool closest_point(const Vec3& s, const Vec3& p, int axis, Vec3& out) {
  const double a = s[0], b = s[1], c = s[2], u = p[0], v = p[1], w = p[2];
  if (axis < 0) {
    double best = std::numeric_limits<double>::infinity();
    for (int i = 0; i < 3; ++i)
      if (near_zero(p[i])) {
        const double others = s.sum() - s[i];
        if (others < best) best = others, axis = i;
      }
  }
  if (axis == 0) {
    double y, z;
    closest_point_on_ellipse(b, c, v, w, y, z);
    out = Vec3(u, y, z);
    return true;
  }
  if (axis == 1) {
    double z, x;
    closest_point_on_ellipse(c, a, w, u, z, x);
    out = Vec3(x, v, z);
    return true;
  }
  if (axis == 2) {
    double x, y;
    closest_point_on_ellipse(a, b, u, v, x, y);
    out = Vec3(x, y, w);
    return true;
  }
  const bool inside = (u / a) * (u / a) + (v / b) * (v / b) + (w / c) * (w / c) < 1;
  double t = inside ? 0 : std::max({a, b, c}) * p.norm();
  for (int i = 0; i < 64; ++i) {
    const double P = t + a * a, Q = t + b * b, R = t + c * c;
    const double F = P * P * Q * Q * R * R - a * a * u * u * Q * Q * R * R - b * b * v * v * P * P * R * R - c * c * w * w * P * P * Q * Q;
    if (std::abs(F) < 1e-9) {
      out = Vec3(a * a * u / P, b * b * v / Q, c * c * w / R);
      return true;
    }
    const double dF = 2 * (P * Q * R * (Q * R + P * R + P * Q) - a * a * u * u * Q * R * (Q + R) - b * b * v * v * P * R * (P + R) -
                           c * c * w * w * P * Q * (P + Q));
    t -= F / dF;
  }
  return false;
}

// The tangent point r from p in the plane vs·x + vs4 = 0 (damped Gauss-Newton on four residuals, as OpenSim).
void tangent_point(double pe, Vec3& r, const Vec3& p, const Vec3& s, const Vec3& vs, double vs4) {
  if (std::abs(pe) < kSurfaceTolerance) {
    r = p;
    return;
  }
  const Vec3 a2 = s.cwiseProduct(s);
  Eigen::Vector4d x(r.x(), r.y(), r.z(), 0.0);
  auto residuals = [&](const Eigen::Vector4d& th) {
    const Vec3 rr = th.head<3>();
    const Vec3 n = 2.0 * rr.cwiseQuotient(a2);
    Eigen::Vector4d e;
    e[0] = vs.dot(rr) + vs4;
    e[1] = rr.cwiseQuotient(s).squaredNorm() - 1;
    e[2] = n.dot(rr) + th[3];
    e[3] = n.dot(p) + th[3];
    return e;
  };
  {
    const Vec3 rr = x.head<3>();
    x[3] = -(2.0 * rr.cwiseQuotient(a2)).dot(rr);
  }
  Eigen::Vector4d e = residuals(x);
  double S = e.squaredNorm(), S_old = S, alpha = 0.01;
  for (int outer = 0; S > 1e-8 && outer < 50; ++outer) {
    const Vec3 rr = x.head<3>();
    const double pc = unit(p - rr).dot(unit(p));
    const double dd = pc > 0.1 ? 1 - std::pow(pc, 100) : 1.0;
    Eigen::Matrix4d J;   // J(variable, equation)
    for (int i = 0; i < 3; ++i) J.row(i) << vs[i], 2 * rr[i] / a2[i], 4 * rr[i] / a2[i], 2 * p[i] / a2[i];
    J.row(3) << 0, 0, 1, 1;
    const Eigen::Vector4d g = -J * e;
    Eigen::Matrix4d H = J * J.transpose();
    const Eigen::Vector4d diag = H.diagonal();
    Eigen::Vector4d v = Eigen::Vector4d::Zero();
    for (int k = 0; S >= S_old && k < 1000; ++k) {
      for (int i = 0; i < 4; ++i) H(i, i) = diag[i] * (1 + alpha);
      v = (dd / 16.0) * H.inverse() * g;
      x += v;
      e = residuals(x);
      S_old = S;
      S = e.squaredNorm();
      alpha *= 4;
    }
    alpha /= 8;
    double fakt = 0.5;
    for (int k = 0; S <= S_old && k < 1000; ++k) {
      fakt *= 2;
      x += fakt * v;
      e = residuals(x);
      S_old = S;
      S = e.squaredNorm();
    }
    x -= fakt * v;
    e = residuals(x);
    S = e.squaredNorm();
    S_old = S;
  }
  r = x.head<3>();
}

// Length of the surface path r1 → r2 in the plane (vs, vs4); `far_side` goes the other way round.
// Returns the polyline's length and its second and second-to-last points (for the wrong-way check).
double surface_distance(const Vec3& r1, const Vec3& r2, const Vec3& s, const Vec3& vs, double vs4, double factor, bool far_side,
                        int& points, Vec3& second, Vec3& penultimate) {
  const double chord_model = (r1 - r2).norm() / factor;
  if (chord_model < 0.001) {
    points = 2;
    second = r2, penultimate = r1;
    return (r1 - r2).norm();
  }
  const int n = std::min(static_cast<int>(chord_model / 0.001), 499);
  int imax = 0;
  for (int i = 1; i < 3; ++i)
    if (std::abs(vs[i]) > std::abs(vs[imax])) imax = i;
  Vec3 a0 = Vec3::Zero();
  a0[imax] = -vs4 / vs[imax];
  const Vec3 b1 = unit(r1 - a0), b2 = unit(r2 - a0);
  const double phi0 = std::acos(b1.dot(b2));
  const Vec3 z = unit(b1.cross(b2)), y = z.cross(b1);
  const double dphi = far_side ? -(2 * std::numbers::pi - phi0) / n : phi0 / n;
  double length = 0;
  Vec3 previous = r1;
  points = n + 1;
  for (int j = 1; j < n; ++j) {
    const Vec3 rho = std::cos(j * dphi) * b1 + std::sin(j * dphi) * y;
    const Vec3 rs = rho.cwiseQuotient(s), as = a0.cwiseQuotient(s);
    const double A = rs.squaredNorm(), B = 2 * rs.dot(as), C = as.squaredNorm() - 1;
    const double lambda = (-B + std::sqrt(B * B - 4 * A * C)) / (2 * A);
    const Vec3 sj = a0 + lambda * rho;
    if (j == 1) second = sj;
    if (j == n - 1) penultimate = sj;
    length += (sj - previous).norm();
    previous = sj;
  }
  length += (r2 - previous).norm();
  if (n == 1) second = r2, penultimate = r1;
  return length;
}

}  // namespace

WrapResult wrap_ellipsoid(const WrapObject& o, const PathWrap& wrap, const Vec3& P1, const Vec3& P2) {
  WrapResult out;
  // Work in units where the semi-axes sum to 3.
  const double factor = 3.0 / o.dimensions.sum();
  const Vec3 p1 = factor * P1, p2 = factor * P2, s = factor * o.dimensions;
  const double p1e = p1.cwiseQuotient(s).squaredNorm() - 1, p2e = p2.cwiseQuotient(s).squaredNorm() - 1;
  if (p1e < -kSurfaceTolerance || p2e < -kSurfaceTolerance) {
    out.code = WrapCode::inside_radius;
    return out;
  }
  const Vec3 p1p2 = p1 - p2;
  if (std::abs(unit(p1).dot(unit(p2)) - 1) < kSurfaceTolerance) return out;   // both on nearly one ray from the centre
  // The segment must cross the surface twice: x(l) = p2 + l (p1 − p2), 0 < l < 1.
  const Vec3 f1 = p1p2.cwiseQuotient(s), f2 = p2.cwiseQuotient(s);
  const double A = f1.squaredNorm(), B = 2 * f1.dot(f2), C = f2.squaredNorm() - 1, disc = B * B - 4 * A * C;
  if (disc < 0) return out;
  const double l1 = (-B + std::sqrt(disc)) / (2 * A), l2 = (-B - std::sqrt(disc)) / (2 * A);
  if (!(l1 > 0 && l1 < 1) || !(l2 > 0 && l2 < 1)) return out;
  Vec3 r1 = p2 + l1 * p1p2, r2 = p2 + l2 * p1p2;
  const Vec3 d = r2 - r1;

  // Axis-plane ("Frans") candidates: where the segment between the crossings meets each coordinate plane.
  const Vec3 mu = unit(p1p2).cwiseAbs();
  std::array<Vec3, 3> sv_axis, c1_axis;
  std::array<double, 3> t_axis{};
  for (int i = 0; i < 3; ++i) {
    t_axis[i] = -r1[i] / d[i];
    sv_axis[i] = r1 + t_axis[i] * d;
    c1_axis[i] = Vec3::Zero();
    closest_point(s, sv_axis[i], i, c1_axis[i]);
  }
  int best = 0;
  for (int i = 1; i < 3; ++i)
    if (mu[i] > mu[best]) best = i;
  double mu_best = mu[best];

  Vec3 c1 = Vec3::Zero();
  double fan_weight = -std::numeric_limits<double>::infinity();
  if (wrap.method == "midpoint") {
    closest_point(s, 0.5 * (r1 + r2), -1, c1);
  } else {
    const bool hybrid = wrap.method == "hybrid";
    if (hybrid && mu_best > kMinMu) {
      const double T = t_axis[best];
      double blend = 1;
      if (T < 0 || T > 1) blend = 0;
      else if (T < kBoundaryBlend) blend = T / kBoundaryBlend;
      else if (T > 1 - kBoundaryBlend) blend = (1 - T) / kBoundaryBlend;
      if (blend < 1) mu_best = kMinMu + blend * (mu_best - kMinMu);
    }
    if (!hybrid || mu_best > kMinMu) c1 = c1_axis[best];
    if (hybrid && mu_best < kMaxMu) {
      const Vec3 mid = r1 + 0.5 * d;
      Vec3 sum = Vec3::Zero();
      for (int k = 1; k < kFanSamples - 1; ++k) {
        const Vec3 qk = r1 + (static_cast<double>(k) / kFanSamples) * d;
        Vec3 ck = Vec3::Zero();
        closest_point(s, qk, -1, ck);
        sum += unit(ck - qk);
      }
      const Vec3 g = mid + unit(sum);
      if (mu_best <= kMinMu) {
        closest_point(s, g, -1, c1);
        fan_weight = 1;
      } else {
        const double tau = (mu_best - kMinMu) / (kMaxMu - kMinMu);
        Vec3 cf = Vec3::Zero();
        closest_point(s, g, -1, cf);
        closest_point(s, tau * c1_axis[best] + (1 - tau) * cf, -1, c1);
        fan_weight = 1 - tau;
      }
    }
  }
  // Starting guesses for the tangent points.
  if (wrap.method != "axial" || (t_axis[best] > 0 && t_axis[best] < 1)) r1 = r2 = c1;

  // Quadrant: mirror c1 to the allowed side (and, after a fan, pull it back toward the bisector).
  if (o.quadrant_axis >= 0) {
    const int k = o.quadrant_axis;
    if (sign_of(c1[k]) != o.quadrant_sign) {
      c1[k] = -c1[k];
      r1 = r2 = c1;
      fan_weight = std::min(fan_weight, 1.0);
      if (fan_weight > 0) {
        c1[k] += fan_weight * (0 - c1[k]);
        closest_point(s, c1, -1, c1);
      }
    }
  }

  const Vec3 vs = unit(p1p2.cross(p1 - c1));
  const double vs4 = -vs.dot(c1);
  tangent_point(p1e, r1, p1, s, vs, vs4);
  tangent_point(p2e, r2, p2, s, vs, vs4);

  int points = 0;
  Vec3 second, penultimate;
  double length = surface_distance(r1, r2, s, vs, vs4, factor, false, points, second, penultimate);
  // With a quadrant, a path leaving a tangent point back toward its own end point has gone the wrong way round.
  if (o.quadrant_axis >= 0 && points > 2) {
    if (unit(p1 - r1).dot(unit(second - r1)) > 0 || unit(p2 - r2).dot(unit(penultimate - r2)) > 0)
      length = surface_distance(r1, r2, s, vs, vs4, factor, true, points, second, penultimate);
  }
  out.code = WrapCode::mandatory;
  out.r1 = r1 / factor;
  out.r2 = r2 / factor;
  out.length = length / factor;
  out.valid = std::isfinite(out.length) && out.r1.allFinite() && out.r2.allFinite();
  return out;
}

}  // namespace cuffwatch::model
