// The Ipopt wrapper on real Ipopt solves: Ipopt's documented HS071 example, a bound-constrained QP whose
// solution and multipliers are known in closed form (the KKT signs stated in nlp.hpp), infeasibility,
// iteration and time limits, warm starts, the derivative checker, concurrency, and malformed problems.
#include <gtest/gtest.h>
#include <time.h>

#include <cmath>
#include <chrono>
#include <functional>
#include <future>
#include <stdexcept>
#include <thread>
#include <utility>
#include <vector>

#include "cuffwatch/opt/ipopt_solver.hpp"

using namespace cuffwatch::opt;

namespace {

// Hock–Schittkowski problem 71, Ipopt's tutorial example:
//   min x1 x4 (x1 + x2 + x3) + x3   s.t.  x1 x2 x3 x4 ≥ 25,  Σ xi² = sum_squares (40),  1 ≤ xi ≤ 5,
// started at (1, 5, 5, 1). Exact gradient, Jacobian and Lagrangian Hessian (dense lower triangle).
class Hs071 : public Nlp {
 public:
  explicit Hs071(double sum_squares = 40) : sum_squares_(sum_squares) {}
  int objective_calls = 0;

  int num_variables() const override { return 4; }
  int num_constraints() const override { return 2; }
  Bounds bounds() const override {
    return {Vector::Constant(4, 1.0), Vector::Constant(4, 5.0), Eigen::Vector2d(25, sum_squares_), Eigen::Vector2d(infinity, sum_squares_)};
  }
  Vector starting_point() const override { return Eigen::Vector4d(1, 5, 5, 1); }

  double objective(const ConstVectorRef& x) override {
    ++objective_calls;
    return x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2];
  }
  void gradient(const ConstVectorRef& x, VectorRef g) override {
    g[0] = x[3] * (2 * x[0] + x[1] + x[2]);
    g[1] = x[0] * x[3];
    g[2] = x[0] * x[3] + 1;
    g[3] = x[0] * (x[0] + x[1] + x[2]);
  }
  void constraints(const ConstVectorRef& x, VectorRef g) override {
    g[0] = x.prod();
    g[1] = x.squaredNorm();
  }
  SparsityPattern jacobian_structure() const override { return dense_pattern(2, 4); }
  void jacobian_values(const ConstVectorRef& x, VectorRef v) override {
    v << x[1] * x[2] * x[3], x[0] * x[2] * x[3], x[0] * x[1] * x[3], x[0] * x[1] * x[2], 2 * x[0], 2 * x[1], 2 * x[2], 2 * x[3];
  }
  bool has_hessian() const override { return true; }
  SparsityPattern hessian_structure() const override { return lower_triangle_pattern(4); }
  void hessian_values(const ConstVectorRef& x, double s, const ConstVectorRef& l, VectorRef v) override {
    // Row by row: (0,0) (1,0) (1,1) (2,0) (2,1) (2,2) (3,0) (3,1) (3,2) (3,3).
    v << s * 2 * x[3] + 2 * l[1],                                              //
        s * x[3] + l[0] * x[2] * x[3], 2 * l[1],                                //
        s * x[3] + l[0] * x[1] * x[3], l[0] * x[0] * x[3], 2 * l[1],             //
        s * (2 * x[0] + x[1] + x[2]) + l[0] * x[1] * x[2], s * x[0] + l[0] * x[0] * x[2], s * x[0] + l[0] * x[0] * x[1], 2 * l[1];
  }

 private:
  double sum_squares_;
};

// Ipopt's documented HS071 solution (Ipopt documentation, "The C++ interface", hs071 output):
// x* = (1.00000000, 4.74299963, 3.82114998, 1.37940829), f* = 17.0140173 — 8-9 significant digits.
const Eigen::Vector4d hs071_x(1.00000000, 4.74299963, 3.82114998, 1.37940829);
const double hs071_f = 17.0140173;

