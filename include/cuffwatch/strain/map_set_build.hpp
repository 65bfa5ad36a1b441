// Building one strain-map set straight into the cache, within a memory bound: the whole set in one pass when
// it fits, else element by element with the aggregates made from the written element maps; then every map's
// Gaussian fit (maps/gaussian_fit.hpp), stored in its file.
#pragma once

#include <atomic>
#include <cstddef>
#include <functional>
#include <optional>
#include <vector>

#include "cuffwatch/maps/gaussian_fit.hpp"
#include "cuffwatch/model/model.hpp"
#include "cuffwatch/strain/map_builder.hpp"
#include "cuffwatch/strain/map_set_cache.hpp"

namespace cuffwatch::strain {

// A build's progress over both phases: the maps (grid poses, counted per build pass) and then their fits (slice
// fits: every map's AR slices × levels, once per fit pass; a warm pass that run_map_fit skips counts as done).
struct MapSetBuildProgress {
  bool fitting = false;                            // in the fit phase
  std::size_t poses_done = 0, poses_total = 0;     // grid size × build passes
  std::size_t fits_done = 0, fits_total = 0;       // maps × AR slices × fitted levels × (1 + warm passes)
  double seconds = 0;                              // since the build started
  double poses_per_second = 0;                     // over the maps phase
  double fits_per_second = 0;                      // over the fit phase so far (0 before it)
  // Of the job's estimated work (map_set_work's weights, fixed at the start: it never goes back), and the time
  // left at the current phase's rate (the fit phase's own once it has begun); -1 until there is a rate.
  double fraction = 0;
  double eta_seconds = -1;
};

// What a spec's build will do, and the estimated single-core seconds of each phase (docs/strain.md, "Fits of a
// set": per-pose and per-node costs measured on the development machine). The estimates only weight the two
// phases in `fraction`; ETAs come from measured rates.
struct MapSetWork {
  std::size_t build_passes = 1;
  std::size_t poses_total = 0;
  std::size_t fits_total = 0;
  double build_cost = 0, fit_cost = 0;
};
MapSetWork map_set_work(const MapSetSpec& spec, std::size_t memory_budget_bytes);

// How every map of a set is fitted, part of what the set's key names (kMapSetBuilderVersion): spec.fit_k
// components, maps::GaussianFitOptions' defaults, the warm passes of map_set_fit_warm_passes, at the levels of
// map_set_fit_levels. Passive: 1 warm pass (the passive cuff map at K = 3: max/mean RMSE 0.257/0.180 pp against
// 0.255/0.177 with run_map_fit's 2, for two thirds of the time). Active: no warm pass, and at most
// kMaxFittedLevels levels — fitting every slice of every level of a standard active set would take an hour and a
// half on this machine (docs/strain.md, "Fits of a set").
int map_set_fit_warm_passes(const MapSetSpec& spec);
// What run_map_fit is given for a map of the set: the map itself, or (active, fewer fitted levels) a copy holding
// only the fitted levels.
maps::ScalarMap map_set_fit_input(const maps::ScalarMap& map, const MapSetSpec& spec);

struct MapSetBuildOptions {
  unsigned threads = 0;   // build_strain_maps workers (0: hardware concurrency)
  // Maps held in memory at once may take this much. A set whose maps together exceed it (the standard active set
  // of 8 elements: 13 maps × 59 MiB ≈ 770 MiB) is built one element per pass and its aggregates made from the
  // written element maps, holding about 4 maps at the peak (≈ 240 MiB) instead of all of them.
  std::size_t memory_budget_bytes = std::size_t{256} << 20;
  // After each AR slice built and each slice fitted (from the worker that finished it; calls are serialised).
  std::function<void(const MapSetBuildProgress&)> progress;
  const std::atomic<bool>* cancel = nullptr;   // checked before each AR slice, each slice fit, and between passes
};

struct MapSetBuildOutcome {
  bool cancelled = false;                 // nothing was stored
  std::optional<MapSetManifest> manifest; // the stored set (unless cancelled)
  std::size_t passes = 0;                 // 1 (whole set at once) or the number of elements
  std::size_t poses_done = 0, poses_total = 0;
  double seconds = 0;
  double fit_seconds = 0;                 // of `seconds`, the fit phase
};

// The number of build passes the spec takes under a budget (1, or the element count).
std::size_t map_set_build_passes(const MapSetSpec& spec, std::size_t memory_budget_bytes);

// Builds the (validated) spec's maps from `model` (which must be the file spec.model_sha256 names) into `cache`,
// each stored with its fit (run_map_fit, spec.fit_k, map_set_fit_warm_passes; bit-identical whatever the thread
// count). Maps equal build_strain_maps' bit for bit whichever way the set is split. Throws what the builder throws
// (ModelError when the model lacks an element, common::Error on a bad spec, MapError when a file cannot be
// written); nothing is left in the cache then, nor when cancelled.
MapSetBuildOutcome build_map_set(const model::Model& model, const MapSetSpec& spec, MapSetCache& cache,
                                 const MapSetBuildOptions& options = {});

}  // namespace cuffwatch::strain
