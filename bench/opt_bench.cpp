// The Ipopt wrapper's cost per solve and per Ipopt iteration: a 25-variable dense QP with 5 equality
// constraints (the size of one muscle-redundancy frame), with and without bounds, cold and warm; and HS071.
// DESIGN.md §4 expects ≈ 0.5 ms per iteration from Debian's Ipopt 3.11 + MUMPS. Run: build/bench/opt_bench
#include <benchmark/benchmark.h>

#include <random>

#include "cuffwatch/opt/ipopt_solver.hpp"

using namespace cuffwatch::opt;

namespace {

// min ½ xᵀQx + cᵀx  s.t.  A x = b (5 rows),  optionally 0 ≤ x ≤ 1. Q = MᵀM/n + I, everything dense and
// drawn once from a fixed seed; b = A·(0.5, …, 0.5) so the box and the equalities meet.
class DenseQp : public Nlp {
 public:
  static constexpr int n = 25, m = 5;

  explicit DenseQp(bool box) : box_(box) {
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(-1, 1);
    Eigen::MatrixXd M(n, n);
    for (int i = 0; i < n * n; ++i) M.data()[i] = u(rng);
    Q_ = M.transpose() * M / n + Eigen::MatrixXd::Identity(n, n);
    A_.resize(m, n);
    for (int i = 0; i < m * n; ++i) A_.data()[i] = u(rng);
    c_.resize(n);
    for (int i = 0; i < n; ++i) c_[i] = 2 * u(rng);
    b_ = A_ * Vector::Constant(n, 0.5);
  }
  Vector& linear_cost() { return c_; }

  int num_variables() const override { return n; }
  int num_constraints() const override { return m; }
  Bounds bounds() const override {
    const double lo = box_ ? 0 : -infinity, hi = box_ ? 1 : infinity;
    return {Vector::Constant(n, lo), Vector::Constant(n, hi), b_, b_};
  }
  Vector starting_point() const override { return Vector::Constant(n, 0.5); }
  double objective(const ConstVectorRef& x) override { return 0.5 * x.dot(Q_ * x) + c_.dot(x); }
  void gradient(const ConstVectorRef& x, VectorRef g) override { g.noalias() = Q_ * x + c_; }
  void constraints(const ConstVectorRef& x, VectorRef g) override { g.noalias() = A_ * x; }
  SparsityPattern jacobian_structure() const override { return dense_pattern(m, n); }
  void jacobian_values(const ConstVectorRef&, VectorRef v) override {
    for (int i = 0, k = 0; i < m; ++i)
      for (int j = 0; j < n; ++j) v[k++] = A_(i, j);
  }
  bool has_hessian() const override { return true; }
  SparsityPattern hessian_structure() const override { return lower_triangle_pattern(n); }
  void hessian_values(const ConstVectorRef&, double s, const ConstVectorRef&, VectorRef v) override {
    for (int i = 0, k = 0; i < n; ++i)
      for (int j = 0; j <= i; ++j) v[k++] = s * Q_(i, j);
  }

