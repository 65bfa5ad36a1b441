// One pose-grid slice (45 × 36, 4° cells) to PNG: colormap, 8 px cells, axes, legend, zones computed and
// outlined — what a slice request in the API costs (issue 5 target ≤ 5 ms); and the float32 block for the browser.
// Run: build/bench/render_bench
#include <benchmark/benchmark.h>

#include "cuffwatch/maps/render.hpp"
#include "cuffwatch/maps/synthetic_maps.hpp"

using namespace cuffwatch::maps;

static void BM_RenderSlicePng(benchmark::State& state) {
  const MapSlice s = synthetic_slice("shared_control");
  RenderOptions o;
  o.title = "cuff  AR -2 deg  passive";
  for (auto _ : state) benchmark::DoNotOptimize(render_slice_png(s, o));
}
BENCHMARK(BM_RenderSlicePng)->Unit(benchmark::kMillisecond);

static void BM_RenderSlicePngNoZones(benchmark::State& state) {
  const MapSlice s = synthetic_slice("shared_control");
  RenderOptions o;
  o.show_zones = false;
  for (auto _ : state) benchmark::DoNotOptimize(render_slice_png(s, o));
}
BENCHMARK(BM_RenderSlicePngNoZones)->Unit(benchmark::kMillisecond);

static void BM_SliceF32(benchmark::State& state) {
  const MapSlice s = synthetic_slice("shared_control");
  for (auto _ : state) benchmark::DoNotOptimize(slice_f32(s, {.element = "cuff", .ar_deg = -2.0, .activation = std::nullopt}));
}
BENCHMARK(BM_SliceF32)->Unit(benchmark::kMicrosecond);

BENCHMARK_MAIN();
