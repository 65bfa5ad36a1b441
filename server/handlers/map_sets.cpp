// Strain-map sets: list, request a build (or join the one running, or find it built), watch its progress, cancel
// it, and read a ready set's maps one PE × SE slice at a time (JSON, PNG, float32) with the zones of a slice and
// the Gaussian fit of a slice.
#include <nlohmann/json.hpp>

#include "api/cursor.hpp"
#include "api/json_body.hpp"
#include "api/representations.hpp"
#include "cuffwatch/maps/render.hpp"
#include "cuffwatch/store/map_set_repository.hpp"
#include "cuffwatch/store/model_repository.hpp"
#include "handlers/common.hpp"
#include "handlers/handlers.hpp"
#include "handlers/models.hpp"
#include "http/responses.hpp"
#include "map_sets/map_set_json.hpp"
#include "map_sets/map_set_service.hpp"
#include "map_sets/slices.hpp"

namespace cuffwatch::server {

namespace {

constexpr double kMaxWaitSeconds = 60;

bool is_final(const std::string& status) { return status != "queued" && status != "building"; }

store::MapSetRecord find_set(App& app, store::Id id) {
  auto conn = app.pool().acquire();
  auto s = store::MapSetRepository(*conn).find(id);
  if (!s) throw common::not_found("map set " + std::to_string(id));
  return *s;
}

Response list_map_sets(App& app, RequestContext& ctx) {
  require(ctx, auth::kMapsRead);
  ctx.allow_query({"model_id", "status", "limit", "cursor"});
  store::MapSetQuery q;
  q.model_id = ctx.query_int("model_id", 1, INT64_MAX);
  if (auto s = ctx.query_string("status")) {
    static const std::initializer_list<std::string_view> kStatus = {"queued", "building", "ready", "failed", "cancelled", "interrupted"};
    if (std::find(kStatus.begin(), kStatus.end(), *s) == kStatus.end())
      throw invalid_query("status", "'status' must be queued, building, ready, failed, cancelled or interrupted");
    q.status = *s;
  }
  q.after = ctx.query_cursor("map-sets");
  q.limit = ctx.query_limit();
  std::vector<store::MapSetRecord> items;
  std::vector<std::optional<store::ModelRecord>> models;
  std::optional<store::Keyset> next;
  {
    auto conn = app.pool().acquire();
    auto page = store::MapSetRepository(*conn).list(q);
    store::ModelRepository mr(*conn);
    for (auto& s : page.items) models.push_back(mr.find(s.model_id));
    items = std::move(page.items);
    next = page.next;
  }
  nlohmann::json out = {{"items", nlohmann::json::array()}};
  for (std::size_t i = 0; i < items.size(); ++i)
    out["items"].push_back(map_set_json(app, items[i], models[i] ? &*models[i] : nullptr));
  out["next_cursor"] = api::next_cursor(next, "map-sets") ? nlohmann::json(*api::next_cursor(next, "map-sets")) : nlohmann::json(nullptr);
  return json_response(http::status::ok, out);
}

Response create_map_set(App& app, RequestContext& ctx) {
  require(ctx, auth::kMapsBuild);
  ctx.allow_query({});
  auto body = api::parse_object(ctx.request.body());
  std::optional<std::int64_t> model_id;
  if (body.contains("model_id")) {
    if (!body["model_id"].is_number_integer() || body["model_id"].get<std::int64_t>() < 1)
      throw common::invalid_field("model_id", "'model_id' must be a positive integer");
    model_id = body["model_id"].get<std::int64_t>();
    body.erase("model_id");
  } else {
    // No model named: the default model for strain (the generic Thoracoscapular model, handlers/models.hpp).
    auto conn = app.pool().acquire();
    model_id = default_strain_model_id(*conn);
    if (!model_id) throw common::missing_field("model_id");
  }
  if (body.contains("model_sha256"))
    throw common::invalid_field("model_sha256", "name the model by 'model_id'; its file hash is the server's to fill in");
  // "activation_levels": "default" asks for DESIGN.md §3's 100 levels 0 … 0.495.
  if (body.contains("activation_levels") && body["activation_levels"] == "default")
    body["activation_levels"] = maps::default_activation_levels();
  if (!body.contains("elements")) body["elements"] = {"cuff"};   // default: all 8 elements, so every tendon and cuff
  body["model_sha256"] = std::string(64, '0');   // placeholder so the spec parses; replaced by the model's hash
  const auto spec = strain::map_set_spec_from_json(body);
  store::ModelRecord model_row;
  {
    auto conn = app.pool().acquire();
    auto m = store::ModelRepository(*conn).find(*model_id);
    if (!m) throw common::Error(common::ErrorKind::not_found, "model_not_found",
                                "model " + std::to_string(*model_id) + " does not exist", "model_id");
    if (m->archived) throw common::invalid_field("model_id", "model " + std::to_string(*model_id) + " is archived");
    model_row = *m;
  }
  const auto set = app.map_sets().request(model_row, spec, ctx.who().user.id);
  auto res = json_response(set.status == "ready" ? http::status::ok : http::status::accepted, map_set_json(app, set, &model_row));
  res.set(http::field::location, "/api/v1/map-sets/" + std::to_string(set.id));
  return res;
}

Response get_map_set(App& app, RequestContext& ctx) {
  require(ctx, auth::kMapsRead);
  ctx.allow_query({"wait", "for"});
  auto set = find_set(app, ctx.param(0));
  // ?for=fits: the long poll waits for the fit phase too (a ready set's fits), not only for the maps.
  const auto for_what = ctx.query_string("for", 8);
  if (for_what && *for_what != "maps" && *for_what != "fits") throw invalid_query("for", "'for' is 'maps' (the default) or 'fits'");
  const bool for_fits = for_what && *for_what == "fits";
  // ?wait=S: answer when the build is over or after S seconds, whichever comes first (watching without polling).
  if (const auto wait = ctx.query_double("wait", 0, kMaxWaitSeconds); wait && *wait > 0 && (!is_final(set.status) || (for_fits && set.status == "ready"))) {
    app.map_sets().wait(set.cache_key, std::chrono::milliseconds(static_cast<long long>(*wait * 1000)), for_fits);
    set = find_set(app, set.id);
  }
  auto conn = app.pool().acquire();
  auto m = store::ModelRepository(*conn).find(set.model_id);
  return json_response(http::status::ok, map_set_json(app, set, m ? &*m : nullptr));
}

Response cancel_map_set(App& app, RequestContext& ctx) {
  require(ctx, auth::kMapsBuild);
  ctx.allow_query({});
  const auto set = find_set(app, ctx.param(0));
  if (!app.map_sets().cancel(set))
    throw common::Error(common::ErrorKind::conflict, "not_running",
                        "map set " + std::to_string(set.id) + " is " + set.status +
                            ": only a queued or building set, or a ready set's pending or running fits, can be cancelled");
  const auto now = find_set(app, set.id);
  auto conn = app.pool().acquire();
  auto m = store::ModelRepository(*conn).find(now.model_id);
  return json_response(http::status::ok, map_set_json(app, now, m ? &*m : nullptr));
}

Response map_slice(App& app, RequestContext& ctx, bool zones) {
  require(ctx, auth::kMapsRead);
  const auto set = find_set(app, ctx.param(0));
  const auto spec = strain::map_set_spec_from_json(nlohmann::json::parse(set.spec));
  strain::target_from_name(ctx.name(0), "map");   // 400 naming every accepted name for one outside the vocabulary
  const auto q = read_slice_query(ctx, spec, !zones);
  const auto map = app.map_sets().map(set, ctx.name(0));
  const auto slice = maps::slice_of(*map, q.i_ar, q.level);
  SliceLabelsExtra labels{ctx.name(0), set.id, std::nullopt};
  const maps::ZoneThresholds thresholds;   // a model's set: the defaults (a patient's set uses theirs)
  if (zones) return zones_response(maps::compute_zones(slice, thresholds), q, labels);
  return slice_response(slice, q, labels, thresholds);
}

Response map_fit(App& app, RequestContext& ctx) {
  require(ctx, auth::kMapsRead);
  const auto set = find_set(app, ctx.param(0));
  const auto spec = strain::map_set_spec_from_json(nlohmann::json::parse(set.spec));
  strain::target_from_name(ctx.name(0), "map");   // 400 naming every accepted name for one outside the vocabulary
  auto q = read_slice_query(ctx, spec, false);
  std::shared_ptr<const maps::MapFit> fit;
  try {
    fit = app.map_sets().fit(set, ctx.name(0));
  } catch (const common::Error& e) {
    if (e.code() != "fits_pending") throw;
    return fits_pending_response(e, app.map_sets().job_status(set.cache_key));
  }
  const int level = nearest_fit_level(*fit, q);
  return fit_response(*fit, fit->at(q.i_ar, level), q, SliceLabelsExtra{ctx.name(0), set.id, std::nullopt});
}

}  // namespace

void register_map_set_routes(Router& r, App& app) {
  r.add(http::verb::get, "/api/v1/map-sets", [&app](RequestContext& c) { return list_map_sets(app, c); });
  r.add(http::verb::post, "/api/v1/map-sets", [&app](RequestContext& c) { return create_map_set(app, c); }).blocking = true;
  r.add(http::verb::get, "/api/v1/map-sets/{id}", [&app](RequestContext& c) { return get_map_set(app, c); }).blocking = true;
  r.add(http::verb::post, "/api/v1/map-sets/{id}/cancel", [&app](RequestContext& c) { return cancel_map_set(app, c); });
  // Reading a map from disk the first time (a 4-D map is tens of MB) runs off the I/O threads.
  r.add(http::verb::get, "/api/v1/map-sets/{id}/maps/{name}", [&app](RequestContext& c) { return map_slice(app, c, false); }).blocking = true;
  r.add(http::verb::get, "/api/v1/map-sets/{id}/maps/{name}/zones", [&app](RequestContext& c) { return map_slice(app, c, true); }).blocking = true;
  r.add(http::verb::get, "/api/v1/map-sets/{id}/maps/{name}/fit", [&app](RequestContext& c) { return map_fit(app, c); }).blocking = true;
}

}  // namespace cuffwatch::server
