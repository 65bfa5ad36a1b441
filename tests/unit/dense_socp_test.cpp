// The dense SOCP interior-point solver against Ipopt (through the project's wrapper, exact derivatives, the cone
// as the smooth constraint ‖Cx + d‖² ≤ (eᵀx + f)², eᵀx + f ≥ 0): random convex QPs, problems with an active
// 3-dim cone, a synthetic RMR-shaped frame; infeasible and unbounded problems; warm starts; malformed input.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>

#include <Eigen/LU>

#include "cuffwatch/opt/dense_socp.hpp"
#include "cuffwatch/opt/ipopt_solver.hpp"

using namespace cuffwatch::opt;
using Eigen::MatrixXd;

namespace {

// The solver's default time limit is one 200 Hz tick of wall time (5 ms): right for a live frame, wrong for a test
// on a loaded CI machine, where a solve may be descheduled for longer. Tests check results, not speed (bench/), so
// they run without that limit, except where the limit itself is tested.
DenseSocpOptions untimed() {
  DenseSocpOptions o;
  o.max_time = 60.0;
  return o;
}

// The same problem as an Nlp: g = [A_eq x; A_in x; per cone ‖Cx + d‖² − (eᵀx + f)², eᵀx + f].
class SocpNlp : public Nlp {
 public:
  explicit SocpNlp(const DenseSocpProblem& p) : p_(p) {}
  int num_variables() const override { return p_.num_variables(); }
  int num_constraints() const override {
    return static_cast<int>(p_.b_eq.size() + p_.l_A.size() + 2 * p_.cones.size());
  }
  Bounds bounds() const override {
    const int ne = static_cast<int>(p_.b_eq.size()), ni = static_cast<int>(p_.l_A.size()), m = num_constraints();
    Bounds b{p_.lb, p_.ub, Vector(m), Vector(m)};
    b.g_lower.head(ne) = p_.b_eq, b.g_upper.head(ne) = p_.b_eq;
    b.g_lower.segment(ne, ni) = p_.l_A, b.g_upper.segment(ne, ni) = p_.u_A;
    for (std::size_t k = 0; k < p_.cones.size(); ++k) {
      const int row = ne + ni + 2 * static_cast<int>(k);
      b.g_lower[row] = -infinity, b.g_upper[row] = 0;
      b.g_lower[row + 1] = 0, b.g_upper[row + 1] = infinity;
    }
    return b;
  }
  Vector starting_point() const override {
    Vector x(num_variables());
    for (int i = 0; i < x.size(); ++i)
      x[i] = std::isfinite(p_.lb[i]) && std::isfinite(p_.ub[i]) ? 0.5 * (p_.lb[i] + p_.ub[i]) : std::isfinite(p_.lb[i]) ? p_.lb[i] + 1 : std::isfinite(p_.ub[i]) ? p_.ub[i] - 1 : 0;
    return x;
  }
  double objective(const ConstVectorRef& x) override { return 0.5 * x.dot(p_.H * x) + p_.g.dot(x); }
  void gradient(const ConstVectorRef& x, VectorRef g) override { g = p_.H * x + p_.g; }
  void constraints(const ConstVectorRef& x, VectorRef g) override {
    const int ne = static_cast<int>(p_.b_eq.size()), ni = static_cast<int>(p_.l_A.size());
    g.head(ne) = p_.A_eq * x;
    g.segment(ne, ni) = p_.A_in * x;
    for (std::size_t k = 0; k < p_.cones.size(); ++k) {
      const SecondOrderCone& c = p_.cones[k];
      const double t = c.e.dot(x) + c.f;
      g[ne + ni + 2 * k] = (c.C * x + c.d).squaredNorm() - t * t;
      g[ne + ni + 2 * k + 1] = t;
    }
  }
  SparsityPattern jacobian_structure() const override { return dense_pattern(num_constraints(), num_variables()); }
  void jacobian_values(const ConstVectorRef& x, VectorRef v) override {
    const int n = num_variables(), ne = static_cast<int>(p_.b_eq.size()), ni = static_cast<int>(p_.l_A.size());
    MatrixXd J(num_constraints(), n);
    J.topRows(ne) = p_.A_eq;
    J.middleRows(ne, ni) = p_.A_in;
    for (std::size_t k = 0; k < p_.cones.size(); ++k) {
      const SecondOrderCone& c = p_.cones[k];
      const double t = c.e.dot(x) + c.f;
      J.row(ne + ni + 2 * k) = 2 * (c.C.transpose() * (c.C * x + c.d) - t * c.e).transpose();
      J.row(ne + ni + 2 * k + 1) = c.e.transpose();
    }
    for (int i = 0, k = 0; i < J.rows(); ++i)
      for (int j = 0; j < n; ++j) v[k++] = J(i, j);
  }
  bool has_hessian() const override { return true; }
  SparsityPattern hessian_structure() const override { return lower_triangle_pattern(num_variables()); }
  void hessian_values(const ConstVectorRef&, double s, const ConstVectorRef& l, VectorRef v) override {
    MatrixXd L = s * p_.H;
    const int base = static_cast<int>(p_.b_eq.size() + p_.l_A.size());
    for (std::size_t k = 0; k < p_.cones.size(); ++k) {
      const SecondOrderCone& c = p_.cones[k];
      L += l[base + 2 * k] * (2 * c.C.transpose() * c.C - 2 * c.e * c.e.transpose());
    }
    for (int i = 0, k = 0; i < L.rows(); ++i)
      for (int j = 0; j <= i; ++j) v[k++] = L(i, j);
  }

