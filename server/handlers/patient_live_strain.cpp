// A patient's live strain at one pose: the eight elements' compliant-tendon equilibria at that pose and their
// activations, as the patient's maps show them (multipliers, thresholds), computed on the spot — it needs no map,
// so it answers while the patient's maps are still building, and says so (what a live session shows per tick).
#include <cmath>
#include <sstream>

#include <nlohmann/json.hpp>

#include "cuffwatch/common/pose_grid.hpp"
#include "cuffwatch/strain/live_strain.hpp"
#include "cuffwatch/strain/patient_live_strain.hpp"
#include "handlers/common.hpp"
#include "handlers/handlers.hpp"
#include "handlers/patient_maps.hpp"
#include "http/responses.hpp"
#include "map_sets/map_set_service.hpp"

namespace cuffwatch::server {

namespace {

// Pose angles are taken as given (like the maps, AR is not clamped to the coordinate's range); ±180° bounds typos.
constexpr double kAngleLimitDeg = 180.0;

// `activation` (one value for every element) or `activations` (eight, comma-separated, in vocabulary order);
// neither: every element at its minimum activation (the passive maps' state).
std::array<double, strain::element_count> read_activations(const RequestContext& ctx) {
  std::array<double, strain::element_count> a{};
  const auto one = ctx.query_double("activation", 0.0, 1.0);
  const auto list = ctx.query_string("activations", 400);
  if (one && list) throw invalid_query("activations", "give 'activation' (every element) or 'activations' (each element), not both");
  if (one) a.fill(*one);
  if (!list) return a;
  std::istringstream in(*list);
  std::string item;
  std::size_t n = 0;
  const auto bad = [] {
    return invalid_query("activations", "'activations' must be eight numbers from 0 to 1, comma-separated, one per element in the "
                                        "order Supraspinatus_A, Supraspinatus_P, Infraspinatus_S, Infraspinatus_I, TeresMinor, "
                                        "Subscapularis_S, Subscapularis_M, Subscapularis_I");
  };
  while (std::getline(in, item, ',')) {
    if (n == a.size() || item.empty()) throw bad();
    std::size_t used = 0;
    double v = 0;
    try {
      v = std::stod(item, &used);
    } catch (const std::exception&) {
      throw bad();
    }
    if (used != item.size() || !std::isfinite(v) || v < 0 || v > 1) throw bad();
    a[n++] = v;
  }
  if (n != a.size() || (!list->empty() && list->back() == ',')) throw bad();
  return a;
}

double required_angle(const RequestContext& ctx, const char* name) {
  const auto v = ctx.query_double(name, -kAngleLimitDeg, kAngleLimitDeg);
  if (!v) throw invalid_query(name, std::string("'") + name + "' (degrees) is required: the pose is pe, se and ar");
  return *v;
}

bool on_axis(const common::PoseAxis& a, double deg) {
  return deg >= std::min(a.start_deg, a.last_deg()) && deg <= std::max(a.start_deg, a.last_deg());
}

// Whether the patient's maps are there, and how far their build is: live strain needs none of it.
nlohmann::json maps_status(App& app, const PatientMaps& pm) {
  nlohmann::json j = {{"map_set_id", nullptr}, {"status", "not_built"}, {"percent", 0.0}, {"eta_seconds", nullptr}};
  if (pm.set) {
    j["map_set_id"] = pm.set->id;
    j["status"] = pm.set->status;
    j["percent"] = pm.set->status == "ready" ? 100.0 : 0.0;
    if (const auto job = app.map_sets().job_status(pm.set->cache_key); job && pm.set->status != "ready") {
      if (!strain::is_final(job->state)) j["status"] = std::string(strain::name(job->state));
      j["percent"] = job->percent;
      if (job->eta_seconds >= 0) j["eta_seconds"] = job->eta_seconds;
    }
  }
  const bool ready = j["status"] == "ready";
  j["pending"] = !ready;
  j["message"] = ready ? "the patient's strain maps are ready"
                       : "the patient's strain maps are pending (" + j["status"].get<std::string>() +
                             "); live strain needs no maps" +
                             (pm.set ? std::string() : ": POST /api/v1/patients/" + std::to_string(pm.patient.id) + "/map-set builds them");
  return j;
}

Response get_live_strain(App& app, RequestContext& ctx) {
  require(ctx, auth::kMapsRead);
  ctx.allow_query({"pe", "se", "ar", "activation", "activations"});
  common::GridPose pose;   // (its fields are ar, pe, se: named, so no order to get wrong)
  pose.pe_deg = required_angle(ctx, "pe"), pose.se_deg = required_angle(ctx, "se"), pose.ar_deg = required_angle(ctx, "ar");
  const auto requested = read_activations(ctx);
  const PatientMaps pm = patient_maps(app, ctx);
  const auto live = app.map_sets().live_strain(pm.model);

  strain::LiveStrain::Workspace ws(*live);
  std::array<double, strain::element_count> used{};
  for (std::size_t s = 0; s < live->elements().size(); ++s) {
    const std::size_t e = strain::index_of(live->elements()[s]);
    used[e] = std::max(requested[e], live->minimum_activation(s));   // as evaluate() does
  }
  strain::StrainResult raw;
  live->evaluate(ws, common::to_theta_rad(pose), used, raw);
  strain::PatientLiveStrain out;
  strain::scale_for_patient(raw, pm.settings, out);

  nlohmann::json elements = nlohmann::json::object(), activations = nlohmann::json::object(), tendons = nlohmann::json::object(),
                 zones = nlohmann::json::object();
  for (strain::Element e : strain::all_elements) {
    elements[std::string(strain::name(e))] = out.strain.element[strain::index_of(e)];
    activations[std::string(strain::name(e))] = used[strain::index_of(e)];
  }
  for (strain::Tendon t : strain::all_tendons) {
    tendons[std::string(strain::name(t))] = out.strain.tendon[strain::index_of(t)];
    zones[std::string(strain::name(t))] = strain::name(out.tendon_zone[strain::index_of(t)]);
  }
  zones["cuff"] = strain::name(out.cuff_zone);
  const auto& g = pm.spec.grid;
  nlohmann::json body = {
      {"patient_id", pm.patient.id},
      {"model", {{"id", pm.model.id}, {"name", pm.model.name}}},
      {"pose", {{"pe_deg", pose.pe_deg}, {"se_deg", pose.se_deg}, {"ar_deg", pose.ar_deg},
                {"within_map_grid", on_axis(g.pe, pose.pe_deg) && on_axis(g.se, pose.se_deg) && on_axis(g.ar, pose.ar_deg)}}},
      {"activations", activations},
      {"units", "percent"},
      {"strain", {{"elements", elements}, {"tendons", tendons}, {"cuff", out.strain.cuff}}},
      {"zones", zones},
      {"unconverged", out.strain.unconverged},
      {"settings", {{"thresholds", strain::thresholds_to_json(pm.settings)},
                    {"multipliers", strain::multipliers_to_json(pm.settings)},
                    {"version", pm.settings_version}}},
      {"maps", maps_status(app, pm)},
  };
  return json_response(http::status::ok, body);
}

}  // namespace

void register_patient_live_strain_routes(Router& r, App& app) {
  // Blocking: the first request for a model builds its evaluator (~60 ms); then it is ~10 µs per pose.
  r.add(http::verb::get, "/api/v1/patients/{id}/live-strain", [&app](RequestContext& c) { return get_live_strain(app, c); }).blocking = true;
}

}  // namespace cuffwatch::server