// A bound-constrained QP with a closed-form solution:
//   min ½‖x − c‖²,  c = (2, 1, −1, 0, 3)
//   s.t. g1 = x1 + x2 + x3 ≤ 1,   1.5 ≤ g2 = x2 + x4 ≤ 3,
//        0 ≤ x1 ≤ 0.6,  0 ≤ x2, x3 ≤ 2,  −5 ≤ x4 ≤ 5,  x5 ≤ 1.
// Guessing the active set {g1 at its upper bound, g2 at its lower bound, x3 at 0, x5 at 1} and solving
// the KKT system of nlp.hpp (x − c + Jᵀλ − z_L + z_U = 0):
//   x3 = 0, x5 = 1; x1 = 2 − λ1, x2 = λ1 − 1 (g1 = 1), x4 = −λ2, x2 − 1 + λ1 + λ2 = 0, x2 + x4 = 1.5
//   ⇒ λ = (1.5, −1), x = (0.5, 0.5, 0, 1, 1), z_L3 = 1 + λ1 = 2.5, z_U5 = c5 − 1 = 2, f = 4.25;
// the guess holds: λ1 ≥ 0 at an upper bound, λ2 ≤ 0 at a lower bound, z ≥ 0, x1, x2, x4 strictly inside.
class BoundQp : public Nlp {
 public:
  int objective_calls = 0;
  const Vector c = (Vector(5) << 2, 1, -1, 0, 3).finished();

  int num_variables() const override { return 5; }
  int num_constraints() const override { return 2; }
  Bounds bounds() const override {
    return {(Vector(5) << 0, 0, 0, -5, -infinity).finished(), (Vector(5) << 0.6, 2, 2, 5, 1).finished(),
            Eigen::Vector2d(-infinity, 1.5), Eigen::Vector2d(1, 3)};
  }
  Vector starting_point() const override { return Vector::Constant(5, 0.1); }
  double objective(const ConstVectorRef& x) override {
    ++objective_calls;
    return 0.5 * (x - c).squaredNorm();
  }
  void gradient(const ConstVectorRef& x, VectorRef g) override { g = x - c; }
  void constraints(const ConstVectorRef& x, VectorRef g) override { g << x[0] + x[1] + x[2], x[1] + x[3]; }
  SparsityPattern jacobian_structure() const override { return {{0, 0, 0, 1, 1}, {0, 1, 2, 1, 3}}; }
  void jacobian_values(const ConstVectorRef&, VectorRef v) override { v.setOnes(); }
  bool has_hessian() const override { return true; }
  SparsityPattern hessian_structure() const override { return {{0, 1, 2, 3, 4}, {0, 1, 2, 3, 4}}; }
  void hessian_values(const ConstVectorRef&, double s, const ConstVectorRef&, VectorRef v) override { v.setConstant(s); }
};

// The unit disc and the half-plane x + y ≥ 3 do not meet (the line is 3/√2 ≈ 2.1 from the origin).
class Infeasible : public Nlp {
 public:
  int num_variables() const override { return 2; }
  int num_constraints() const override { return 2; }
  Bounds bounds() const override {
    return {Vector::Constant(2, -infinity), Vector::Constant(2, infinity), Eigen::Vector2d(-infinity, 3), Eigen::Vector2d(1, infinity)};
  }
  Vector starting_point() const override { return Eigen::Vector2d(0.5, 0.5); }
  double objective(const ConstVectorRef& x) override { return (x.array() - 2).square().sum(); }
  void gradient(const ConstVectorRef& x, VectorRef g) override { g = 2 * (x.array() - 2); }
  void constraints(const ConstVectorRef& x, VectorRef g) override { g << x.squaredNorm(), x[0] + x[1]; }
  SparsityPattern jacobian_structure() const override { return dense_pattern(2, 2); }
  void jacobian_values(const ConstVectorRef& x, VectorRef v) override { v << 2 * x[0], 2 * x[1], 1, 1; }
  bool has_hessian() const override { return true; }
  SparsityPattern hessian_structure() const override { return {{0, 1}, {0, 1}}; }
  void hessian_values(const ConstVectorRef&, double s, const ConstVectorRef& l, VectorRef v) override { v.setConstant(2 * s + 2 * l[0]); }
};

// Stationarity residual ∇f + Jᵀλ − z_L + z_U at the result (the sign convention of nlp.hpp).
Vector kkt_residual(Nlp& p, const SolveResult& r) {
  Vector grad(p.num_variables());
  p.gradient(r.x, grad);
  const SparsityPattern jac = p.jacobian_structure();
  Vector values(jac.nonzeros());
  p.jacobian_values(r.x, values);
  for (int k = 0; k < jac.nonzeros(); ++k) grad[jac.cols[k]] += values[k] * r.lambda[jac.rows[k]];
  return grad - r.z_lower + r.z_upper;
}