 private:
  const DenseSocpProblem& p_;
};

SolveResult ipopt_reference(const DenseSocpProblem& p) {
  SocpNlp nlp(p);
  IpoptOptions o;
  o.tolerance = 1e-12;   // the reference must be well inside the comparison's 1e-6 / 1e-8
  o.bound_relax_factor = 0;
  return solve_with_ipopt(nlp, o);
}

double cone_slack(const SecondOrderCone& c, const Vector& x) { return c.e.dot(x) + c.f - (c.C * x + c.d).norm(); }

// A random strictly convex QP around a feasible point xf: equalities and two-sided rows through xf, bounds
// around it (some one-sided or missing).
DenseSocpProblem random_qp(std::mt19937& rng, int n, int ne, int ni, Vector* feasible = nullptr) {
  std::uniform_real_distribution<double> u(-1, 1), pos(0.1, 1);
  DenseSocpProblem p;
  MatrixXd M = MatrixXd::NullaryExpr(n, n, [&] { return u(rng); });
  p.H = M.transpose() * M / n + 0.1 * MatrixXd::Identity(n, n);
  p.g = Vector::NullaryExpr(n, [&] { return 3 * u(rng); });
  const Vector xf = Vector::NullaryExpr(n, [&] { return u(rng); });
  p.A_eq = MatrixXd::NullaryExpr(ne, n, [&] { return u(rng); });
  p.b_eq = p.A_eq * xf;
  p.A_in = MatrixXd::NullaryExpr(ni, n, [&] { return u(rng); });
  p.l_A = p.A_in * xf - Vector::NullaryExpr(ni, [&] { return pos(rng); });
  p.u_A = p.A_in * xf + Vector::NullaryExpr(ni, [&] { return pos(rng); });
  p.lb = xf - Vector::NullaryExpr(n, [&] { return 0.5 * pos(rng); });
  p.ub = xf + Vector::NullaryExpr(n, [&] { return 0.5 * pos(rng); });
  for (int i = 0; i < n; i += 5) p.lb[i] = -infinity;
  for (int i = 2; i < n; i += 7) p.ub[i] = infinity;
  if (ni > 0) p.u_A[0] = infinity;
  if (feasible) *feasible = xf;
  return p;
}

// A synthetic RMR frame (issue 6's problem; made-up but realistic magnitudes, not the model): 22 muscles with
// moment arms 0.01–0.05 m (the cuff's 0.01–0.025) and max forces 100–1000 N, 3 reserves (optimal torque 10 N·m, |c| ≤ 100), weights
// 1 and 10 (H = diag(2w)), 3 acceleration equalities A_acc x = θ̈ (arm inertia 0.05–0.2 kg·m²) and the
// glenohumeral cone of half-angle 19.03° (the seed's ψ_max) on the reaction force F = R_F x + F0. Muscles 0–7
// ("rotator cuff") pull within 15° of the glenoid axis, the others 35–75° off it, shearing to one side. The muscle parameters
// vary slowly with `t` (s), as a motion would make them; bounds are the activation-dynamics bounds of the
// seed (τ_act 10 ms, τ_deact 40 ms, Δt 10 ms) around a_prev, clipped to [0.01, 1].
struct RmrShape {
  static constexpr int muscles = 22, reserves = 3, n = muscles + reserves;
  MatrixXd R;          // 3 × 22 moment arms (m)
  Vector F_max, phase, rate;
  MatrixXd U;          // 3 × 22 unit force directions on the humeral head (z: into the glenoid)
  Eigen::Matrix3d inertia;
  Vector a_true;       // a smooth activation pattern that makes the torques (so every frame is feasible)

