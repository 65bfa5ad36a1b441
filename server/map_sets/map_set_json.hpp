// How a map set looks in the API: its row (model, spec, status, times) with the live progress of its build.
#pragma once

#include <nlohmann/json.hpp>

#include "app.hpp"
#include "cuffwatch/store/records.hpp"

namespace cuffwatch::server {

// `model` may be null (a row whose model was removed): then only its id is shown.
nlohmann::json map_set_json(App& app, const store::MapSetRecord& set, const store::ModelRecord* model);

}  // namespace cuffwatch::server
