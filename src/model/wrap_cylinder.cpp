// WrapCylinder with OpenSim's semantics: the axis is the wrap frame's z axis; tangent points in the plane
// perpendicular to it, slid along the axis to the plane through both path points and an apex on the surface,
// then a helix between them. With several wraps on the path OpenSim slides both tangent points along the axis
// until the straight parts meet the helix tangentially (within 0.1°, at most 100 steps); the converged path is
// the geodesic, which has a closed form (unrolled, it is one straight line), computed here instead: equal to
// OpenSim's within its tolerance, smooth, and stationary, so its moment arms are exact. A quadrant-restricted
// cylinder wraps the long way round when both points lie on the other side.
//
// The wrap is solved once on plain numbers, every decision included (which tangent candidates, the long way,
// which point slides, no wrap). For dual numbers the derivatives of the tangent points and the length with
// respect to the six inputs then follow in closed form along the branch taken: a tangent point's azimuth
// ψ = atan2(y, x) ± acos(R/ρ) moves only with its own end point's (x, y); a slid height by implicit
// differentiation of "in the plane through p1, p2 and the apex"; the geodesic heights and the helix length by
// the chain rule through their formulas. The derivatives of the same function as dual numbers through the whole
// algorithm gave (and more accurate where a wrap vanishes, θ → 0, where the dual acos loses digits), for a few
// dozen multiply-adds instead of hundreds of 6-wide dual operations. OpenSim's geometry is followed without its
// intermediate unit vectors where only a direction or a sign is used (the axis crossing, the candidate choice,
// the apex and the plane): the same decisions and, to rounding, the same numbers.
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>
#include <type_traits>

#include "cuffwatch/model/wrapping.hpp"

