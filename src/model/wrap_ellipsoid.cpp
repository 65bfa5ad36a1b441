// WrapEllipsoid with OpenSim's semantics. An ellipsoid wraps only a segment that passes through it; the
// wrapping plane goes through both points and a surface point c1 chosen by the PathWrap's method (midpoint,
// axial, or the hybrid blend of the axial "Frans" point and a fan of closest points); the tangent points solve a
// damped least-squares system in that plane; the surface path is a polyline of rays from a centre in the plane.
// OpenSim's iterations are reproduced step by step (its tolerances are loose, so an exact solver would differ).
#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <immintrin.h>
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
// The ellipsoid tangent iteration's end root is certified (certified_basin) where the affine-covariant Kantorovich
// h = ωη ≤ kCertifiedH and the split g of the residuals' level set ≤ kCertifiedG, tried below a sum of squares of
// kAffineBelow (above it the bounds rarely pass: the cost of trying). Near the surface (|p/s|² − 1 < kNearSurface)
// the certificate of before stays: the classical h = βLη ≤ kCertifiedH, tried below kCertifyBelow.
constexpr double kCertifiedH = 0.25, kCertifiedG = 0.5, kAffineBelow = 1e-2;
constexpr double kNearSurface = 1e-2, kCertifyBelow = 1e-4;


template <typename S>
double sign_of(const S& x) { return scalar_value(x) >= 0 ? 1.0 : -1.0; }
template <typename S>
bool near_zero(const S& x) { return std::abs(scalar_value(x)) <= kRoundoff; }
// A sum of three values in the order Eigen reduces a 3-vector of S — (a + b) + c for doubles (vectorised), a + (b + c)
// for dual numbers (unrolled by halves) — so that a norm or dot product taken on values is exactly the value of S's.
template <typename S>
double sum3(double a, double b, double c) {
  if constexpr (wrap_dual_width<S> == 0) return (a + b) + c;
  else return a + (b + c);
}
// The derivative part of a dual scalar S (N = wrap_dual_width<S> directions).
template <typename S>
using Grad = Eigen::Matrix<double, wrap_dual_width<S>, 1>;

template <typename S>
WrapVec3<S> unit(const WrapVec3<S>& v) {
  if constexpr (wrap_dual_width<S> == 0) {
    const S n = v.norm();
    return n < std::numeric_limits<double>::epsilon() ? WrapVec3<S>(WrapVec3<S>::Zero()) : WrapVec3<S>(v / n);
  } else {
    // With dual numbers: the value in plain numbers, the derivative in closed form, du = (I − uuᵀ)·dv/|v| (the
    // generic version divides dual numbers by a dual norm, component by component).
    const Vec3 w(v[0].value(), v[1].value(), v[2].value());
    const double n = w.norm();
    if (n < std::numeric_limits<double>::epsilon()) return WrapVec3<S>::Zero();
    const double inv = 1 / n;
    const Vec3 u = w / n;
    const Grad<S> along = u[0] * v[0].derivatives() + u[1] * v[1].derivatives() + u[2] * v[2].derivatives();
    WrapVec3<S> out;
    for (int i = 0; i < 3; ++i) out[i] = S(u[i], inv * (v[i].derivatives() - u[i] * along));
    return out;
  }
}

// The last Newton step of closest_point_on_ellipse, from t = tv, taken in S, and the point it gives.
template <typename S>
void ellipse_last_step(const S& a, const S& b, const S& u, const S& v, double tv, S& x, S& y) {
  if constexpr (wrap_dual_width<S> == 0) {
    S t(tv);
    {
      const S P = t + a * a, Q = t + b * b;
      const S F = P * P * Q * Q - a * a * u * u * Q * Q - b * b * v * v * P * P;
      t -= F / (2 * (P * Q * (P + Q) - a * a * u * u * Q - b * b * v * v * P));
    }
    x = a * a * u / (t + a * a), y = b * b * v / (t + b * b);
  } else {
    // With dual numbers: the same values in plain numbers (the same operations in the same order), the derivative
    // in closed form (the semi-axes are constants; only F and F' depend on u, v): with F_u = −2a²u·Q², F'_u = −4a²u·Q
    // (likewise for v), dt = −(F_p·F' − F·F'_p)/F'²·dp, then dx = a²/(t+a²)·du − a²u/(t+a²)²·dt.
    const double av = a.value(), bv = b.value(), uv = u.value(), vv = v.value();
    const double P = tv + av * av, Q = tv + bv * bv;
    const double F = P * P * Q * Q - av * av * uv * uv * Q * Q - bv * bv * vv * vv * P * P;
    const double dF = 2 * (P * Q * (P + Q) - av * av * uv * uv * Q - bv * bv * vv * vv * P);
    const double t = tv - F / dF;
    const double ku = -((-2 * av * av * uv * Q * Q) * dF - F * (-4 * av * av * uv * Q)) / (dF * dF);
    const double kv = -((-2 * bv * bv * vv * P * P) * dF - F * (-4 * bv * bv * vv * P)) / (dF * dF);
    const Grad<S> dt = ku * u.derivatives() + kv * v.derivatives();
    const double ia = 1 / (t + av * av), ib = 1 / (t + bv * bv);
    x = S(av * av * uv / (t + av * av), (av * av * ia) * u.derivatives() - (av * av * uv * ia * ia) * dt);
    y = S(bv * bv * vv / (t + bv * bv), (bv * bv * ib) * v.derivatives() - (bv * bv * vv * ib * ib) * dt);
  }
}

// Closest point on the ellipse x²/a² + y²/b² = 1 to (u, v) (Eberly).
template <typename S>
void closest_point_on_ellipse(const S& a, const S& b, const S& u, const S& v, S& x, S& y) {
  using std::abs, std::sqrt, std::max;
  if (near_zero(u) && near_zero(v)) {
    if (a < b) x = u < 0 ? -a : a, y = v;
    else x = u, y = v < 0 ? -b : b;
    return;
  }
  if (near_zero(u)) {
    if (a >= b || abs(v) >= b - a * a / b) {
      x = u, y = v >= 0 ? b : -b;
    } else {
      y = b * b * v / (b * b - a * a);
      x = a * sqrt(abs(1 - (y / b) * (y / b)));
    }
    return;
  }
  if (near_zero(v)) {
    if (b >= a || abs(u) >= a - b * b / a) {
      x = u >= 0 ? a : -a, y = v;
    } else {
      x = a * a * u / (a * a - b * b);
      y = b * sqrt(abs(1 - (x / a) * (x / a)));
    }
    return;
  }
  // Newton on F(t) in plain numbers until OpenSim's |F| < 1e-9; then one more step, taken in S: for doubles it
  // puts t at machine precision (far below that tolerance), so the result does not step with the iteration count;
  // for dual numbers it is exactly the implicit derivative dt = −F_p/F_t, at the cost of one step.
  const double av = scalar_value(a), bv = scalar_value(b), uv = scalar_value(u), vv = scalar_value(v);
  const bool inside = (uv / av) * (uv / av) + (vv / bv) * (vv / bv) < 1;
  double tv = inside ? 0.0 : std::max(av, bv) * std::sqrt(uv * uv + vv * vv);
  for (int i = 0; i < 64; ++i) {
    const double P = tv + av * av, Q = tv + bv * bv;
    const double F = P * P * Q * Q - av * av * uv * uv * Q * Q - bv * bv * vv * vv * P * P;
    if (std::abs(F) < 1e-9) break;
    tv -= F / (2 * (P * Q * (P + Q) - av * av * uv * uv * Q - bv * bv * vv * vv * P));
  }
  for (int i = 0; i < 40; ++i) {   // on to machine precision (see closest_point)
    const double P = tv + av * av, Q = tv + bv * bv;
    const double F = P * P * Q * Q - av * av * uv * uv * Q * Q - bv * bv * vv * vv * P * P;
    const double step = F / (2 * (P * Q * (P + Q) - av * av * uv * uv * Q - bv * bv * vv * vv * P));
    if (!std::isfinite(step) || std::abs(step) < 1e-15 * std::max(1.0, std::abs(tv))) break;
    tv -= step;
  }
  ellipse_last_step<S>(a, b, u, v, tv, x, y);
}

// Eberly's polynomial F(t) = P²Q²R² − a²u²Q²R² − b²v²P²R² − c²w²P²Q² (P = t + a², ...) of the closest point to
// (u, v, w), and F'(t) in dF.
template <typename S>
S eberly_polynomial(const S& t, const S& a, const S& b, const S& c, const S& u, const S& v, const S& w, S& dF) {
  const S P = t + a * a, Q = t + b * b, R = t + c * c;
  dF = 2 * (P * Q * R * (Q * R + P * R + P * Q) - a * a * u * u * Q * R * (Q + R) - b * b * v * v * P * R * (P + R) -
            c * c * w * w * P * Q * (P + Q));
  return P * P * Q * Q * R * R - a * a * u * u * Q * Q * R * R - b * b * v * v * P * P * R * R - c * c * w * w * P * P * Q * Q;
}

// The parameter t of the closest point c = (a²u/(t+a²), b²v/(t+b²), c²w/(t+c²)) off the coordinate planes:
// OpenSim's Newton (Eberly) to |F| < 1e-9, false when it does not get there in 64 steps (OpenSim then leaves the
// point as it was), then on to machine precision — near the medial surface of the interior F has a near-double
// root, where |F| < 1e-9 still leaves t loose.
// `warm` (optional): a start near the root, e.g. the neighbouring fan sample's. On (−min a², ∞) the root is unique
// (F = −G·P²Q²R² with G = Σ(aᵢpᵢ/(t+aᵢ²))² − 1 strictly decreasing there), so a warm start that lands in that interval
// finds the very root the cold start finds; anything else falls back to the cold start.
bool ellipsoid_parameter(double av, double bv, double cv, double uv, double vv, double wv, double& tv,
                         double warm = std::numeric_limits<double>::quiet_NaN()) {
  auto f = [&](double t, double& dF) { return eberly_polynomial<double>(t, av, bv, cv, uv, vv, wv, dF); };
  const double pole = -std::min({av * av, bv * bv, cv * cv});
  if (std::isfinite(warm)) {
    tv = warm;
    bool converged = false;
    for (int i = 0; i < 16 && !converged; ++i) {
      double dF;
      const double F = f(tv, dF);
      converged = std::abs(F) < 1e-9;
      if (!converged) tv -= F / dF;
    }
    if (converged && tv > pole) {
      for (int i = 0; i < 40; ++i) {
        double dF;
        const double step = f(tv, dF) / dF;
        if (!std::isfinite(step) || std::abs(step) < 1e-15 * std::max(1.0, std::abs(tv))) break;
        tv -= step;
      }
      if (tv > pole) return true;
    }
  }
  const bool inside = (uv / av) * (uv / av) + (vv / bv) * (vv / bv) + (wv / cv) * (wv / cv) < 1;
  tv = inside ? 0.0 : std::max({av, bv, cv}) * std::sqrt(uv * uv + vv * vv + wv * wv);
  bool converged = false;
  for (int i = 0; i < 64 && !converged; ++i) {
    double dF;
    const double F = f(tv, dF);
    converged = std::abs(F) < 1e-9;
    if (!converged) tv -= F / dF;
  }
  if (!converged) return false;
  for (int i = 0; i < 40; ++i) {
    double dF;
    const double step = f(tv, dF) / dF;
    if (!std::isfinite(step) || std::abs(step) < 1e-15 * std::max(1.0, std::abs(tv))) break;
    tv -= step;
  }
  return true;
}

// A start for ellipsoid_parameter at a point p outside the surface: the parameter t of a sphere's closest point,
// fitted at p's radial projection c₀ = p/ρ (ρ = |p/a| > 1): p − c = t·c/a² there, so t₀ = |p − c₀| / |c₀/a²|.
// It lands near the root: from the cold start (an upper bound) Newton on Eberly's polynomial (degree six) takes some
// eight steps to get there, from t₀ about three. NaN (no start) inside, where the cold start stays.
double outside_start(double av, double bv, double cv, double uv, double vv, double wv) {
  const Vec3 s(av, bv, cv), p(uv, vv, wv);
  const double rho = p.cwiseQuotient(s).norm();
  if (!(rho > 1)) return std::numeric_limits<double>::quiet_NaN();
  return (rho - 1) * p.norm() / p.cwiseQuotient(s.cwiseProduct(s)).norm();
}

// Closest point on the ellipsoid (semi-axes s) to p; `axis` (-1: choose) names a coordinate treated as zero.
// Returns false (leaving `out` untouched) when the Newton iteration does not converge, as OpenSim does.
template <typename S>
bool closest_point(const WrapVec3<S>& s, const WrapVec3<S>& p, int axis, WrapVec3<S>& out) {
  using std::abs;
  using V = WrapVec3<S>;
  const S a = s[0], b = s[1], c = s[2], u = p[0], v = p[1], w = p[2];
  if (axis < 0) {
    double best = std::numeric_limits<double>::infinity();
    for (int i = 0; i < 3; ++i)
      if (near_zero(p[i])) {
        const double others = scalar_value(S(s.sum() - s[i]));
        if (others < best) best = others, axis = i;
      }
  }
  if (axis == 0) {
    S y, z;
    closest_point_on_ellipse<S>(b, c, v, w, y, z);
    out = V(u, y, z);
    return true;
  }
  if (axis == 1) {
    S z, x;
    closest_point_on_ellipse<S>(c, a, w, u, z, x);
    out = V(x, v, z);
    return true;
  }
  if (axis == 2) {
    S x, y;
    closest_point_on_ellipse<S>(a, b, u, v, x, y);
    out = V(x, y, w);
    return true;
  }
  // As in the 2-D case: OpenSim's Newton in plain numbers, then one step in S.
  double tv = 0;
  if (!ellipsoid_parameter(scalar_value(a), scalar_value(b), scalar_value(c), scalar_value(u), scalar_value(v), scalar_value(w), tv,
                           outside_start(scalar_value(a), scalar_value(b), scalar_value(c), scalar_value(u), scalar_value(v), scalar_value(w))))
    return false;
  if constexpr (wrap_dual_width<S> > 0) {
    // The step's derivative in closed form (the semi-axes are constants): with F_u = −2a²u·Q²R² and
    // F'_u = −4a²u·QR(Q+R) (likewise for v, w), d(F/F') = (F_p·F' − F·F'_p)/F'²·dp.
    const double av = a.value(), bv = b.value(), cv = c.value(), uv = u.value(), vv = v.value(), wv = w.value();
    double dF;
    const double F = eberly_polynomial<double>(tv, av, bv, cv, uv, vv, wv, dF);
    const double t = tv - F / dF;
    const double P = tv + av * av, Q = tv + bv * bv, R = tv + cv * cv;
    const double Fp[3] = {-2 * av * av * uv * Q * Q * R * R, -2 * bv * bv * vv * P * P * R * R, -2 * cv * cv * wv * P * P * Q * Q};
    const double dFp[3] = {-4 * av * av * uv * Q * R * (Q + R), -4 * bv * bv * vv * P * R * (P + R), -4 * cv * cv * wv * P * Q * (P + Q)};
    Grad<S> dt = Grad<S>::Zero();
    for (int i = 0; i < 3; ++i) dt -= ((Fp[i] * dF - F * dFp[i]) / (dF * dF)) * p[i].derivatives();
    const double a2[3] = {av * av, bv * bv, cv * cv}, q[3] = {uv, vv, wv};
    for (int i = 0; i < 3; ++i) {
      const double inv = 1 / (t + a2[i]);
      out[i] = S(a2[i] * q[i] / (t + a2[i]), (a2[i] * inv) * p[i].derivatives() - (a2[i] * q[i] * inv * inv) * dt);
    }
  } else {
    S t(tv), dF;
    const S F = eberly_polynomial<S>(t, a, b, c, u, v, w, dF);
    t -= F / dF;
    out = V(a * a * u / (t + a * a), b * b * v / (t + b * b), c * c * w / (t + c * c));
  }
  return true;
}

