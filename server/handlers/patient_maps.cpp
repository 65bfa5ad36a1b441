#include "handlers/patient_maps.hpp"

#include "cuffwatch/store/map_set_repository.hpp"
#include "cuffwatch/store/model_repository.hpp"
#include "cuffwatch/store/strain_settings_repository.hpp"
#include "handlers/models.hpp"
#include "handlers/patient_access.hpp"
#include "map_sets/map_set_json.hpp"

namespace cuffwatch::server {

PatientMaps patient_maps(App& app, const RequestContext& ctx) {
  auto conn = app.pool().acquire();
  PatientMaps pm;
  pm.patient = visible_patient(*conn, ctx, ctx.param(0));
  std::optional<store::Id> model_id;
  if (auto row = store::StrainSettingsRepository(*conn).find(pm.patient.id)) {
    strain::read_thresholds_json(nlohmann::json::parse(row->thresholds), pm.settings);
    strain::read_multipliers_json(nlohmann::json::parse(row->multipliers), pm.settings);
    pm.settings_version = row->version;
    model_id = row->model_id;
  }
  if (!model_id) model_id = default_strain_model_id(*conn);
  if (!model_id)
    throw common::Error(common::ErrorKind::not_found, "model_not_found",
                        "this patient has no model for strain and the default model is not installed; set one with "
                        "PUT /api/v1/patients/" + std::to_string(pm.patient.id) + "/strain-settings");
  auto m = store::ModelRepository(*conn).find(*model_id);
  if (!m) throw common::Error(common::ErrorKind::not_found, "model_not_found", "model " + std::to_string(*model_id) + " does not exist");
  pm.model = *m;
  pm.spec.model_sha256 = m->sha256;
  pm.spec.elements.assign(strain::all_elements.begin(), strain::all_elements.end());
  pm.set = store::MapSetRepository(*conn).find_by_cache_key(strain::map_set_key(pm.spec));
  return pm;
}

nlohmann::json patient_maps_json(App& app, const PatientMaps& pm) {
  return {{"patient_id", pm.patient.id},
          {"model", {{"id", pm.model.id}, {"name", pm.model.name}}},
          {"settings",
           {{"thresholds", strain::thresholds_to_json(pm.settings)},
            {"multipliers", strain::multipliers_to_json(pm.settings)},
            {"version", pm.settings_version}}},
          {"map_set", pm.set ? map_set_json(app, *pm.set, &pm.model) : nlohmann::json(nullptr)}};
}

}  // namespace cuffwatch::server
