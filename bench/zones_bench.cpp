// Zones of one pose-grid slice (45 × 36, 4° cells): mask, contours, ellipses, damped band and distance
// field for M* and the two-bump map at the default thresholds; and one exact closest-contour-point query,
// what a controller does every tick. Run: build/bench/zones_bench
#include <benchmark/benchmark.h>

#include "cuffwatch/maps/synthetic_maps.hpp"
#include "cuffwatch/maps/zones.hpp"

using namespace cuffwatch::maps;

static void BM_ZonesSharedControlSlice(benchmark::State& state) {
  const MapSlice s = synthetic_slice("shared_control");
  for (auto _ : state) benchmark::DoNotOptimize(compute_zones(s));
}
BENCHMARK(BM_ZonesSharedControlSlice)->Unit(benchmark::kMicrosecond);

static void BM_ZonesTwoBumpSlice(benchmark::State& state) {
  const MapSlice s = synthetic_slice("two_bumps");
  for (auto _ : state) benchmark::DoNotOptimize(compute_zones(s));
}
BENCHMARK(BM_ZonesTwoBumpSlice)->Unit(benchmark::kMicrosecond);

static void BM_ClosestContourPoint(benchmark::State& state) {
  const ZoneEllipse e{40, 90, 35, 25, 10};
  double pe = 50, se = 100;
  for (auto _ : state) {
    const ContourPoint p = closest_contour_point(e, pe, se);
    benchmark::DoNotOptimize(p);
    pe += 1e-6;  // defeat caching of one query
  }
}
BENCHMARK(BM_ClosestContourPoint)->Unit(benchmark::kNanosecond);

BENCHMARK_MAIN();