namespace cuffwatch::model {

namespace {

constexpr double kLineEpsilon = 1e-5;
constexpr double kRoundoff = 2e-13;

using Grad = Eigen::Matrix<double, 6, 1>;   // d/d(p1, p2) of one number
using Vec2 = Eigen::Vector2d;

double sign_of(double x) { return x >= 0 ? 1.0 : -1.0; }

// The wrap on plain numbers, and the branch it took (what the derivative needs).
struct CylinderSolution {
  WrapResult result;
  bool helix = false;               // reached the helix: r1, r2 and the length are set
  double sigma1 = 1, sigma2 = 1;    // tangent candidate: +1 counter-clockwise about +z from the point's azimuth, −1 clockwise
  bool slid1 = false, slid2 = false, long_wrap = false;
  Vec3 mpt = Vec3::Zero(), apex = Vec3::Zero();   // the slide's plane: through p1, p2 and apex
  double theta = 0;
};

CylinderSolution solve_cylinder(const WrapObject& o, const Vec3& p1, const Vec3& p2, bool single_wrap) {
  CylinderSolution w;
  WrapResult& out = w.result;
  const double R = o.radius, half = o.length / 2;
  auto rho2 = [](const Vec3& p) { return p.x() * p.x() + p.y() * p.y(); };
  if (rho2(p1) < R * R || rho2(p2) < R * R) {
    out.code = WrapCode::inside_radius;
    return w;
  }
  // OpenSim intersects the path's line with the axis: where the segment passes closest to the axis, a fraction t12
  // along it. A hit when that is inside the radius, between p1 and p2. NaN when the path is parallel to the axis
  // (OpenSim's lines test: |u × z|² ≤ 2e-13): then nothing below counts as a hit.
  Vec3 near12 = Vec3::Constant(std::numeric_limits<double>::quiet_NaN());
  double t12 = std::numeric_limits<double>::quiet_NaN();
  const Vec3 dp = p2 - p1;
  const double dp_across = dp.x() * dp.x() + dp.y() * dp.y();
  if (dp_across > kRoundoff * dp.squaredNorm()) {
    t12 = -(p1.x() * dp.x() + p1.y() * dp.y()) / dp_across;
    near12 = p1 + t12 * dp;
  }
  const bool hit = near12.x() * near12.x() + near12.y() * near12.y() < R * R && t12 > 0 && t12 < 1;
  WrapCode code = WrapCode::wrapped;
  const int k = o.quadrant_axis;
  const double s = o.quadrant_sign;
  const bool constrained = k >= 0;
  if (!constrained) {
    if (!hit) return w;
    code = WrapCode::mandatory;
  }

  // Tangent candidates at each point's height: a turns counter-clockwise about +z from the point's azimuth.
  const Vec3 p11(0.0, 0.0, p1.z()), p22(0.0, 0.0, p2.z());
  const double rho1 = std::sqrt(rho2(p1)), rho2v = std::sqrt(rho2(p2));
  auto candidates = [&](const Vec3& p, double rho, const Vec3& axis_point, Vec3& ta, Vec3& tb) {
    const Vec3 e(p.x() / rho, p.y() / rho, 0.0);
    const Vec3 pp = axis_point + (R * R / rho) * e;
    const double h = std::sqrt(R * R - R * R * R * R / (rho * rho));
    const Vec3 u(-e.y(), e.x(), 0.0);
    ta = pp + h * u;
    tb = pp - h * u;
  };
  Vec3 r1a, r1b, r2a, r2b;
  candidates(p1, rho1, p11, r1a, r1b);
  candidates(p2, rho2v, p22, r2a, r2b);
  Vec3 r1, r2;
  bool far_side = false;
  auto take = [&](bool first_a, bool second_a) {
    r1 = first_a ? r1a : r1b, r2 = second_a ? r2a : r2b;
    w.sigma1 = first_a ? 1.0 : -1.0, w.sigma2 = second_a ? 1.0 : -1.0;
  };
  if (!constrained) {
    // OpenSim takes the pair whose directions from the axis agree best; all four radii are R, so the dot products
    // of the unnormalised directions decide the same.
    const Vec3 a1a = r1a - p11, a1b = r1b - p11, a2a = r2a - p22, a2b = r2b - p22;
    const double d1 = a1a.dot(a2a), d2 = a1a.dot(a2b), d3 = a1b.dot(a2a), d4 = a1b.dot(a2b);
    if (d1 > d2 && d1 > d3 && d1 > d4) take(true, true);
    else if (d2 > d3 && d2 > d4) take(true, false);
    else if (d3 > d4) take(false, true);
    else take(false, false);
  } else {
    auto in_q = [&](const Vec3& x) { return sign_of(x[k]) == s; };
    if (in_q(p1) || in_q(p2)) {
      if (hit) code = WrapCode::mandatory;
      else if (sign_of(p1[k]) != sign_of(p2[k]) && !in_q(near12)) code = WrapCode::wrapped;
      else return w;
    }
    // OpenSim compares the angles α (r1a to r2b about the axis) and β (r1b to r2a): all four radii are R, so the
    // dot products decide the same.
    const bool alpha_bigger = Vec3(r1a - p11).dot(Vec3(r2b - p22)) < Vec3(r1b - p11).dot(Vec3(r2a - p22));
    auto ccw = [&](bool far) { take(true, false), far_side = far; };
    auto cw = [&](bool far) { take(false, true), far_side = far; };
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
    w.long_wrap = ((r1 - p11) + (r2 - p22)).dot((r1 - p1) + (r2 - p2)) < 0;
  }

  // Slide the tangent points along the axis onto the plane through p1, p2 and an apex on the surface.
  {
    // OpenSim's apex: R along z × n0, n0 the unit normal of the plane through the axis point at mpt's height, p1 and
    // p2, on mpt's side (the far side when asked); the axis point itself where a unit vector of that construction is
    // undefined (OpenSim's unit vectors are zero below machine epsilon). Computed without its four normalisations.
    constexpr double eps2 = std::numeric_limits<double>::epsilon() * std::numeric_limits<double>::epsilon();
    const Vec3 mpt = p1 + rho1 / (rho1 + rho2v) * (p2 - p1);
    const Vec3 axispt(0.0, 0.0, mpt.z());
    const Vec3 c1 = p1 - axispt, c2 = p2 - axispt, c = c1.cross(c2);
    const double c_all = c.squaredNorm(), c_across = c.x() * c.x() + c.y() * c.y();
    Vec3 apex = axispt;
    if (c_all >= eps2 * c1.squaredNorm() * c2.squaredNorm() && c_across >= eps2 * c_all) {
      const double c_norm = std::sqrt(c_across);
      const Vec3 v1(-c.y() / c_norm, c.x() / c_norm, 0.0);
      const bool toward = (mpt - axispt).dot(v1) > 0;   // axispt + R·v1 is the nearer to mpt
      apex = axispt + (toward != far_side ? R : -R) * v1;
    }
    // The vertical through a tangent point r (±10 along the axis) meets the plane through p1, p2 and the apex at
    // r + (20τ − 10)·z, τ = (N·(p1 − r) + 10 N_z)/(20 N_z), when τ ∈ [−1e-5, 1 + 1e-5] and |20 n_z| ≥ 1e-5 for the unit
    // normal n (zero when p1, p2 and the apex are collinear): OpenSim's segment–plane intersection, with N unscaled.
    const Vec3 a1 = p1 - apex, a2 = p2 - apex, N = a1.cross(a2);
    const double n_all = N.squaredNorm();
    const bool plane = n_all >= eps2 * a1.squaredNorm() * a2.squaredNorm() && 400 * N.z() * N.z() >= kLineEpsilon * kLineEpsilon * n_all;
    auto onto_plane = [&](const Vec3& r) -> std::optional<Vec3> {
      if (!plane) return std::nullopt;
      const double tau = (N.dot(p1 - r) + 10 * N.z()) / (20 * N.z());
      if (tau < -kLineEpsilon || tau > 1 + kLineEpsilon) return std::nullopt;
      return Vec3(r.x(), r.y(), (r.z() - 10) + tau * 20);
    };
    const auto r1p = onto_plane(r1), r2p = onto_plane(r2);
    // OpenSim then projects the slid point onto the line through p11 with direction p22 (a position used as a
    // direction): that is the axis, the projection's height z1 + (z − z1); when p22 is zero the projection is p11
    // itself and the point never slides. Reproduced, and the same line for both points, as OpenSim has it.
    const bool axis_line = std::abs(p2.z()) >= std::numeric_limits<double>::epsilon();
    auto projected = [&](const Vec3& pt) { return axis_line ? p1.z() + (pt.z() - p1.z()) : p1.z(); };
    const double z12 = (p1.z() - p2.z()) * (p1.z() - p2.z());
    if (r1p) {
      const double qz = projected(*r1p);
      if ((qz - p2.z()) * (qz - p2.z()) < z12) r1 = *r1p, w.slid1 = true;
    }
    if (r2p) {
      const double qz = projected(*r2p);
      if ((qz - p1.z()) * (qz - p1.z()) < z12) r2 = *r2p, w.slid2 = true;
    }
    w.mpt = mpt, w.apex = apex;
  }
  // The cylinder's finite length matters only here.
  if ((r1.z() < -half || r1.z() > half) && (r2.z() < -half || r2.z() > half)) return w;

  // The helix from r1 to r2 over the angle between them (the long way when long_wrap): length √((Rθ)² + Δz²).
  const Vec3 u(r1.x() / R, r1.y() / R, 0.0), v(r2.x() / R, r2.y() / R, 0.0);
  double theta = std::acos(u.dot(v) / (u.norm() * v.norm()));
  if (w.long_wrap) theta = 2 * std::numbers::pi - theta;
  if (!single_wrap) {
    // The geodesic OpenSim's iteration converges to: unrolled, p1 → r1 → helix → r2 → p2 is one straight line, so
    // the tangent heights divide the rise from p1 to p2 in proportion to the distances across.
    const double across1 = std::sqrt((p1.x() - r1.x()) * (p1.x() - r1.x()) + (p1.y() - r1.y()) * (p1.y() - r1.y()));
    const double across2 = std::sqrt((p2.x() - r2.x()) * (p2.x() - r2.x()) + (p2.y() - r2.y()) * (p2.y() - r2.y()));
    const double across = across1 + R * theta + across2, rise = p2.z() - p1.z();
    r1.z() = p1.z() + rise * across1 / across;
    r2.z() = p1.z() + rise * (across1 + R * theta) / across;
  }
  const double axial = r2.z() - r1.z();
  const double length = std::sqrt(R * theta * R * theta + axial * axial);
  out.code = code;
  out.r1 = r1;
  out.r2 = r2;
  out.length = length;
  out.valid = std::isfinite(length);
  w.helix = true;
  w.theta = theta;
  return w;
}

// ∂(r1, r2)/∂(p1, p2) (rows: x, y, z) and ∂length/∂(p1, p2) of a wrap that reached the helix, along its branch.
void cylinder_derivatives(const WrapObject& o, const Vec3& p1, const Vec3& p2, bool single_wrap, const CylinderSolution& w,
                          Eigen::Matrix<double, 3, 6>& dr1, Eigen::Matrix<double, 3, 6>& dr2, Grad& dlength) {
  const double R = o.radius;
  const Vec3 &r1 = w.result.r1, &r2 = w.result.r2;
  // A tangent point is R(cos ψ, sin ψ) with ψ = atan2(y, x) + σ·acos(R/ρ) of its own end point:
  // ∂ψ/∂(x, y) = ((−y, x) + σR/√(ρ² − R²)·(x, y)) / ρ², and ∂(tangent point)/∂ψ = (−t_y, t_x).
  auto azimuth_gradient = [R](const Vec3& p, double sigma) {
    const double rr = p.x() * p.x() + p.y() * p.y(), k = sigma * R / std::sqrt(rr - R * R);
    return Vec2((k * p.x() - p.y()) / rr, (k * p.y() + p.x()) / rr);
  };
  const Vec2 g1 = azimuth_gradient(p1, w.sigma1), g2 = azimuth_gradient(p2, w.sigma2);
  dr1.setZero();
  dr2.setZero();
  dr1.block<1, 2>(0, 0) = -r1.y() * g1.transpose(), dr1.block<1, 2>(1, 0) = r1.x() * g1.transpose();
  dr2.block<1, 2>(0, 3) = -r2.y() * g2.transpose(), dr2.block<1, 2>(1, 3) = r2.x() * g2.transpose();
  // θ is the azimuth of r2 less that of r1 when r2 lies counter-clockwise of r1 (and the other way round), 2π − θ
  // the long way.
  const double turn = (r1.x() * r2.y() - r1.y() * r2.x() >= 0 ? 1.0 : -1.0) * (w.long_wrap ? -1.0 : 1.0);
  Grad dtheta = Grad::Zero();
  dtheta.segment<2>(0) = -turn * g1, dtheta.segment<2>(3) = turn * g2;

  Grad dz1 = Grad::Zero(), dz2 = Grad::Zero();
  if (!single_wrap) {
    // r1.z = z1 + rise·a1/a, r2.z = z1 + rise·(a1 + Rθ)/a, a = a1 + Rθ + a2 (the distances across).
    auto across_gradient = [](const Vec3& p, const Vec3& r, const Vec2& g, double& across) {
      const Vec2 d(p.x() - r.x(), p.y() - r.y());
      across = std::sqrt(d.x() * d.x() + d.y() * d.y());
      const double along = d.y() * r.x() - d.x() * r.y();   // d · ∂r/∂ψ
      return Vec2((d - along * g) / across);
    };
    double a1 = 0, a2 = 0;
    const Vec2 ga1 = across_gradient(p1, r1, g1, a1), ga2 = across_gradient(p2, r2, g2, a2);
    const double a = a1 + R * w.theta + a2, rise = p2.z() - p1.z(), f1 = a1 / a, f2 = (a1 + R * w.theta) / a;
    Grad da1 = Grad::Zero(), da = R * dtheta;
    da1.segment<2>(0) = ga1;
    da += da1;
    da.segment<2>(3) += ga2;
    const Grad df1 = (da1 - f1 * da) / a, df2 = (da1 + R * dtheta - f2 * da) / a;
    dz1 = rise * df1, dz2 = rise * df2;
    dz1[2] += 1 - f1, dz1[5] += f1;
    dz2[2] += 1 - f2, dz2[5] += f2;
  } else {
    // A slid point X stays in the plane through p1, p2 and the apex: with N = (p1 − apex) × (p2 − apex),
    // N·(X − p1) = 0, so N_z dz = N·dp1 − N_x dx − N_y dy − (X − p1)·dN. The apex is R·û at the height of
    // mpt = p1 + w(p2 − p1), w = ρ1/(ρ1 + ρ2), û = ±(mpt's horizontal direction), or on the axis when that
    // direction is undefined (as OpenSim's construction gives it).
    const double rho1 = std::sqrt(p1.x() * p1.x() + p1.y() * p1.y()), rho2 = std::sqrt(p2.x() * p2.x() + p2.y() * p2.y());
    const double wt = rho1 / (rho1 + rho2), ws = (rho1 + rho2) * (rho1 + rho2);
    Grad dw = Grad::Zero();
    dw.segment<2>(0) = (rho2 / (rho1 * ws)) * p1.head<2>(), dw.segment<2>(3) = (-rho1 / (rho2 * ws)) * p2.head<2>();
    const Vec2 m = w.mpt.head<2>(), apex_xy = w.apex.head<2>();
    const double mm = m.norm();
    const bool on_axis = apex_xy.squaredNorm() == 0.0;
    const Vec3 A = p1 - w.apex, B = p2 - w.apex, N = A.cross(B);
    auto slid_height_gradient = [&](const Vec3& x, const Eigen::Matrix<double, 3, 6>& dx) {
      const Vec3 x1 = x - p1, gA = B.cross(x1), gB = x1.cross(A), gAB = gA + gB;
      Grad dz;
      dz.head<3>() = N - gA, dz.tail<3>() = -gB;
      dz -= N.x() * dx.row(0).transpose() + N.y() * dx.row(1).transpose();
      // + (gA + gB)·d(apex), d(apex) = T·d(mpt): T = diag(±R/|m|·(I − ûûᵀ), 1), or (0, 0, 1) on the axis.
      Vec3 t(0.0, 0.0, gAB.z());
      if (!on_axis) {
        const Vec2 uh = m / mm, g = gAB.head<2>();
        const double side = apex_xy.dot(m) >= 0 ? 1.0 : -1.0;
        t.head<2>() = (side * R / mm) * (g - uh.dot(g) * uh);
      }
      dz.head<3>() += (1 - wt) * t, dz.tail<3>() += wt * t;
      dz += t.dot(p2 - p1) * dw;
      return Grad(dz / N.z());
    };
    if (w.slid1) dz1 = slid_height_gradient(r1, dr1);
    else dz1[2] = 1;
    if (w.slid2) dz2 = slid_height_gradient(r2, dr2);
    else dz2[5] = 1;
  }
  dr1.row(2) = dz1.transpose(), dr2.row(2) = dz2.transpose();
  const double axial = r2.z() - r1.z();
  dlength = (R * w.theta * R * dtheta + axial * (dz2 - dz1)) / w.result.length;
}

}  // namespace

template <typename S>
BasicWrapResult<S> wrap_cylinder(const WrapObject& o, const WrapVec3<S>& p1, const WrapVec3<S>& p2, bool single_wrap) {
  if constexpr (std::is_same_v<S, double>) {
    return solve_cylinder(o, p1, p2, single_wrap).result;
  } else {
    const Vec3 x1(scalar_value(p1[0]), scalar_value(p1[1]), scalar_value(p1[2]));
    const Vec3 x2(scalar_value(p2[0]), scalar_value(p2[1]), scalar_value(p2[2]));
    const CylinderSolution w = solve_cylinder(o, x1, x2, single_wrap);
    BasicWrapResult<S> out;
    out.code = w.result.code, out.valid = w.result.valid, out.discrete = w.result.discrete;
    if (!w.helix) return out;
    Eigen::Matrix<double, 3, 6> dr1, dr2;
    Grad dlength;
    cylinder_derivatives(o, x1, x2, single_wrap, w, dr1, dr2, dlength);
    // The inputs' own derivatives (the seeds) are chained through, unless they are the six directions themselves
    // (as geometry_path.cpp seeds WrapDual); a narrower dual carries d/dq of a path's few columns.
    constexpr int N = wrap_dual_width<S>;
    Eigen::Matrix<double, 6, N> seed;
    for (int i = 0; i < 3; ++i) seed.row(i) = p1[i].derivatives().transpose(), seed.row(3 + i) = p2[i].derivatives().transpose();
    if constexpr (N == 6) {
      if (!seed.isIdentity(0.0)) {
        dr1 = (dr1 * seed).eval(), dr2 = (dr2 * seed).eval();
        dlength = (seed.transpose() * dlength).eval();
      }
      for (int i = 0; i < 3; ++i) {
        out.r1[i] = S(w.result.r1[i], dr1.row(i).transpose());
        out.r2[i] = S(w.result.r2[i], dr2.row(i).transpose());
      }
      out.length = S(w.result.length, dlength);
    } else {
      const Eigen::Matrix<double, 3, N> d1 = dr1 * seed, d2 = dr2 * seed;
      for (int i = 0; i < 3; ++i) {
        out.r1[i] = S(w.result.r1[i], d1.row(i).transpose());
        out.r2[i] = S(w.result.r2[i], d2.row(i).transpose());
      }
      out.length = S(w.result.length, seed.transpose() * dlength);
    }
    return out;
  }
}

template BasicWrapResult<double> wrap_cylinder(const WrapObject&, const WrapVec3<double>&, const WrapVec3<double>&, bool);
template BasicWrapResult<WrapDual> wrap_cylinder(const WrapObject&, const WrapVec3<WrapDual>&, const WrapVec3<WrapDual>&, bool);
template BasicWrapResult<WrapDualN<4>> wrap_cylinder(const WrapObject&, const WrapVec3<WrapDualN<4>>&, const WrapVec3<WrapDualN<4>>&, bool);

}  // namespace cuffwatch::model
