// Building one strain-map set straight into the cache, within a memory bound: the whole set in one pass when
// it fits, else element by element with the aggregates made from the written element maps.
#pragma once

#include <atomic>
#include <cstddef>
#include <functional>
#include <optional>

#include "cuffwatch/model/model.hpp"
#include "cuffwatch/strain/map_builder.hpp"
#include "cuffwatch/strain/map_set_cache.hpp"

namespace cuffwatch::strain {

struct MapSetBuildOptions {
  unsigned threads = 0;   // build_strain_maps workers (0: hardware concurrency)
  // Maps held in memory at once may take this much. A set whose maps together exceed it (the standard active set
  // of 8 elements: 13 maps × 59 MiB ≈ 770 MiB) is built one element per pass and its aggregates made from the
  // written element maps, holding about 4 maps at the peak (≈ 240 MiB) instead of all of them.
  std::size_t memory_budget_bytes = std::size_t{256} << 20;
  // Poses done count every pass: total = grid size × passes (1, or the number of elements).
  std::function<void(const MapBuildProgress&)> progress;
  const std::atomic<bool>* cancel = nullptr;   // checked before each AR slice and between passes
};

struct MapSetBuildOutcome {
  bool cancelled = false;                 // nothing was stored
  std::optional<MapSetManifest> manifest; // the stored set (unless cancelled)
  std::size_t passes = 0;                 // 1 (whole set at once) or the number of elements
  std::size_t poses_done = 0, poses_total = 0;
  double seconds = 0;
};

// The number of build passes the spec takes under a budget (1, or the element count).
std::size_t map_set_build_passes(const MapSetSpec& spec, std::size_t memory_budget_bytes);

// Builds the (validated) spec's maps from `model` (which must be the file spec.model_sha256 names) into `cache`.
// Maps equal build_strain_maps' bit for bit whichever way the set is split. Throws what the builder throws
// (ModelError when the model lacks an element, common::Error on a bad spec, MapError when a file cannot be
// written); nothing is left in the cache then, nor when cancelled.
MapSetBuildOutcome build_map_set(const model::Model& model, const MapSetSpec& spec, MapSetCache& cache,
                                 const MapSetBuildOptions& options = {});

}  // namespace cuffwatch::strain
