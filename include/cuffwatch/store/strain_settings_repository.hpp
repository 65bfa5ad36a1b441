// Each patient's strain settings (model, zone thresholds and map multipliers per tendon) as stored JSON;
// no row means the defaults. Writes are guarded by the row's version, as patient records are.
#pragma once

#include "cuffwatch/store/database.hpp"
#include "cuffwatch/store/records.hpp"

namespace cuffwatch::store {

class StrainSettingsRepository {
 public:
  explicit StrainSettingsRepository(Connection& c) : c_(c) {}

  std::optional<StrainSettingsRecord> find(Id patient_id);
  // Inserts (expected_version 0: there must be no row yet) or replaces the row (its version must be
  // expected_version). Returns the new version, or nullopt when the expected version no longer matches.
  std::optional<std::int64_t> put(const StrainSettingsRecord& s, std::int64_t expected_version);

 private:
  Connection& c_;
};

}  // namespace cuffwatch::store
