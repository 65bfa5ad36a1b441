// The dense SOCP solver on a synthetic RMR-shaped problem (22 activations + 3 reserves, 3 acceleration equalities,
// the glenohumeral cone; tests/unit/dense_socp_test.cpp describes the instance) along 1,000 slowly varying frames —
// 10 s of motion at 100 Hz, each frame's activation bounds from the previous frame's solution — cold and warm-started,
// with median and p99 per solve and heap allocations per solve (malloc interposed: must be 0); the same frames with
// Ipopt for the ratio. Run: build/bench/dense_socp_bench
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <random>
#include <vector>

#include <Eigen/LU>

#include "allocation_counter.hpp"
#include "cuffwatch/opt/dense_socp.hpp"
#include "cuffwatch/opt/ipopt_solver.hpp"

using namespace cuffwatch::opt;
using Eigen::MatrixXd;

namespace {

constexpr int muscles = 22, reserves = 3, n = muscles + reserves, frames = 1000;

// The synthetic RMR instance of the unit test (same construction, same seed 4): made-up muscle geometry with
// realistic magnitudes; the muscle parameters vary slowly with t.
struct RmrShape {
  MatrixXd R = MatrixXd(3, muscles), U = MatrixXd(3, muscles);
  Vector F_max = Vector(muscles), phase = Vector(muscles), rate = Vector(muscles), a_true = Vector(muscles);
  Eigen::Matrix3d inertia;

  explicit RmrShape(unsigned seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u01(0, 1);
    for (int i = 0; i < muscles; ++i) {
      const double arm = i < 8 ? 0.01 + 0.015 * u01(rng) : 0.02 + 0.03 * u01(rng);
      for (int j = 0; j < 3; ++j) R(j, i) = (u01(rng) < 0.5 ? -1 : 1) * arm * (0.5 + 0.5 * u01(rng));
      F_max[i] = 100 + 900 * u01(rng);
      phase[i] = 6.283 * u01(rng), rate[i] = 0.5 + u01(rng);
      const double off = (i < 8 ? 15 * u01(rng) : 35 + 40 * u01(rng)) * M_PI / 180, az = i < 8 ? 6.283 * u01(rng) : 1.2 * (u01(rng) - 0.5);
      U.col(i) << std::sin(off) * std::cos(az), std::sin(off) * std::sin(az), std::cos(off);
      a_true[i] = 0.05 + 0.25 * u01(rng);
    }
    const Eigen::Matrix3d B = Eigen::Matrix3d::Random() * 0.03;
    inertia = B * B.transpose() + Eigen::Vector3d(0.05 + 0.15 * u01(rng), 0.05 + 0.15 * u01(rng), 0.05 + 0.15 * u01(rng)).asDiagonal().toDenseMatrix();
  }

  void frame(double t, const Vector& a_prev, DenseSocpProblem& p) const {
    Vector force(muscles), act(muscles);
    for (int i = 0; i < muscles; ++i) {
      force[i] = F_max[i] * (0.8 + 0.2 * std::sin(rate[i] * t + phase[i]));
      act[i] = a_true[i] * (1 + 0.3 * std::sin(0.7 * t + phase[i]));
    }
    MatrixXd torque(3, n);
    torque.leftCols(muscles) = R * force.asDiagonal();
    torque.rightCols(reserves) = 10 * Eigen::Matrix3d::Identity();
    p.H = Vector::Constant(n, 2.0).asDiagonal();
    p.H.diagonal().tail(reserves).setConstant(20.0);
    p.g = Vector::Zero(n);
    p.A_eq = inertia.inverse() * torque;
    p.b_eq = inertia.inverse() * (torque.leftCols(muscles) * act);
    p.A_in.resize(0, n), p.l_A.resize(0), p.u_A.resize(0);
    p.lb.resize(n), p.ub.resize(n);
    for (int i = 0; i < muscles; ++i) {
      const double a = a_prev[i], dt = 0.01;
      p.lb[i] = std::clamp(a - a * (0.5 + 1.5 * a) * dt / 0.04, 0.01, 1.0);
      p.ub[i] = std::clamp(a + (1 - a) / (0.5 + 1.5 * a) * dt / 0.01, 0.01, 1.0);
    }
    p.lb.tail(reserves).setConstant(-100), p.ub.tail(reserves).setConstant(100);
    MatrixXd RF = MatrixXd::Zero(3, n);
    RF.leftCols(muscles) = U * force.asDiagonal();
    const Eigen::Vector3d F0(30 * std::sin(0.5 * t), 25 + 10 * std::cos(0.3 * t), 40);
    const double tan_max = std::tan(19.03 * M_PI / 180);
    p.cones.resize(1);
    p.cones[0].C = RF.topRows(2);
    p.cones[0].d = F0.head(2);
    p.cones[0].e = tan_max * RF.row(2).transpose();
    p.cones[0].f = tan_max * F0[2];
  }
};

// The motion, built once: frame k's bounds come from frame k−1's solution, as a streaming RMR would make them;
// solutions[k] is frame k's solution (the warm start of frame k + 1).
struct Motion {
  std::vector<DenseSocpProblem> problems;
  std::vector<DenseSocpResult> solutions;
  DenseSocpSizes sizes;

