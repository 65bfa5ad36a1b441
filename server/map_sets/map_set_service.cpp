#include "map_sets/map_set_service.hpp"

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/common/log.hpp"
#include "cuffwatch/common/time_format.hpp"
#include "cuffwatch/model/model_file.hpp"
#include "cuffwatch/store/map_set_repository.hpp"
#include "cuffwatch/store/model_repository.hpp"
#include "cuffwatch/strain/map_set_fits.hpp"
#include "cuffwatch/strain/vocabulary.hpp"

namespace cuffwatch::server {

using common::Error;
using common::ErrorKind;

namespace {

std::string status_name(strain::JobState s) { return std::string(strain::name(s)); }

bool is_running(const std::string& status) { return status == "queued" || status == "building"; }

// Fits kept loaded (a passive map's is 8 KB, an active one's ≈ 0.8 MB).
constexpr std::size_t kMaxFits = 256;

// A row whose cache key is not its spec's key under this builder: built by another one (e.g. the one that keyed
// sets by their fit's K, kMapSetBuilderVersion 2). Its files are not found under the key any more.
bool is_stale(const store::MapSetRecord& row) {
  try {
    return strain::map_set_key(strain::map_set_spec_from_json(nlohmann::json::parse(row.spec))) != row.cache_key;
  } catch (const std::exception&) {
    return true;
  }
}

}  // namespace

MapSetService::MapSetService(store::ConnectionPool& pool, const common::Clock& clock, MapSetServiceOptions options)
    : pool_(pool), clock_(clock), options_(std::move(options)), cache_((options_.data_dir / "map-sets").string(), &clock) {
  strain::MapBuildJobsOptions jo;
  jo.threads = options_.build_threads;
  jo.clock = &clock_;
  jo.on_change = [this](const strain::JobStatus& s) { on_job_change(s); };
  jobs_ = std::make_unique<strain::MapBuildJobs>(cache_, std::move(jo));
}

MapSetService::~MapSetService() {
  // The jobs' destructor cancels what runs; those rows must come back on the next start, not read 'cancelled'.
  stopping_ = true;
  jobs_.reset();
}

std::string MapSetService::directory_of(const std::string& cache_key) const { return "map-sets/" + cache_key; }

std::optional<strain::MapSetManifest> MapSetService::manifest(const std::string& cache_key) const {
  return cache_.find(cache_key);
}

std::shared_ptr<const model::Model> MapSetService::model(const store::ModelRecord& row) {
  std::lock_guard lock(models_mutex_);
  if (auto it = models_.find(row.sha256); it != models_.end()) return it->second;
  const auto path = options_.data_dir / row.stored_path;
  std::shared_ptr<const model::Model> m;
  try {
    m = std::make_shared<const model::Model>(model::read_model_file(path.string()));
  } catch (const std::exception& e) {
    // The row was validated when it was stored: a file that no longer loads is the server's problem.
    throw Error(ErrorKind::internal, "model_unavailable",
                "model " + std::to_string(row.id) + " (" + row.name + ") cannot be loaded from its file: " + e.what());
  }
  models_.emplace(row.sha256, m);
  return m;
}

std::shared_ptr<const strain::LiveStrain> MapSetService::live_strain(const store::ModelRecord& row) {
  auto m = model(row);
  std::lock_guard lock(live_mutex_);
  if (auto it = live_.find(row.sha256); it != live_.end()) return it->second;
  // The evaluator refers to its model: one allocation holds both, and the pointer handed out keeps them alive.
  struct Held {
    std::shared_ptr<const model::Model> model;
    strain::LiveStrain live;
  };
  std::shared_ptr<const Held> held;
  try {
    held = std::make_shared<const Held>(Held{m, strain::LiveStrain(*m)});
  } catch (const model::ModelError& e) {
    throw Error(ErrorKind::conflict, "model_cannot_serve_strain",
                "model " + std::to_string(row.id) + " (" + row.name + ") cannot give rotator-cuff strain: " + e.what());
  }
  std::shared_ptr<const strain::LiveStrain> live(held, &held->live);
  live_.emplace(row.sha256, live);
  return live;
}

store::MapSetRecord MapSetService::request(const store::ModelRecord& model_row, strain::MapSetSpec spec,
                                           std::optional<store::Id> user) {
  spec.model_sha256 = model_row.sha256;
  spec = spec.canonical();
  spec.validate();
  const auto key = strain::map_set_key(spec);
  auto m = model(model_row);
  try {
    strain::model_muscle_indices(*m, spec.elements);   // a model without an element is a bad request, up front
  } catch (const std::exception& e) {
    throw common::invalid_field("elements", e.what());
  }

  store::MapSetRecord row;
  {
    auto conn = pool_.acquire();
    store::MapSetRepository repo(*conn);
    auto found = repo.find_by_cache_key(key);
    if (!found) {
      row.model_id = model_row.id;
      row.cache_key = key;
      row.kind = spec.is_active() ? "active" : "passive";
      row.spec = strain::map_set_spec_json(spec).dump();
      row.status = "queued";
      row.created_by = user;
      row.created_at = common::format_utc(clock_.now());
      row.directory = directory_of(key);
      try {
        row.id = repo.create(row);
      } catch (const Error& e) {
        if (e.kind() != ErrorKind::conflict) throw;
        found = repo.find_by_cache_key(key);   // a concurrent request of the same set won the insert
        if (!found) throw;
        row = *found;
      }
    } else {
      row = *found;
    }
    const auto job = jobs_->status(key);
    const bool job_alive = job && !strain::is_final(job->state);
    if (row.status == "ready" && cache_.contains(key)) {
      // A request of a ready set restarts its fit phase when its fits are not all stored and none runs (after a
      // cancelled or failed fit); the maps are not touched.
      const std::string fits = job ? job->fits.status : "none";
      if (fits == "none" || fits == "cancelled" || fits == "failed") (void)jobs_->start(m, spec);
      return row;
    }
    if (is_running(row.status) && job_alive) return row;
    if (row.status != "queued") {
      store::MapSetStatusUpdate u;
      u.status = "queued";
      u.expected_status = row.status;
      u.at = common::format_utc(clock_.now());
      repo.update_status(row.id, u);
      row.status = "queued";
      row.error.reset();
    }
  }
  start_job(row, model_row);
  auto conn = pool_.acquire();
  auto now_row = store::MapSetRepository(*conn).find(row.id);
  return now_row ? *now_row : row;
}

void MapSetService::start_job(const store::MapSetRecord& row, const store::ModelRecord& model_row) {
  auto spec = strain::map_set_spec_from_json(nlohmann::json::parse(row.spec));
  const auto st = jobs_->start(model(model_row), std::move(spec));
  if (st.from_cache) on_job_change(st);   // found on disk: no job runs, so no callback comes
}

void MapSetService::on_job_change(const strain::JobStatus& s) {
  store::MapSetStatusUpdate u;
  u.status = stopping_ && s.state == strain::JobState::cancelled ? "interrupted" : status_name(s.state);
  if (s.state == strain::JobState::failed) u.error = s.error;
  const auto at = s.state == strain::JobState::building ? s.started_at : s.finished_at;
  u.at = common::format_utc(at ? *at : clock_.now());
  try {
    auto conn = pool_.acquire();
    store::MapSetRepository repo(*conn);
    if (auto row = repo.find_by_cache_key(s.key)) repo.update_status(row->id, u);
  } catch (const std::exception& e) {
    // The job's outcome is on disk either way; the row is corrected by resume() on the next start.
    common::log_error("map set status not recorded", {{"key", s.key}, {"status", u.status}, {"error", e.what()}});
  }
  if (s.state == strain::JobState::failed)
    common::log_error("map set build failed", {{"key", s.key}, {"error", s.error}});
}

int MapSetService::resume() {
  std::vector<store::MapSetRecord> todo, fits_todo;
  {
    auto conn = pool_.acquire();
    store::MapSetRepository repo(*conn);
    store::MapSetQuery q;
    q.limit = 200;
    for (;;) {
      auto page = repo.list(q);
      for (auto& s : page.items) {
        if (is_stale(s)) {
          // Rebuilding it under its new key would leave this row behind (no job reports to its key): it ends
          // failed, saying why; a request of the same spec makes a new row and builds the set with fits.
          if (s.status != "failed" && s.status != "cancelled") {
            store::MapSetStatusUpdate u;
            u.status = "failed";
            u.expected_status = s.status;
            u.error = "built by another map-set builder version; request the set again to rebuild it";
            u.at = common::format_utc(clock_.now());
            repo.update_status(s.id, u);
          }
          continue;
        }
        const bool files_gone = s.status == "ready" && !cache_.contains(s.cache_key);
        if (is_running(s.status) || s.status == "interrupted" || files_gone) todo.push_back(s);
        else if (s.status == "ready") fits_todo.push_back(s);   // the fit phase resumes (a no-op when all are stored)
      }
      if (!page.next) break;
      q.after = page.next;
    }
  }
  int queued = 0;
  for (auto& s : todo) {
    try {
      store::ModelRecord model_row;
      {
        auto conn = pool_.acquire();
        auto found = store::ModelRepository(*conn).find(s.model_id);
        if (!found) continue;
        model_row = *found;
        store::MapSetStatusUpdate u;
        u.status = "queued";
        u.expected_status = s.status;
        u.at = common::format_utc(clock_.now());
        store::MapSetRepository(*conn).update_status(s.id, u);
      }
      start_job(s, model_row);
      ++queued;
    } catch (const std::exception& e) {
      common::log_error("map set not resumed", {{"map_set_id", s.id}, {"error", e.what()}});
    }
  }
  // Ready sets whose fits were not all stored when the server stopped: their maps stay as they are (ready); only
  // the missing fits are queued (behind the builds above).
  for (auto& s : fits_todo) {
    try {
      auto conn = pool_.acquire();
      auto found = store::ModelRepository(*conn).find(s.model_id);
      if (!found) continue;
      const auto m = cache_.find(s.cache_key);
      if (!m || strain::read_map_set_fits(cache_, s.cache_key).complete(*m)) continue;
      // Straight to the jobs: the row is ready and stays as it is (no status write, same finished_at).
      (void)jobs_->start(model(*found), strain::map_set_spec_from_json(nlohmann::json::parse(s.spec)));
    } catch (const std::exception& e) {
      common::log_error("map set fits not resumed", {{"map_set_id", s.id}, {"error", e.what()}});
    }
  }
  return queued;
}

std::optional<strain::JobStatus> MapSetService::job_status(const std::string& cache_key) const {
  return jobs_->status(cache_key);
}

bool MapSetService::wait(const std::string& cache_key, std::chrono::milliseconds timeout, bool fits) const {
  struct Slot {   // the waiter count goes back down however this returns
    std::atomic<int>& n;
    ~Slot() { n.fetch_sub(1); }
  } slot{waiters_};
  if (waiters_.fetch_add(1) >= options_.max_waiters) return false;
  if (fits) jobs_->wait_fits(cache_key, timeout);
  else jobs_->wait(cache_key, timeout);
  return true;
}

bool MapSetService::cancel(const store::MapSetRecord& set) {
  if (jobs_->cancel(set.cache_key)) return true;
  if (!is_running(set.status)) return false;
  // A row left running with no job behind it (the server restarted and could not resume it).
  auto conn = pool_.acquire();
  store::MapSetStatusUpdate u;
  u.status = "cancelled";
  u.expected_status = set.status;
  u.at = common::format_utc(clock_.now());
  return store::MapSetRepository(*conn).update_status(set.id, u);
}

namespace {

void require_ready(const store::MapSetRecord& set, const strain::MapBuildJobs& jobs) {
  bool ready = set.status == "ready";
  if (!ready && is_running(set.status)) {
    // The job may have finished a moment before its row was updated (the callback runs after the state change).
    const auto job = jobs.status(set.cache_key);
    ready = job && job->state == strain::JobState::ready;
  }
  if (!ready)
    throw Error(ErrorKind::conflict, "map_set_not_ready", "map set " + std::to_string(set.id) + " is " + set.status +
                                                              ", not ready: its maps cannot be read yet");
}

}  // namespace

std::shared_ptr<const maps::MapFit> MapSetService::fit(const store::MapSetRecord& set, std::string_view name) {
  require_ready(set, *jobs_);
  const std::string key = set.cache_key + "/" + std::string(name);
  {
    std::lock_guard lock(maps_mutex_);
    if (auto it = fits_.find(key); it != fits_.end()) return it->second;
  }
  const auto manifest = cache_.find(set.cache_key);
  if (!manifest) throw Error(ErrorKind::conflict, "map_set_not_ready", "map set " + std::to_string(set.id) + ": its files are not on disk");
  if (!manifest->entry(strain::target_from_name(name).name))
    throw Error(ErrorKind::not_found, "not_found", "map set " + std::to_string(set.id) + " holds no map '" + std::string(name) + "'");
  // Outside the lock: reads the fit's file once. conflict "fits_pending" until that map's fit is stored.
  auto loaded = std::make_shared<const maps::MapFit>(strain::load_map_set_fit(cache_, *manifest, name));
  std::lock_guard lock(maps_mutex_);
  if (fits_.size() >= kMaxFits) fits_.clear();
  return fits_.emplace(key, loaded).first->second;
}

std::shared_ptr<const maps::ScalarMap> MapSetService::map(const store::MapSetRecord& set, std::string_view name) {
  require_ready(set, *jobs_);
  const std::string lru_key = set.cache_key + "/" + std::string(name);
  {
    std::lock_guard lock(maps_mutex_);
    for (auto it = lru_.begin(); it != lru_.end(); ++it)
      if (it->key == lru_key) {
        lru_.splice(lru_.begin(), lru_, it);
        return it->map;
      }
  }
  // Outside the lock: a 4-D map is tens of MB to read and verify, and other slices must not wait for it.
  auto loaded = cache_.load(set.cache_key).map(name);
  std::lock_guard lock(maps_mutex_);
  for (auto it = lru_.begin(); it != lru_.end(); ++it)
    if (it->key == lru_key) return it->map;   // loaded meanwhile by another request
  const std::size_t bytes = loaded->values.size() * sizeof(double);
  lru_.push_front({lru_key, loaded, bytes});
  lru_bytes_ += bytes;
  while (lru_bytes_ > options_.memory_cache_bytes && lru_.size() > 1) {
    lru_bytes_ -= lru_.back().bytes;
    lru_.pop_back();
  }
  return loaded;
}

}  // namespace cuffwatch::server