 private:
  bool box_;
  Eigen::MatrixXd Q_, A_;
  Vector c_, b_;
};

class Hs071 : public Nlp {
 public:
  int num_variables() const override { return 4; }
  int num_constraints() const override { return 2; }
  Bounds bounds() const override {
    return {Vector::Constant(4, 1.0), Vector::Constant(4, 5.0), Eigen::Vector2d(25, 40), Eigen::Vector2d(infinity, 40)};
  }
  Vector starting_point() const override { return Eigen::Vector4d(1, 5, 5, 1); }
  double objective(const ConstVectorRef& x) override { return x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2]; }
  void gradient(const ConstVectorRef& x, VectorRef g) override {
    g << x[3] * (2 * x[0] + x[1] + x[2]), x[0] * x[3], x[0] * x[3] + 1, x[0] * (x[0] + x[1] + x[2]);
  }
  void constraints(const ConstVectorRef& x, VectorRef g) override { g << x.prod(), x.squaredNorm(); }
  SparsityPattern jacobian_structure() const override { return dense_pattern(2, 4); }
  void jacobian_values(const ConstVectorRef& x, VectorRef v) override {
    v << x[1] * x[2] * x[3], x[0] * x[2] * x[3], x[0] * x[1] * x[3], x[0] * x[1] * x[2], 2 * x[0], 2 * x[1], 2 * x[2], 2 * x[3];
  }
  bool has_hessian() const override { return true; }
  SparsityPattern hessian_structure() const override { return lower_triangle_pattern(4); }
  void hessian_values(const ConstVectorRef& x, double s, const ConstVectorRef& l, VectorRef v) override {
    v << s * 2 * x[3] + 2 * l[1], s * x[3] + l[0] * x[2] * x[3], 2 * l[1], s * x[3] + l[0] * x[1] * x[3], l[0] * x[0] * x[3], 2 * l[1],
        s * (2 * x[0] + x[1] + x[2]) + l[0] * x[1] * x[2], s * x[0] + l[0] * x[0] * x[2], s * x[0] + l[0] * x[0] * x[1], 2 * l[1];
  }
};

// The timed loop every benchmark shares: one full solve per iteration; reports Ipopt iterations per solve
// and wall time per Ipopt iteration.
void time_solves(benchmark::State& state, Nlp& p, const IpoptOptions& o) {
  long iterations = 0;
  for (auto _ : state) {
    const SolveResult r = solve_with_ipopt(p, o);
    if (!r.converged()) {
      state.SkipWithError(r.message.c_str());
      return;
    }
    iterations += r.iterations;
    benchmark::DoNotOptimize(r.objective);
  }
  state.counters["ipopt_iters"] = benchmark::Counter(static_cast<double>(iterations), benchmark::Counter::kAvgIterations);
  state.counters["s_per_ipopt_iter"] =
      benchmark::Counter(static_cast<double>(iterations), benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}

void BM_IpoptDenseQp25Box(benchmark::State& state) {
  DenseQp p(true);
  time_solves(state, p, {});
}
BENCHMARK(BM_IpoptDenseQp25Box)->Unit(benchmark::kMillisecond)->UseRealTime();

// The same with MUMPS's workspace margin at the given percentage (Ipopt's default is 1000; ours 20).
void BM_IpoptDenseQp25BoxMumpsMem(benchmark::State& state) {
  DenseQp p(true);
  IpoptOptions o;
  o.mumps_mem_percent = static_cast<int>(state.range(0));
  time_solves(state, p, o);
}
BENCHMARK(BM_IpoptDenseQp25BoxMumpsMem)->Arg(10)->Arg(100)->Arg(1000)->Unit(benchmark::kMillisecond)->UseRealTime();

// Equalities only: Ipopt's Newton step solves the QP at once, so this is the fixed cost of a solve.
void BM_IpoptDenseQp25EqualityOnly(benchmark::State& state) {
  DenseQp p(false);
  time_solves(state, p, {});
}
BENCHMARK(BM_IpoptDenseQp25EqualityOnly)->Unit(benchmark::kMillisecond)->UseRealTime();

// The next frame of a stream: the cost vector moved by 2 %, started from the previous frame's solution.
void BM_IpoptDenseQp25BoxWarmStart(benchmark::State& state) {
  DenseQp previous(true);
  const SolveResult r = solve_with_ipopt(previous);
  DenseQp p(true);
  p.linear_cost() *= 1.02;
  IpoptOptions o;
  o.warm_start = WarmStart::from(r);
  time_solves(state, p, o);
}
BENCHMARK(BM_IpoptDenseQp25BoxWarmStart)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_IpoptHs071(benchmark::State& state) {
  Hs071 p;
  time_solves(state, p, {});
}
BENCHMARK(BM_IpoptHs071)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
