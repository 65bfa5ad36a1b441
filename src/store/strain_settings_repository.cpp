#include "cuffwatch/store/strain_settings_repository.hpp"

namespace cuffwatch::store {

std::optional<StrainSettingsRecord> StrainSettingsRepository::find(Id patient_id) {
  auto q = c_.prepare(
      "SELECT patient_id, model_id, thresholds, multipliers, updated_at, version FROM patient_strain_settings WHERE patient_id = ?");
  q->bind(1, patient_id);
  if (!q->step()) return std::nullopt;
  StrainSettingsRecord r;
  r.patient_id = q->int64(0);
  r.model_id = q->optional_int64(1);
  r.thresholds = q->text(2);
  r.multipliers = q->text(3);
  r.updated_at = q->text(4);
  r.version = q->int64(5);
  return r;
}

std::optional<std::int64_t> StrainSettingsRepository::put(const StrainSettingsRecord& s, std::int64_t expected_version) {
  if (expected_version == 0) {
    // INSERT OR IGNORE: a row written meanwhile by someone else makes this a version mismatch, not an error.
    c_.prepare("INSERT OR IGNORE INTO patient_strain_settings (patient_id, model_id, thresholds, multipliers, updated_at, version)"
               " VALUES (?, ?, ?, ?, ?, 1)")
        ->bind(1, s.patient_id)
        .bind(2, s.model_id)
        .bind(3, s.thresholds)
        .bind(4, s.multipliers)
        .bind(5, s.updated_at)
        .run();
    if (c_.changes() == 0) return std::nullopt;
    return 1;
  }
  c_.prepare("UPDATE patient_strain_settings SET model_id = ?, thresholds = ?, multipliers = ?, updated_at = ?,"
             " version = version + 1 WHERE patient_id = ? AND version = ?")
      ->bind(1, s.model_id)
      .bind(2, s.thresholds)
      .bind(3, s.multipliers)
      .bind(4, s.updated_at)
      .bind(5, s.patient_id)
      .bind(6, expected_version)
      .run();
  if (c_.changes() == 0) return std::nullopt;
  return expected_version + 1;
}

}  // namespace cuffwatch::store
