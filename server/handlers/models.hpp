// What other resources need to know about models: which builtin is the default model for strain, and whether
// a model row can serve strain maps (its summary has all eight rotator-cuff elements).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "cuffwatch/store/database.hpp"
#include "cuffwatch/store/records.hpp"

namespace cuffwatch::server {

// The shipped file of the default model for strain: the generic Thoracoscapular shoulder model.
inline constexpr const char* kDefaultStrainModelFile = "thoracoscapular_generic.cwmodel.json";

// The id of the (non-archived) builtin row of kDefaultStrainModelFile; nullopt when it is not registered
// (models.builtin_dir points at a folder without it).
std::optional<store::Id> default_strain_model_id(store::Connection& conn);

// The rotator-cuff elements (vocabulary names) a model row's summary lacks; empty when it has all eight.
std::vector<std::string> missing_cuff_elements(const store::ModelRecord& m);

}  // namespace cuffwatch::server