  explicit RmrShape(unsigned seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u01(0, 1);
    R.resize(3, muscles), F_max.resize(muscles), phase.resize(muscles), rate.resize(muscles), U.resize(3, muscles), a_true.resize(muscles);
    for (int i = 0; i < muscles; ++i) {
      const double arm = i < 8 ? 0.01 + 0.015 * u01(rng) : 0.02 + 0.03 * u01(rng);   // the cuff's arms are the shorter
      for (int j = 0; j < 3; ++j) R(j, i) = (u01(rng) < 0.5 ? -1 : 1) * arm * (0.5 + 0.5 * u01(rng));
      F_max[i] = 100 + 900 * u01(rng);
      phase[i] = 6.283 * u01(rng), rate[i] = 0.5 + u01(rng);
      // Superficial muscles shear the head mostly one way (superiorly, as the deltoid does in abduction).
      const double off = (i < 8 ? 15 * u01(rng) : 35 + 40 * u01(rng)) * M_PI / 180, az = i < 8 ? 6.283 * u01(rng) : 1.2 * (u01(rng) - 0.5);
      U.col(i) << std::sin(off) * std::cos(az), std::sin(off) * std::sin(az), std::cos(off);
      a_true[i] = 0.05 + 0.25 * u01(rng);
    }
    const Eigen::Matrix3d B = Eigen::Matrix3d::Random() * 0.03;
    inertia = B * B.transpose() + Eigen::Vector3d(0.05 + 0.15 * u01(rng), 0.05 + 0.15 * u01(rng), 0.05 + 0.15 * u01(rng)).asDiagonal().toDenseMatrix();
  }

