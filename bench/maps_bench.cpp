// Map lookups and map files: one trilinear lookup with gradient on the standard grid (passive, and active with
// 100 activation levels) by ScalarMap and by its MapLookup copy (single, batched, cache-cold), and writing/reading
// a checksummed map file. Target (issue 5): lookup ≤ 50 ns. "allocations" counts heap allocations in the loop (0).
// Run: build/bench/maps_bench
#include <benchmark/benchmark.h>

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <random>
#include <span>
#include <vector>

#include "cuffwatch/maps/map_file.hpp"
#include "cuffwatch/maps/map_lookup.hpp"
#include "cuffwatch/maps/scalar_map.hpp"

#include "allocation_counter.hpp"   // last: it declares glibc's allocation functions, which system headers also do

using namespace cuffwatch::maps;

namespace {

ScalarMap smooth_map(std::vector<double> levels) {
  ScalarMap m(cuffwatch::common::PoseGrid::standard(), std::move(levels),
              {"tendon_strain", "percent", "Supraspinatus_A", "element", "", {}});
  for (std::size_t n = 0; n < m.values.size(); ++n) m.values[n] = std::sin(0.001 * static_cast<double>(n));
  return m;
}

// Random poses inside the grid (and activations), drawn up front so the loop times the lookup only; 4096 of
// them cycle through so successive lookups hit different cells, as a moving arm's do not (a pessimistic cache).
struct Queries {
  std::vector<double> ar, pe, se, act;
  explicit Queries(std::size_t n) {
    std::mt19937_64 rng(42);
    std::uniform_real_distribution<double> a(-90, 98), p(-20, 156), s(0, 140), u(0, 0.495);
    for (std::size_t i = 0; i < n; ++i) ar.push_back(a(rng)), pe.push_back(p(rng)), se.push_back(s(rng)), act.push_back(u(rng));
  }
};

void BM_MapSamplePassive(benchmark::State& state) {
  const ScalarMap m = smooth_map({});
  const Queries q(4096);
  std::size_t i = 0;
  for (auto _ : state) {
    const MapSample s = m.sample(q.ar[i], q.pe[i], q.se[i]);
    benchmark::DoNotOptimize(s);
    i = (i + 1) & 4095;
  }
}
BENCHMARK(BM_MapSamplePassive)->Unit(benchmark::kNanosecond);

void BM_MapSampleActive100Levels(benchmark::State& state) {
  const ScalarMap m = smooth_map(default_activation_levels());
  const Queries q(4096);
  std::size_t i = 0;
  for (auto _ : state) {
    const MapSample s = m.sample(q.ar[i], q.pe[i], q.se[i], q.act[i]);
    benchmark::DoNotOptimize(s);
    i = (i + 1) & 4095;
  }
}
BENCHMARK(BM_MapSampleActive100Levels)->Unit(benchmark::kNanosecond);

// A moving arm: successive lookups 0.05° apart (a 200 Hz tick at 10°/s), so the cells stay in cache.
void BM_MapSamplePassiveTrajectory(benchmark::State& state) {
  const ScalarMap m = smooth_map({});
  std::vector<double> ar, pe;
  for (int n = 0; n < 2048; ++n) ar.push_back(-20 + 0.05 * n), pe.push_back(40 + 0.03 * n);
  std::size_t i = 0;
  for (auto _ : state) {
    const MapSample s = m.sample(ar[i], pe[i], 60);
    benchmark::DoNotOptimize(s);
    i = (i + 1) & 2047;
  }
}
BENCHMARK(BM_MapSamplePassiveTrajectory)->Unit(benchmark::kNanosecond);

// The same moving arm on the 4-D map (62 MB, so random lookups above are DRAM misses), activation drifting too.
void BM_MapSampleActiveTrajectory(benchmark::State& state) {
  const ScalarMap m = smooth_map(default_activation_levels());
  std::vector<double> ar, pe, act;
  for (int n = 0; n < 2048; ++n) ar.push_back(-20 + 0.05 * n), pe.push_back(40 + 0.03 * n), act.push_back(0.1 + 1e-4 * n);
  std::size_t i = 0;
  for (auto _ : state) {
    const MapSample s = m.sample(ar[i], pe[i], 60, act[i]);
    benchmark::DoNotOptimize(s);
    i = (i + 1) & 2047;
  }
}
BENCHMARK(BM_MapSampleActiveTrajectory)->Unit(benchmark::kNanosecond);

// ---- MapLookup (the float32 bricked copy, include/cuffwatch/maps/map_lookup.hpp) on the same queries ----------

// Built once for all MapLookup cases (the 4-D one takes about a second); 62 MB of map + 63 MB of lookup
// (+ 236 MB for the overlapped layout's case).
const ScalarMap& active_map() {
  static const ScalarMap m = smooth_map(default_activation_levels());
  return m;
}
const MapLookup& active_lookup() {
  static const MapLookup l(active_map());
  return l;
}

// The same map with bricks overlapping along AR and PE (MapLookup::Layout::overlapped: 236 MB, 1.5 lines a lookup).
const MapLookup& active_lookup_overlapped() {
  static const MapLookup l(active_map(), MapLookup::Layout::overlapped);
  return l;
}

void BM_MapLookupPassive(benchmark::State& state) {
  const MapLookup l(smooth_map({}));
  const Queries q(4096);
  std::size_t i = 0;
  for (auto _ : state) {
    const MapSample s = l.sample(q.ar[i], q.pe[i], q.se[i]);
    benchmark::DoNotOptimize(s);
    i = (i + 1) & 4095;
  }
}
BENCHMARK(BM_MapLookupPassive)->Unit(benchmark::kNanosecond);

// Single random 4-D lookups, one at a time, cycling over 4096 queries.
void random_active_lookups(benchmark::State& state, const MapLookup& l) {
  const Queries q(4096);
  std::size_t i = 0;
  const long before = g_allocations.load();
  for (auto _ : state) {
    const MapSample s = l.sample(q.ar[i], q.pe[i], q.se[i], q.act[i]);
    benchmark::DoNotOptimize(s);
    i = (i + 1) & 4095;
  }
  state.counters["allocations"] = static_cast<double>(g_allocations.load() - before);
}

void BM_MapLookupActive100Levels(benchmark::State& state) { random_active_lookups(state, active_lookup()); }
BENCHMARK(BM_MapLookupActive100Levels)->Unit(benchmark::kNanosecond);

// BM_MapLookupActive100Levels's queries on the overlapped layout.
void BM_MapLookupActive100LevelsOverlapped(benchmark::State& state) { random_active_lookups(state, active_lookup_overlapped()); }
BENCHMARK(BM_MapLookupActive100LevelsOverlapped)->Unit(benchmark::kNanosecond);

void BM_MapLookupActiveTrajectory(benchmark::State& state) {
  const MapLookup& l = active_lookup();
  std::vector<double> ar, pe, act;
  for (int n = 0; n < 2048; ++n) ar.push_back(-20 + 0.05 * n), pe.push_back(40 + 0.03 * n), act.push_back(0.1 + 1e-4 * n);
  std::size_t i = 0;
  for (auto _ : state) {
    const MapSample s = l.sample(ar[i], pe[i], 60, act[i]);
    benchmark::DoNotOptimize(s);
    i = (i + 1) & 2047;
  }
}
BENCHMARK(BM_MapLookupActiveTrajectory)->Unit(benchmark::kNanosecond);

// sample_many over blocks of 64 random queries (an MPC horizon's worth); the time per query is the counter.
void BM_MapLookupActive100LevelsBatch64(benchmark::State& state) {
  const MapLookup& l = active_lookup();
  const Queries q(4096);
  std::vector<MapQuery> queries;
  for (std::size_t n = 0; n < 4096; ++n) queries.push_back({q.ar[n], q.pe[n], q.se[n], q.act[n]});
  std::vector<MapSample> out(64);
  std::size_t i = 0;
  const long before = g_allocations.load();
  for (auto _ : state) {
    l.sample_many(std::span<const MapQuery>(queries).subspan(i, 64), out);
    benchmark::DoNotOptimize(out.data());
    i = (i + 64) & 4095;
  }
  state.counters["allocations"] = static_cast<double>(g_allocations.load() - before);
  state.counters["ns_per_query"] =
      benchmark::Counter(64.0 * 1e-9, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_MapLookupActive100LevelsBatch64)->Unit(benchmark::kNanosecond);

// The cold case: 2^20 random queries, so the cells they touch (≈ 20 M lines) cannot stay in any cache — every
// lookup is a DRAM (and, on 4 KB pages, TLB) miss. The 4096-query cases above re-touch a working set of a few MB.
struct ColdQueries {
  static constexpr std::size_t kCount = std::size_t{1} << 20;
  std::vector<MapQuery> q;
  ColdQueries() {
    const Queries r(kCount);
    for (std::size_t n = 0; n < kCount; ++n) q.push_back({r.ar[n], r.pe[n], r.se[n], r.act[n]});
  }
};

void BM_MapSampleActive100LevelsCold(benchmark::State& state) {
  const ScalarMap& m = active_map();
  const ColdQueries c;
  std::size_t i = 0;
  for (auto _ : state) {
    const MapQuery& x = c.q[i];
    const MapSample s = m.sample(x.ar_deg, x.pe_deg, x.se_deg, x.activation);
    benchmark::DoNotOptimize(s);
    i = (i + 1) & (ColdQueries::kCount - 1);
  }
}
BENCHMARK(BM_MapSampleActive100LevelsCold)->Unit(benchmark::kNanosecond);

void BM_MapLookupActive100LevelsCold(benchmark::State& state) {
  const MapLookup& l = active_lookup();
  const ColdQueries c;
  std::size_t i = 0;
  for (auto _ : state) {
    const MapQuery& x = c.q[i];
    const MapSample s = l.sample(x.ar_deg, x.pe_deg, x.se_deg, x.activation);
    benchmark::DoNotOptimize(s);
    i = (i + 1) & (ColdQueries::kCount - 1);
  }
}
BENCHMARK(BM_MapLookupActive100LevelsCold)->Unit(benchmark::kNanosecond);

void BM_MapLookupActive100LevelsColdBatch64(benchmark::State& state) {
  const MapLookup& l = active_lookup();
  const ColdQueries c;
  std::vector<MapSample> out(64);
  std::size_t i = 0;
  for (auto _ : state) {
    l.sample_many(std::span<const MapQuery>(c.q).subspan(i, 64), out);
    benchmark::DoNotOptimize(out.data());
    i = (i + 64) & (ColdQueries::kCount - 1);
  }
  state.counters["ns_per_query"] =
      benchmark::Counter(64.0 * 1e-9, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_MapLookupActive100LevelsColdBatch64)->Unit(benchmark::kNanosecond);

std::string bench_path(const char* name) {
  return (std::filesystem::temp_directory_path() / (std::string("cw_maps_bench_") + std::to_string(::getpid()) + name)).string();
}

// One passive map (77,760 values, 622 KB) written atomically with fsync, and read back with full validation.
void BM_MapFileWritePassive(benchmark::State& state) {
  const ScalarMap m = smooth_map({});
  const std::string path = bench_path(".cwmap");
  for (auto _ : state) write_map_file(path, m);
  std::filesystem::remove(path);
}
BENCHMARK(BM_MapFileWritePassive)->Unit(benchmark::kMillisecond);

void BM_MapFileReadPassive(benchmark::State& state) {
  const ScalarMap m = smooth_map({});
  const std::string path = bench_path("_read.cwmap");
  write_map_file(path, m);
  for (auto _ : state) {
    const ScalarMap back = read_map_file(path);
    benchmark::DoNotOptimize(back.values.data());
  }
  std::filesystem::remove(path);
}
BENCHMARK(BM_MapFileReadPassive)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
