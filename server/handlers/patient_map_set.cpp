// A patient's strain maps: the passive map set of the patient's model (the one in their strain settings, else the
// default model), building it, and its slices and zones as that patient sees them — each tendon's values times
// its multiplier, aggregates recomputed from the scaled elements, zones against the patient's own thresholds.
#include <nlohmann/json.hpp>

#include "cuffwatch/maps/render.hpp"
#include "cuffwatch/store/map_set_repository.hpp"
#include "cuffwatch/store/model_repository.hpp"
#include "cuffwatch/store/strain_settings_repository.hpp"
#include "cuffwatch/strain/patient_maps.hpp"
#include "cuffwatch/strain/patient_settings.hpp"
#include "handlers/common.hpp"
#include "handlers/handlers.hpp"
#include "handlers/models.hpp"
#include "handlers/patient_access.hpp"
#include "handlers/patient_maps.hpp"
#include "http/responses.hpp"
#include "map_sets/map_set_json.hpp"
#include "map_sets/map_set_service.hpp"
#include "map_sets/slices.hpp"

namespace cuffwatch::server {

namespace {

Response get_patient_map_set(App& app, RequestContext& ctx) {
  require(ctx, auth::kMapsRead);
  ctx.allow_query({});
  return json_response(http::status::ok, patient_maps_json(app, patient_maps(app, ctx)));
}

Response build_patient_map_set(App& app, RequestContext& ctx) {
  require(ctx, auth::kMapsBuild);
  ctx.allow_query({});
  if (!ctx.request.body().empty()) {
    const auto body = nlohmann::json::parse(ctx.request.body(), nullptr, false);
    if (!body.is_object() || !body.empty())
      throw common::Error(common::ErrorKind::invalid_input, "invalid_body",
                          "this request takes no fields (the patient's model and the passive spec are implied); send {} or nothing");
  }
  auto pm = patient_maps(app, ctx);
  pm.set = app.map_sets().request(pm.model, pm.spec, ctx.who().user.id);
  auto res = json_response(pm.set->status == "ready" ? http::status::ok : http::status::accepted, patient_maps_json(app, pm));
  res.set(http::field::location, "/api/v1/map-sets/" + std::to_string(pm.set->id));
  return res;
}

Response patient_slice(App& app, RequestContext& ctx, bool zones) {
  require(ctx, auth::kMapsRead);
  const auto target = strain::target_from_name(ctx.name(0), "map");
  const auto pm = patient_maps(app, ctx);
  const auto q = read_slice_query(ctx, pm.spec, !zones);
  if (!pm.set)
    throw common::Error(common::ErrorKind::conflict, "map_set_not_ready",
                        "this patient's strain maps have not been built yet: POST /api/v1/patients/" +
                            std::to_string(pm.patient.id) + "/map-set builds them");
  // The element maps the target covers (held for the length of this request), then the patient's values.
  std::array<std::shared_ptr<const maps::ScalarMap>, strain::element_count> held;
  strain::ElementMaps element_maps{};
  for (auto e : target.elements) {
    held[strain::index_of(e)] = app.map_sets().map(*pm.set, strain::name(e));
    element_maps[strain::index_of(e)] = held[strain::index_of(e)].get();
  }
  SliceLabelsExtra labels{target.name, pm.set->id, pm.patient.id};
  const bool is_cuff = target.kind == strain::StrainTarget::Kind::cuff;
  const auto& tendon_thresholds =
      pm.settings.thresholds_of(target.kind == strain::StrainTarget::Kind::element ? strain::tendon_of(target.element) : target.tendon);
  if (zones || (q.format == SliceFormat::png && is_cuff)) {
    std::array<maps::MapSlice, strain::element_count> slices;
    strain::ElementSlices element_slices{};
    for (auto e : target.elements) {
      slices[strain::index_of(e)] = maps::slice_of(*element_maps[strain::index_of(e)], q.i_ar, q.level);
      element_slices[strain::index_of(e)] = &slices[strain::index_of(e)];
    }
    const auto zs = strain::patient_zones(element_slices, target, pm.spec.aggregate, pm.settings);
    if (zones) {
      // The cuff's zones come from each tendon's own thresholds (strain::patient_zones): say so, with them.
      const nlohmann::json stated =
          is_cuff ? nlohmann::json{{"per_tendon", strain::thresholds_to_json(pm.settings)},
                                   {"rule", "unsafe where any tendon exceeds its own unsafe threshold; damped likewise"}}
                  : nlohmann::json{{"unsafe", tendon_thresholds.unsafe}, {"damped", tendon_thresholds.damped}};
      return zones_response(zs, q, labels, stated);
    }
    maps::MapSlice values;
    strain::patient_slice(element_maps, q.i_ar, q.level, target, pm.spec.aggregate, pm.settings, values);
    return slice_response(values, q, labels, strain::cuff_score_thresholds, &zs);
  }
  maps::MapSlice values;
  strain::patient_slice(element_maps, q.i_ar, q.level, target, pm.spec.aggregate, pm.settings, values);
  return slice_response(values, q, labels, is_cuff ? maps::ZoneThresholds{} : tendon_thresholds);
}

// The fit of the patient's slice: the stored fit scaled by the tendon's multiplier (strain::scale_fit_for_patient).
Response patient_fit(App& app, RequestContext& ctx) {
  require(ctx, auth::kMapsRead);
  const auto target = strain::target_from_name(ctx.name(0), "map");
  const auto pm = patient_maps(app, ctx);
  auto q = read_slice_query(ctx, pm.spec, false);
  if (!pm.set)
    throw common::Error(common::ErrorKind::conflict, "map_set_not_ready",
                        "this patient's strain maps have not been built yet: POST /api/v1/patients/" +
                            std::to_string(pm.patient.id) + "/map-set builds them");
  std::shared_ptr<const maps::MapFit> fit;
  try {
    fit = app.map_sets().fit(*pm.set, target.name);
  } catch (const common::Error& e) {
    if (e.code() != "fits_pending") throw;
    return fits_pending_response(e, app.map_sets().job_status(pm.set->cache_key));
  }
  const int level = nearest_fit_level(*fit, q);   // a patient's set is passive: 0
  const maps::SliceFit scaled = strain::scale_fit_for_patient(fit->at(q.i_ar, level), target.name, pm.settings);
  return fit_response(*fit, scaled, q, SliceLabelsExtra{target.name, pm.set->id, pm.patient.id});
}

}  // namespace

void register_patient_map_set_routes(Router& r, App& app) {
  r.add(http::verb::get, "/api/v1/patients/{id}/map-set", [&app](RequestContext& c) { return get_patient_map_set(app, c); });
  r.add(http::verb::post, "/api/v1/patients/{id}/map-set", [&app](RequestContext& c) { return build_patient_map_set(app, c); }).blocking = true;
  r.add(http::verb::get, "/api/v1/patients/{id}/map-set/maps/{name}", [&app](RequestContext& c) { return patient_slice(app, c, false); }).blocking = true;
  r.add(http::verb::get, "/api/v1/patients/{id}/map-set/maps/{name}/zones", [&app](RequestContext& c) { return patient_slice(app, c, true); }).blocking = true;
  r.add(http::verb::get, "/api/v1/patients/{id}/map-set/maps/{name}/fit", [&app](RequestContext& c) { return patient_fit(app, c); }).blocking = true;
}

}  // namespace cuffwatch::server
