// What every request about a patient's strain reads first: the patient (if the caller may see them), their strain
// settings, the model their maps come from, and that model's passive map set (if one was ever requested).
#pragma once

#include <cstdint>
#include <optional>

#include <nlohmann/json.hpp>

#include "app.hpp"
#include "cuffwatch/store/records.hpp"
#include "cuffwatch/strain/map_set.hpp"
#include "cuffwatch/strain/patient_settings.hpp"
#include "http/request_context.hpp"

namespace cuffwatch::server {

struct PatientMaps {
  store::PatientRecord patient;
  strain::PatientStrainSettings settings;
  std::int64_t settings_version = 0;   // 0: none stored, the defaults apply
  store::ModelRecord model;
  strain::MapSetSpec spec;             // passive, all eight elements, max, standard grid
  std::optional<store::MapSetRecord> set;
};

// The patient is path parameter 0. not_found for an unknown or invisible patient, or when neither their settings
// nor the installation name a model ("model_not_found", saying how to set one).
PatientMaps patient_maps(App& app, const RequestContext& ctx);

// {"patient_id", "model": {"id", "name"}, "settings": {"thresholds", "multipliers", "version"}, "map_set"} (docs/api.md).
nlohmann::json patient_maps_json(App& app, const PatientMaps& pm);

}  // namespace cuffwatch::server
