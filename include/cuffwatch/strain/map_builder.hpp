// Building strain maps over the pose grid from a model: chosen elements, and the tendon/cuff aggregates they
// complete, passive (each muscle at its minimum activation) or at explicit activation levels; threaded, cancellable.
#pragma once

#include <atomic>
#include <cstddef>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "cuffwatch/common/pose_grid.hpp"
#include "cuffwatch/maps/scalar_map.hpp"
#include "cuffwatch/model/model.hpp"
#include "cuffwatch/strain/vocabulary.hpp"

namespace cuffwatch::strain {

struct MapBuildProgress {
  std::size_t done = 0, total = 0;   // grid poses (each pose covers every activation level)
  double seconds = 0;                // since the build started
  double poses_per_second = 0;
};

struct MapBuildOptions {
  common::PoseGrid grid = common::PoseGrid::standard();
  std::vector<Element> elements{all_elements.begin(), all_elements.end()};
  Aggregate aggregate = Aggregate::max;
  // Empty: passive maps (3-D; excitation 0, i.e. every muscle at its minimum activation, the authors' convention).
  // Else active maps [AR][PE][SE][level]; a level below a muscle's minimum activation is evaluated at that minimum.
  std::vector<double> activation_levels;
  unsigned threads = 0;                  // 0: std::thread::hardware_concurrency(); at most one per AR slice
  std::string model_sha256;              // provenance stored in every map (64 hex digits, or empty)
  // Called after each finished AR slice, from the worker thread that finished it (calls are serialised).
  std::function<void(const MapBuildProgress&)> progress;
  // Checked before each AR slice; once true the build stops and reports `cancelled`.
  const std::atomic<bool>* cancel = nullptr;
};

struct MapBuildResult {
  // Element maps (in element order), then each tendon all of whose elements were built, then `cuff` when all 8
  // were. Empty when cancelled (a partial map would pass for a real one).
  std::vector<maps::ScalarMap> maps;
  bool cancelled = false;
  std::size_t poses_done = 0, poses_total = 0;
  double seconds = 0;
  unsigned threads = 0;
  int unconverged = 0;   // equilibria that did not converge (their values are the solver's last iterate)

  // The map named in the vocabulary (element, tendon or "cuff"); common::Error "unknown_element" when the name is
  // unknown, not_found when that map was not built.
  const maps::ScalarMap& map(std::string_view name) const;
};

// Every value is computed from its own pose alone (one model::Data per thread), so the result is bit-identical
// whatever the thread count. ModelError when the model lacks a chosen element; common::Error on bad options
// (no elements, levels not finite/increasing/in [0, 1]).
MapBuildResult build_strain_maps(const model::Model& m, const MapBuildOptions& options);

}  // namespace cuffwatch::strain