  // Fills `p` (sizes fixed: assignments in place) for time t, with bounds around a_prev.
  void frame(double t, const Vector& a_prev, DenseSocpProblem& p, bool cone = true) const {
    Vector force(muscles), act(muscles);
    for (int i = 0; i < muscles; ++i) {
      force[i] = F_max[i] * (0.8 + 0.2 * std::sin(rate[i] * t + phase[i]));   // f_L·f_V·cos α·F_max at the frame's state
      act[i] = a_true[i] * (1 + 0.3 * std::sin(0.7 * t + phase[i]));
    }
    const Eigen::Matrix3d inv = inertia.inverse();
    MatrixXd torque(3, n);
    torque.leftCols(muscles) = R * force.asDiagonal();
    torque.rightCols(reserves) = 10 * Eigen::Matrix3d::Identity();
    p.H = Vector::Constant(n, 2.0).asDiagonal();
    p.H.diagonal().tail(reserves).setConstant(20.0);
    p.g = Vector::Zero(n);
    p.A_eq = inv * torque;
    p.b_eq = inv * (torque.leftCols(muscles) * act);
    p.A_in.resize(0, n), p.l_A.resize(0), p.u_A.resize(0);
    p.lb.resize(n), p.ub.resize(n);
    for (int i = 0; i < muscles; ++i) {
      const double a = a_prev[i], dt = 0.01;
      p.lb[i] = std::clamp(a - a * (0.5 + 1.5 * a) * dt / 0.04, 0.01, 1.0);
      p.ub[i] = std::clamp(a + (1 - a) / (0.5 + 1.5 * a) * dt / 0.01, 0.01, 1.0);
    }
    p.lb.tail(reserves).setConstant(-100), p.ub.tail(reserves).setConstant(100);
    if (!cone) return p.cones.clear();
    MatrixXd RF = MatrixXd::Zero(3, n);
    RF.leftCols(muscles) = U * force.asDiagonal();
    const Eigen::Vector3d F0(30 * std::sin(0.5 * t), 25 + 10 * std::cos(0.3 * t), 40);   // gravity, passive, brace (N)
    const double tan_max = std::tan(19.03 * M_PI / 180);
    p.cones.resize(1);
    p.cones[0].C = RF.topRows(2);
    p.cones[0].d = F0.head(2);
    p.cones[0].e = tan_max * RF.row(2).transpose();
    p.cones[0].f = tan_max * F0[2];
  }
};

void expect_matches_ipopt(const DenseSocpProblem& p, const DenseSocpResult& r, const SolveResult& ref, double* max_dx, double* max_df) {
  ASSERT_TRUE(ref.converged()) << ref.message;
  const double dx = (r.x - ref.x).cwiseAbs().maxCoeff();
  const double df = std::abs(r.objective - ref.objective) / std::max(1.0, std::abs(ref.objective));
  EXPECT_LT(dx, 1e-6);
  EXPECT_LT(df, 1e-8);
  *max_dx = std::max(*max_dx, dx), *max_df = std::max(*max_df, df);
}

// The KKT conditions of the header's sign convention, at the result.
double stationarity(const DenseSocpProblem& p, const DenseSocpResult& r) {
  Vector s = p.H * r.x + p.g + p.A_eq.transpose() * r.y_eq + p.A_in.transpose() * r.lambda_in - r.z_lower + r.z_upper;
  for (std::size_t k = 0, off = 0; k < p.cones.size(); ++k) {
    const int q = p.cones[k].dim();
    s -= p.cones[k].e * r.u_cones[off] + p.cones[k].C.transpose() * r.u_cones.segment(off + 1, q - 1);
    off += q;
  }
  return s.cwiseAbs().maxCoeff();
}

TEST(DenseSocp, RandomQpsMatchIpopt) {
  std::mt19937 rng(11);
  double max_dx = 0, max_df = 0;
  int iterations = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const int n = 5 + trial, ne = trial % 4, ni = trial % 3;
    const DenseSocpProblem p = random_qp(rng, n, ne, ni);
    DenseSocpWorkspace ws(DenseSocpSizes::of(p));
    DenseSocpResult r(ws.sizes());
    ASSERT_EQ(solve_dense_socp(p, ws, r, untimed()), DenseSocpStatus::solved) << "trial " << trial << ": " << r.message;
    expect_matches_ipopt(p, r, ipopt_reference(p), &max_dx, &max_df);
    EXPECT_LT(stationarity(p, r), 1e-7) << "trial " << trial;
    EXPECT_GE(r.z_lower.minCoeff(), 0);
    EXPECT_GE(r.z_upper.minCoeff(), 0);
    iterations = std::max(iterations, r.iterations);
  }
  RecordProperty("max_dx", std::to_string(max_dx));
  std::printf("random QPs vs Ipopt: max |dx| %.3g, max rel |df| %.3g, max iterations %d\n", max_dx, max_df, iterations);
}

// A cone through the feasible point's neighbourhood that the cone-free solution violates, so it is active.
TEST(DenseSocp, ActiveConeMatchesIpopt) {
  std::mt19937 rng(12);
  std::uniform_real_distribution<double> u(-1, 1);
  double max_dx = 0, max_df = 0;
  int acceptable = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const int n = 6 + trial % 10;
    Vector xf;
    DenseSocpProblem p = random_qp(rng, n, trial % 3, trial % 2, &xf);
    DenseSocpWorkspace free_ws(DenseSocpSizes::of(p));
    DenseSocpResult free_r(free_ws.sizes());
    ASSERT_EQ(solve_dense_socp(p, free_ws, free_r, untimed()), DenseSocpStatus::solved) << free_r.message;
    SecondOrderCone c;
    c.C = MatrixXd::NullaryExpr(2, n, [&] { return u(rng); });
    c.d = -c.C * xf;   // ‖C xf + d‖ = 0
    c.e = Vector::NullaryExpr(n, [&] { return 0.05 * u(rng); });
    const double f_lo = -c.e.dot(xf), f_hi = (c.C * free_r.x + c.d).norm() - c.e.dot(free_r.x);
    ASSERT_GT(f_hi, f_lo) << "trial " << trial;
    c.f = f_lo + 0.3 * (f_hi - f_lo);
    ASSERT_LT(cone_slack(c, free_r.x), 0);   // violated without the cone
    p.cones.push_back(c);
    DenseSocpWorkspace ws(DenseSocpSizes::of(p));
    DenseSocpResult r(ws.sizes());
    solve_dense_socp(p, ws, r, untimed());
    ASSERT_TRUE(r.converged()) << "trial " << trial << ": " << r.message;
    acceptable += r.status == DenseSocpStatus::acceptable;
    EXPECT_NEAR(cone_slack(p.cones[0], r.x), 0, 1e-7) << "trial " << trial;   // active
    EXPECT_GT(r.u_cones[0], 1e-6);                                           // with a positive multiplier …
    EXPECT_GE(r.u_cones[0] - r.u_cones.tail(2).norm(), -1e-9);               // … inside the dual cone
    EXPECT_LT(stationarity(p, r), 1e-7);
    expect_matches_ipopt(p, r, ipopt_reference(p), &max_dx, &max_df);
  }
  std::printf("active cone vs Ipopt: max |dx| %.3g, max rel |df| %.3g, %d of 20 acceptable\n", max_dx, max_df, acceptable);
}