// The four residuals of a tangent point x = (r, d) from p in the plane (vs, vs4): in the plane, on the surface,
// and the tangent plane at r (normal n = 2r/a², offset d) through both r and p; J(variable, equation).
template <typename S>
Eigen::Matrix<S, 4, 1> tangent_residuals(const Eigen::Matrix<S, 4, 1>& x, const WrapVec3<S>& p, const WrapVec3<S>& a2,
                                         const WrapVec3<S>& vs, const S& vs4) {
  const WrapVec3<S> r = x.template head<3>();
  const WrapVec3<S> n = 2.0 * r.cwiseQuotient(a2);
  Eigen::Matrix<S, 4, 1> e;
  e[0] = vs.dot(r) + vs4;
  e[1] = (r.array() * r.array() / a2.array()).sum() - 1;
  e[2] = n.dot(r) + x[3];
  e[3] = n.dot(p) + x[3];
  return e;
}
template <typename S>
Eigen::Matrix<S, 4, 4> tangent_jacobian(const Eigen::Matrix<S, 4, 1>& x, const WrapVec3<S>& p, const WrapVec3<S>& a2,
                                        const WrapVec3<S>& vs) {
  Eigen::Matrix<S, 4, 4> J;
  for (int i = 0; i < 3; ++i) J.row(i) << vs[i], 2 * x[i] / a2[i], 4 * x[i] / a2[i], 2 * p[i] / a2[i];
  J.row(3) << S(0.0), S(0.0), S(1.0), S(1.0);
  return J;
}


// Whether x is certified to lie where OpenSim's iteration can only end at the root Newton reaches from x.
// e is quadratic in x: e(x + δ) = e(x) + Jᵀδ + q(δ)·b with b = (0, 1, 2, 0) and q(δ) = Σᵢ δᵢ²/aᵢ² (i < 3), so
// Jᵀ(y) − Jᵀ(z) = 2b·(D(y − z))ᵀ (D = diag(1/a², 0)) is rank one, and J⁻ᵀb = (C₁; 0) (C's below: J⁻ᵀ's columns 1
// and 2 are (C₁ + 2C₂; −2) and (−C₂; 1)).
// (1) The affine-covariant Newton–Kantorovich theorem (Deuflhard & Heindl 1979; Deuflhard, Newton Methods for
// Nonlinear Problems, Thm 2.1): ‖J⁻ᵀ(x)(Jᵀ(y) − Jᵀ(z))‖ = 2|C₁|·|D(y − z)| ≤ ω|y − z| for all y, z with
// ω = 2|C₁|/min a², so with the Newton step η = |n|, n = J⁻ᵀe, and h = ωη ≤ ½ Newton from x converges to a root x*
// within (1 − √(1−2h))/ω of x, the only root within (1 + √(1−2h))/ω. Accepted: h ≤ ¼, so x* is within 1.2η of x
// and the other root beyond 6.8η: the nearer closed-form root is x*. (The classical bound used before, βL with
// β ≥ ‖J⁻ᵀ‖ and L = √20/min a², is several times larger than ω: about one round later.)
// (2) OpenSim's descent stays with x*. It lowers ssq = |e|² in plain residuals, whose level sets h does not bound
// (an ill-conditioned J stretches them), so they are bounded apart. A point x + δ with |e(x + δ)| ≤ |e(x)| has
// e + Jᵀδ + q(δ)b = ρ, |ρ| ≤ |e|, so δ = J⁻ᵀρ − n − q(δ)(C₁; 0); in the seminorm |δ|_D = √q(δ), τ = |δ|_D ≤
// A + ν + β_D·τ² with A = ‖D^½J⁻ᵀ_r‖_F·|e| (J⁻ᵀ's first three rows), ν = |n|_D, β_D = |C₁|_D. Where g = 4(A + ν)β_D
// ≤ ½ that leaves two pieces, τ ≤ τ₁ or τ ≥ τ₂, τ₁,₂ = (1 ∓ √(1−g))/(2β_D), τ₂ ≥ 5.8τ₁. x lies in the near one, and
// so does x* (τ ≤ 1.2η/min a ≤ 0.6h/β_D < τ₂); the other root lies in the far one: the roots are δ = −n − t(C₁; 0) with
// t = τ² solving |n_r + tC₁|²_D = t, a quadratic whose two roots sum to (1 − 2n_r·DC₁)/β_D² ≥ ¾/β_D², so the larger
// has τ ≥ 0.61/β_D > τ₁. OpenSim's iteration ends at ssq ≤ 1e-8 < |e(x)|², in one of the pieces, and gets from the
// near one to the far one only by a jump of D-length beyond τ₂ − τ₁: its trials are 1/16 of a damped Gauss–Newton
// step (at most about the way to x*), and its doubling along a ray jumps at most twice as far as it has gone along
// it (≤ 4τ₁ within the near piece), landing within 5τ₁ < τ₂ of x. So it ends in x*'s piece, and the Newton polish
// (steps kept only while ssq falls) ends at x*, the only root there. (That takes OpenSim's trials as descents: a trial
// that raises ssq is kept by its loop, not undone; near x* the residuals are nearly linear and the first 1/16 step
// of a damped Gauss–Newton step lowers ssq, as before.) The bounds are tried below ssq 1e-2 (above it they rarely
// pass: the cost of trying). Checked against the never-stopped iteration: the same root in every one of 1.07
// million recorded and perturbed calls and 1.07 million stress calls.
// Where OpenSim's iteration would end uncertified but is certified here (2 % of the calls) the result is the
// polished closed-form root instead of its polished end point: the same root, 4e-14 apart at most (rounding).
// Near the surface (|p/s|² − 1 < 1e-2) the two tangent points from p draw together (both tend to p) and the root is
// ill-conditioned: there the closed form instead of the end point moved moment arms by up to 1e-12 relative
// (3.9e-12 m/rad at one of 6,000 random poses), so there the earlier certificate stays (ssq < 1e-4, h = βLη ≤ ¼),
// and those calls stay as they were.
// J⁻ᵀ without a 4×4 inverse: Jᵀ's rows are vs, m, 2m + (0,0,0,1) and w + (0,0,0,1) (m = 2r/a², w = 2p/a²;
// 4r/a² is 2m exactly), so Jᵀy = b is y₃ = b₂ − 2b₁ and M·y_r = (b₀, b₁, b₃ − b₂ + 2b₁) with M's rows vs, m, w,
// whose inverse has the columns C₀, C₁, C₂ = m×w, w×vs, vs×m over det M. J⁻ᵀ's columns are then (C₀; 0),
// (C₁ + 2C₂; −2), (−C₂; 1), (C₂; 0). (Only the decision below uses them.)
// The bounds are compared as lhs ≤ rhs, without divisions or square roots: with C₁ = W/det M and n_r = Y/det M
// (W = w×vs), h ≤ ¼ is 4|W|²(|Y|² + det²n₃²) ≤ ¼²·det⁴·min a⁴, and g ≤ ½ is (F + |Y|²_D + 2√(F·|Y|²_D))·|W|²_D ≤
// ½²·det⁴/16 with F = det²·‖D^½J⁻ᵀ_r‖²_F·|e|² (only where h passes: its one square root).
struct Bound {
  double lhs, rhs;
};
struct BasinBounds {
  Bound h, g;   // (g only where h passes)
};
BasinBounds basin_bounds(const Vec3& m, const Vec3& w, const Eigen::Vector4d& e, const Vec3& vs, const Vec3& ia2, bool near_surface) {
  constexpr double inf = std::numeric_limits<double>::infinity();
  const Vec3 mw = m.cross(w), W = w.cross(vs), V = vs.cross(m);
  const double det = vs.dot(mw);
  const double b1 = e[1], b3 = e[3] - e[2] + 2 * e[1];
  const Vec3 Y = mw * e[0] + W * b1 + V * b3;
  const double n3 = e[2] - 2 * e[1];
  if (near_surface) {
    const double inv_det = 1 / det;
    const Vec3 c0 = inv_det * mw, c1 = inv_det * W, c2 = inv_det * V, yr = inv_det * Y;
    const double beta = std::sqrt(c0.squaredNorm() + (c1 + 2 * c2).squaredNorm() + 2 * c2.squaredNorm() + 5);
    const double eta = std::sqrt(yr.squaredNorm() + n3 * n3);
    return {{beta * std::sqrt(20.0) * ia2.maxCoeff() * eta, kCertifiedH}, {0, inf}};
  }
  const double det2 = det * det, min_a4 = 1 / (ia2.maxCoeff() * ia2.maxCoeff());
  const Bound h{4 * W.squaredNorm() * (Y.squaredNorm() + det2 * n3 * n3), kCertifiedH * kCertifiedH * det2 * det2 * min_a4};
  if (!(h.lhs <= h.rhs)) return {h, {inf, 0}};
  auto d2 = [&](const Vec3& v) { return v.cwiseProduct(v).dot(ia2); };   // |v|_D²
  const double fe = (d2(mw) + d2(W + 2 * V) + 2 * d2(V)) * e.squaredNorm(), yd = d2(Y);
  return {h, {(fe + yd + 2 * std::sqrt(fe * yd)) * d2(W), kCertifiedG * kCertifiedG * det2 * det2 / 16}};
}
bool certified_basin(const Eigen::Vector4d& x, const Eigen::Vector4d& e, const Vec3& p, const Vec3& ia2, const Vec3& vs, bool near_surface) {
  if (!(e.squaredNorm() < (near_surface ? kCertifyBelow : kAffineBelow))) return false;
  Vec3 m, w;
  for (int i = 0; i < 3; ++i) m[i] = 2 * x[i] * ia2[i], w[i] = 2 * p[i] * ia2[i];
  const BasinBounds b = basin_bounds(m, w, e, vs, ia2, near_surface);
  return b.h.lhs <= b.h.rhs && b.g.lhs <= b.g.rhs;
}

// OpenSim's damped Gauss-Newton for the tangent point, step by step (its loose stop: sum of squares < 1e-8),
// stopped early where its end root is certified (certified_basin). Returns whether it stopped early. (tangent_point
// first runs quick_tangent_point, the same iteration cheaper where only its decisions matter.)
bool damped_tangent_point(Eigen::Vector4d& x, const Vec3& p, const Vec3& a2, const Vec3& vs, double vs4, bool near_surface) {
  Eigen::Vector4d e = tangent_residuals<double>(x, p, a2, vs, vs4);
  double ssq = e.squaredNorm(), ssq_old = ssq, alpha = 0.01;
  const Vec3 p_unit = unit<double>(p), ia2 = a2.cwiseInverse();
  for (int outer = 0; ssq > 1e-8 && outer < 50; ++outer) {
    if (certified_basin(x, e, p, ia2, vs, near_surface)) return true;
    const Vec3 rr = x.head<3>();
    const double pc = unit<double>(Vec3(p - rr)).dot(p_unit);
    double pc100 = pc * pc;   // pc¹⁰⁰ = pc⁶⁴·pc³²·pc⁴ by squaring (std::pow is a library call; the iteration only
    pc100 *= pc100;           // needs the damping roughly: the Newton polish below makes the result independent of it)
    const double pc4 = pc100;
    for (int k = 0; k < 3; ++k) pc100 *= pc100;   // pc³²
    const double pc32 = pc100;
    pc100 = pc32 * pc32 * pc32 * pc4;
    const double dd = pc > 0.1 ? 1 - pc100 : 1.0;
    const Eigen::Matrix4d J = tangent_jacobian<double>(x, p, a2, vs);
    const Eigen::Vector4d g = -J * e;
    Eigen::Matrix4d H = J * J.transpose();
    const Eigen::Vector4d diag = H.diagonal();
    Eigen::Vector4d v = Eigen::Vector4d::Zero();
    for (int k = 0; ssq >= ssq_old && k < 1000; ++k) {
      for (int i = 0; i < 4; ++i) H(i, i) = diag[i] * (1 + alpha);
      v = (dd / 16.0) * H.inverse() * g;
      x += v;
      e = tangent_residuals<double>(x, p, a2, vs, vs4);
      ssq_old = ssq;
      ssq = e.squaredNorm();
      alpha *= 4;
    }
    alpha /= 8;
    double fakt = 0.5;
    for (int k = 0; ssq <= ssq_old && k < 1000; ++k) {
      fakt *= 2;
      x += fakt * v;
      e = tangent_residuals<double>(x, p, a2, vs, vs4);
      ssq_old = ssq;
      ssq = e.squaredNorm();
    }
    x -= fakt * v;
    e = tangent_residuals<double>(x, p, a2, vs, vs4);
    ssq = e.squaredNorm();
    ssq_old = ssq;
  }
  return false;
}

