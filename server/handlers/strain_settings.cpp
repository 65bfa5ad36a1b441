// A patient's strain settings: GET (the defaults when none are stored) and PUT (full replacement, guarded by
// `version` as patient updates are). Access as for the patient record: readers of the patient may read them,
// writers of the patient may replace them.
#include <nlohmann/json.hpp>

#include "api/json_body.hpp"
#include "cuffwatch/store/model_repository.hpp"
#include "cuffwatch/store/strain_settings_repository.hpp"
#include "cuffwatch/strain/patient_settings.hpp"
#include "handlers/common.hpp"
#include "handlers/handlers.hpp"
#include "handlers/models.hpp"
#include "handlers/patient_access.hpp"
#include "http/responses.hpp"

namespace cuffwatch::server {

namespace {

struct Current {
  strain::PatientStrainSettings settings;
  std::optional<store::Id> model_id;
  std::optional<std::string> updated_at;
  std::int64_t version = 0;   // 0: nothing stored, the defaults apply
};

Current current_settings(store::Connection& conn, store::Id patient_id) {
  Current c;
  auto row = store::StrainSettingsRepository(conn).find(patient_id);
  if (!row) return c;
  // Stored rows were validated when written; a row that no longer reads is a bug worth a 500, not a default.
  strain::read_thresholds_json(nlohmann::json::parse(row->thresholds), c.settings);
  strain::read_multipliers_json(nlohmann::json::parse(row->multipliers), c.settings);
  c.model_id = row->model_id;
  c.updated_at = row->updated_at;
  c.version = row->version;
  return c;
}

Response settings_response(store::Connection& conn, store::Id patient_id, const Current& c) {
  const auto default_id = default_strain_model_id(conn);
  nlohmann::json body = {{"patient_id", patient_id},
                         {"model_id", c.model_id ? nlohmann::json(*c.model_id) : nlohmann::json(nullptr)},
                         {"effective_model_id", c.model_id ? nlohmann::json(*c.model_id)
                                                           : default_id ? nlohmann::json(*default_id) : nlohmann::json(nullptr)},
                         {"thresholds", strain::thresholds_to_json(c.settings)},
                         {"multipliers", strain::multipliers_to_json(c.settings)},
                         {"updated_at", c.updated_at ? nlohmann::json(*c.updated_at) : nlohmann::json(nullptr)},
                         {"version", c.version}};
  return json_response(http::status::ok, body);
}

Response get_settings(App& app, RequestContext& ctx) {
  require(ctx, auth::kPatientsRead);
  ctx.allow_query({});
  auto conn = app.pool().acquire();
  const auto patient = visible_patient(*conn, ctx, ctx.param(0));
  return settings_response(*conn, patient.id, current_settings(*conn, patient.id));
}

void check_model(store::Connection& conn, store::Id id) {
  auto m = store::ModelRepository(conn).find(id);
  if (!m) throw common::invalid_field("model_id", "model " + std::to_string(id) + " does not exist");
  if (m->archived) throw common::invalid_field("model_id", "model " + std::to_string(id) + " is archived");
  const auto missing = missing_cuff_elements(*m);
  if (!missing.empty()) {
    std::string list;
    for (const auto& e : missing) list += (list.empty() ? "" : ", ") + e;
    throw common::invalid_field("model_id", "model " + std::to_string(id) + " cannot give strain maps: it has no muscle " + list);
  }
}

Response put_settings(App& app, RequestContext& ctx) {
  require(ctx, auth::kPatientsWrite);
  ctx.allow_query({});
  const auto body = api::parse_object(ctx.request.body());
  api::JsonObjectReader in(body);
  if (!in.has("model_id")) throw common::missing_field("model_id");
  const auto model_id = in.nullable_int("model_id", 1, INT64_MAX).value;
  if (!in.has("thresholds")) throw common::missing_field("thresholds");
  if (!in.has("multipliers")) throw common::missing_field("multipliers");
  in.optional_object("thresholds");    // marks them read; their content is read strictly below
  in.optional_object("multipliers");
  const auto expected_version = in.optional_int("version", 0, INT64_MAX);
  in.finish();
  strain::PatientStrainSettings s;
  strain::read_thresholds_json(body.at("thresholds"), s);
  strain::read_multipliers_json(body.at("multipliers"), s);
  strain::validate(s);

  auto conn = app.pool().acquire();
  store::Transaction tx(*conn);
  const auto patient = visible_patient(*conn, ctx, ctx.param(0));
  if (model_id) check_model(*conn, *model_id);
  const Current before = current_settings(*conn, patient.id);
  if (expected_version && *expected_version != before.version)
    throw common::conflict("the strain settings were changed by someone else (version " + std::to_string(before.version) +
                               "); reload and try again",
                           "version");
  nlohmann::json changes = nlohmann::json::object();
  auto id_json = [](const std::optional<store::Id>& v) { return v ? nlohmann::json(*v) : nlohmann::json(nullptr); };
  if (before.version == 0 || model_id != before.model_id) changes["model_id"] = {{"from", id_json(before.model_id)}, {"to", id_json(model_id)}};
  // Clinical values of a patient are recorded as changed, not copied into the log (as the diagnosis is).
  for (auto t : strain::all_tendons) {
    const auto i = strain::index_of(t);
    const auto& a = before.settings.thresholds[i];
    const auto& b = s.thresholds[i];
    if (a.unsafe != b.unsafe || a.damped != b.damped) changes["thresholds." + std::string(strain::name(t))] = {{"changed", true}};
    if (before.settings.multiplier[i] != s.multiplier[i]) changes["multipliers." + std::string(strain::name(t))] = {{"changed", true}};
  }
  Current after{s, model_id, before.updated_at, before.version};
  if (!changes.empty()) {
    store::StrainSettingsRecord rec;
    rec.patient_id = patient.id;
    rec.model_id = model_id;
    rec.thresholds = strain::thresholds_to_json(s).dump();
    rec.multipliers = strain::multipliers_to_json(s).dump();
    rec.updated_at = app.now();
    const auto version = store::StrainSettingsRepository(*conn).put(rec, before.version);
    if (!version) throw common::conflict("the strain settings were changed concurrently; try again");
    after.updated_at = rec.updated_at;
    after.version = *version;
    audit(*conn, app, ctx.who().user.id, {"strain_settings.update", "patient", patient.id, patient.pseudonym, changes});
  }
  tx.commit();
  return settings_response(*conn, patient.id, after);
}

}  // namespace

void register_strain_settings_routes(Router& r, App& app) {
  r.add(http::verb::get, "/api/v1/patients/{id}/strain-settings", [&app](RequestContext& c) { return get_settings(app, c); });
  r.add(http::verb::put, "/api/v1/patients/{id}/strain-settings", [&app](RequestContext& c) { return put_settings(app, c); });
}

}  // namespace cuffwatch::server