TEST(DenseSocp, RmrShapedFrameMatchesIpoptWithTheConeActive) {
  double max_dx = 0, max_df = 0;
  for (unsigned seed = 1; seed <= 5; ++seed) {
    const RmrShape shape(seed);
    DenseSocpProblem free_p, p;
    shape.frame(0.3, shape.a_true, free_p, false);
    shape.frame(0.3, shape.a_true, p);
    DenseSocpWorkspace free_ws(DenseSocpSizes::of(free_p)), ws(DenseSocpSizes::of(p));
    DenseSocpResult free_r(free_ws.sizes()), r(ws.sizes());
    ASSERT_EQ(solve_dense_socp(free_p, free_ws, free_r, untimed()), DenseSocpStatus::solved) << free_r.message;
    solve_dense_socp(p, ws, r, untimed());
    ASSERT_TRUE(r.converged()) << r.message;
    EXPECT_LT(cone_slack(p.cones[0], free_r.x), 0) << "seed " << seed << ": the cone should bind";
    EXPECT_NEAR(cone_slack(p.cones[0], r.x), 0, 1e-6) << "seed " << seed;
    EXPECT_LT((p.A_eq * r.x - p.b_eq).cwiseAbs().maxCoeff(), 1e-8);
    EXPECT_GE((r.x - p.lb).minCoeff(), -1e-9);
    EXPECT_GE((p.ub - r.x).minCoeff(), -1e-9);
    expect_matches_ipopt(p, r, ipopt_reference(p), &max_dx, &max_df);
    std::printf("RMR seed %u: %s in %d iterations, cone multiplier %.3g, %.1f us\n", seed, std::string(to_string(r.status)).c_str(), r.iterations, r.u_cones[0], 1e6 * r.solve_time);
  }
  std::printf("RMR-shaped vs Ipopt: max |dx| %.3g, max rel |df| %.3g\n", max_dx, max_df);
}

// A fixed variable (lb = ub) has no interior; it still converges to Ipopt's solution.
TEST(DenseSocp, FixedVariableMatchesIpopt) {
  std::mt19937 rng(13);
  Vector xf;
  DenseSocpProblem p = random_qp(rng, 10, 2, 1, &xf);
  p.lb[3] = p.ub[3] = xf[3];
  DenseSocpWorkspace ws(DenseSocpSizes::of(p));
  DenseSocpResult r(ws.sizes());
  solve_dense_socp(p, ws, r, untimed());
  ASSERT_TRUE(r.converged()) << to_string(r.status) << ": " << r.message;
  EXPECT_NEAR(r.x[3], xf[3], 1e-8);
  double max_dx = 0, max_df = 0;
  expect_matches_ipopt(p, r, ipopt_reference(p), &max_dx, &max_df);
  std::printf("fixed variable: %s in %d iterations, |dx| %.3g\n", std::string(to_string(r.status)).c_str(), r.iterations, max_dx);
}