// The two tangent points from p in the plane vs·r + vs₄ = 0 in closed form: the tangent plane at r passes through p
// exactly when r lies on p's polar plane r·(p/a²) = 1, so they are where the line of the two planes meets the
// surface (a quadratic). Moves x to the one nearer its r (the root the iteration was heading for) when that is
// unambiguous — nearer by a factor of four or more — so the Newton polish starts at rounding level; returns false,
// leaving x, otherwise (no real pair, or the two too close to tell apart) and the polish starts from x itself.
bool nearest_tangent_root(Eigen::Vector4d& x, const Vec3& p, const Vec3& a2, const Vec3& vs, double vs4) {
  const Vec3 m = p.cwiseQuotient(a2), w = vs.cross(m);
  const double vv = vs.squaredNorm(), vm = vs.dot(m), mm = m.squaredNorm(), det = vv * mm - vm * vm;
  if (!(det > 0)) return false;
  const double alpha = (-vs4 * mm - vm) / det, beta = (vv + vs4 * vm) / det;   // r0 = α·vs + β·m on both planes
  const Vec3 r0 = alpha * vs + beta * m;
  const Vec3 wa = w.cwiseQuotient(a2);
  const double A = wa.dot(w), B = 2 * wa.dot(r0), C = r0.cwiseQuotient(a2).dot(r0) - 1, disc = B * B - 4 * A * C;
  if (!(disc > 0) || !(A > 0)) return false;
  const double q = -0.5 * (B + (B >= 0 ? 1.0 : -1.0) * std::sqrt(disc));   // (no cancellation)
  const double t1 = q / A, t2 = C / q;
  const Vec3 r1 = r0 + t1 * w, r2 = r0 + t2 * w, r = x.head<3>();
  const double d1 = (r - r1).norm(), d2 = (r - r2).norm();
  if (!(std::min(d1, d2) * 4 <= std::max(d1, d2)) || !std::isfinite(d1 + d2)) return false;
  const Vec3& root = d1 < d2 ? r1 : r2;
  // (Element by element: a comma initializer assigns through a dynamic-size block, whose unused 4-wide path GCC
  // then warns reads past the 3-vector in an x86-64-v3 build.)
  x.head<3>() = root;
  x[3] = -(2.0 * root.cwiseQuotient(a2)).dot(root);
  return true;
}

// H·y = g for the damped normal equations (H = J·Jᵀ with its diagonal scaled by 1 + α: symmetric positive definite;
// only the lower triangle is read): y₃ eliminated with H₃₃ (= 2(1 + α): J's last row is (0, 0, 1, 1)), then the 3×3
// Schur complement S (positive definite too) by its adjugate, whose columns are cross products of S's rows. Two
// divisions side by side, where an LDLᵀ chains four and the 4×4 cofactor inverse takes several times the work.
Eigen::Vector4d solve_damped(const Eigen::Matrix4d& H, const Eigen::Vector4d& g) {
  const double i33 = 1 / H(3, 3);
  const Vec3 h(H(3, 0), H(3, 1), H(3, 2)), hs = h * i33;
  const double s00 = H(0, 0) - h[0] * hs[0], s10 = H(1, 0) - h[1] * hs[0], s20 = H(2, 0) - h[2] * hs[0];
  const double s11 = H(1, 1) - h[1] * hs[1], s21 = H(2, 1) - h[2] * hs[1], s22 = H(2, 2) - h[2] * hs[2];
  const Vec3 b = g.head<3>() - hs * g[3];
  const Vec3 r0(s00, s10, s20), r1(s10, s11, s21), r2(s20, s21, s22);
  const Vec3 c0 = r1.cross(r2), c1 = r2.cross(r0), c2 = r0.cross(r1);
  const Vec3 yr = (c0 * b[0] + c1 * b[1] + c2 * b[2]) / r0.dot(c0);
  Eigen::Vector4d y;
  y.head<3>() = yr;   // (not a comma initializer: see nearest_tangent_root)
  y[3] = (g[3] - h.dot(yr)) * i33;
  return y;
}

// damped_tangent_point's iteration, cheaper, for the calls where only its decision matters. Where OpenSim's iteration
// ends certified (certified_basin, at the round's start), the result is the closed-form root nearest its x
// (nearest_tangent_root), which does not depend on the iterates' last bits: only on which root, and on the round's
// decision to certify. So the rounds here take shortcuts that round differently — 1/a² taken once (products instead
// of the residuals' six divisions), J·Jᵀ from J's structure, the damped system by solve_damped instead of the 4×4
// cofactor inverse, the doubling's last accepted point kept instead of stepping back and evaluating again, pc² instead
// of pc — but take every decision OpenSim's iteration takes, in the same order (the damping trials, the doubling,
// the stop at ssq ≤ 1e-8, h and g of certified_basin, pc > 0.1). The iterates stay within rounding of
// OpenSim's (each round moves toward the root, so differences do not grow), so each decision is the same unless it
// is within rounding of going the other way: any decision within kQuickMargin (relative) of its threshold gives up.
// Returns true, with x at the closed-form root, where it reaches the round damped_tangent_point certifies; false,
// with x untouched, anywhere else — OpenSim's iteration ends uncertified (its end point then enters the result, to
// the bit), a decision too close to call, no closed-form root — and the caller runs damped_tangent_point itself
// (0.15 % of the calls; the two agreed to the bit on 1.07 million random calls).
constexpr double kQuickMargin = 1e-7;
bool quick_tangent_point(Eigen::Vector4d& x_out, const Vec3& p, const Vec3& a2, const Vec3& vs, double vs4, bool near_surface) {
  const Vec3 ia2 = a2.cwiseInverse(), w = 2 * p.cwiseProduct(ia2);
  auto residuals = [&](const Eigen::Vector4d& y) {
    const Vec3 r = y.head<3>();
    const double s = r.cwiseProduct(ia2).dot(r);
    return Eigen::Vector4d(vs.dot(r) + vs4, s - 1, 2 * s + y[3], w.dot(r) + y[3]);
  };
  auto close = [](double a, double b) { return !(std::abs(a - b) > kQuickMargin * std::max(std::abs(a), std::abs(b))); };
  Eigen::Vector4d x = x_out, e = residuals(x);
  double ssq = e.squaredNorm(), ssq_old = ssq, alpha = 0.01;
  const Vec3 p_unit = unit<double>(p);
  for (int outer = 0; outer < 50; ++outer) {
    if (close(ssq, 1e-8) || !(ssq > 1e-8)) return false;   // (OpenSim's iteration ends uncertified)
    bool certify = false;   // (the decisions of certified_basin)
    const double gate = near_surface ? kCertifyBelow : kAffineBelow;
    if (close(ssq, gate)) return false;
    if (ssq < gate) {
      const BasinBounds b = basin_bounds(Vec3(2 * x.head<3>().cwiseProduct(ia2)), w, e, vs, ia2, near_surface);
      if (!std::isfinite(b.h.lhs + b.h.rhs) || close(b.h.lhs, b.h.rhs)) return false;
      certify = b.h.lhs <= b.h.rhs;
      if (certify && !near_surface) {
        if (!std::isfinite(b.g.lhs + b.g.rhs) || close(b.g.lhs, b.g.rhs)) return false;
        certify = b.g.lhs <= b.g.rhs;
      }
    }
    if (certify) {
      if (!nearest_tangent_root(x, p, a2, vs, vs4)) return false;
      x_out = x;
      return true;
    }
    // pc = cos(p − r, p) enters only as pc > 0.1 and pc¹⁰⁰ = (pc²)⁵⁰: pc² = (u·p̂)²/|u|², no square root.
    const Vec3 rr = x.head<3>(), u = p - rr;
    const double uu = u.squaredNorm(), up = u.dot(p_unit), pc2 = up * up / uu;
    if (!(uu > 1e-30) || close(pc2, 0.01)) return false;
    const double pc4 = pc2 * pc2, pc8 = pc4 * pc4, pc16 = pc8 * pc8, pc32 = pc16 * pc16;
    const double pc100 = pc32 * pc32 * pc32 * pc4;
    const double dd = up > 0 && pc2 > 0.01 ? 1 - pc100 : 1.0;
    // J's rows are (vs_i, 2q_i, 4q_i, w_i) and (0, 0, 1, 1), q = r/a², so g = −J·e and H = J·Jᵀ take these forms.
    const Vec3 q = rr.cwiseProduct(ia2);
    Eigen::Vector4d g;
    Eigen::Matrix4d H = Eigen::Matrix4d::Zero();   // (solve_damped reads the lower triangle)
    for (int i = 0; i < 3; ++i) {
      g[i] = -(vs[i] * e[0] + 2 * q[i] * e[1] + 4 * q[i] * e[2] + w[i] * e[3]);
      for (int j = 0; j <= i; ++j) H(i, j) = vs[i] * vs[j] + 20 * q[i] * q[j] + w[i] * w[j];
      H(3, i) = 4 * q[i] + w[i];
    }
    g[3] = -(e[2] + e[3]);
    H(3, 3) = 2;
    const Eigen::Vector4d diag = H.diagonal();
    Eigen::Vector4d v = Eigen::Vector4d::Zero();
    int k = 0;
    for (; ssq >= ssq_old && k < 1000; ++k) {
      for (int i = 0; i < 4; ++i) H(i, i) = diag[i] * (1 + alpha);
      v = (dd / 16.0) * solve_damped(H, g);
      x += v;
      e = residuals(x);
      ssq_old = ssq;
      ssq = e.squaredNorm();
      if (close(ssq, ssq_old) || !std::isfinite(ssq)) return false;
      alpha *= 4;
    }
    if (k == 1000) return false;
    alpha /= 8;
    double fakt = 0.5;
    Eigen::Vector4d x_last = x, e_last = e;
    for (k = 0; ssq <= ssq_old && k < 1000; ++k) {
      fakt *= 2;
      x_last = x, e_last = e;
      x += fakt * v;
      e = residuals(x);
      ssq_old = ssq;
      ssq = e.squaredNorm();
      if (close(ssq, ssq_old) || !std::isfinite(ssq)) return false;
    }
    if (k == 1000) return false;
    x = x_last, e = e_last;   // (OpenSim steps back, x −= fakt·v, and evaluates again)
    ssq = e.squaredNorm();
    ssq_old = ssq;
  }
  return false;
}

// The fan: the sum of the unit vectors from 298 points along the segment r1 → r1 + d to their closest points on
// the surface (a point whose Newton does not converge contributes from the origin, as in OpenSim).
// Neighbouring samples are close, so each Newton starts from the previous samples' roots (solve_fan_roots); the
// root on (−min a², ∞) is unique, so it is the one OpenSim's cold start finds (see ellipsoid_parameter).
// `portable`: by the four-lane versions of its loops whatever the processor (the test that every version gives the
// same bits compares them with the version the processor picks).
Vec3 fan_sum(const Vec3& s, const Vec3& r1, const Vec3& d, bool portable = false);
template <int N>
WrapVec3<WrapDualN<N>> fan_sum(const WrapVec3<WrapDualN<N>>& s, const WrapVec3<WrapDualN<N>>& r1, const WrapVec3<WrapDualN<N>>& d,
                               bool portable = false);

// The fan's closest points. Sample k's parameter t is the root of G(t) = Σ(aᵢqᵢ/(t+aᵢ²))² − 1 (q = r1 + τ_k·d),
// found by Newton on G rather than on Eberly's polynomial F = −G·P²Q²R²: the same root, but G is convex and strictly
// decreasing on (−min a², ∞), with no near-double root near the interior's medial surface, so the step size bounds
// the error (below). t(τ) is smooth along the segment, so each Newton starts from a quintic extrapolation of the six
// roots before it (error O(h⁶), h = 1/300) and mostly needs one step. A sample's Newton depends on the roots
// before it, so the 298 samples are cut into eight runs solved side by side in SIMD lanes, two samples of each run
// at a time (fan_pair_step): independent chains the processor overlaps instead of waiting on each division in
// turn. Where the runs begin, and which roots a guess is made from, are choices: the same
// roots, each converged to machine precision from its own start, so a different cut moves results by rounding
// only (eight runs instead of four moved lengths by ≤ 2.1e-15 m, moment arms by ≤ 5e-14 m/rad over the
// glenohumeral sweep and by ≤ 1.4e-12 m/rad, 4e-13 of its value, over 18,000 random poses).
// A root depends on its own run alone (a lane's Newton stops when its own step is small, whatever the lanes beside
// it do), so the runs can share vectors any way: eight lanes in one AVX-512 vector, or two vectors of four
// elsewhere, give the same bits.
// The roots go to a table first; the unit vectors (and, for moment arms, their Jacobians) are then summed over
// the table eight samples at a time, without branches.
constexpr int kFanCount = kFanSamples - 2;   // samples k = 1 … 298 at τ = k/300, stored at index k − 1
constexpr int kFanPadded = (kFanCount + 7) / 8 * 8;   // whole groups of eight
constexpr std::array<double, kFanPadded> kFanTau = [] {
  std::array<double, kFanPadded> tau{};
  for (int i = 0; i < kFanPadded; ++i) tau[static_cast<std::size_t>(i)] = static_cast<double>(i + 1) / kFanSamples;
  return tau;
}();
// The fan's eight runs (solve_fan_roots): the first kFanCount % 8 one sample longer than the rest, so that they all
// end at the same step but the last. Run r holds the samples kFanRunStart[r] + step, step < kFanRunEnd[r] − start.
constexpr int kFanRuns = 8;
constexpr int kFanShortRun = kFanCount / kFanRuns, kFanLongRuns = kFanCount % kFanRuns;
constexpr int kFanSteps = kFanShortRun + (kFanLongRuns > 0 ? 1 : 0);
constexpr std::array<double, kFanRuns> kFanRunStart = [] {
  std::array<double, kFanRuns> start{};
  for (int r = 0; r < kFanRuns; ++r) start[static_cast<std::size_t>(r)] = r * kFanShortRun + (r < kFanLongRuns ? r : kFanLongRuns);
  return start;
}();
constexpr std::array<double, kFanRuns> kFanRunEnd = [] {
  std::array<double, kFanRuns> end{};
  for (int r = 0; r < kFanRuns; ++r) end[static_cast<std::size_t>(r)] = kFanRunStart[static_cast<std::size_t>(r)] + kFanShortRun + (r < kFanLongRuns ? 1 : 0);
  return end;
}();
// The runs' sample positions τ by step (the same divisions as kFanTau, done at compile time; past a run's end a
// harmless position that is never read).
constexpr std::array<std::array<double, kFanRuns>, kFanSteps> kFanStepTau = [] {
  std::array<std::array<double, kFanRuns>, kFanSteps> tau{};
  for (int step = 0; step < kFanSteps; ++step)
    for (int r = 0; r < kFanRuns; ++r)
      tau[static_cast<std::size_t>(step)][static_cast<std::size_t>(r)] =
          (kFanRunStart[static_cast<std::size_t>(r)] + step + 1) / kFanSamples;
  return tau;
}();
struct FanRoots {
  std::array<double, kFanPadded> t;          // the root where solved, else 0 (harmless in the sums' loops)
  std::array<double, kFanPadded> solved;     // 1 where t is the root, else 0
  std::array<double, kFanPadded> counts;     // 1 where the sample is summed here (solved or unsolved), else 0
  int special;                               // how many samples lie on a coordinate plane (closest_point's special
  std::array<short, kFanCount> special_sample;   // case, summed apart): usually none; those samples, in order
};

