// Strain-map set builds as background jobs: one worker thread builds queued sets one at a time into the cache,
// with progress (percent, poses/s, ETA), cancellation, one shared job per cache key, and a state-change callback.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "cuffwatch/common/clock.hpp"
#include "cuffwatch/model/model.hpp"
#include "cuffwatch/strain/map_set.hpp"
#include "cuffwatch/strain/map_set_cache.hpp"

namespace cuffwatch::strain {

// queued → building → ready | failed | cancelled; queued → cancelled. ready also for a set found in the cache.
enum class JobState { queued, building, ready, failed, cancelled };
std::string_view name(JobState s);   // "queued", "building", "ready", "failed", "cancelled"
inline bool is_final(JobState s) { return s == JobState::ready || s == JobState::failed || s == JobState::cancelled; }

struct JobStatus {
  std::string key;                 // map_set_key(spec): the job's and the set's id
  MapSetSpec spec;                 // canonical
  JobState state = JobState::queued;
  std::uint64_t job = 0;           // the job's number in this MapBuildJobs (0: found in the cache, no job ran)
  bool from_cache = false;         // ready because the set was already on disk
  double percent = 0;              // 100 · poses_done / poses_total; 100 when ready
  std::size_t poses_done = 0, poses_total = 0;   // counted per build pass (grid size × passes)
  std::size_t passes = 0;          // 1, or the element count when built element by element (memory bound)
  double poses_per_second = 0;     // since the build started (0 until the first AR slice is done)
  double eta_seconds = -1;         // remaining, at the current rate; -1 when unknown (queued, no rate yet), 0 final
  std::optional<common::SystemTime> queued_at, started_at, finished_at;   // from the injected common::Clock
  std::string error;               // failed: the message (e.g. the model lacks an element, a disk write failed)
  std::string error_code;          // failed: common::Error code, or "internal"
  // The second phase of a ready set's job: its maps' Gaussian fits (map_set_fits.hpp), which the maps do not
  // wait for. status: "none" (not all fitted, and no fit queued: start() queues it), "pending" (queued behind
  // map builds), "fitting", "ready" (every map's fit stored), "failed", "cancelled" (the fits stored so far stay).
  struct Fits {
    std::string status = "none";
    std::size_t maps_done = 0, maps_total = 0;       // maps with a stored fit
    std::size_t slices_done = 0, slices_total = 0;   // of the running fit (MapSetFitProgress)
    double percent = 0;                              // of all the maps' fits (100 when ready)
    double slices_per_second = 0;
    double eta_seconds = -1;                         // -1 unknown, 0 ready
    std::string error;                               // failed: the message
  } fits;
};

// The status as the API shows it: {"key", "state", "job", "from_cache", "percent", "poses_done", "poses_total",
// "passes", "poses_per_second", "eta_seconds" (null when unknown), "queued_at"/"started_at"/"finished_at" (ISO-8601
// UTC or null), "error"/"error_code" (null unless failed), "spec" (map_set_spec_json), "fits": {"status",
// "percent", "eta_s" (null when unknown), "maps_done", "maps_total", "slices_done", "slices_total",
// "slices_per_second", "error"}}.
nlohmann::json job_status_json(const JobStatus& s);

struct MapBuildJobsOptions {
  unsigned threads = 0;                                 // per build (0: hardware concurrency)
  std::size_t memory_budget_bytes = std::size_t{256} << 20;   // MapSetBuildOptions::memory_budget_bytes
  const common::Clock* clock = nullptr;                 // timestamps; nullptr: the system clock
  // Called on every state change (queued, building, ready, failed, cancelled) of a job — not for a start() that
  // found the set in the cache. Calls come in the order of the changes and never two at once, possibly from
  // another thread than the one that made the change; the callback may call this object (status, start, cancel).
  // It must stay callable until the destructor returns (which reports the cancellations it makes). Changes of
  // the fit phase alone (JobStatus::fits) are not reported: the state stays ready; status() shows them.
  std::function<void(const JobStatus&)> on_change;
};

class MapBuildJobs {
 public:
  explicit MapBuildJobs(MapSetCache& cache, MapBuildJobsOptions options = {});
  // Cancels every queued and building job (reported through on_change) and joins the worker.
  ~MapBuildJobs();
  MapBuildJobs(const MapBuildJobs&) = delete;
  MapBuildJobs& operator=(const MapBuildJobs&) = delete;