TEST(DenseSocp, ContradictoryEqualitiesAreInfeasible) {
  DenseSocpProblem p;
  p.H = MatrixXd::Identity(3, 3), p.g = Vector::Zero(3);
  p.A_eq.resize(2, 3);
  p.A_eq << 1, 1, 0, 1, 1, 0;   // x0 + x1 = 1 and x0 + x1 = 2
  p.b_eq = Eigen::Vector2d(1, 2);
  p.A_in.resize(0, 3), p.l_A.resize(0), p.u_A.resize(0);
  p.lb = Vector::Constant(3, -10), p.ub = Vector::Constant(3, 10);
  DenseSocpWorkspace ws(DenseSocpSizes::of(p));
  DenseSocpResult r(ws.sizes());
  EXPECT_EQ(solve_dense_socp(p, ws, r, untimed()), DenseSocpStatus::infeasible) << to_string(r.status) << ": " << r.message;
  EXPECT_TRUE(r.x.allFinite());
  // The Farkas certificate, normalised: A_eqᵀy − z_lower + z_upper = 0 with b_eqᵀy − lbᵀz_lower + ubᵀz_upper = −1.
  EXPECT_NEAR(p.b_eq.dot(r.y_eq) - p.lb.dot(r.z_lower) + p.ub.dot(r.z_upper), -1, 1e-6);
  EXPECT_LT((p.A_eq.transpose() * r.y_eq - r.z_lower + r.z_upper).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_GT(std::abs(r.y_eq[0]), 1e-3);   // it is the equalities that conflict
}

TEST(DenseSocpInfeasible, ConeOutOfReachOfTheBoundsIsInfeasible) {
  // x ∈ [0, 1]², ‖x − (5, 5)‖ ≤ 1: the disc is 4√2 − 1 ≈ 4.7 away from the box.
  DenseSocpProblem p;
  p.H = MatrixXd::Identity(2, 2), p.g = Vector::Zero(2);
  p.A_eq.resize(0, 2), p.b_eq.resize(0), p.A_in.resize(0, 2), p.l_A.resize(0), p.u_A.resize(0);
  p.lb = Vector::Zero(2), p.ub = Vector::Ones(2);
  p.cones.push_back({MatrixXd::Identity(2, 2), Eigen::Vector2d(-5, -5), Vector::Zero(2), 1.0});
  DenseSocpWorkspace ws(DenseSocpSizes::of(p));
  DenseSocpResult r(ws.sizes());
  EXPECT_EQ(solve_dense_socp(p, ws, r, untimed()), DenseSocpStatus::infeasible) << to_string(r.status) << ": " << r.message;
  EXPECT_TRUE(r.x.allFinite() && r.u_cones.allFinite() && r.z_lower.allFinite() && r.z_upper.allFinite());
  EXPECT_LT(r.iterations, 50);
  // An RMR frame whose cone cannot be met: every muscle pulls 60° off the axis to the same side, so their
  // shear grows 5× faster than the cone's radius, and F0's 35 N of shear needs ≥ 63 N of compression.
  RmrShape shape(3);
  for (int i = 0; i < RmrShape::muscles; ++i) shape.U.col(i) << std::sin(M_PI / 3), 0, std::cos(M_PI / 3);
  DenseSocpProblem q;
  shape.frame(0.3, shape.a_true, q);
  DenseSocpWorkspace wq(DenseSocpSizes::of(q));
  DenseSocpResult rq(wq.sizes());
  EXPECT_EQ(solve_dense_socp(q, wq, rq, untimed()), DenseSocpStatus::infeasible) << to_string(rq.status) << ": " << rq.message;
  EXPECT_TRUE(rq.x.allFinite());
}

TEST(DenseSocp, UnboundedObjectiveIsDualInfeasible) {
  // min ½x0² − x1 with x1 ≥ 0 and nothing above it.
  DenseSocpProblem p;
  p.H = Eigen::Vector2d(1, 0).asDiagonal(), p.g = Eigen::Vector2d(0, -1);
  p.A_eq.resize(0, 2), p.b_eq.resize(0), p.A_in.resize(0, 2), p.l_A.resize(0), p.u_A.resize(0);
  p.lb = Eigen::Vector2d(-infinity, 0), p.ub = Vector::Constant(2, infinity);
  DenseSocpWorkspace ws(DenseSocpSizes::of(p));
  DenseSocpResult r(ws.sizes());
  EXPECT_EQ(solve_dense_socp(p, ws, r, untimed()), DenseSocpStatus::dual_infeasible) << to_string(r.status) << ": " << r.message;
  EXPECT_GT(r.x[1], 0);   // the ray
}

// The next frame of a slow motion: a warm start from the previous frame's solution takes fewer iterations
// than a cold start and lands on the same solution.
TEST(DenseSocp, WarmStartFromThePreviousFrameTakesFewerIterations) {
  const RmrShape shape(4);
  DenseSocpProblem p;
  shape.frame(0.0, shape.a_true, p);
  DenseSocpWorkspace ws(DenseSocpSizes::of(p));
  DenseSocpResult prev(ws.sizes()), cold(ws.sizes()), warm(ws.sizes());
  solve_dense_socp(p, ws, prev, untimed());
  ASSERT_TRUE(prev.converged()) << prev.message;
  int cold_total = 0, warm_total = 0;
  Vector a_prev = prev.x.head(RmrShape::muscles);
  for (int k = 1; k <= 20; ++k) {
    shape.frame(0.01 * k, a_prev, p);
    solve_dense_socp(p, ws, cold, untimed());
    ASSERT_TRUE(cold.converged()) << cold.message;
    solve_dense_socp(p, ws, warm, untimed(), {&prev});
    ASSERT_TRUE(warm.converged()) << warm.message;
    EXPECT_LT((warm.x - cold.x).cwiseAbs().maxCoeff(), 1e-6) << "frame " << k;
    cold_total += cold.iterations, warm_total += warm.iterations;
    prev = warm;
    a_prev = warm.x.head(RmrShape::muscles);
  }
  std::printf("20 frames: cold %d iterations, warm %d\n", cold_total, warm_total);
  EXPECT_LT(warm_total, cold_total);
}

TEST(DenseSocp, BadInputIsInvalidProblemNamingTheField) {
  const RmrShape shape(5);
  DenseSocpProblem good;
  shape.frame(0.1, shape.a_true, good);
  DenseSocpWorkspace ws(DenseSocpSizes::of(good));
  DenseSocpResult r(ws.sizes());
  auto expect_invalid = [&](const DenseSocpProblem& p, const std::string& field, const DenseSocpOptions& o = {}) {
    EXPECT_EQ(solve_dense_socp(p, ws, r, o), DenseSocpStatus::invalid_problem) << field;
    EXPECT_NE(r.message.find(field), std::string::npos) << r.message;
    EXPECT_EQ(r.iterations, 0);
  };
  DenseSocpProblem p = good;
  p.H(3, 4) = NAN;
  expect_invalid(p, "problem.H(3, 4)");
  p = good, p.H(0, 1) = 1;
  expect_invalid(p, "not symmetric");
  p = good, p.g.resize(24);
  expect_invalid(p, "problem.g has 24 entries");
  p = good, p.lb[3] = 0.9, p.ub[3] = 0.2;
  expect_invalid(p, "problem.ub[3] = 0.2 < problem.lb[3] = 0.9");
  p = good, p.ub[1] = -infinity;
  expect_invalid(p, "problem.ub[1] is -infinity");
  p = good, p.b_eq[2] = infinity;
  expect_invalid(p, "problem.b_eq[2]");
  p = good, p.cones[0].d[1] = NAN;
  expect_invalid(p, "problem.cones[0].d[1]");
  p = good, p.cones[0].C.resize(3, 25);
  expect_invalid(p, "problem.cones[0].C is 3 x 25");
  p = good, p.cones.clear();
  expect_invalid(p, "problem.cones has 0 cones");
  DenseSocpOptions o;
  o.max_iterations = 0;
  expect_invalid(good, "options.max_iterations", o);
  o = {}, o.tolerance_feasibility = NAN;
  expect_invalid(good, "options.tolerance_feasibility", o);
  DenseSocpResult bad_prev(ws.sizes());
  bad_prev.x[7] = NAN;
  EXPECT_EQ(solve_dense_socp(good, ws, r, untimed(), {&bad_prev}), DenseSocpStatus::invalid_problem);
  EXPECT_NE(r.message.find("warm_start.previous->x[7]"), std::string::npos) << r.message;
  // And the good problem still solves in the same workspace.
  EXPECT_EQ(solve_dense_socp(good, ws, r, untimed()), DenseSocpStatus::solved) << r.message;
}

TEST(DenseSocp, IterationAndTimeLimitsStopTheSolve) {
  const RmrShape shape(2);
  DenseSocpProblem p;
  shape.frame(0.1, shape.a_true, p);
  DenseSocpWorkspace ws(DenseSocpSizes::of(p));
  DenseSocpResult r(ws.sizes());
  DenseSocpOptions o = untimed();
  o.max_iterations = 2;
  EXPECT_EQ(solve_dense_socp(p, ws, r, o), DenseSocpStatus::max_iterations);
  EXPECT_EQ(r.iterations, 2);
  EXPECT_TRUE(r.x.allFinite());
  o = {}, o.max_time = 1e-9;
  EXPECT_EQ(solve_dense_socp(p, ws, r, o), DenseSocpStatus::time_limit);
  EXPECT_TRUE(r.x.allFinite());
}

}  // namespace