  Motion() {
    const RmrShape shape(4);
    DenseSocpProblem p;
    shape.frame(0, shape.a_true, p);
    sizes = DenseSocpSizes::of(p);
    DenseSocpWorkspace ws(sizes);
    Vector a_prev = shape.a_true;
    for (int k = 0; k < frames; ++k) {
      shape.frame(0.01 * k, a_prev, p);
      DenseSocpResult r(sizes);
      solve_dense_socp(p, ws, r, {}, {k > 0 ? &solutions.back() : nullptr});
      problems.push_back(p);
      solutions.push_back(r);
      a_prev = r.x.head(muscles);
    }
  }
};
const Motion& motion() {
  static const Motion m;
  return m;
}

// A local copy of the unit test's Nlp form (the cone as ‖Cx + d‖² ≤ (eᵀx + f)², eᵀx + f ≥ 0), for Ipopt.
class SocpNlp : public Nlp {
 public:
  const DenseSocpProblem* p = nullptr;
  int num_variables() const override { return n; }
  int num_constraints() const override { return 5; }
  Bounds bounds() const override {
    Bounds b{p->lb, p->ub, Vector(5), Vector(5)};
    b.g_lower << p->b_eq, -infinity, 0;
    b.g_upper << p->b_eq, 0, infinity;
    return b;
  }
  Vector starting_point() const override { return 0.5 * (p->lb + p->ub); }
  double objective(const ConstVectorRef& x) override { return 0.5 * x.dot(p->H * x) + p->g.dot(x); }
  void gradient(const ConstVectorRef& x, VectorRef g) override { g = p->H * x + p->g; }
  void constraints(const ConstVectorRef& x, VectorRef g) override {
    const SecondOrderCone& c = p->cones[0];
    const double t = c.e.dot(x) + c.f;
    g << p->A_eq * x, (c.C * x + c.d).squaredNorm() - t * t, t;
  }
  SparsityPattern jacobian_structure() const override { return dense_pattern(5, n); }
  void jacobian_values(const ConstVectorRef& x, VectorRef v) override {
    const SecondOrderCone& c = p->cones[0];
    const double t = c.e.dot(x) + c.f;
    MatrixXd J(5, n);
    J.topRows(3) = p->A_eq;
    J.row(3) = 2 * (c.C.transpose() * (c.C * x + c.d) - t * c.e).transpose();
    J.row(4) = c.e.transpose();
    for (int i = 0, k = 0; i < 5; ++i)
      for (int j = 0; j < n; ++j) v[k++] = J(i, j);
  }
  bool has_hessian() const override { return true; }
  SparsityPattern hessian_structure() const override { return lower_triangle_pattern(n); }
  void hessian_values(const ConstVectorRef&, double s, const ConstVectorRef& l, VectorRef v) override {
    const SecondOrderCone& c = p->cones[0];
    const MatrixXd L = s * p->H + l[3] * (2 * c.C.transpose() * c.C - 2 * c.e * c.e.transpose());
    for (int i = 0, k = 0; i < n; ++i)
      for (int j = 0; j <= i; ++j) v[k++] = L(i, j);
  }
};

void report(benchmark::State& state, std::vector<double>& times, long iterations, long solves, long allocations) {
  std::sort(times.begin(), times.end());
  const auto at = [&](double q) { return times[std::min(times.size() - 1, static_cast<std::size_t>(q * static_cast<double>(times.size())))]; };
  state.counters["median_us"] = 1e6 * at(0.5);
  state.counters["p99_us"] = 1e6 * at(0.99);
  state.counters["max_us"] = 1e6 * times.back();
  state.counters["solver_iters"] = static_cast<double>(iterations) / static_cast<double>(solves);
  state.counters["allocs_per_solve"] = static_cast<double>(allocations) / static_cast<double>(solves);
}

// One benchmark iteration = one frame, cycling through the motion; warm: from the previous frame's solution.
// With an argument: warm_start_push = 10^−arg (the comparison in docs/solvers.md, "Warm start").
void BM_DenseSocpRmrFrame(benchmark::State& state, bool warm) {
  const Motion& mo = motion();
  DenseSocpOptions o;
  if (state.range(0) > 0) o.warm_start_push = std::pow(10.0, -static_cast<double>(state.range(0)));
  DenseSocpWorkspace ws(mo.sizes);
  DenseSocpResult r(mo.sizes);
  std::vector<double> times;
  times.reserve(1 << 20);
  long iterations = 0, solves = 0, failures = 0, allocations = 0;
  int k = 1;
  for (auto _ : state) {
    const long before = g_allocations.load(std::memory_order_relaxed);
    const auto t0 = std::chrono::steady_clock::now();
    solve_dense_socp(mo.problems[k], ws, r, o, {warm ? &mo.solutions[k - 1] : nullptr});
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    allocations += g_allocations.load(std::memory_order_relaxed) - before;
    if (times.size() < times.capacity()) times.push_back(dt);
    failures += !r.converged();
    iterations += r.iterations, ++solves;
    k = k + 1 < frames ? k + 1 : 1;
  }
  if (failures > 0) state.SkipWithError("a frame did not converge");
  if (allocations > 0) state.SkipWithError("the solver allocated on the heap");
  report(state, times, iterations, solves, allocations);
}
BENCHMARK_CAPTURE(BM_DenseSocpRmrFrame, cold, false)->Arg(0)->Iterations(3 * (frames - 1))->Unit(benchmark::kMicrosecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_DenseSocpRmrFrame, warm, true)->Arg(0)->Arg(2)->Arg(3)->Arg(6)->Arg(8)->Iterations(3 * (frames - 1))->Unit(benchmark::kMicrosecond)->UseRealTime();

// Ipopt on the first 200 frames of the same motion (≈ 5–10 ms each: the whole motion would take 10 s),
// cold (from the box's centre) or warm (from Ipopt's solution of the previous frame).
void BM_IpoptRmrFrame(benchmark::State& state, bool warm) {
  const Motion& mo = motion();
  constexpr int count = 200;
  SocpNlp nlp;
  std::vector<SolveResult> previous(count);
  if (warm)
    for (int k = 0; k < count; ++k) nlp.p = &mo.problems[k], previous[k] = solve_with_ipopt(nlp);
  std::vector<double> times;
  long iterations = 0, solves = 0, failures = 0;
  int k = 1;
  for (auto _ : state) {
    nlp.p = &mo.problems[k];
    IpoptOptions o;
    if (warm) o.warm_start = WarmStart::from(previous[k - 1]);
    const auto t0 = std::chrono::steady_clock::now();
    const SolveResult r = solve_with_ipopt(nlp, o);
    times.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    failures += !r.converged();
    iterations += r.iterations, ++solves;
    k = k + 1 < count ? k + 1 : 1;
  }
  if (failures > 0) state.SkipWithError("a frame did not converge");
  report(state, times, iterations, solves, 0);
}
BENCHMARK_CAPTURE(BM_IpoptRmrFrame, cold, false)->Iterations(199)->Unit(benchmark::kMicrosecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_IpoptRmrFrame, warm, true)->Iterations(199)->Unit(benchmark::kMicrosecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
