// The sum-of-Gaussians fit of a map slice: evaluating a fitted slice (value + gradient, and with the Hessian)
// at random poses, and one K = 3 fit of a slice. Target (issue 5): fit value+gradient ≤ 100 ns for K = 3.
// Run: build/bench/fit_bench
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <vector>

#include "cuffwatch/common/allocator_tuning.hpp"
#include "cuffwatch/maps/gaussian_fit.hpp"

using namespace cuffwatch::maps;

namespace {

// Three components and an offset of the size the passive cuff map's fits have (normalised axes).
SliceFit three_components() {
  SliceFit f;
  f.g = {{3.0, 0.25, 0.62, 0.20, 0.15}, {1.5, 0.75, 0.21, 0.10, 0.25}, {-0.8, 0.3, 0.4, 0.12, 0.3}};
  f.offset = 0.4;
  return f;
}

// Random poses over the standard slice, drawn up front so the loop times the evaluation only.
struct Poses {
  std::vector<double> pe, se;
  explicit Poses(std::size_t n) {
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> p(-20, 156), s(0, 140);
    for (std::size_t i = 0; i < n; ++i) pe.push_back(p(rng)), se.push_back(s(rng));
  }
};

void BM_FitValueGradientK3(benchmark::State& state) {
  const SliceFit f = three_components();
  const Poses q(4096);
  std::size_t i = 0;
  Eigen::Vector2d g;
  for (auto _ : state) {
    const double v = f.evaluate(q.pe[i], q.se[i], &g);
    benchmark::DoNotOptimize(v);
    benchmark::DoNotOptimize(g);
    i = (i + 1) & 4095;
  }
}
BENCHMARK(BM_FitValueGradientK3)->Unit(benchmark::kNanosecond);

void BM_FitValueGradientHessianK3(benchmark::State& state) {
  const SliceFit f = three_components();
  const Poses q(4096);
  std::size_t i = 0;
  Eigen::Vector2d g;
  Eigen::Matrix2d h;
  for (auto _ : state) {
    const double v = f.evaluate(q.pe[i], q.se[i], &g, &h);
    benchmark::DoNotOptimize(v);
    benchmark::DoNotOptimize(g);
    benchmark::DoNotOptimize(h);
    i = (i + 1) & 4095;
  }
}
BENCHMARK(BM_FitValueGradientHessianK3)->Unit(benchmark::kNanosecond);

// One K = 3 fit (greedy, no warm start) of a standard 45 × 36 slice sampled from three components plus a ripple
// the form cannot represent, so the solver works as on a real map.
void BM_FitSliceK3(benchmark::State& state) {
  const SliceFit truth = three_components();
  MapSlice s = make_slice(SliceAxes{});
  for (int i = 0; i < s.pe_count; ++i)
    for (int j = 0; j < s.se_count; ++j)
      s.values[static_cast<std::size_t>(i) * s.se_count + j] =
          truth.value(s.pe_deg(i), s.se_deg(j)) + 0.1 * std::sin(0.2 * s.pe_deg(i)) * std::cos(0.15 * s.se_deg(j));
  for (auto _ : state) {
    SliceFit f = fit_slice(s, 3);
    benchmark::DoNotOptimize(f.rmse_pp);
  }
}
BENCHMARK(BM_FitSliceK3)->Unit(benchmark::kMillisecond);

// A map's fit evaluated between AR slices and activation levels (MapFit::evaluate): the blend of four K = 3 slice
// fits, value + gradient (AR, PE, SE) + Hessian (PE, SE) + d/d activation. What a controller calls off the nodes.
void BM_MapFitEvaluateBetweenSlicesK3(benchmark::State& state) {
  MapFit f;
  f.K = 3;
  f.ar = {-90, 4, 48};
  f.ar_count = 48;
  f.activation_levels = {0.0, 0.1, 0.2};
  f.level_count = 3;
  for (int n = 0; n < 48 * 3; ++n) {
    SliceFit s = three_components();
    s.g[0].A += 0.01 * n;
    f.slices.push_back(s);
  }
  const Poses q(4096);
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> ar(-90, 98), act(0, 0.2);
  std::vector<double> ars, acts;
  for (int i = 0; i < 4096; ++i) ars.push_back(ar(rng)), acts.push_back(act(rng));
  std::size_t i = 0;
  for (auto _ : state) {
    const FitSample s = f.evaluate(ars[i], q.pe[i], q.se[i], acts[i]);
    benchmark::DoNotOptimize(s);
    i = (i + 1) & 4095;
  }
}
BENCHMARK(BM_MapFitEvaluateBetweenSlicesK3)->Unit(benchmark::kNanosecond);

// The same on a passive map's fit (two slices blended along AR): the planners' and controllers' common case.
void BM_MapFitEvaluatePassiveK3(benchmark::State& state) {
  MapFit f;
  f.K = 3;
  f.ar = {-90, 4, 48};
  f.ar_count = 48;
  for (int n = 0; n < 48; ++n) f.slices.push_back(three_components());
  const Poses q(4096);
  std::mt19937_64 rng(13);
  std::uniform_real_distribution<double> ar(-90, 98);
  std::vector<double> ars;
  for (int i = 0; i < 4096; ++i) ars.push_back(ar(rng));
  std::size_t i = 0;
  for (auto _ : state) {
    const FitSample s = f.evaluate(ars[i], q.pe[i], q.se[i]);
    benchmark::DoNotOptimize(s);
    i = (i + 1) & 4095;
  }
}
BENCHMARK(BM_MapFitEvaluatePassiveK3)->Unit(benchmark::kNanosecond);

}  // namespace

// The heap settings the server and cuffwatch-strain run the fits with (common/allocator_tuning.hpp).
int main(int argc, char** argv) {
  cuffwatch::common::tune_allocator();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
