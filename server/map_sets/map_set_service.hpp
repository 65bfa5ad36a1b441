// The server's strain-map sets: build requests recorded in the map_sets table, the background jobs that build
// them into the on-disk cache (their states mirrored into the table), the models they load, and the maps the
// API slices (recently used maps kept in memory within a budget).
#pragma once

#include <atomic>
#include <chrono>
#include <cstddef>
#include <filesystem>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>

#include "cuffwatch/common/clock.hpp"
#include "cuffwatch/maps/gaussian_fit.hpp"
#include "cuffwatch/maps/scalar_map.hpp"
#include "cuffwatch/model/model.hpp"
#include "cuffwatch/store/database.hpp"
#include "cuffwatch/store/records.hpp"
#include "cuffwatch/strain/map_build_jobs.hpp"
#include "cuffwatch/strain/map_set.hpp"
#include "cuffwatch/strain/live_strain.hpp"
#include "cuffwatch/strain/map_set_cache.hpp"

namespace cuffwatch::server {

struct MapSetServiceOptions {
  std::filesystem::path data_dir;                         // the cache is <data_dir>/map-sets
  unsigned build_threads = 0;                             // per build (0: every core)
  std::size_t memory_cache_bytes = std::size_t{512} << 20;   // maps kept loaded for slicing (LRU)
  // Long polls (GET …?wait=) hold a thread of the server's small blocking pool (it also hashes passwords and reads
  // maps): at most this many wait at once; the others are answered at once, as a plain GET.
  int max_waiters = 1;
};

class MapSetService {
 public:
  MapSetService(store::ConnectionPool& pool, const common::Clock& clock, MapSetServiceOptions options);
  ~MapSetService();   // cancels running builds (their rows become 'interrupted' on the next start)
  MapSetService(const MapSetService&) = delete;
  MapSetService& operator=(const MapSetService&) = delete;

  // At start-up. A build request is accepted data: sets a killed process left queued or building, and ready
  // sets whose files have gone, are queued again. Returns how many were queued.
  int resume();

  // Builds `spec` (model_sha256 is set from `model_row`) or joins the build of the same cache key, or finds the
  // set ready. Returns the row. common::Error (invalid_input) for a bad spec or a model without the elements.
  store::MapSetRecord request(const store::ModelRecord& model_row, strain::MapSetSpec spec, std::optional<store::Id> user);

  // Live progress of a row's job (nullopt when no job of this process knows the key).
  std::optional<strain::JobStatus> job_status(const std::string& cache_key) const;
  // Blocks until the key's job is final or `timeout` passes (for GET ...?wait=); at once when no job runs or when
  // max_waiters others are waiting already (then false).
  // fits: until the fit phase of a ready set is over too (MapBuildJobs::wait_fits).
  bool wait(const std::string& cache_key, std::chrono::milliseconds timeout, bool fits = false) const;
  // Cancels a queued or building set; false when it was neither.
  bool cancel(const store::MapSetRecord& set);

  // One map of a ready set, from memory or disk. common::Error not_found when the set holds no such map;
  // conflict when the set is not ready.
  std::shared_ptr<const maps::ScalarMap> map(const store::MapSetRecord& set, std::string_view name);
  // The Gaussian fit of that map, once the set's fit phase has stored it (kept in memory once read; fits are
  // small). Errors as map(), and conflict "fits_pending" until it is stored (the job's fits progress says how far).
  std::shared_ptr<const maps::MapFit> fit(const store::MapSetRecord& set, std::string_view name);

  // The loaded model of a row (loaded once per file hash).
  std::shared_ptr<const model::Model> model(const store::ModelRecord& row);
  // The live-strain evaluator of a row's model for all eight elements (built once per file hash: ~60 ms, its
  // equilibria's start tables; then shared, immutable). common::Error (conflict, "model_cannot_serve_strain")
  // naming what the model lacks.
  std::shared_ptr<const strain::LiveStrain> live_strain(const store::ModelRecord& row);

  std::string directory_of(const std::string& cache_key) const;   // relative to the data dir
  const strain::MapSetCache& cache() const { return cache_; }
  // The manifest of a complete set on disk (its maps' files, value ranges, build figures); nullopt otherwise.
  std::optional<strain::MapSetManifest> manifest(const std::string& cache_key) const;

 private:
  void on_job_change(const strain::JobStatus& s);
  void start_job(const store::MapSetRecord& row, const store::ModelRecord& model_row);

  store::ConnectionPool& pool_;
  const common::Clock& clock_;
  MapSetServiceOptions options_;
  strain::MapSetCache cache_;

  std::mutex models_mutex_;
  std::map<std::string, std::shared_ptr<const model::Model>> models_;   // by file hash
  std::mutex live_mutex_;
  std::map<std::string, std::shared_ptr<const strain::LiveStrain>> live_;   // by file hash (each holds its model)

  // Loaded maps, most recently used first, within options_.memory_cache_bytes.
  struct Loaded {
    std::string key;   // cache key + '/' + map name
    std::shared_ptr<const maps::ScalarMap> map;
    std::size_t bytes = 0;
  };
  std::mutex maps_mutex_;
  std::list<Loaded> lru_;
  std::size_t lru_bytes_ = 0;
  std::map<std::string, std::shared_ptr<const maps::MapFit>> fits_;   // same keys; ≤ 1 MB each, cleared past kMaxFits

  std::atomic<bool> stopping_{false};
  mutable std::atomic<int> waiters_{0};
  std::unique_ptr<strain::MapBuildJobs> jobs_;   // last: its worker calls back into the members above
};

}  // namespace cuffwatch::server
