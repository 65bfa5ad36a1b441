#include "map_sets/map_set_json.hpp"

#include "cuffwatch/common/time_format.hpp"
#include "cuffwatch/strain/map_build_jobs.hpp"
#include "cuffwatch/strain/map_set.hpp"
#include "cuffwatch/strain/map_set_fits.hpp"
#include "map_sets/map_set_service.hpp"

namespace cuffwatch::server {

namespace {

nlohmann::json opt(const std::optional<std::string>& s) { return s ? nlohmann::json(*s) : nlohmann::json(nullptr); }

bool is_final(const std::string& status) { return status != "queued" && status != "building"; }

}  // namespace

nlohmann::json map_set_json(App& app, const store::MapSetRecord& s, const store::ModelRecord* model) {
  const auto spec = strain::map_set_spec_from_json(nlohmann::json::parse(s.spec));
  auto spec_json = strain::map_set_spec_json(spec);
  spec_json.erase("model_sha256");   // shown with the model
  nlohmann::json j = {
      {"id", s.id},
      {"model", model ? nlohmann::json{{"id", model->id}, {"name", model->name}, {"sha256", model->sha256}}
                      : nlohmann::json{{"id", s.model_id}}},
      {"kind", s.kind},
      {"cache_key", s.cache_key},
      {"spec", spec_json},
      {"aggregate", spec_json["aggregate"]},
      {"grid", spec_json["grid"]},
      {"activation_levels", spec_json["activation_levels"]},
      {"maps", strain::map_set_map_names(spec)},
      {"status", s.status},
      {"error", opt(s.error)},
      {"created_by", s.created_by ? nlohmann::json(*s.created_by) : nlohmann::json(nullptr)},
      {"created_at", s.created_at},
      {"started_at", opt(s.started_at)},
      {"finished_at", opt(s.finished_at)},
  };
  nlohmann::json progress = {{"percent", s.status == "ready" ? 100.0 : 0.0}, {"poses_done", nullptr},
                             {"poses_total", nullptr}, {"poses_per_second", nullptr}, {"eta_seconds", nullptr}};
  nlohmann::json fit_phase = nullptr;   // the job's fits part (its second phase), once the maps are ready
  // While it runs the job is the truth (the row follows it a moment later); once final, the row is.
  const auto job = app.map_sets().job_status(s.cache_key);
  if (job && job->spec == spec) {
    if (!is_final(s.status)) {
      j["status"] = std::string(strain::name(job->state));
      if (job->started_at && !s.started_at) j["started_at"] = common::format_utc(*job->started_at);
      // A job that has just ended is final a moment before its row is: its end time too (the one the row then
      // holds), never a ready set without one.
      if (strain::is_final(job->state) && job->finished_at) j["finished_at"] = common::format_utc(*job->finished_at);
    }
    if (!is_final(s.status) || s.status == "ready") {
      const auto live = strain::job_status_json(*job);   // the jobs' own JSON form; the API shows its progress part
      progress = nlohmann::json::object();
      for (const char* k : {"percent", "poses_done", "poses_total", "passes", "poses_per_second", "eta_seconds"}) progress[k] = live[k];
      if (j["status"] == "ready") progress["percent"] = 100.0, fit_phase = live["fits"];
    }
  }
  j["progress"] = std::move(progress);
  // Each map's value range over the whole set, so that a viewer can colour every slice on one scale.
  // And the fit phase: its status and progress, and each stored map's Gaussian fit (K and its error over the
  // slices; the fit itself: .../maps/{name}/fit). null until the maps are ready.
  nlohmann::json ranges = nullptr;
  if (j["status"] == "ready")
    if (const auto m = app.map_sets().manifest(s.cache_key)) {
      ranges = nlohmann::json::object();
      for (const auto& e : m->maps) ranges[e.name] = {{"min", e.min}, {"max", e.max}};
      if (fit_phase.is_null()) fit_phase = {{"status", "none"}, {"percent", 0.0}, {"eta_s", nullptr}};
      nlohmann::json per_map = nlohmann::json::object();
      for (const auto& e : strain::read_map_set_fits(app.map_sets().cache(), s.cache_key).maps)
        per_map[e.name] = {{"K", e.K}, {"max_rmse_pp", e.max_rmse}, {"mean_rmse_pp", e.mean_rmse}, {"max_abs_error_pp", e.max_abs}};
      fit_phase["maps"] = std::move(per_map);
    }
  j["ranges"] = std::move(ranges);
  j["fits"] = std::move(fit_phase);
  return j;
}

}  // namespace cuffwatch::server