TEST(IpoptSolver, SolvesHs071ToIpoptsDocumentedSolution) {
  Hs071 p;
  const SolveResult r = solve_with_ipopt(p);
  ASSERT_EQ(r.status, SolveStatus::solved) << r.message;
  EXPECT_TRUE(r.converged());
  ASSERT_EQ(r.backend_status, 0);   // Ipopt's Solve_Succeeded
  // Ipopt's documented values carry 8-9 digits; the brief's bound is 1e-6.
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(r.x[i], hs071_x[i], 1e-6) << "x[" << i << "]";
  EXPECT_NEAR(r.objective, hs071_f, 1e-6);
  EXPECT_NEAR(r.g[0], 25, 1e-6);   // both constraints active at the solution
  EXPECT_NEAR(r.g[1], 40, 1e-6);
  EXPECT_LT(kkt_residual(p, r).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_GT(r.iterations, 0);
  EXPECT_LT(r.iterations, 30);
  EXPECT_GT(r.wall_time, 0);
  EXPECT_NE(r.message.find("optimal solution found"), std::string::npos) << r.message;
}

TEST(IpoptSolver, BoundQpMatchesClosedFormSolutionAndMultiplierSigns) {
  BoundQp p;
  const SolveResult r = solve_with_ipopt(p);
  ASSERT_EQ(r.status, SolveStatus::solved) << r.message;
  const Vector x = (Vector(5) << 0.5, 0.5, 0, 1, 1).finished();
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(r.x[i], x[i], 1e-7) << "x[" << i << "]";
  EXPECT_NEAR(r.objective, 4.25, 1e-7);
  EXPECT_NEAR(r.lambda[0], 1.5, 1e-6);    // g1 on its upper bound: λ ≥ 0
  EXPECT_NEAR(r.lambda[1], -1.0, 1e-6);   // g2 on its lower bound: λ ≤ 0
  const Vector z_l = (Vector(5) << 0, 0, 2.5, 0, 0).finished(), z_u = (Vector(5) << 0, 0, 0, 0, 2).finished();
  for (int i = 0; i < 5; ++i) {
    EXPECT_NEAR(r.z_lower[i], z_l[i], 1e-6) << "z_lower[" << i << "]";
    EXPECT_NEAR(r.z_upper[i], z_u[i], 1e-6) << "z_upper[" << i << "]";
  }
  EXPECT_LT(kkt_residual(p, r).cwiseAbs().maxCoeff(), 1e-7);
}

// Fixing x3 at 0 (x_lower = x_upper) keeps the solution; Ipopt 3.11 drops fixed variables from its
// iterate, and the wrapper restores their multiplier from stationarity: still z_lower,3 = 2.5.
TEST(IpoptSolver, FixedVariableGetsItsMultiplier) {
  struct Fixed : BoundQp {
    Bounds bounds() const override {
      Bounds b = BoundQp::bounds();
      b.x_upper[2] = 0;
      return b;
    }
  } p;
  const SolveResult r = solve_with_ipopt(p);
  ASSERT_EQ(r.status, SolveStatus::solved) << r.message;
  EXPECT_EQ(r.x[2], 0.0);
  EXPECT_NEAR(r.objective, 4.25, 1e-7);
  EXPECT_NEAR(r.z_lower[2], 2.5, 1e-6);
  EXPECT_EQ(r.z_upper[2], 0.0);
  EXPECT_LT(kkt_residual(p, r).cwiseAbs().maxCoeff(), 1e-7);
}

TEST(IpoptSolver, ReportsInfeasibleProblem) {
  Infeasible p;
  const SolveResult r = solve_with_ipopt(p);
  EXPECT_EQ(r.status, SolveStatus::infeasible) << r.message;
  EXPECT_FALSE(r.converged());
  ASSERT_EQ(r.x.size(), 2);
  // Ipopt's restoration phase minimises the ℓ1 violation max(0, x² + y² − 1) + max(0, 3 − x − y): by
  // symmetry on the diagonal x = y = t, where it is 3 − 2t inside the disc and grows (4t − 2 > 0) outside,
  // so the point of local infeasibility is the disc's edge t = 1/√2 — the disc is met, the line is not.
  EXPECT_NEAR(r.x[0], std::sqrt(0.5), 1e-4);
  EXPECT_NEAR(r.x[1], std::sqrt(0.5), 1e-4);
  EXPECT_NEAR(r.g[0], 1, 1e-4);
  EXPECT_NEAR(r.g[1], std::sqrt(2.0), 1e-4);
}

TEST(IpoptSolver, StopsAtMaxIterationsWithTheLastIterate) {
  Hs071 p;
  IpoptOptions o;
  o.max_iterations = 3;
  const SolveResult r = solve_with_ipopt(p, o);
  ASSERT_EQ(r.status, SolveStatus::max_iterations) << r.message;
  EXPECT_EQ(r.iterations, 3);
  ASSERT_EQ(r.x.size(), 4);
  // The last iterate: inside the bounds, not the start and not yet the solution; its objective and
  // constraint values are those of x.
  EXPECT_TRUE((r.x.array() >= 1 - 1e-6).all() && (r.x.array() <= 5 + 1e-6).all()) << r.x.transpose();
  EXPECT_GT((r.x - p.starting_point()).norm(), 1e-3);
  EXPECT_GT((r.x - Vector(hs071_x)).norm(), 1e-4);
  EXPECT_NEAR(r.objective, p.objective(r.x), 1e-9);
  Vector g(2);
  p.constraints(r.x, g);
  EXPECT_NEAR((r.g - g).norm(), 0, 1e-9);
}

// A slightly different problem's solution and multipliers are a better start than (1, 5, 5, 1).
TEST(IpoptSolver, WarmStartFromAPerturbedSolutionTakesFewerIterations) {
  Hs071 perturbed(40.5);
  const SolveResult previous = solve_with_ipopt(perturbed);
  ASSERT_EQ(previous.status, SolveStatus::solved) << previous.message;

  Hs071 p;
  const SolveResult cold = solve_with_ipopt(p);
  IpoptOptions o;
  o.warm_start = WarmStart::from(previous);
  const SolveResult warm = solve_with_ipopt(p, o);
  ASSERT_EQ(cold.status, SolveStatus::solved) << cold.message;
  ASSERT_EQ(warm.status, SolveStatus::solved) << warm.message;
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(warm.x[i], hs071_x[i], 1e-6);
  EXPECT_LT(warm.iterations, cold.iterations);
  std::printf("HS071: cold start %d iterations, warm start from sum_squares = 40.5: %d\n", cold.iterations, warm.iterations);

  // A primal-only warm start (x without multipliers) is accepted too.
  IpoptOptions primal;
  primal.warm_start = WarmStart{previous.x, {}, {}, {}};
  const SolveResult r = solve_with_ipopt(p, primal);
  ASSERT_EQ(r.status, SolveStatus::solved) << r.message;
  EXPECT_NEAR(r.objective, hs071_f, 1e-6);
}

TEST(IpoptSolver, DerivativeCheckerAgreesWithTheTestProblems) {
  IpoptOptions o;
  o.derivative_test = DerivativeTest::second_order;
  Hs071 hs071;
  BoundQp qp;
  Infeasible infeasible;
  for (Nlp* p : std::initializer_list<Nlp*>{&hs071, &qp, &infeasible}) {
    const SolveResult r = solve_with_ipopt(*p, o);
    ASSERT_TRUE(r.derivative_check.has_value()) << r.message;
    EXPECT_EQ(r.derivative_check->errors, 0) << r.derivative_check->report;
    EXPECT_TRUE(r.derivative_check->report.empty()) << r.derivative_check->report;
  }
}

// The checker is not a formality: a wrong gradient entry is caught and named.
TEST(IpoptSolver, DerivativeCheckerFlagsAWrongGradient) {
  struct WrongGradient : Hs071 {
    void gradient(const ConstVectorRef& x, VectorRef g) override {
      Hs071::gradient(x, g);
      g[2] += 0.5;
    }
  } p;
  IpoptOptions o;
  o.derivative_test = DerivativeTest::first_order;
  o.max_iterations = 0;
  const SolveResult r = solve_with_ipopt(p, o);
  ASSERT_TRUE(r.derivative_check.has_value()) << r.message;
  EXPECT_EQ(r.derivative_check->errors, 1);
  EXPECT_NE(r.derivative_check->report.find("grad_f["), std::string::npos) << r.derivative_check->report;
}

TEST(IpoptSolver, LimitedMemoryHessianReachesTheSameSolution) {
  struct NoHessian : Hs071 {
    bool has_hessian() const override { return false; }
  } p;
  const SolveResult r = solve_with_ipopt(p);   // automatic: L-BFGS for a problem without a Hessian
  ASSERT_TRUE(r.converged()) << r.message;
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(r.x[i], hs071_x[i], 1e-5);

  Hs071 with_hessian;
  IpoptOptions o;
  o.hessian_approximation = HessianApproximation::limited_memory;
  const SolveResult lbfgs = solve_with_ipopt(with_hessian, o);
  ASSERT_TRUE(lbfgs.converged()) << lbfgs.message;
  EXPECT_NEAR(lbfgs.objective, hs071_f, 1e-6);

  o.hessian_approximation = HessianApproximation::exact;
  const SolveResult refused = solve_with_ipopt(p, o);
  EXPECT_EQ(refused.status, SolveStatus::invalid_problem);
  EXPECT_NE(refused.message.find("hessian_approximation"), std::string::npos) << refused.message;
}

TEST(IpoptSolver, PrintsNothingToStdoutAndLogsOnRequest) {
  Hs071 p;
  testing::internal::CaptureStdout();
  const SolveResult quiet = solve_with_ipopt(p);
  IpoptOptions o;
  o.print_level = 5;
  const SolveResult verbose = solve_with_ipopt(p, o);
  const std::string printed = testing::internal::GetCapturedStdout();
  EXPECT_EQ(printed, "");
  EXPECT_EQ(quiet.log, "");
  EXPECT_NE(verbose.log.find("This is Ipopt version 3.11"), std::string::npos) << verbose.log.substr(0, 400);
  EXPECT_NE(verbose.log.find("EXIT: Optimal Solution Found"), std::string::npos);
}

// A problem whose every evaluation is slow: the wall-clock limit stops it with the last iterate.
TEST(IpoptSolver, StopsAtTheWallClockLimit) {
  struct Slow : Hs071 {
    double objective(const ConstVectorRef& x) override {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
      return Hs071::objective(x);
    }
  } p;
  IpoptOptions o;
  o.max_wall_time = 0.1;
  const SolveResult r = solve_with_ipopt(p, o);
  EXPECT_EQ(r.status, SolveStatus::time_limit) << r.message;
  EXPECT_NE(r.message.find("max_wall_time"), std::string::npos) << r.message;
  EXPECT_GE(r.wall_time, 0.1);
  EXPECT_LT(r.wall_time, 5.0);   // stopped within a few iterations of the limit, not after a full solve
  EXPECT_EQ(r.x.size(), 4);
  EXPECT_LT(r.cpu_time, r.wall_time);   // sleeping is not CPU
}

// The CPU limit counts this thread's CPU only (a busy objective burns it; sleeping would not).
TEST(IpoptSolver, StopsAtTheCpuTimeLimit) {
  struct Busy : Hs071 {
    double objective(const ConstVectorRef& x) override {
      const double until = cpu_now() + 0.01;
      volatile double sink = 0;
      while (cpu_now() < until) sink = sink + 1;
      return Hs071::objective(x);
    }
    static double cpu_now() {
      timespec ts{};
      clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
      return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
    }
  } p;
  IpoptOptions o;
  o.max_cpu_time = 0.05;
  const SolveResult r = solve_with_ipopt(p, o);
  EXPECT_EQ(r.status, SolveStatus::time_limit) << r.message;
  EXPECT_NE(r.message.find("max_cpu_time"), std::string::npos) << r.message;
  EXPECT_GE(r.cpu_time, 0.05);
  EXPECT_LT(r.iterations, 8);   // HS071 needs 8 iterations; the limit stopped it before
}

TEST(IpoptSolver, NanFromACallbackIsInvalidNumberNamingTheEntry) {
  struct NanGradient : Hs071 {
    void gradient(const ConstVectorRef& x, VectorRef g) override {
      Hs071::gradient(x, g);
      g[1] = std::nan("");
    }
  } p;
  const SolveResult r = solve_with_ipopt(p);
  EXPECT_EQ(r.status, SolveStatus::invalid_number) << r.message;
  EXPECT_NE(r.message.find("gradient()[1] = nan"), std::string::npos) << r.message;

  struct NanObjective : Hs071 {
    double objective(const ConstVectorRef&) override { return std::nan(""); }
  } q;
  const SolveResult s = solve_with_ipopt(q);
  EXPECT_EQ(s.status, SolveStatus::invalid_number) << s.message;
  EXPECT_NE(s.message.find("objective() = nan at iteration 0"), std::string::npos) << s.message;
}

TEST(IpoptSolver, RethrowsAnExceptionFromACallback) {
  struct Throws : Hs071 {
    int calls = 0;
    void constraints(const ConstVectorRef& x, VectorRef g) override {
      if (++calls == 3) throw std::domain_error("pose outside the model's range");
      Hs071::constraints(x, g);
    }
  } p;
  EXPECT_THROW(
      {
        try {
          solve_with_ipopt(p);
        } catch (const std::domain_error& e) {
          EXPECT_STREQ(e.what(), "pose outside the model's range");
          throw;
        }
      },
      std::domain_error);
  // The wrapper is usable again afterwards (the lock was released, Ipopt cleaned up).
  Hs071 q;
  EXPECT_EQ(solve_with_ipopt(q).status, SolveStatus::solved);
}

// Malformed problems and options are refused before Ipopt runs: no evaluation, no Ipopt status.
TEST(IpoptSolver, InvalidInputIsRefusedWithoutCallingIpopt) {
  struct Broken : BoundQp {
    std::function<void(Bounds&)> edit_bounds = [](Bounds&) {};
    std::function<void(SparsityPattern&)> edit_jacobian = [](SparsityPattern&) {}, edit_hessian = [](SparsityPattern&) {};
    Vector x0 = Vector::Constant(5, 0.1);
    Bounds bounds() const override {
      Bounds b = BoundQp::bounds();
      edit_bounds(b);
      return b;
    }
    Vector starting_point() const override { return x0; }
    SparsityPattern jacobian_structure() const override {
      SparsityPattern s = BoundQp::jacobian_structure();
      edit_jacobian(s);
      return s;
    }
    SparsityPattern hessian_structure() const override {
      SparsityPattern s = BoundQp::hessian_structure();
      edit_hessian(s);
      return s;
    }
  };
  struct Case {
    const char* what;
    std::function<void(Broken&, IpoptOptions&)> edit;
    const char* message;   // a part of the message that names the field at fault
  };
  const std::vector<Case> cases = {
      {"x_lower too short", [](Broken& b, IpoptOptions&) { b.edit_bounds = [](Bounds& x) { x.x_lower.resize(4); }; },
       "bounds().x_lower has 4 entries, expected n = 5"},
      {"g_upper too long", [](Broken& b, IpoptOptions&) { b.edit_bounds = [](Bounds& x) { x.g_upper = Vector::Ones(3); }; },
       "bounds().g_upper has 3 entries, expected m = 2"},
      {"NaN bound", [](Broken& b, IpoptOptions&) { b.edit_bounds = [](Bounds& x) { x.x_upper[3] = std::nan(""); }; },
       "bounds().x_upper[3] is NaN"},
      {"lower > upper", [](Broken& b, IpoptOptions&) { b.edit_bounds = [](Bounds& x) { x.g_lower[1] = 4; }; },
       "bounds().g_lower[1] = 4 > bounds().g_upper[1] = 3"},
      {"lower = +inf", [](Broken& b, IpoptOptions&) { b.edit_bounds = [](Bounds& x) { x.x_lower[0] = x.x_upper[0] = infinity; }; },
       "bounds().x_lower[0] is +infinity"},
      {"start too short", [](Broken& b, IpoptOptions&) { b.x0 = Vector::Zero(3); }, "starting_point() has 3 entries, expected n = 5"},
      {"NaN start", [](Broken& b, IpoptOptions&) { b.x0[2] = std::nan(""); }, "starting_point()[2] = nan is not finite"},
      {"Jacobian row out of range", [](Broken& b, IpoptOptions&) { b.edit_jacobian = [](SparsityPattern& s) { s.rows[4] = 2; }; },
       "jacobian_structure() entry 4 (2, 3) is outside the 2 x 5 matrix"},
      {"Jacobian index lists disagree", [](Broken& b, IpoptOptions&) { b.edit_jacobian = [](SparsityPattern& s) { s.cols.pop_back(); }; },
       "jacobian_structure() has 5 row indices but 4 column indices"},
      {"Hessian above the diagonal", [](Broken& b, IpoptOptions&) { b.edit_hessian = [](SparsityPattern& s) { s.cols[1] = 4; }; },
       "hessian_structure() entry 1 (1, 4) is above the diagonal"},
      {"warm start wrong size", [](Broken&, IpoptOptions& o) { o.warm_start = WarmStart{Vector::Zero(5), Vector::Zero(5), Vector::Zero(5), Vector::Zero(1)}; },
       "options.warm_start.lambda has 1 entries, expected m = 2"},
      {"unbounded wall time", [](Broken&, IpoptOptions& o) { o.max_wall_time = infinity; }, "options.max_wall_time must be a positive finite number"},
      {"negative tolerance", [](Broken&, IpoptOptions& o) { o.tolerance = -1; }, "options.tolerance must be a positive finite number (got -1)"},
      {"print level", [](Broken&, IpoptOptions& o) { o.print_level = 13; }, "options.print_level must be in 0..12"},
  };
  for (const Case& c : cases) {
    Broken b;
    IpoptOptions o;
    c.edit(b, o);
    const SolveResult r = solve_with_ipopt(b, o);
    EXPECT_EQ(r.status, SolveStatus::invalid_problem) << c.what << ": " << r.message;
    EXPECT_NE(r.message.find(c.message), std::string::npos) << c.what << ": " << r.message;
    EXPECT_FALSE(r.backend_status.has_value()) << c.what;
    EXPECT_EQ(b.objective_calls, 0) << c.what;
    EXPECT_EQ(r.x.size(), 0) << c.what;
  }
}

TEST(IpoptSolver, RefusesASolveNestedInACallback) {
  struct Nesting : Hs071 {
    SolveResult inner;
    double objective(const ConstVectorRef& x) override {
      if (inner.message.empty()) {
        Hs071 other;
        inner = solve_with_ipopt(other);
      }
      return Hs071::objective(x);
    }
  } p;
  const SolveResult outer = solve_with_ipopt(p);
  EXPECT_EQ(outer.status, SolveStatus::solved) << outer.message;
  EXPECT_EQ(p.inner.status, SolveStatus::invalid_problem);
  EXPECT_NE(p.inner.message.find("cannot nest"), std::string::npos) << p.inner.message;
}

TEST(IpoptSolver, ConcurrentSolvesFromTwoThreadsBothSucceed) {
  std::vector<SolveResult> results(4);
  std::vector<std::thread> threads;
  for (std::size_t i = 0; i < results.size(); ++i)
    threads.emplace_back([&results, i] {
      Hs071 p;
      results[i] = solve_with_ipopt(p);
    });
  for (auto& t : threads) t.join();
  for (const SolveResult& r : results) {
    ASSERT_EQ(r.status, SolveStatus::solved) << r.message;
    EXPECT_NEAR((r.x - Vector(hs071_x)).cwiseAbs().maxCoeff(), 0, 1e-6);
  }
}

// Solves are serialised: a call that cannot get the lock within its wall-time budget gives up cleanly.
TEST(IpoptSolver, GivesUpWaitingForAnotherSolveAtTheWallClockLimit) {
  std::promise<void> entered, release;
  std::shared_future<void> released = release.get_future().share();
  struct Blocking : Hs071 {
    std::promise<void>* entered = nullptr;
    std::shared_future<void> released;
    double objective(const ConstVectorRef& x) override {
      if (entered) std::exchange(entered, nullptr)->set_value();
      released.wait();
      return Hs071::objective(x);
    }
  };
  SolveResult first;
  std::thread holder([&] {
    Blocking p;
    p.entered = &entered;
    p.released = released;
    first = solve_with_ipopt(p);
  });
  entered.get_future().wait();   // the first solve is inside Ipopt, holding the lock

  Hs071 p;
  IpoptOptions o;
  o.max_wall_time = 0.05;
  const SolveResult waited = solve_with_ipopt(p, o);
  release.set_value();
  holder.join();

  EXPECT_EQ(waited.status, SolveStatus::time_limit) << waited.message;
  EXPECT_NE(waited.message.find("another Ipopt solve"), std::string::npos) << waited.message;
  EXPECT_FALSE(waited.backend_status.has_value());
  EXPECT_EQ(p.objective_calls, 0);
  EXPECT_GE(waited.wall_time, 0.05);
  EXPECT_EQ(first.status, SolveStatus::solved) << first.message;
}

}  // namespace
