// Strain hot paths on the generic shoulder model: live strain of the 8 rotator-cuff elements (what every 200 Hz
// control tick needs; target ≤ 10 µs) and its parts, and map builds over the standard 77,760-pose grid (passive,
// 8 elements, target ≤ 10 s on 2 cores; one element's active map, 100 levels, target ≤ 60 s). The live benchmarks
// count heap allocations per iteration (malloc interposed in this program). Run: build/bench/strain_bench
#include <benchmark/benchmark.h>

#include <atomic>
#include <cstdlib>
#include <string>
#include <vector>

#include "cuffwatch/common/pose_grid.hpp"
#include "cuffwatch/maps/scalar_map.hpp"
#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/strain/live_strain.hpp"
#include "cuffwatch/strain/map_builder.hpp"

#include "allocation_counter.hpp"

using namespace cuffwatch;
using namespace cuffwatch::strain;

namespace {

const model::Model& generic() {
  static const model::Model m =
      model::read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/ThoracoscapularShoulderModel.osim");
  return m;
}

// Poses along an abduction in the scapular plane with some rotation, so the timed loop meets slack, toe-region
// and stretched tendons and every wrap case rather than one lucky pose.
std::vector<Eigen::Vector3d> poses() {
  std::vector<Eigen::Vector3d> out;
  for (int k = 0; k < 32; ++k) out.push_back(common::to_theta_rad({-60.0 + 4.0 * k, 10.0 + 3.0 * k, 4.0 * k}));
  return out;
}

// The whole live evaluation: forward kinematics, 8 path lengths (wrapping), 8 static equilibria, aggregates.
void BM_LiveStrain8Elements(benchmark::State& state) {
  const LiveStrain live(generic());
  LiveStrain::Workspace ws(live);
  const auto ps = poses();
  const std::array<double, element_count> a{0.05, 0.1, 0.02, 0.3, 0.0, 0.15, 0.2, 0.1};
  StrainResult r;
  std::size_t k = 0;
  timed(state, [&] {
    live.evaluate(ws, ps[k++ % ps.size()], a, r);
    benchmark::DoNotOptimize(r);
  });
}
BENCHMARK(BM_LiveStrain8Elements)->Unit(benchmark::kMicrosecond);

// Its first half: forward kinematics and the 8 path lengths.
void BM_LiveStrain8PathLengths(benchmark::State& state) {
  const LiveStrain live(generic());
  LiveStrain::Workspace ws(live);
  const auto ps = poses();
  std::size_t k = 0;
  timed(state, [&] {
    live.set_pose(ws, ps[k++ % ps.size()]);
    benchmark::DoNotOptimize(ws.path_length);
  });
}
BENCHMARK(BM_LiveStrain8PathLengths)->Unit(benchmark::kMicrosecond);

// Its second half: the 8 equilibria at lengths already computed (cycling over the poses' lengths).
void BM_LiveStrain8Equilibria(benchmark::State& state) {
  const LiveStrain live(generic());
  std::vector<LiveStrain::Workspace> at;
  for (const auto& p : poses()) {
    at.emplace_back(live);
    live.set_pose(at.back(), p);
  }
  std::size_t k = 0;
  int unconverged = 0;
  timed(state, [&] {
    const auto& ws = at[k++ % at.size()];
    double total = 0;
    for (std::size_t s = 0; s < element_count; ++s) total += live.slot_strain(ws, s, 0.1, &unconverged);
    benchmark::DoNotOptimize(total);
  });
}
BENCHMARK(BM_LiveStrain8Equilibria)->Unit(benchmark::kMicrosecond);

// Each element's path length alone (forward kinematics outside the loop), to show where the time goes.
void BM_PathLengthPerElement(benchmark::State& state) {
  const model::Model& m = generic();
  const Element e = all_elements[static_cast<std::size_t>(state.range(0))];
  const int mi = model_muscle_indices(m, std::array{e})[0];
  model::Data d(m);
  Eigen::VectorXd q = m.default_coordinates();
  const auto ps = poses();
  std::vector<Eigen::VectorXd> qs;
  for (const auto& p : ps) {
    q[m.coordinate_index("plane_elv")] = p[0], q[m.coordinate_index("shoulder_elv")] = p[1], q[m.coordinate_index("axial_rot")] = p[2];
    qs.push_back(q);
  }
  std::vector<model::Data> ds;
  for (const auto& qq : qs) {
    ds.emplace_back(m);
    model::forward_kinematics(m, ds.back(), qq);
  }
  state.SetLabel(std::string(name(e)));
  std::size_t k = 0;
  timed(state, [&] {
    const std::size_t n = k++ % qs.size();
    benchmark::DoNotOptimize(model::path_length(m, ds[n], m.muscles[static_cast<std::size_t>(mi)].path, qs[n]));
  });
}
BENCHMARK(BM_PathLengthPerElement)->DenseRange(0, 7)->Unit(benchmark::kMicrosecond);

// Passive maps of the 8 elements (+ 4 tendons + cuff) over the standard grid, on every core (2 here).
void BM_PassiveMaps8ElementsStandardGrid(benchmark::State& state) {
  const model::Model& m = generic();
  for (auto _ : state) {
    MapBuildOptions o;
    const MapBuildResult r = build_strain_maps(m, o);
    state.counters["poses_per_second"] = static_cast<double>(r.poses_done) / r.seconds;
    state.counters["threads"] = r.threads;
    benchmark::DoNotOptimize(r.maps.data());
  }
}
BENCHMARK(BM_PassiveMaps8ElementsStandardGrid)->Iterations(1)->UseRealTime()->Unit(benchmark::kSecond);

// One element's active map (100 activation levels 0…0.495) over the standard grid, on every core.
void BM_ActiveMapSupraspinatusA100Levels(benchmark::State& state) {
  const model::Model& m = generic();
  for (auto _ : state) {
    MapBuildOptions o;
    o.elements = {Element::supraspinatus_a};
    o.activation_levels = maps::default_activation_levels();
    const MapBuildResult r = build_strain_maps(m, o);
    state.counters["poses_per_second"] = static_cast<double>(r.poses_done) / r.seconds;
    benchmark::DoNotOptimize(r.maps.data());
  }
}
BENCHMARK(BM_ActiveMapSupraspinatusA100Levels)->Iterations(1)->UseRealTime()->Unit(benchmark::kSecond);

}  // namespace

BENCHMARK_MAIN();