  // Returns at once. The spec is made canonical and validated, and the model checked to have every element
  // (common::Error naming the field / model::ModelError naming the element; nothing is created then). Already
  // in the cache: a ready status (from_cache, no job). A job of the same key queued or building: that job's
  // status. Otherwise a new queued job (a failed or cancelled one of that key is replaced). `model` must be the
  // file spec.model_sha256 names; the job holds it until it ends.
  JobStatus start(std::shared_ptr<const model::Model> model, MapSetSpec spec);

  // A set in the cache whose fits are not all stored gets its fit phase queued by start() (unless one is queued
  // or running): after a restart, after a cancelled or failed fit. Map builds always go first: a running fit
  // yields to a queued build between two maps, and resumes after it (the fits stored meanwhile are kept).

  // The newest job of that key, or ready from_cache when the set is on disk; nullopt when neither. A ready job
  // whose set has been removed from the cache since is forgotten (nullopt).
  std::optional<JobStatus> status(const std::string& key) const;
  // Every job this object knows (queued and building first, in queue order; then finished ones by key).
  std::vector<JobStatus> list() const;
  // A queued job is dropped, a building one stops before its next AR slice; either ends cancelled and nothing
  // of it is stored. A ready set whose fits are pending or fitting: only the fit stops (fits.status cancelled,
  // the maps stay ready, the fits stored so far stay; start() queues the rest again). False when none of these.
  bool cancel(const std::string& key);
  // Blocks until the key's job is final and on_change has been called with that state (or `timeout` passes);
  // returns its status then (nullopt as status()). Not from inside on_change (it would wait for itself).
  std::optional<JobStatus> wait(const std::string& key, std::chrono::milliseconds timeout) const;
  // Blocks until the key's job is final and, when ready, its fit phase too (fits ready, failed, cancelled or
  // none), or `timeout` passes.
  std::optional<JobStatus> wait_fits(const std::string& key, std::chrono::milliseconds timeout) const;

  MapSetCache& cache() const { return cache_; }

 private:
  struct Job;
  void run();
  struct Outcome {
    JobState state;
    std::string error, error_code;
  };
  Outcome build(const std::shared_ptr<Job>& job);
  void fit(const std::shared_ptr<Job>& job, std::unique_lock<std::mutex>& lock);   // the fit phase; lock held on entry and exit
  void queue_fit(const std::shared_ptr<Job>& job);   // needs mutex_
  JobStatus::Fits disk_fits(const std::string& key, const MapSetManifest& m) const;
  JobStatus snapshot(const Job& job) const;   // needs mutex_
  void notify(std::unique_lock<std::mutex>& lock, const std::shared_ptr<Job>& job);   // queue + deliver
  common::SystemTime now() const;

  MapSetCache& cache_;
  MapBuildJobsOptions options_;
  common::SystemClock system_clock_;
  mutable std::mutex mutex_;
  mutable std::condition_variable changed_;       // job state changes (wait) and queue pushes (worker)
  std::deque<std::shared_ptr<Job>> queue_;        // queued jobs, oldest first
  std::shared_ptr<Job> current_;                  // the building job
  std::deque<std::shared_ptr<Job>> fit_queue_;    // ready sets waiting for their fit phase, oldest first
  std::shared_ptr<Job> fitting_;                  // the job whose fits are being made
  mutable std::map<std::string, std::shared_ptr<Job>> jobs_;   // newest job per key (status() forgets removed sets)
  std::deque<JobStatus> events_;                  // state changes not yet delivered to on_change
  bool delivering_ = false;
  bool stopping_ = false;
  std::uint64_t next_job_ = 1;
  std::thread worker_;                            // last: started when everything above exists
};

}  // namespace cuffwatch::strain