// Four or eight samples at a time in GCC vector types (D4: SSE2 pairs in the default version, AVX2 registers where
// the processor has them; D8: AVX-512 registers). The helpers taking and returning them are always inlined, so no
// call passes a vector and the ABI note GCC gives for them does not apply.
#pragma GCC diagnostic ignored "-Wpsabi"
using D4 = double __attribute__((vector_size(32)));
using M4 = long __attribute__((vector_size(32)));   // lane masks of D4 comparisons (−1 true, 0 false)
using D8 = double __attribute__((vector_size(64)));
using M8 = long __attribute__((vector_size(64)));
inline D4 splat(double x) { return D4{x, x, x, x}; }
[[gnu::always_inline]] inline D4 load4(const double* p) {
  D4 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
[[gnu::always_inline]] inline D4 sqrt4(const D4& x) {
  D4 r;
  for (int i = 0; i < 4; ++i) r[i] = __builtin_sqrt(x[i]);
  return r;
}

// The roots' lanes, W of them (V their values, M their masks). Written so that every mask is one comparison, or a
// comparison with masks already made: GCC 12 turns the and/or of two 8-lane comparisons into scalar code lane by
// lane, so two conditions are joined as one comparison of a max or min (the sign of a difference of doubles is that
// of the difference, so max(a − b, c − d) ≤ 0 is exactly a ≤ b and c ≤ d).
template <int W>
struct FanLaneTypes;
template <>
struct FanLaneTypes<4> {
  using V = D4;
  using M = M4;
};
template <>
struct FanLaneTypes<8> {
  using V = D8;
  using M = M8;
};
// |x| by clearing the sign bits: one AND, where a select on x < 0 is three instructions (575 → 555 ns for one fan's
// roots). The two differ only in the sign of a zero, which no use here can tell.
template <class V>
[[gnu::always_inline]] inline V lanes_abs(const V& x) {
  using M = decltype(x < x);
  return reinterpret_cast<V>(reinterpret_cast<M>(x) & (M{} + std::numeric_limits<long>::max()));   // (all bits but the sign)
}
template <class V>
[[gnu::always_inline]] inline V lanes_max(const V& a, const V& b) { return a < b ? b : a; }   // std::max, lane by lane
template <class V>
[[gnu::always_inline]] inline V lanes_min(const V& a, const V& b) { return b < a ? b : a; }   // std::min, lane by lane
// Whether every lane / some lane of a mask is true. Eight lanes (only in the AVX-512 version, where these are
// inlined) by one test of the mask: GCC's own reduction moves all eight lanes to scalar registers, 22 instructions,
// and the roots' loop takes three of these per pair of samples (one fan's roots: 575 → 525 ns).
[[gnu::always_inline]] inline bool lanes_all(const M4& m) { return ((m[0] & m[1]) & (m[2] & m[3])) != 0; }
[[gnu::always_inline]] inline bool lanes_any(const M4& m) { return ((m[0] | m[1]) | (m[2] | m[3])) != 0; }
// (Not always_inline: a function with a target cannot be forced into the templates above it, which have none; GCC
// inlines it once they are inlined into the AVX-512 version.)
[[gnu::target("arch=x86-64-v4")]] inline bool lanes_all(const M8& m) {
  return _mm512_test_epi64_mask(reinterpret_cast<__m512i>(m), reinterpret_cast<__m512i>(m)) == 0xFF;
}
[[gnu::target("arch=x86-64-v4")]] inline bool lanes_any(const M8& m) {
  return _mm512_test_epi64_mask(reinterpret_cast<__m512i>(m), reinterpret_cast<__m512i>(m)) != 0;
}
template <class V>
[[gnu::always_inline]] inline V lanes_load(const double* p) {
  V v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

// Newton on G from t, lane by lane, for C vectors of lanes at once (a pair's two samples: independent chains the
// processor overlaps), until each lane has taken a small step; a lane keeps its t from then on, so its root does
// not depend on the lanes beside it, in its vector or the other. `slack` ≤ 0 marks a lane done: set it ≤ 0
// beforehand for lanes that are not to be solved (they step along on a harmless point and are not read); > 0
// after the loop: not converged.
template <class V, int C>
[[gnu::always_inline]] inline void fan_newton(const Vec3& sv, const double* a2, double pole, const V (&qn)[C][3], const V (&lo)[C], V (&t)[C],
                                              V (&slack)[C]) {
  using M = decltype(t[0] < t[0]);
  for (int it = 0; it < 60; ++it) {
    for (int c = 0; c < C; ++c) {
      const V s0 = t[c] + a2[0], s1 = t[c] + a2[1], s2 = t[c] + a2[2];
      // G and G' times powers of P = s0·s1·s2, so that the step takes one division: with pᵢ = P/sᵢ and
      // Aᵢ = aᵢqᵢpᵢ (= gᵢ·P), G·P² = ΣAᵢ² − P² and (−G'/2)·P³ = ΣAᵢ²pᵢ.
      const V p0 = s1 * s2, p1 = s0 * s2, p2 = s0 * s1, P = s0 * p0;
      const V A0 = sv[0] * qn[c][0] * p0, A1 = sv[1] * qn[c][1] * p1, A2 = sv[2] * qn[c][2] * p2;
      // (Summed in pairs: the two halves of G·P² are ready together, one addition sooner.)
      const V GP2 = (A0 * A0 + A1 * A1) + (A2 * A2 - P * P);
      const V HP3 = A0 * A0 * p0 + A1 * A1 * p1 + A2 * A2 * p2;
      const V dt = -(GP2 * (0.5 * P)) / HP3;
      // An overshoot from the right is held at the midpoint between the bound and t (G is convex, so from
      // there on Newton climbs monotonically).
      const V next = t[c] - dt, mid = 0.5 * (t[c] + lo[c]);
      // Quadratic convergence with |G''/2G'| ≤ 1.5/(t − pole): after a step below 1e-8·(t − pole) the error is
      // below 1.5e-16·(t − pole), i.e. every t + aᵢ² to machine precision. Done: that step, not held at the
      // midpoint. (A NaN step stays NaN here and never counts as done.)
      const V step_slack = lanes_max<V>(lanes_abs<V>(dt) - 1e-8 * (t[c] - pole), mid - next);
      const M was_done = slack[c] <= 0;
      t[c] = was_done ? t[c] : lanes_max<V>(next, mid);
      slack[c] = was_done ? slack[c] : step_slack;
    }
    V worst = slack[0];
    for (int c = 1; c < C; ++c) worst = lanes_max<V>(worst, slack[c]);
    if (lanes_all(worst <= 0)) break;
  }
}

// W runs of the fan, one per lane: the last roots (newest first) and how many of them each lane has (up to 4);
// `uniform`: that count where every lane has the same (what the short way of fan_pair_step needs), else −1.
template <int W>
struct FanLanes {
  typename FanLaneTypes<W>::V h0, h1, h2, h3, h4, h5, known;
  int uniform;
};

// The guesses for the two samples k, k + 1 of a pair, from a lane's `known` last roots before k (h0 = t(k − 1),
// newest first): the polynomial through them (quintic at most) one step on, at k, and two steps on, at k + 1; else
// lo. So k + 1 does not wait for k's root, and a pair's two Newtons run side by side: each run is two chains, with
// no second warm-up. Quintic, not cubic: over random poses of both shoulder models the cubic's guess is off by
// more than the 1e-8 one Newton step absorbs for 42 % of the samples one step on (56 % two steps on), the
// quintic's for 6 % (11 %); the weights (up to 321 in sum) cost ~1e-13 of t in rounding, far below that.
// (The newest roots last: the critical path.)
template <class V>
[[gnu::always_inline]] inline V extrapolate_one(int known, const V& h0, const V& h1, const V& h2, const V& h3, const V& h4, const V& h5, const V& lo) {
  switch (known) {
    case 6: return 6 * h0 - ((15 * h1 - 20 * h2) + (15 * h3 - 6 * h4 + h5));
    case 5: return 5 * h0 - ((10 * h1 - 10 * h2) + (5 * h3 - h4));
    case 4: return 4 * h0 - (6 * h1 - 4 * h2 + h3);
    case 3: return 3 * h0 - (3 * h1 - h2);
    case 2: return 2 * h0 - h1;
    case 1: return h0;
    default: return lo;
  }
}
template <class V>
[[gnu::always_inline]] inline V extrapolate_two(int known, const V& h0, const V& h1, const V& h2, const V& h3, const V& h4, const V& h5, const V& lo) {
  switch (known) {
    case 6: return 21 * h0 - ((70 * h1 - 105 * h2) + (84 * h3 - 35 * h4 + 6 * h5));
    case 5: return 15 * h0 - ((40 * h1 - 45 * h2) + (24 * h3 - 5 * h4));
    case 4: return 10 * h0 - (20 * h1 - 15 * h2 + 4 * h3);
    case 3: return 6 * h0 - (8 * h1 - 3 * h2);
    case 2: return 3 * h0 - 2 * h1;
    case 1: return h0;
    default: return lo;
  }
}
// The guess of sample k + c of the pair from each lane's own count (the long way: counts differ between lanes).
template <class V>
[[gnu::always_inline]] inline V extrapolate_by_lane(int c, const V& known, const FanLanes<static_cast<int>(sizeof(V) / sizeof(double))>& L,
                                                    const V& lo) {
  const auto at = [&](int k) __attribute__((always_inline)) {
    return c == 0 ? extrapolate_one<V>(k, L.h0, L.h1, L.h2, L.h3, L.h4, L.h5, lo) : extrapolate_two<V>(k, L.h0, L.h1, L.h2, L.h3, L.h4, L.h5, lo);
  };
  return known >= 6 ? at(6) : known == 5 ? at(5) : known == 4 ? at(4) : known == 3 ? at(3) : known == 2 ? at(2) : known == 1 ? at(1) : lo;
}

// The bookkeeping of one of a pair's samples (step `step`, lanes' roots t where `newton` and converged): history,
// count, the table, and OpenSim's own (cold, Eberly) iteration where the warm Newton did not end. A lane's count
// restarts from nothing after a sample it did not solve.
template <int W>
[[gnu::always_inline]] inline void record_fan_sample(FanLanes<W>& L, int first_run, int step, const typename FanLaneTypes<W>::V& t,
                                                     const typename FanLaneTypes<W>::V& slack, const typename FanLaneTypes<W>::M& newton,
                                                     const typename FanLaneTypes<W>::V (&q)[3], const Vec3& sv, FanRoots& roots) {
  using V = typename FanLaneTypes<W>::V;
  using M = typename FanLaneTypes<W>::M;
  const M solved = (newton ? slack : V{} + 1.0) <= 0;
  L.h5 = solved ? L.h4 : L.h5, L.h4 = solved ? L.h3 : L.h4, L.h3 = solved ? L.h2 : L.h3, L.h2 = solved ? L.h1 : L.h2, L.h1 = solved ? L.h0 : L.h1, L.h0 = solved ? t : L.h0;
  const V more = L.known + 1.0;
  L.known = solved ? (more < 6.0 ? more : V{} + 6.0) : V{};
  for (int l = 0; l < W; ++l) {
    const std::size_t run = static_cast<std::size_t>(first_run + l);
    const int i = static_cast<int>(kFanRunStart[run]) + step;
    if (i >= static_cast<int>(kFanRunEnd[run])) continue;
    const std::size_t ii = static_cast<std::size_t>(i);
    if (!newton[l]) {
      roots.special_sample[static_cast<std::size_t>(roots.special++)] = static_cast<short>(i);
      roots.t[ii] = roots.solved[ii] = roots.counts[ii] = 0.0;
      continue;
    }
    if (solved[l]) {
      roots.t[ii] = t[l];
      continue;
    }
    const double x = q[0][l], y = q[1][l], z = q[2][l];
    double root = 0;
    if (ellipsoid_parameter(sv[0], sv[1], sv[2], x, y, z, root)) {
      double dF;
      root -= eberly_polynomial<double>(root, sv[0], sv[1], sv[2], x, y, z, dF) / dF;
      roots.t[ii] = root;
    } else {   // c stays at the origin: counted, with zero reciprocals
      roots.t[ii] = roots.solved[ii] = 0.0;
    }
  }
}

// One pair of steps (samples 2·pair and 2·pair + 1 of each run) of W runs (bank b: runs W·b … W·b + W − 1) into
// the table.
template <int W>
[[gnu::always_inline]] inline void fan_pair_step(FanLanes<W>& L, int bank, int pair, const Vec3& sv, const double* a2, double pole,
                                                 const Vec3& r1, const Vec3& d, FanRoots& roots) {
  using V = typename FanLaneTypes<W>::V;
  using M = typename FanLaneTypes<W>::M;
  const int first_run = W * bank, first_step = 2 * pair;
  V q[2][3], aq[2][3], plane_distance[2];
  for (int c = 0; c < 2; ++c) {
    const V tau = lanes_load<V>(&kFanStepTau[static_cast<std::size_t>(first_step + c)][static_cast<std::size_t>(first_run)]);
    for (int i = 0; i < 3; ++i) q[c][i] = r1[i] + tau * d[i], aq[c][i] = lanes_abs<V>(q[c][i]);
    plane_distance[c] = lanes_min<V>(lanes_min<V>(aq[c][0], aq[c][1]), aq[c][2]);   // on a coordinate plane: ≤ kRoundoff
  }
  const V inf = V{} + std::numeric_limits<double>::infinity();
  // At the root every term of G is at most 1, so t ≥ aᵢ|qᵢ| − aᵢ² for each i: a bound > −min a² (q is off the
  // coordinate planes) where G ≥ 0, from which Newton climbs monotonically to the root.
  // The short way, nearly every pair: every lane with the same count of roots before it (the warm-up of all
  // runs is in step), both samples in its run and off the coordinate planes, and every lane's Newton finishing.
  // It computes what the long way below computes there (the same guesses, the same Newton), without its selects
  // and lane by lane writes: the fan's loop is bound by the instructions it issues as much as by its divisions.
  V lo[2], t[2], slack[2];
  M newton[2];
  if (L.uniform >= 0 && first_step + 1 < kFanShortRun && !lanes_any(lanes_min<V>(plane_distance[0], plane_distance[1]) <= kRoundoff))
      [[likely]] {
    for (int c = 0; c < 2; ++c)
      lo[c] = lanes_max<V>(lanes_max<V>(sv[0] * aq[c][0] - a2[0], sv[1] * aq[c][1] - a2[1]), sv[2] * aq[c][2] - a2[2]);
    const V guess[2] = {extrapolate_one<V>(L.uniform, L.h0, L.h1, L.h2, L.h3, L.h4, L.h5, lo[0]),
                        extrapolate_two<V>(L.uniform, L.h0, L.h1, L.h2, L.h3, L.h4, L.h5, lo[1])};
    for (int c = 0; c < 2; ++c) {
      t[c] = guess[c] > lo[c] ? guess[c] : lo[c];   // (also when the guess is NaN)
      slack[c] = inf;
    }
    fan_newton<V, 2>(sv, a2, pole, q, lo, t, slack);
    if (lanes_all(lanes_max<V>(slack[0], slack[1]) <= 0)) [[likely]] {
      L.h5 = L.h3, L.h4 = L.h2, L.h3 = L.h1, L.h2 = L.h0, L.h1 = t[0], L.h0 = t[1];
      L.uniform = L.uniform < 4 ? L.uniform + 2 : 6;
      for (int c = 0; c < 2; ++c)
        for (int l = 0; l < W; ++l)
          roots.t[static_cast<std::size_t>(kFanRunStart[static_cast<std::size_t>(first_run + l)]) + static_cast<std::size_t>(first_step + c)] =
              t[c][l];
      return;
    }
    L.known = V{} + static_cast<double>(L.uniform);   // (what every lane's count was)
    newton[0] = newton[1] = ~M{};   // (every lane)
  } else {
    if (L.uniform >= 0) L.known = V{} + static_cast<double>(L.uniform);
    // The long way: the warm-up of each run, its last pair, samples on a coordinate plane.
    const V end = lanes_load<V>(&kFanRunEnd[static_cast<std::size_t>(first_run)]);
    V qn[2][3];
    for (int c = 0; c < 2; ++c) {
      const V index = lanes_load<V>(&kFanRunStart[static_cast<std::size_t>(first_run)]) + static_cast<double>(first_step + c);   // (exact)
      // Solved by Newton: in its run (index < end) and off the coordinate planes (plane_distance > kRoundoff).
      newton[c] = lanes_max<V>(index - end, kRoundoff - plane_distance[c]) < 0;
      // A lane past its run's end or on a coordinate plane steps along on a harmless point (half-way to the
      // surface along the axes) and is not read.
      for (int i = 0; i < 3; ++i) qn[c][i] = newton[c] ? q[c][i] : V{} + 0.5 * sv[i];
      lo[c] = lanes_max<V>(lanes_max<V>(sv[0] * lanes_abs<V>(qn[c][0]) - a2[0], sv[1] * lanes_abs<V>(qn[c][1]) - a2[1]),
                           sv[2] * lanes_abs<V>(qn[c][2]) - a2[2]);
      const V guess = extrapolate_by_lane<V>(c, newton[c] ? L.known : V{}, L, lo[c]);
      t[c] = guess > lo[c] ? guess : lo[c];   // (also when the guess is NaN)
      slack[c] = newton[c] ? inf : V{} - 1.0;
    }
    fan_newton<V, 2>(sv, a2, pole, qn, lo, t, slack);
  }
  for (int c = 0; c < 2; ++c) record_fan_sample<W>(L, first_run, first_step + c, t[c], slack[c], newton[c], q[c], sv, roots);
  L.uniform = lanes_all(L.known == L.known[0]) ? static_cast<int>(L.known[0]) : -1;
}

// The roots of the table: the eight runs side by side, as W-lane vectors (8 / W of them) stepped in turn, two
// samples of each run at a time. Each run's Newtons wait for its last pair's roots (the guesses), so one run's
// pairs form a chain of dependent divisions; the processor overlaps the runs' and the pairs' chains.
static_assert(kFanSteps % 2 == 0, "whole pairs of steps");
template <int W>
[[gnu::always_inline]] inline void fan_roots(const Vec3& sv, const Vec3& r1, const Vec3& d, FanRoots& roots) {
  using V = typename FanLaneTypes<W>::V;
  constexpr int kBanks = kFanRuns / W;
  const double a2[3] = {sv[0] * sv[0], sv[1] * sv[1], sv[2] * sv[2]};
  const double pole = -std::min({a2[0], a2[1], a2[2]});
  // Every sample is taken as solved and counted, the padding as neither; the rare samples that are not are
  // rewritten by record_fan_sample (filling the weights whole is cheaper than writing them lane by lane).
  for (int i = 0; i < kFanPadded; ++i) {
    const std::size_t ii = static_cast<std::size_t>(i);
    roots.solved[ii] = roots.counts[ii] = i < kFanCount ? 1.0 : 0.0;
  }
  for (int i = kFanCount; i < kFanPadded; ++i) roots.t[static_cast<std::size_t>(i)] = 0.0;
  roots.special = 0;
  // Lane state stays in registers: the lanes are built and updated with vector operations (writing one lane of a
  // vector and then reading it whole would stall on the store).
  FanLanes<W> lanes[kBanks];
  for (auto& l : lanes) l = FanLanes<W>{V{}, V{}, V{}, V{}, V{}, V{}, V{}, 0};
  for (int pair = 0; pair < kFanSteps / 2; ++pair)
    for (int b = 0; b < kBanks; ++b) fan_pair_step<W>(lanes[b], b, pair, sv, a2, pole, r1, d, roots);
  std::sort(roots.special_sample.begin(), roots.special_sample.begin() + roots.special);   // (found run by run)
}
// (The AVX2 and default versions of these three go unused in a build for x86-64-v4, which always takes the first.)
[[gnu::target("arch=x86-64-v4")]] void solve_fan_roots(const Vec3& sv, const Vec3& r1, const Vec3& d, FanRoots& roots) {
  fan_roots<8>(sv, r1, d, roots);
}
[[maybe_unused]] [[gnu::target("avx2")]] void solve_fan_roots(const Vec3& sv, const Vec3& r1, const Vec3& d, FanRoots& roots) { fan_roots<4>(sv, r1, d, roots); }
void portable_fan_roots(const Vec3& sv, const Vec3& r1, const Vec3& d, FanRoots& roots) { fan_roots<4>(sv, r1, d, roots); }
[[maybe_unused]] [[gnu::target("default")]] void solve_fan_roots(const Vec3& sv, const Vec3& r1, const Vec3& d, FanRoots& roots) {
  portable_fan_roots(sv, r1, d, roots);
}

// The sums over the table, in groups of eight samples. Lane j of a running sum adds the samples 8g + j in turn,
// and the lanes are added pairwise at the end. With AVX-512 a group is one register (V = D8); otherwise (V = D4)
// the four-lane loop runs twice, over the groups' first and second halves, and the two halves' lanes are added in
// the same pairs (GCC 12 would lower a 64-byte vector's comparisons for AVX2 lane by lane in scalar code). Each
// lane does the same operations in the same order either way, and the file is built without floating-point
// contraction (so the AVX-512 version has no fused multiply-adds the others lack): every version gives the same
// bits. Where a sample does not count its weights are zero: `solved` (1 or 0) zeroes its reciprocals (c at the
// origin), and 1/n is zeroed for padding, special cases and c at q.

// What the sums need of V beyond arithmetic (V = D8 or D4).
template <class V>
struct Lanes8;
template <>
struct Lanes8<D8> {
  static D8 splat(double x) { return D8{x, x, x, x, x, x, x, x}; }
  static D8 load(const double* p) {
    D8 v;
    std::memcpy(&v, p, sizeof v);
    return v;
  }
  static D8 sqrt(const D8& x) {
    D8 r;
    for (int i = 0; i < 8; ++i) r[i] = __builtin_sqrt(x[i]);
    return r;
  }
  // where x ≥ y: a, else b
  static D8 select_at_least(const D8& x, const D8& y, const D8& a, const D8& b) { return x >= y ? a : b; }
};
template <>
struct Lanes8<D4> {
  static D4 splat(double x) { return ::cuffwatch::model::splat(x); }
  static D4 load(const double* p) { return load4(p); }
  static D4 sqrt(const D4& x) { return sqrt4(x); }
  static D4 select_at_least(const D4& x, const D4& y, const D4& a, const D4& b) { return x >= y ? a : b; }
};
// The lanes' sum of a running sum: one D8, or the two D4 halves.
inline double lanes_total(const D8& x) { return ((x[0] + x[1]) + (x[2] + x[3])) + ((x[4] + x[5]) + (x[6] + x[7])); }
inline double lanes_total(const D4& lo, const D4& hi) { return ((lo[0] + lo[1]) + (lo[2] + lo[3])) + ((hi[0] + hi[1]) + (hi[2] + hi[3])); }

// One group of eight samples: q, the reciprocals 1/(t + aᵢ²) (0 unless solved), u = c − q and 1/|u| (0 where
// the sample does not count).
template <class V>
struct FanGroup {
  V q[3], inv[3], u[3], inv_n;
};
template <class V>
[[gnu::always_inline]] inline FanGroup<V> fan_group(const double* a2, const Vec3& r1, const Vec3& d, const FanRoots& roots, int k) {
  using L = Lanes8<V>;
  FanGroup<V> g;
  const V tau = L::load(&kFanTau[static_cast<std::size_t>(k)]), t = L::load(&roots.t[static_cast<std::size_t>(k)]);
  const V solved = L::load(&roots.solved[static_cast<std::size_t>(k)]), counts = L::load(&roots.counts[static_cast<std::size_t>(k)]);
  const V s0 = t + a2[0], s1 = t + a2[1], s2 = t + a2[2];
  const V r = solved / (s0 * s1 * s2);   // t is the root or 0: every s > 0
  g.inv[0] = s1 * s2 * r, g.inv[1] = s0 * s2 * r, g.inv[2] = s0 * s1 * r;
  V nn = L::splat(0.0);
  for (int i = 0; i < 3; ++i) {
    g.q[i] = r1[i] + tau * d[i];
    g.u[i] = a2[i] * g.q[i] * g.inv[i] - g.q[i];
    nn += g.u[i] * g.u[i];
  }
  const V n = L::sqrt(nn), one = L::splat(1.0), zero = L::splat(0.0), eps = L::splat(std::numeric_limits<double>::epsilon());
  g.inv_n = L::select_at_least(n, eps, counts, zero) / L::select_at_least(n, eps, n, one);
  return g;
}

// Σ unit(c − q) over the table's solved and unsolved samples (special cases are added by the caller): the
// running sums of the samples 8g + offset + lane.
template <class V>
[[gnu::always_inline]] inline void add_units(const Vec3& sv, const Vec3& r1, const Vec3& d, const FanRoots& roots, int offset, V (&acc)[3]) {
  using L = Lanes8<V>;
  const double a2[3] = {sv[0] * sv[0], sv[1] * sv[1], sv[2] * sv[2]};
  for (int i = 0; i < 3; ++i) acc[i] = L::splat(0.0);
  for (int k = offset; k < kFanPadded; k += 8) {
    const FanGroup<V> g = fan_group<V>(a2, r1, d, roots, k);
    for (int i = 0; i < 3; ++i) acc[i] += g.u[i] * g.inv_n;
  }
}
[[gnu::target("arch=x86-64-v4")]] Vec3 fan_unit_sum(const Vec3& sv, const Vec3& r1, const Vec3& d, const FanRoots& roots) {
  D8 acc[3];
  add_units<D8>(sv, r1, d, roots, 0, acc);
  return Vec3(lanes_total(acc[0]), lanes_total(acc[1]), lanes_total(acc[2]));
}
[[gnu::always_inline]] inline Vec3 unit_sum_in_halves(const Vec3& sv, const Vec3& r1, const Vec3& d, const FanRoots& roots) {
  D4 lo[3], hi[3];
  add_units<D4>(sv, r1, d, roots, 0, lo);
  add_units<D4>(sv, r1, d, roots, 4, hi);
  return Vec3(lanes_total(lo[0], hi[0]), lanes_total(lo[1], hi[1]), lanes_total(lo[2], hi[2]));
}
[[maybe_unused]] [[gnu::target("avx2")]] Vec3 fan_unit_sum(const Vec3& sv, const Vec3& r1, const Vec3& d, const FanRoots& roots) {
  return unit_sum_in_halves(sv, r1, d, roots);
}
Vec3 portable_fan_unit_sum(const Vec3& sv, const Vec3& r1, const Vec3& d, const FanRoots& roots) {
  return unit_sum_in_halves(sv, r1, d, roots);
}
[[maybe_unused]] [[gnu::target("default")]] Vec3 fan_unit_sum(const Vec3& sv, const Vec3& r1, const Vec3& d, const FanRoots& roots) {
  return portable_fan_unit_sum(sv, r1, d, roots);
}

// The same sum, with Σ ∂unit/∂q in `all` and Σ τ·∂unit/∂q in `toward_r2`. Per sample, with e = u/n (u = c − q),
// α = a²/(t+a²), v = a²q/(t+a²)² and H = Σgᵢ²/(t+aᵢ²) (g = aq/(t+a²)): the implicit function theorem gives
// ∂t/∂q = −G_q/G_t = v/H, so ∂c/∂q = diag(α) − v·vᵀ/H, and ∂e/∂q = (I − eeᵀ)(∂c/∂q − I)/n. c moves on the surface,
// whose normal e is, so eᵀ·∂c/∂q = 0 and
//   ∂e/∂q = (diag(α − 1) + e·eᵀ − v·vᵀ/H) / n,
// symmetric (it is minus the Hessian of the distance to the surface): six sums instead of nine, no projection.
// A sample whose Newton failed (c at the origin) has ∂c/∂q = 0: its reciprocals are 0, so α = 0 and v = 0, and
// the formula gives (eeᵀ − I)/n, its projection exactly.
//
// Each group is a chain of the divider's operations with products on either side: 1/P, then √(u·u), 1/n and
// 1/(n·H) (they need it), then the Jacobian sums. Done group by group, the chain of one group filled the
// processor's window and the divider and the multipliers took turns. Instead the groups go through three stages at
// once, each stage kFanLead groups ahead of the next (one ahead was 10 % slower, three no faster): stage A (the
// reciprocals, u, v, α − 1 and H), stage B (1/n and 1/(n·H)), stage C (e, the sums of e, ∂e and τ·∂e), handed
// over in a ring of groups on the stack. (With AVX-512's 32 registers the 15 running sums stay in registers; in
// the other versions they live in memory. Stage B writes back only its two reciprocals: e written there was slower.)
template <class V>
struct FanStages {
  static constexpr int kRing = 8;   // ≥ 2·kFanLead + 1, a power of two
  struct Group {
    V u[3], diag[3], v[3];   // u = c − q, α − 1, v
    V uu_inv_n;              // u·u; from stage B on 1/n (0 where the sample does not count)
    V H_v_scale;             // H; from stage B on 1/(n·H) (0 where unsolved)
  };
  Group ring[kRing];
};
constexpr int kFanLead = 2;
// The running sums of e, ∂e and τ·∂e (the upper triangle) over the samples 8g + offset + lane.
template <class V>
struct FanJacobianSums {
  V e[3], all[6], tau[6];
};
template <class V>
[[gnu::always_inline]] inline void add_unit_jacobians(const Vec3& sv, const Vec3& r1, const Vec3& d, const FanRoots& roots, int offset,
                                                      FanJacobianSums<V>& out) {
  using L = Lanes8<V>;
  using Stages = FanStages<V>;
  const double a2[3] = {sv[0] * sv[0], sv[1] * sv[1], sv[2] * sv[2]};
  constexpr int kUpper = 6;   // (0,0) (1,1) (2,2) (0,1) (0,2) (1,2)
  constexpr int kRow[kUpper] = {0, 1, 2, 0, 0, 1}, kCol[kUpper] = {0, 1, 2, 1, 2, 2};
  constexpr int kGroups = kFanPadded / 8;
  static_assert(Stages::kRing >= 2 * kFanLead + 1 && kGroups > 2 * kFanLead);
  Stages stages;
  V (&acc)[3] = out.e;
  V (&acc_all)[kUpper] = out.all;
  V (&acc_tau)[kUpper] = out.tau;
  for (int i = 0; i < 3; ++i) acc[i] = L::splat(0.0);
  for (int m = 0; m < kUpper; ++m) acc_all[m] = acc_tau[m] = L::splat(0.0);
  const auto group = [&](int g) __attribute__((always_inline)) -> typename Stages::Group& { return stages.ring[g % Stages::kRing]; };
  const auto stage_a = [&](int g) __attribute__((always_inline)) {
    const std::size_t k = static_cast<std::size_t>(8 * g + offset);
    typename Stages::Group& p = group(g);
    const V tau = L::load(&kFanTau[k]), t = L::load(&roots.t[k]), solved = L::load(&roots.solved[k]);
    const V s0 = t + a2[0], s1 = t + a2[1], s2 = t + a2[2];
    // (The loop is bound by its multiplications, so they are shared: s₀s₁ and s₂·r for the reciprocals, qᵢ/(t+aᵢ²)
    // for c and H. 62 → 51 per group; one fan's sums 495 → 461 ns.)
    const V s01 = s0 * s1, r = solved / (s01 * s2);   // t is the root or 0: every s > 0
    const V s2r = s2 * r;
    const V inv[3] = {s1 * s2r, s0 * s2r, s01 * r};
    V uu, H;
    for (int i = 0; i < 3; ++i) {
      const V q = r1[i] + tau * d[i];
      const V qi = q * inv[i], c = a2[i] * qi;
      p.u[i] = c - q;
      p.diag[i] = a2[i] * inv[i] - 1.0;
      p.v[i] = c * inv[i];
      const V uu_i = p.u[i] * p.u[i], H_i = p.v[i] * qi;   // (gᵢ²/(t+aᵢ²) = aᵢ²qᵢ²/(t+aᵢ²)³ = vᵢ·qᵢ/(t+aᵢ²))
      uu = i == 0 ? uu_i : uu + uu_i;
      H = i == 0 ? H_i : H + H_i;
    }
    p.uu_inv_n = uu;
    p.H_v_scale = H;
  };
  const auto stage_b = [&](int g) __attribute__((always_inline)) {
    const std::size_t k = static_cast<std::size_t>(8 * g + offset);
    typename Stages::Group& p = group(g);
    const V solved = L::load(&roots.solved[k]), counts = L::load(&roots.counts[k]);
    const V n = L::sqrt(p.uu_inv_n), one = L::splat(1.0), zero = L::splat(0.0), eps = L::splat(std::numeric_limits<double>::epsilon());
    const V inv_n = L::select_at_least(n, eps, counts, zero) / L::select_at_least(n, eps, n, one);
    p.uu_inv_n = inv_n;
    p.H_v_scale = inv_n / (p.H_v_scale + (1.0 - solved));   // (unsolved: H = 0 and v = 0)
  };
  const auto stage_c = [&](int g) __attribute__((always_inline)) {
    const typename Stages::Group& p = group(g);
    V e[3], en[3], vn[3];
    for (int i = 0; i < 3; ++i) {
      e[i] = p.u[i] * p.uu_inv_n;
      en[i] = e[i] * p.uu_inv_n;
      vn[i] = p.v[i] * p.H_v_scale;
      acc[i] += e[i];
    }
    for (int m = 0; m < kUpper; ++m) {
      const int i = kRow[m], j = kCol[m];
      V de = e[i] * en[j] - p.v[i] * vn[j];
      if (i == j) de += p.diag[i] * p.uu_inv_n;
      acc_all[m] += de;
      acc_tau[m] += acc_all[m];   // (Σ of the running sums: see below)
    }
  };
  // (Filled and drained apart, so that the steady loop has no branches.)
  for (int g = 0; g < 2 * kFanLead; ++g) {
    stage_a(g);
    if (g >= kFanLead) stage_b(g - kFanLead);
  }
  for (int g = 0; g + 2 * kFanLead < kGroups; ++g) {
    stage_a(g + 2 * kFanLead);
    stage_b(g + kFanLead);
    stage_c(g);
  }
  for (int g = kGroups - 2 * kFanLead; g < kGroups; ++g) {
    if (g + kFanLead < kGroups) stage_b(g + kFanLead);
    stage_c(g);
  }
  // Σ τ·∂e without a product per sample: lane j's samples are 8g + c − 1 (c = offset + j + 1), at τ = (8g + c)/300,
  // so with S = Σ ∂e and U = Σ_g (the running sum after group g) = Σ_g (G − g)·∂e_g, Σ τ·∂e = ((8G + c)·S − 8U)/300.
  V c;
  for (int l = 0; l < static_cast<int>(sizeof(V) / sizeof(double)); ++l) c[l] = static_cast<double>(8 * kGroups + offset + l + 1);
  for (int m = 0; m < kUpper; ++m) acc_tau[m] = (c * acc_all[m] - 8.0 * acc_tau[m]) / static_cast<double>(kFanSamples);
}
// The lanes' totals into the caller's sums (`total`: the lanes of one running sum, or of its two halves).
template <class F>
[[gnu::always_inline]] inline Vec3 jacobian_totals(F&& total, Mat3& all, Mat3& toward_r2) {
  constexpr int kRow[6] = {0, 1, 2, 0, 0, 1}, kCol[6] = {0, 1, 2, 1, 2, 2};
  for (int m = 0; m < 6; ++m) {
    const int i = kRow[m], j = kCol[m];
    all(i, j) = all(j, i) = total([](const auto& s) { return s.all; }, m);
    toward_r2(i, j) = toward_r2(j, i) = total([](const auto& s) { return s.tau; }, m);
  }
  return Vec3(total([](const auto& s) { return s.e; }, 0), total([](const auto& s) { return s.e; }, 1), total([](const auto& s) { return s.e; }, 2));
}
[[gnu::target("arch=x86-64-v4")]] Vec3 fan_unit_sum_with_jacobians(const Vec3& sv, const Vec3& r1, const Vec3& d, const FanRoots& roots,
                                                                 Mat3& all, Mat3& toward_r2) {
  FanJacobianSums<D8> sums;
  add_unit_jacobians<D8>(sv, r1, d, roots, 0, sums);
  return jacobian_totals([&](auto field, int m) { return lanes_total(field(sums)[m]); }, all, toward_r2);
}
[[gnu::always_inline]] inline Vec3 unit_jacobians_in_halves(const Vec3& sv, const Vec3& r1, const Vec3& d, const FanRoots& roots, Mat3& all,
                                                            Mat3& toward_r2) {
  FanJacobianSums<D4> lo, hi;
  add_unit_jacobians<D4>(sv, r1, d, roots, 0, lo);
  add_unit_jacobians<D4>(sv, r1, d, roots, 4, hi);
  return jacobian_totals([&](auto field, int m) { return lanes_total(field(lo)[m], field(hi)[m]); }, all, toward_r2);
}
[[maybe_unused]] [[gnu::target("avx2")]] Vec3 fan_unit_sum_with_jacobians(const Vec3& sv, const Vec3& r1, const Vec3& d, const FanRoots& roots, Mat3& all,
                                                       Mat3& toward_r2) {
  return unit_jacobians_in_halves(sv, r1, d, roots, all, toward_r2);
}
Vec3 portable_fan_unit_sum_with_jacobians(const Vec3& sv, const Vec3& r1, const Vec3& d, const FanRoots& roots, Mat3& all,
                                          Mat3& toward_r2) {
  return unit_jacobians_in_halves(sv, r1, d, roots, all, toward_r2);
}
[[maybe_unused]] [[gnu::target("default")]] Vec3 fan_unit_sum_with_jacobians(const Vec3& sv, const Vec3& r1, const Vec3& d, const FanRoots& roots, Mat3& all,
                                                          Mat3& toward_r2) {
  return portable_fan_unit_sum_with_jacobians(sv, r1, d, roots, all, toward_r2);
}

Vec3 fan_sum(const Vec3& s, const Vec3& r1, const Vec3& d, bool portable) {
  FanRoots roots;
  portable ? portable_fan_roots(s, r1, d, roots) : solve_fan_roots(s, r1, d, roots);
  Vec3 sum = portable ? portable_fan_unit_sum(s, r1, d, roots) : fan_unit_sum(s, r1, d, roots);
  for (int sp = 0; sp < roots.special; ++sp) {
      const Vec3 q = r1 + kFanTau[static_cast<std::size_t>(roots.special_sample[static_cast<std::size_t>(sp)])] * d;
      Vec3 c = Vec3::Zero();
      closest_point<double>(s, q, -1, c);
      const Vec3 u = c - q;
      const double n = u.norm();
      if (!(n < std::numeric_limits<double>::epsilon())) sum += u * (1 / n);
    }
  return sum;
}

// A fan sample on a coordinate plane, with dual numbers (closest_point's special cases): adds its unit vector to
// `sum`, its ∂unit/∂q to `all` and τ times that to `toward_r2`. Rare, so kept out of the main loop.
// (Seeded on q's three coordinates, whatever the caller's width: the semi-axes are constants.)
[[gnu::noinline]] void special_fan_sample(const Vec3& sv, const Vec3& q, double tau, Vec3& sum, Mat3& all, Mat3& toward_r2) {
  using D = WrapDualN<3>;
  WrapVec3<D> qd, s;
  for (int i = 0; i < 3; ++i) qd[i] = D(q[i], 3, i), s[i] = D(sv[i]);
  WrapVec3<D> cd = WrapVec3<D>::Zero();
  closest_point<D>(s, qd, -1, cd);
  Vec3 c;
  Mat3 dc;
  for (int i = 0; i < 3; ++i) c[i] = cd[i].value(), dc.row(i) = cd[i].derivatives().transpose();
  const Vec3 w = c - q;
  const double n = w.norm();
  if (n < std::numeric_limits<double>::epsilon()) return;
  const Vec3 e = w / n;
  sum += e;
  const Mat3 de = (Mat3::Identity() - e * e.transpose()) / n * (dc - Mat3::Identity());
  all += de;
  toward_r2 += tau * de;
}

// With dual numbers the fan would cost 298 dual closest-point solves; instead each sample's 3×3 Jacobian comes in
// closed form from the implicit function theorem, and the sums Σ(1−τ)J, ΣτJ chain to r1 and r1 + d. Same values,
// same derivatives, a fraction of the work.
template <int N>
WrapVec3<WrapDualN<N>> fan_sum(const WrapVec3<WrapDualN<N>>& s, const WrapVec3<WrapDualN<N>>& r1, const WrapVec3<WrapDualN<N>>& d,
                               bool portable) {
  const Vec3 sv(s[0].value(), s[1].value(), s[2].value()), r1v(r1[0].value(), r1[1].value(), r1[2].value()),
      dv(d[0].value(), d[1].value(), d[2].value());
  FanRoots roots;
  portable ? portable_fan_roots(sv, r1v, dv, roots) : solve_fan_roots(sv, r1v, dv, roots);
  Mat3 all, toward_r2;   // Σ ∂unit/∂q and Σ τ·∂unit/∂q
  Vec3 sum = portable ? portable_fan_unit_sum_with_jacobians(sv, r1v, dv, roots, all, toward_r2)
                      : fan_unit_sum_with_jacobians(sv, r1v, dv, roots, all, toward_r2);
  for (int sp = 0; sp < roots.special; ++sp) {
      const double tau = kFanTau[static_cast<std::size_t>(roots.special_sample[static_cast<std::size_t>(sp)])];
      special_fan_sample(sv, Vec3(r1v + tau * dv), tau, sum, all, toward_r2);   // let the duals do it
    }
  // q = (1−τ)·r1 + τ·(r1 + d): chain to the derivatives of r1 and r1 + d.
  Eigen::Matrix<double, 3, N> dr1, dr2;
  for (int i = 0; i < 3; ++i) {
    dr1.row(i) = r1[i].derivatives().transpose();
    dr2.row(i) = (r1[i].derivatives() + d[i].derivatives()).transpose();
  }
  const Eigen::Matrix<double, 3, N> dsum = (all - toward_r2) * dr1 + toward_r2 * dr2;
  WrapVec3<WrapDualN<N>> out;
  for (int i = 0; i < 3; ++i) out[i] = WrapDualN<N>(sum[i], dsum.row(i).transpose());
  return out;
}

// The tangent point r from p in the plane vs·x + vs4 = 0: OpenSim's damped iteration (loose), then Newton on the
// four residuals to machine precision (r moves by about OpenSim's tolerance, a few µm at most, and no longer
// depends on how many damped steps were taken), then one Newton step in S — exact derivatives for dual numbers.
template <typename S>
void tangent_point(const S& pe, WrapVec3<S>& r, const WrapVec3<S>& p, const WrapVec3<S>& s, const WrapVec3<S>& vs, const S& vs4) {
  using std::abs;
  if (abs(pe) < kSurfaceTolerance) {
    r = p;
    return;
  }
  auto values = [](const WrapVec3<S>& w) { return Vec3(scalar_value(w[0]), scalar_value(w[1]), scalar_value(w[2])); };
  const Vec3 pv = values(p), sv = values(s), vsv = values(vs), rv = values(r);
  const Vec3 a2 = sv.cwiseProduct(sv);
  const double vs4v = scalar_value(vs4);
  Eigen::Vector4d x(rv.x(), rv.y(), rv.z(), -(2.0 * rv.cwiseQuotient(a2)).dot(rv));
  // Where the iteration's root is certified, x is within 1.2η of it and the other root beyond 6.8η: the nearer
  // closed-form root is that root (elsewhere Newton from x decides, as before). The quick path gets there in most
  // calls; where it cannot tell, OpenSim's iteration runs as it is.
  const bool near_surface = abs(pe) < kNearSurface;
  if (!quick_tangent_point(x, pv, a2, vsv, vs4v, near_surface) && damped_tangent_point(x, pv, a2, vsv, vs4v, near_surface))
    nearest_tangent_root(x, pv, a2, vsv, vs4v);
  // (The residuals at x are kept for the next step and the derivative step below. The step stays one expression:
  // a named J⁻ᵀ times e rounds differently, and moved 3 lengths of 100,000 by an ulp.)
  Eigen::Vector4d e = tangent_residuals<double>(x, pv, a2, vsv, vs4v);
  for (int k = 0; k < 8; ++k) {
    if (e.squaredNorm() < 1e-28) break;
    const Eigen::Vector4d step = tangent_jacobian<double>(x, pv, a2, vsv).transpose().inverse() * e;   // (4×4: closed form)
    const Eigen::Vector4d trial = x - step;
    const Eigen::Vector4d e_trial = tangent_residuals<double>(trial, pv, a2, vsv, vs4v);
    if (!(e_trial.squaredNorm() < e.squaredNorm())) break;
    x = trial;
    e = e_trial;
  }
  // The last step, x − J⁻ᵀe, in plain numbers, and for dual numbers its derivative: at the root it is −J⁻ᵀ·∂e/∂(inputs)
  // (the implicit function theorem; J's own derivative multiplies the residual, which is at rounding level). With x
  // held only e₀ = vs·r + vs₄ and e₃ = n·p + x₃ depend on the inputs (s is a constant). J⁻ᵀ in closed form (see
  // basin_bounds): Jᵀy = b is y₃ = b₂ − 2b₁ and M·y_r = (b₀, b₁, b₃ − b₂ + 2b₁), M's rows vs, m = 2r/a², w = 2p/a², whose
  // inverse has the columns m×w, w×vs, vs×m over det M — a few cross products where the 4×4 inverse and its product
  // with 1 + N columns took several times the work. (The step is at rounding level, |e| < 1e-14: its different
  // rounding seldom reaches the last bit of r, so values stay as they were but for a rare ulp; derivatives move by
  // rounding.)
  Vec3 m, w;
  for (int i = 0; i < 3; ++i) m[i] = 2 * x[i] / a2[i], w[i] = 2 * pv[i] / a2[i];
  const Vec3 c0 = m.cross(w), c1 = w.cross(vsv), c2 = vsv.cross(m);
  const double inv_det = 1 / vsv.dot(c0);
  const Vec3 step = inv_det * (c0 * e[0] + c1 * e[1] + c2 * (e[3] - e[2] + 2 * e[1]));
  if constexpr (wrap_dual_width<S> > 0) {
    Grad<S> de0 = vs4.derivatives(), de3 = Grad<S>::Zero();
    for (int i = 0; i < 3; ++i) de0 += x[i] * vs[i].derivatives(), de3 += m[i] * p[i].derivatives();
    for (int i = 0; i < 3; ++i) r[i] = S(x[i] - step[i], -inv_det * (c0[i] * de0 + c2[i] * de3));
  } else {
    r = x.head<3>() - step;
  }
}

// cos(jφ) and sin(jφ) of the polyline's rays, j = 1, 2, … in turn: libm's at every fourth j (j = 1, 5, 9, …), and
// in between that anchor turned by the fixed angles φ, 2φ, 3φ (angle addition). Each is then within a few units in
// the last place of libm's own, for about a third of the calls (sincos was 3 % of the moment-arm benchmarks).
// Polylines of 8 rays or fewer take libm's throughout.
struct RayTurns {
  bool turned;
  D4 cos_m, sin_m;   // lane m: cos(mφ), sin(mφ) (lane 0: 1 and 0, the anchor itself)
};
inline RayTurns ray_turns(double phi, int n) {
  RayTurns t{n > 8, D4{1, 0, 0, 0}, D4{0, 0, 0, 0}};
  if (t.turned)
    for (int m = 1; m < 4; ++m) t.cos_m[m] = std::cos(m * phi), t.sin_m[m] = std::sin(m * phi);
  return t;
}

// The surface polyline's points and segments, four at a time. Ray j (1 … n − 1; n ≤ 499): its angle's cos and sin,
// the ray ρ_j = cos(jφ)·b1 + sin(jφ)·y, its root λ_j on the surface (|(a0 + λρ)/s|² = 1) and the point
// s_j = a0 + λ_j·ρ_j; s_0 = r1 and s_n = r2. Segment k (1 … n): s_k − s_{k−1}, its length and unit vector (0 for
// a point repeated). Lane for lane the operations of the scalar loop they replace, in its order: the same numbers.
struct Polyline {
  static constexpr int kCapacity = 504;   // 499 segments and their n + 1 points, in whole groups of four
  int n;
  std::array<double, kCapacity> c, sn, lambda, length;
  std::array<double, kCapacity> rho[3], point[3], u[3];
};
[[gnu::always_inline]] inline void store4(double* p, const D4& v) { std::memcpy(p, &v, sizeof v); }

// with_units: the unit vectors too (derivative mode), else the lengths alone.
[[gnu::target_clones("avx2", "default")]] void polyline_points(const Vec3& r1, const Vec3& r2, const Vec3& sv, const Vec3& a0, const Vec3& b1,
                                                              const Vec3& y, double phi, int n, bool with_units, Polyline& p) {
  p.n = n;
  const Vec3 as = a0.cwiseQuotient(sv);
  const double C = as.squaredNorm() - 1;
  const RayTurns turns = ray_turns(phi, n);
  for (int i = 0; i < 3; ++i) p.point[i][0] = r1[i], p.point[i][static_cast<std::size_t>(n)] = r2[i];
  for (int j0 = 1; j0 < n; j0 += 4) {
    D4 c, s;
    if (turns.turned) {
      const double ca = std::cos(j0 * phi), sa = std::sin(j0 * phi);
      c = ca * turns.cos_m - sa * turns.sin_m;
      s = sa * turns.cos_m + ca * turns.sin_m;
      c[0] = ca, s[0] = sa;   // (the anchor itself, exactly)
    } else {
      for (int m = 0; m < 4; ++m) c[m] = std::cos((j0 + m) * phi), s[m] = std::sin((j0 + m) * phi);
    }
    D4 rho[3], rs[3];
    for (int i = 0; i < 3; ++i) rho[i] = c * b1[i] + s * y[i], rs[i] = rho[i] / sv[i];
    const D4 A = (rs[0] * rs[0] + rs[1] * rs[1]) + rs[2] * rs[2];
    const D4 B = 2 * ((rs[0] * as[0] + rs[1] * as[1]) + rs[2] * as[2]);
    const D4 lambda = (-B + sqrt4(B * B - 4 * A * C)) / (2 * A);
    const std::size_t j = static_cast<std::size_t>(j0);
    store4(&p.c[j], c), store4(&p.sn[j], s), store4(&p.lambda[j], lambda);
    for (int i = 0; i < 3; ++i) store4(&p.rho[i][j], rho[i]), store4(&p.point[i][j], a0[i] + lambda * rho[i]);
  }
  // (The last group of rays ran on past n − 1 and wrote over s_n: put it back, and s_n again after it, so that
  // the last group of segments reads only points written.)
  for (int i = 0; i < 3; ++i)
    for (int t = 0; t < 4; ++t) p.point[i][static_cast<std::size_t>(n + t)] = r2[i];
  for (int k0 = 1; k0 <= n; k0 += 4) {
    const std::size_t k = static_cast<std::size_t>(k0);
    D4 seg[3];
    for (int i = 0; i < 3; ++i) seg[i] = load4(&p.point[i][k]) - load4(&p.point[i][k - 1]);
    const D4 len = sqrt4((seg[0] * seg[0] + seg[1] * seg[1]) + seg[2] * seg[2]);
    store4(&p.length[k], len);
    if (!with_units) continue;
    const D4 zero = splat(0.0), inv = 1 / (len > 0 ? len : splat(1.0));
    for (int i = 0; i < 3; ++i) store4(&p.u[i][k], len > 0 ? seg[i] * inv : zero);
  }
}

// The reverse pass's sums over rays 1 … n − 1 (polyline_with_derivative), four rays at a time: each lane sums its own
// rays and the lanes are added at the end, so the sums are the scalar loop's in another order (rounding only). Per
// ray j: g = u_j − u_{j+1}, w = s_j/s², h = g − (g·ρ/w·ρ)·w, λh toward ρ (ρ = cos(jφ)·b1 + sin(jφ)·y). Lanes past
// n − 1 read points, rays and units polyline_points wrote (finite or not) and are masked out.
struct RayGradient {
  Vec3 a0, b1, y;
  double phi;
};
[[gnu::target_clones("avx2", "default")]] RayGradient ray_gradient(const Polyline& p, const Vec3& inv_s2, const Vec3& b1v, const Vec3& yv) {
  D4 a0[3] = {}, b1[3] = {}, y[3] = {}, phi = splat(0.0);
  const D4 zero = splat(0.0), last = splat(static_cast<double>(p.n - 1));
  for (int j0 = 1; j0 < p.n; j0 += 4) {
    const std::size_t j = static_cast<std::size_t>(j0);
    const D4 jj = splat(static_cast<double>(j0)) + D4{0, 1, 2, 3};
    const M4 valid = jj <= last;
    D4 g[3], rho[3], w[3];
    for (int i = 0; i < 3; ++i)
      g[i] = load4(&p.u[i][j]) - load4(&p.u[i][j + 1]), rho[i] = load4(&p.rho[i][j]), w[i] = load4(&p.point[i][j]) * inv_s2[i];
    const D4 kappa = ((g[0] * rho[0] + g[1] * rho[1]) + g[2] * rho[2]) / ((w[0] * rho[0] + w[1] * rho[1]) + w[2] * rho[2]);
    const D4 lambda = load4(&p.lambda[j]), c = load4(&p.c[j]), sn = load4(&p.sn[j]);
    D4 dphi = zero;
    for (int i = 0; i < 3; ++i) {
      const D4 h = valid ? g[i] - kappa * w[i] : zero, grho = valid ? lambda * h : zero;
      a0[i] += h;
      b1[i] += c * grho;
      y[i] += sn * grho;
      dphi += grho * (yv[i] * c - b1v[i] * sn);
    }
    phi += valid ? jj * dphi : zero;
  }
  auto sum = [](const D4& v) { return (v[0] + v[1]) + (v[2] + v[3]); };
  return {Vec3(sum(a0[0]), sum(a0[1]), sum(a0[2])), Vec3(sum(b1[0]), sum(b1[1]), sum(b1[2])), Vec3(sum(y[0]), sum(y[1]), sum(y[2])), sum(phi)};
}

// The surface polyline with dual numbers, differentiated in reverse instead of carried forward through up to
// 499 points: L = Σ|s_j − s_{j−1}| (s_0 = r1, s_n = r2) with s_j = a0 + λ_j·ρ_j, ρ_j = cos(jφ)·b1 + sin(jφ)·y and λ_j
// the ray's root on the surface (|s_j/s|² = 1, so dλ = −(λ·w·dρ + w·da0)/(w·ρ), w = s_j/s²). With ∂L/∂s_j =
// u_j − u_{j+1} (u: the segments' unit vectors) each point adds h = g − κw (κ = g·ρ/w·ρ) to ∂L/∂a0, λh to ∂L/∂ρ;
// then one dot product with the derivatives of a0, b1, y, φ, r1, r2 (few, computed as dual numbers) gives dL.
// The points and segments are polyline_points', as in plain numbers: the same polyline, point for point.
template <typename D>
D polyline_with_derivative(const WrapVec3<D>& r1, const WrapVec3<D>& r2, const WrapVec3<D>& s, const WrapVec3<D>& a0, int imax,
                           const WrapVec3<D>& b1, const WrapVec3<D>& y, const D& dphi, int n, int& points, WrapVec3<D>& second,
                           WrapVec3<D>& penultimate) {
  auto values = [](const WrapVec3<D>& w) { return Vec3(w[0].value(), w[1].value(), w[2].value()); };
  const Vec3 r1v = values(r1), r2v = values(r2), sv = values(s), a0v = values(a0), b1v = values(b1), yv = values(y);
  const double phi = dphi.value();
  const Vec3 inv_s2 = sv.cwiseProduct(sv).cwiseInverse();
  Polyline p;
  polyline_points(r1v, r2v, sv, a0v, b1v, yv, phi, n, true, p);
  double length = 0;
  for (int k = 1; k <= n; ++k) length += p.length[static_cast<std::size_t>(k)];
  // Point j's share of the gradient: ∂L/∂s_j = g = u_j − u_{j+1}.
  const RayGradient rg = ray_gradient(p, inv_s2, b1v, yv);
  const Vec3 &g_a0 = rg.a0, &g_b1 = rg.b1, &g_y = rg.y;
  const double g_phi = rg.phi;
  const auto column = [](const std::array<double, Polyline::kCapacity>* x, std::size_t j) { return Vec3(x[0][j], x[1][j], x[2][j]); };
  points = n + 1;
  const Vec3 u_first = column(p.u, 1), u_last = column(p.u, static_cast<std::size_t>(n));
  const Vec3 sec = n > 1 ? column(p.point, 1) : r2v, pen = n > 1 ? column(p.point, static_cast<std::size_t>(n - 1)) : r1v;
  Grad<D> dl = g_phi * dphi.derivatives() + g_a0[imax] * a0[imax].derivatives();
  for (int i = 0; i < 3; ++i)
    dl += g_b1[i] * b1[i].derivatives() + g_y[i] * y[i].derivatives() - u_first[i] * r1[i].derivatives() + u_last[i] * r2[i].derivatives();
  for (int i = 0; i < 3; ++i) second[i] = D(sec[i]), penultimate[i] = D(pen[i]);   // (compared, never differentiated)
  return D(length, dl);
}

// Length of the surface path r1 → r2 in the plane (vs, vs4); `far_side` goes the other way round.
// Returns the polyline's length and its second and second-to-last points (for the wrong-way check).
template <typename S>
S surface_distance(const WrapVec3<S>& r1, const WrapVec3<S>& r2, const WrapVec3<S>& s, const WrapVec3<S>& vs, const S& vs4, double factor,
                   bool far_side, int& points, WrapVec3<S>& second, WrapVec3<S>& penultimate) {
  using std::acos, std::cos, std::sin, std::sqrt, std::abs;
  using V = WrapVec3<S>;
  // (The chord decides and counts: its value alone, as S's value.)
  double chord[3];
  for (int i = 0; i < 3; ++i) chord[i] = scalar_value(r1[i]) - scalar_value(r2[i]);
  const double chord_model = std::sqrt(sum3<S>(chord[0] * chord[0], chord[1] * chord[1], chord[2] * chord[2])) / factor;
  if (chord_model < 0.001) {
    points = 2;
    second = r2, penultimate = r1;
    return (r1 - r2).norm();
  }
  const int n = std::min(static_cast<int>(chord_model / 0.001), 499);
  int imax = 0;
  for (int i = 1; i < 3; ++i)
    if (abs(vs[i]) > abs(vs[imax])) imax = i;
  V a0 = V::Zero();
  a0[imax] = -vs4 / vs[imax];
  const V b1 = unit<S>(V(r1 - a0)), b2 = unit<S>(V(r2 - a0));
  const S phi0 = acos(b1.dot(b2));
  const V z = unit<S>(V(b1.cross(b2))), y = z.cross(b1);
  const S dphi = far_side ? S(-(2 * std::numbers::pi - phi0) / n) : S(phi0 / n);
  if constexpr (wrap_dual_width<S> > 0) {
    return polyline_with_derivative<S>(r1, r2, s, a0, imax, b1, y, dphi, n, points, second, penultimate);
  } else {
    Polyline p;
    polyline_points(r1, r2, s, a0, b1, y, dphi, n, false, p);
    S length(0.0);
    for (int k = 1; k <= n; ++k) length += p.length[static_cast<std::size_t>(k)];
    points = n + 1;
    if (n == 1) {
      second = r2, penultimate = r1;
    } else {
      for (int i = 0; i < 3; ++i) second[i] = p.point[i][1], penultimate[i] = p.point[i][static_cast<std::size_t>(n - 1)];
    }
    return length;
  }
}

}  // namespace

template <typename S>
BasicWrapResult<S> wrap_ellipsoid(const WrapObject& o, const PathWrap& wrap, const WrapVec3<S>& P1, const WrapVec3<S>& P2) {
  using std::abs, std::sqrt;
  using V = WrapVec3<S>;
  BasicWrapResult<S> out;
  // Work in units where the semi-axes sum to 3.
  const double factor = 3.0 / o.dimensions.sum();
  // (Tests that only decide are taken on the values. Most calls end in them — an end point inside, or a segment
  // that misses the surface — so they run first, in plain numbers, the very operations of S's values in their
  // order, one coordinate at a time: a vector assembled from the values of dual numbers stalls on its stores.)
  double x1[3], x2[3], sv[3];
  for (int i = 0; i < 3; ++i) x1[i] = scalar_value(P1[i]) * factor, x2[i] = scalar_value(P2[i]) * factor, sv[i] = o.dimensions[i] * factor;
  auto square = [](double a) { return a * a; };
  const double p1e = sum3<S>(square(x1[0] / sv[0]), square(x1[1] / sv[1]), square(x1[2] / sv[2])) - 1;
  const double p2e = sum3<S>(square(x2[0] / sv[0]), square(x2[1] / sv[1]), square(x2[2] / sv[2])) - 1;
  if (p1e < -kSurfaceTolerance || p2e < -kSurfaceTolerance) {
    out.code = WrapCode::inside_radius;
    return out;
  }
  // The segment must cross the surface twice: x(l) = p2 + l (p1 − p2), 0 < l < 1.
  {
    double f1[3], f2[3];
    for (int i = 0; i < 3; ++i) f1[i] = (x1[i] - x2[i]) / sv[i], f2[i] = x2[i] / sv[i];
    const double A = sum3<S>(square(f1[0]), square(f1[1]), square(f1[2]));
    const double B = sum3<S>(f1[0] * f2[0], f1[1] * f2[1], f1[2] * f2[2]) * 2;
    const double C = sum3<S>(square(f2[0]), square(f2[1]), square(f2[2])) - 1, disc = B * B - A * 4 * C;
    if (disc < 0) return out;
    const double root = std::sqrt(disc);
    const double l1 = (-B + root) / (A * 2), l2 = (-B - root) / (A * 2);
    if (!(l1 > 0 && l1 < 1) || !(l2 > 0 && l2 < 1)) return out;
  }
  // Both on nearly one ray from the centre (after the crossings, the cheaper test: either ends with the same result).
  {
    const double n1 = std::sqrt(sum3<double>(square(x1[0]), square(x1[1]), square(x1[2])));
    const double n2 = std::sqrt(sum3<double>(square(x2[0]), square(x2[1]), square(x2[2])));
    double u1[3] = {0, 0, 0}, u2[3] = {0, 0, 0};
    if (!(n1 < std::numeric_limits<double>::epsilon())) u1[0] = x1[0] / n1, u1[1] = x1[1] / n1, u1[2] = x1[2] / n1;
    if (!(n2 < std::numeric_limits<double>::epsilon())) u2[0] = x2[0] / n2, u2[1] = x2[1] / n2, u2[2] = x2[2] / n2;
    if (std::abs(sum3<double>(u1[0] * u2[0], u1[1] * u2[1], u1[2] * u2[2]) - 1) < kSurfaceTolerance) return out;
  }
  const V p1 = factor * P1, p2 = factor * P2, s = factor * o.dimensions.cast<S>();
  auto values = [](const V& w) { return Vec3(scalar_value(w[0]), scalar_value(w[1]), scalar_value(w[2])); };
  const Vec3 p1v = values(p1), p2v = values(p2);
  const V p1p2 = p1 - p2;
  const V f1 = p1p2.cwiseQuotient(s), f2 = p2.cwiseQuotient(s);
  const S A = f1.squaredNorm(), B = 2 * f1.dot(f2), C = f2.squaredNorm() - 1, disc = B * B - 4 * A * C;
  const S root = sqrt(disc);
  const S l1 = (-B + root) / (2 * A), l2 = (-B - root) / (2 * A);
  V r1 = p2 + l1 * p1p2, r2 = p2 + l2 * p1p2;
  const V d = r2 - r1;

  // The axis-plane ("Frans") candidate: where the segment between the crossings meets the coordinate plane of
  // the axis the path is most aligned with (OpenSim computes all three planes' points; only this one is used).
  // The alignments |unit(p1 − p2)| only choose the axis, but the chosen one's: unit<S>'s value and derivative for
  // that coordinate alone (the same operations).
  double w[3], u[3] = {0, 0, 0};
  for (int i = 0; i < 3; ++i) w[i] = scalar_value(p1p2[i]);
  const double n = std::sqrt(sum3<double>(w[0] * w[0], w[1] * w[1], w[2] * w[2]));
  const bool degenerate = n < std::numeric_limits<double>::epsilon();
  if (!degenerate) u[0] = w[0] / n, u[1] = w[1] / n, u[2] = w[2] / n;
  int best = 0;
  for (int i = 1; i < 3; ++i)
    if (std::abs(u[i]) > std::abs(u[best])) best = i;
  S mu_best(std::abs(u[best]));
  if constexpr (wrap_dual_width<S> > 0) {
    if (!degenerate) {
      const Grad<S> along = u[0] * p1p2[0].derivatives() + u[1] * p1p2[1].derivatives() + u[2] * p1p2[2].derivatives();
      const Grad<S> du = (1 / n) * (p1p2[best].derivatives() - u[best] * along);
      mu_best.derivatives() = u[best] < 0 ? Grad<S>(-du) : du;
    }
  }
  std::array<V, 3> c1_axis;
  std::array<S, 3> t_axis{};
  t_axis[best] = -r1[best] / d[best];

  V c1 = V::Zero();
  S fan_weight = S(-std::numeric_limits<double>::infinity());
  if (wrap.method == "midpoint") {
    closest_point<S>(s, V(0.5 * (r1 + r2)), -1, c1);
  } else {
    const bool hybrid = wrap.method == "hybrid";
    if (hybrid && mu_best > kMinMu) {
      const S T = t_axis[best];
      S blend(1.0);
      if (T < 0 || T > 1) blend = 0;
      else if (T < kBoundaryBlend) blend = T / kBoundaryBlend;
      else if (T > 1 - kBoundaryBlend) blend = (1 - T) / kBoundaryBlend;
      if (blend < 1) mu_best = kMinMu + blend * (mu_best - kMinMu);
    }
    // (The axis-plane point itself only where it is used: alone or in the blend, not for a fan alone.)
    if (!hybrid || mu_best > kMinMu) {
      c1_axis[best] = V::Zero();
      closest_point<S>(s, V(r1 + t_axis[best] * d), best, c1_axis[best]);
      c1 = c1_axis[best];
    }
    if (hybrid && mu_best < kMaxMu) {
      const V mid = r1 + 0.5 * d;
      const V g = mid + unit<S>(fan_sum(s, r1, d));
      if (mu_best <= kMinMu) {
        closest_point<S>(s, g, -1, c1);
        fan_weight = S(1.0);
      } else {
        const S tau = (mu_best - kMinMu) / (kMaxMu - kMinMu);
        V cf = V::Zero();
        closest_point<S>(s, g, -1, cf);
        closest_point<S>(s, V(tau * c1_axis[best] + (1 - tau) * cf), -1, c1);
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
      // No fan ran: OpenSim derives the weight from the axis alignment.
      if (std::isinf(scalar_value(fan_weight))) fan_weight = 1.0 - (mu_best - kMinMu) / (kMaxMu - kMinMu);
      if (fan_weight > 1.0) fan_weight = S(1.0);
      if (fan_weight > 0) {
        c1[k] += fan_weight * (0 - c1[k]);
        const V pulled = c1;
        closest_point<S>(s, pulled, -1, c1);
      }
    }
  }

  const V vs = unit<S>(V(p1p2.cross(p1 - c1)));
  const S vs4 = -vs.dot(c1);
  tangent_point<S>(S(p1e), r1, p1, s, vs, vs4);
  tangent_point<S>(S(p2e), r2, p2, s, vs, vs4);

  int points = 0;
  V second, penultimate;
  S length = surface_distance<S>(r1, r2, s, vs, vs4, factor, false, points, second, penultimate);
  // With a quadrant, a path leaving a tangent point back toward its own end point has gone the wrong way round.
  if (o.quadrant_axis >= 0 && points > 2) {
    const Vec3 r1v = values(r1), r2v = values(r2);
    if (unit<double>(Vec3(p1v - r1v)).dot(unit<double>(Vec3(values(second) - r1v))) > 0 ||
        unit<double>(Vec3(p2v - r2v)).dot(unit<double>(Vec3(values(penultimate) - r2v))) > 0)
      length = surface_distance<S>(r1, r2, s, vs, vs4, factor, true, points, second, penultimate);
  }
  out.discrete = points;
  out.code = WrapCode::mandatory;
  out.r1 = r1 / factor;
  out.r2 = r2 / factor;
  out.length = length / factor;
  out.valid = std::isfinite(scalar_value(out.length)) && std::isfinite(scalar_value(out.r1.sum())) && std::isfinite(scalar_value(out.r2.sum()));
  return out;
}

template <typename S>
WrapVec3<S> ellipsoid_fan_sum(const WrapVec3<S>& semi_axes, const WrapVec3<S>& r1, const WrapVec3<S>& d, bool portable) {
  return fan_sum(semi_axes, r1, d, portable);
}
template WrapVec3<double> ellipsoid_fan_sum(const WrapVec3<double>&, const WrapVec3<double>&, const WrapVec3<double>&, bool);
template WrapVec3<WrapDual> ellipsoid_fan_sum(const WrapVec3<WrapDual>&, const WrapVec3<WrapDual>&, const WrapVec3<WrapDual>&, bool);

template BasicWrapResult<double> wrap_ellipsoid(const WrapObject&, const PathWrap&, const WrapVec3<double>&, const WrapVec3<double>&);
template BasicWrapResult<WrapDual> wrap_ellipsoid(const WrapObject&, const PathWrap&, const WrapVec3<WrapDual>&, const WrapVec3<WrapDual>&);
template BasicWrapResult<WrapDualN<4>> wrap_ellipsoid(const WrapObject&, const PathWrap&, const WrapVec3<WrapDualN<4>>&,
                                                      const WrapVec3<WrapDualN<4>>&);

}  // namespace cuffwatch::model
