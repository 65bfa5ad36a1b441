#include "cuffwatch/strain/map_build_jobs.hpp"

#include <algorithm>
#include <atomic>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/common/time_format.hpp"
#include "cuffwatch/strain/live_strain.hpp"
#include "cuffwatch/strain/map_set_build.hpp"
#include "cuffwatch/strain/map_set_fits.hpp"

namespace cuffwatch::strain {

std::string_view name(JobState s) {
  switch (s) {
    case JobState::queued: return "queued";
    case JobState::building: return "building";
    case JobState::ready: return "ready";
    case JobState::failed: return "failed";
    case JobState::cancelled: return "cancelled";
  }
  return "unknown";
}

nlohmann::json job_status_json(const JobStatus& s) {
  const auto time = [](const std::optional<common::SystemTime>& t) { return t ? nlohmann::json(common::format_utc(*t)) : nlohmann::json(); };
  const auto text = [](const std::string& t) { return t.empty() ? nlohmann::json() : nlohmann::json(t); };
  return {{"key", s.key},
          {"state", std::string(name(s.state))},
          {"job", s.job},
          {"from_cache", s.from_cache},
          {"percent", s.percent},
          {"poses_done", s.poses_done},
          {"poses_total", s.poses_total},
          {"passes", s.passes},
          {"poses_per_second", s.poses_per_second},
          {"eta_seconds", s.eta_seconds < 0 ? nlohmann::json() : nlohmann::json(s.eta_seconds)},
          {"queued_at", time(s.queued_at)},
          {"started_at", time(s.started_at)},
          {"finished_at", time(s.finished_at)},
          {"error", text(s.error)},
          {"error_code", text(s.error_code)},
          {"spec", map_set_spec_json(s.spec)},
          {"fits",
           {{"status", s.fits.status},
            {"percent", s.fits.percent},
            {"eta_s", s.fits.eta_seconds < 0 ? nlohmann::json() : nlohmann::json(s.fits.eta_seconds)},
            {"maps_done", s.fits.maps_done},
            {"maps_total", s.fits.maps_total},
            {"slices_done", s.fits.slices_done},
            {"slices_total", s.fits.slices_total},
            {"slices_per_second", s.fits.slices_per_second},
            {"error", text(s.fits.error)}}}};
}

struct MapBuildJobs::Job {
  std::uint64_t id = 0;
  std::string key;
  MapSetSpec spec;
  std::shared_ptr<const model::Model> model;   // released when the job ends
  std::atomic<bool> cancel{false};             // read by the builder before each AR slice
  // The rest is guarded by MapBuildJobs::mutex_ (the builder's progress callback holds it for a few stores).
  JobState state = JobState::queued;
  std::size_t poses_done = 0, poses_total = 0, passes = 1;
  double poses_per_second = 0;
  std::optional<common::SystemTime> queued_at, started_at, finished_at;
  std::string error, error_code;
  bool from_cache = false;                     // a set found on disk whose fit phase this job runs
  std::atomic<bool> fit_cancel{false};         // read by the fit before each slice
  JobStatus::Fits fits;                        // guarded by mutex_ like the rest
};

namespace {

JobStatus from_cache_status(const std::string& key, const MapSetManifest& m) {
  JobStatus s;
  s.key = key;
  s.spec = m.spec;
  s.state = JobState::ready;
  s.from_cache = true;
  s.percent = 100;
  s.passes = 1;
  s.poses_done = s.poses_total = m.spec.grid.size();
  s.eta_seconds = 0;
  if (auto t = common::parse_utc(m.created_at)) s.finished_at = *t;
  return s;
}

bool fits_final(const std::string& status) { return status != "pending" && status != "fitting"; }

// A set's fit work in slice nodes (maps × grid nodes × fitted levels): the fit queue takes the smallest first, so a
// small set's fits do not wait a minute behind the default set's.
double fit_work(const MapSetSpec& spec) {
  return static_cast<double>(map_set_map_names(spec).size()) * static_cast<double>(spec.grid.size()) *
         static_cast<double>(std::max<std::size_t>(1, map_set_fit_levels(spec).size()));
}

}  // namespace

MapBuildJobs::MapBuildJobs(MapSetCache& cache, MapBuildJobsOptions options) : cache_(cache), options_(std::move(options)) {
  worker_ = std::thread([this] { run(); });
}

MapBuildJobs::~MapBuildJobs() {
  {
    std::unique_lock lock(mutex_);
    stopping_ = true;
    std::deque<std::shared_ptr<Job>> queued;
    queued.swap(queue_);
    if (current_) current_->cancel.store(true);
    if (fitting_) fitting_->fit_cancel.store(true);
    fit_queue_.clear();
    changed_.notify_all();
    for (const auto& job : queued) {
      job->state = JobState::cancelled;
      job->finished_at = now();
      job->model.reset();
      notify(lock, job);
    }
  }
  worker_.join();
}

common::SystemTime MapBuildJobs::now() const { return (options_.clock ? options_.clock : &system_clock_)->now(); }

JobStatus MapBuildJobs::snapshot(const Job& job) const {
  JobStatus s;
  s.key = job.key;
  s.spec = job.spec;
  s.state = job.state;
  s.job = job.id;
  s.poses_done = job.poses_done;
  s.poses_total = job.poses_total;
  s.passes = job.passes;
  s.poses_per_second = job.poses_per_second;
  s.percent = job.state == JobState::ready ? 100.0
              : job.poses_total      ? 100.0 * static_cast<double>(job.poses_done) / static_cast<double>(job.poses_total)
                                     : 0.0;
  if (is_final(job.state)) s.eta_seconds = 0;
  else if (job.state == JobState::building && job.poses_per_second > 0)
    s.eta_seconds = static_cast<double>(job.poses_total - job.poses_done) / job.poses_per_second;
  s.queued_at = job.queued_at, s.started_at = job.started_at, s.finished_at = job.finished_at;
  s.error = job.error, s.error_code = job.error_code;
  s.from_cache = job.from_cache;
  s.fits = job.fits;
  return s;
}

JobStatus::Fits MapBuildJobs::disk_fits(const std::string& key, const MapSetManifest& m) const {
  JobStatus::Fits f;
  const MapSetFits stored = read_map_set_fits(cache_, key);
  f.maps_total = m.maps.size();
  for (const auto& e : m.maps) f.maps_done += stored.entry(e.name) ? 1 : 0;
  f.percent = f.maps_total ? 100.0 * static_cast<double>(f.maps_done) / static_cast<double>(f.maps_total) : 100.0;
  if (f.maps_done == f.maps_total) f.status = "ready", f.eta_seconds = 0;
  return f;
}

void MapBuildJobs::queue_fit(const std::shared_ptr<Job>& job) {
  job->fit_cancel.store(false);
  job->fits.status = "pending";
  job->fits.error.clear();
  job->fits.eta_seconds = -1;
  fit_queue_.push_back(job);
  changed_.notify_all();
}

void MapBuildJobs::notify(std::unique_lock<std::mutex>& lock, const std::shared_ptr<Job>& job) {
  changed_.notify_all();
  if (!options_.on_change) return;
  events_.push_back(snapshot(*job));
  // One deliverer at a time, in order; whoever is delivering also delivers what others queue meanwhile (so a
  // callback that calls start() or cancel() does not deadlock or overtake).
  if (delivering_) return;
  delivering_ = true;
  while (!events_.empty()) {
    JobStatus e = std::move(events_.front());
    events_.pop_front();
    lock.unlock();
    try {
      options_.on_change(e);
    } catch (...) {
      // A failing observer must not stop the builds; the state itself is unaffected.
    }
    lock.lock();
  }
  delivering_ = false;
  changed_.notify_all();   // wait() returns once the final state's callback has run
}

JobStatus MapBuildJobs::start(std::shared_ptr<const model::Model> model, MapSetSpec spec_in) {
  const MapSetSpec spec = spec_in.canonical();
  spec.validate();
  const std::string key = map_set_key(spec);
  if (!model) throw common::invalid_field("model", "map set build: no model given");
  LiveStrain::check_model(*model, spec.elements);   // the model has every element (ModelError naming it), before any job

  const auto active_job = [&]() -> std::shared_ptr<Job> {
    const auto it = jobs_.find(key);
    return it != jobs_.end() && !is_final(it->second->state) ? it->second : nullptr;
  };
  {
    std::unique_lock lock(mutex_);
    if (stopping_) throw common::Error(common::ErrorKind::unavailable, "unavailable", "map build jobs are shutting down");
    if (auto j = active_job()) return snapshot(*j);
  }
  const auto cached = cache_.find(key);   // file reads outside the lock (the builder updates progress under it)
  std::unique_lock lock(mutex_);
  if (stopping_) throw common::Error(common::ErrorKind::unavailable, "unavailable", "map build jobs are shutting down");
  if (auto j = active_job()) return snapshot(*j);
  if (cached) {
    lock.unlock();
    const JobStatus::Fits on_disk = disk_fits(key, *cached);
    lock.lock();
    if (stopping_) throw common::Error(common::ErrorKind::unavailable, "unavailable", "map build jobs are shutting down");
    if (auto j = active_job()) return snapshot(*j);
    const auto it = jobs_.find(key);
    std::shared_ptr<Job> job = it != jobs_.end() && it->second->state == JobState::ready ? it->second : nullptr;
    if (job && !fits_final(job->fits.status)) return snapshot(*job);
    if (on_disk.status == "ready") {
      if (job) {
        job->fits = on_disk;
        return snapshot(*job);
      }
      JobStatus s = from_cache_status(key, *cached);
      s.fits = on_disk;
      return s;
    }
    // Maps ready, fits missing (a restart, a cancelled or failed fit): the fit phase is queued again.
    if (!job) {
      job = std::make_shared<Job>();
      job->id = 0;   // no map build runs: only the fit phase
      job->key = key;
      job->spec = spec;
      job->state = JobState::ready;
      job->from_cache = true;
      job->passes = 1;
      job->poses_done = job->poses_total = spec.grid.size();
      job->queued_at = job->started_at = job->finished_at = now();
      if (auto t = common::parse_utc(cached->created_at)) job->finished_at = *t;
      jobs_[key] = job;
    }
    job->fits = on_disk;
    queue_fit(job);
    return snapshot(*job);
  }
  auto job = std::make_shared<Job>();
  job->id = next_job_++;
  job->key = key;
  job->spec = spec;
  job->model = std::move(model);
  job->passes = map_set_build_passes(spec, options_.memory_budget_bytes);
  job->poses_total = spec.grid.size() * job->passes;
  job->fits.maps_total = map_set_map_names(spec).size();
  job->queued_at = now();
  jobs_[key] = job;
  queue_.push_back(job);
  const JobStatus s = snapshot(*job);
  notify(lock, job);
  return s;
}

std::optional<JobStatus> MapBuildJobs::status(const std::string& key) const {
  std::shared_ptr<Job> job;
  {
    std::lock_guard lock(mutex_);
    const auto it = jobs_.find(key);
    if (it != jobs_.end()) {
      if (it->second->state != JobState::ready) return snapshot(*it->second);
      job = it->second;
    }
  }
  const auto cached = cache_.find(key);
  if (job) {
    if (cached) {
      std::lock_guard lock(mutex_);
      return snapshot(*job);
    }
    // The set was removed from the cache since the job built it: the job's "ready" would be a lie.
    std::lock_guard lock(mutex_);
    const auto it = jobs_.find(key);
    if (it != jobs_.end() && it->second == job) jobs_.erase(it);
    return std::nullopt;
  }
  if (cached) {
    JobStatus s = from_cache_status(key, *cached);
    s.fits = disk_fits(key, *cached);
    return s;
  }
  return std::nullopt;
}

std::vector<JobStatus> MapBuildJobs::list() const {
  std::lock_guard lock(mutex_);
  std::vector<JobStatus> out;
  if (current_) out.push_back(snapshot(*current_));
  for (const auto& j : queue_) out.push_back(snapshot(*j));
  for (const auto& [key, j] : jobs_)
    if (is_final(j->state)) out.push_back(snapshot(*j));
  return out;
}

bool MapBuildJobs::cancel(const std::string& key) {
  std::unique_lock lock(mutex_);
  const auto it = jobs_.find(key);
  if (it == jobs_.end()) return false;
  const std::shared_ptr<Job> job = it->second;
  if (job->state == JobState::building) {
    job->cancel.store(true);   // the worker reports `cancelled` once the builder has stopped
    return true;
  }
  if (job->state == JobState::ready) {
    if (job->fits.status == "pending") {
      fit_queue_.erase(std::remove(fit_queue_.begin(), fit_queue_.end(), job), fit_queue_.end());
      job->fits.status = "cancelled";
      job->fits.eta_seconds = -1;
      changed_.notify_all();
      return true;
    }
    if (job->fits.status == "fitting") {
      job->fit_cancel.store(true);   // the worker sets "cancelled" once the fit has stopped
      return true;
    }
    return false;
  }
  if (job->state != JobState::queued) return false;
  queue_.erase(std::remove(queue_.begin(), queue_.end(), job), queue_.end());
  job->state = JobState::cancelled;
  job->finished_at = now();
  job->model.reset();
  notify(lock, job);
  return true;
}

std::optional<JobStatus> MapBuildJobs::wait(const std::string& key, std::chrono::milliseconds timeout) const {
  {
    std::unique_lock lock(mutex_);
    changed_.wait_for(lock, timeout, [&] {
      const auto it = jobs_.find(key);
      return (it == jobs_.end() || is_final(it->second->state)) && events_.empty() && !delivering_;
    });
  }
  return status(key);
}

std::optional<JobStatus> MapBuildJobs::wait_fits(const std::string& key, std::chrono::milliseconds timeout) const {
  {
    std::unique_lock lock(mutex_);
    changed_.wait_for(lock, timeout, [&] {
      const auto it = jobs_.find(key);
      if (it == jobs_.end()) return true;
      const Job& j = *it->second;
      return is_final(j.state) && (j.state != JobState::ready || fits_final(j.fits.status)) && events_.empty() && !delivering_;
    });
  }
  return status(key);
}

void MapBuildJobs::fit(const std::shared_ptr<Job>& job, std::unique_lock<std::mutex>& lock) {
  fitting_ = job;
  job->fits.status = "fitting";
  changed_.notify_all();
  lock.unlock();
  MapSetFitOptions o;
  o.threads = options_.threads;
  o.cancel = &job->fit_cancel;
  const double work = fit_work(job->spec);
  o.yield = [&] {
    std::lock_guard l(mutex_);
    if (!queue_.empty()) return true;   // a clinician's maps first
    return std::any_of(fit_queue_.begin(), fit_queue_.end(), [&](const auto& j) { return fit_work(j->spec) < work; });
  };
  o.progress = [&](const MapSetFitProgress& p) {
    std::lock_guard l(mutex_);
    auto& f = job->fits;
    f.maps_done = p.maps_done, f.maps_total = p.maps_total;
    f.slices_done = p.slices_done, f.slices_total = p.slices_total;
    f.slices_per_second = p.slices_per_second;
    f.percent = 100.0 * p.fraction;
    f.eta_seconds = p.eta_seconds;
  };
  std::string status, error;
  try {
    const MapSetFitOutcome r = fit_map_set(cache_, job->key, o);
    status = r.cancelled ? "cancelled" : r.yielded ? "pending" : "ready";
  } catch (const std::exception& e) {
    status = "failed";
    error = e.what();
  }
  JobStatus::Fits on_disk;
  if (const auto m = cache_.find(job->key)) on_disk = disk_fits(job->key, *m);
  lock.lock();
  fitting_.reset();
  auto& f = job->fits;
  f.maps_done = on_disk.maps_done, f.maps_total = on_disk.maps_total;
  if (status == "ready" && on_disk.status != "ready") status = "failed", error = "fits missing after the fit phase";
  f.status = status;
  f.error = error;
  if (status == "ready") f.percent = 100, f.eta_seconds = 0, f.slices_done = f.slices_total;
  else f.eta_seconds = -1;
  if (status == "pending" && !stopping_) fit_queue_.push_front(job);   // after the waiting builds
  if (stopping_ && status == "pending") f.status = "cancelled";
  changed_.notify_all();
}

void MapBuildJobs::run() {
  std::unique_lock lock(mutex_);
  for (;;) {
    changed_.wait(lock, [&] { return stopping_ || !queue_.empty() || !fit_queue_.empty(); });
    if (stopping_) return;
    if (queue_.empty()) {   // no map build waits: the oldest ready set's fits
      const auto next = std::min_element(fit_queue_.begin(), fit_queue_.end(),
                                         [](const auto& a, const auto& b) { return fit_work(a->spec) < fit_work(b->spec); });
      const std::shared_ptr<Job> job = *next;   // the smallest; the oldest of equal ones
      fit_queue_.erase(next);
      fit(job, lock);
      continue;
    }
    const std::shared_ptr<Job> job = queue_.front();
    queue_.pop_front();
    current_ = job;
    job->state = JobState::building;
    job->started_at = now();
    notify(lock, job);
    lock.unlock();
    const Outcome r = build(job);
    lock.lock();
    // The final state and its event in one critical section: wait() never sees the one without the other.
    current_.reset();
    job->state = r.state;
    job->error = r.error;
    job->error_code = r.error_code;
    if (r.state == JobState::ready) {
      job->poses_done = job->poses_total;
      queue_fit(job);   // the second phase, behind any map build queued meanwhile
    }
    job->finished_at = now();
    job->model.reset();
    notify(lock, job);
  }
}

// Runs without the lock; returns the final state for run() to set and report.
MapBuildJobs::Outcome MapBuildJobs::build(const std::shared_ptr<Job>& job) {
  const auto finish = [](JobState state, std::string error = {}, std::string code = {}) {
    return Outcome{state, std::move(error), std::move(code)};
  };
  try {
    // Built meanwhile by another process (or a job that ended just before this one was queued): nothing to do.
    if (cache_.find(job->key)) return finish(JobState::ready);
    MapSetBuildOptions o;
    o.threads = options_.threads;
    o.memory_budget_bytes = options_.memory_budget_bytes;
    o.cancel = &job->cancel;
    o.progress = [&](const MapBuildProgress& p) {
      std::lock_guard lock(mutex_);
      job->poses_done = p.done, job->poses_total = p.total;
      job->poses_per_second = p.poses_per_second;
    };
    const MapSetBuildOutcome r = build_map_set(*job->model, job->spec, cache_, o);
    return finish(r.cancelled ? JobState::cancelled : JobState::ready);
  } catch (const common::Error& e) {
    return finish(JobState::failed, e.what(), e.code());
  } catch (const std::exception& e) {
    return finish(JobState::failed, e.what(), "internal");
  }
}

}  // namespace cuffwatch::strain
