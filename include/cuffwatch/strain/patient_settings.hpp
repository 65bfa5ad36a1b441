// A patient's strain settings: the zone thresholds of each tendon's map and a multiplier per tendon that makes
// an injured or repaired tendon's map more conservative; their validation and their JSON form (API and store).
#pragma once

#include <array>

#include <nlohmann/json.hpp>

#include "cuffwatch/maps/zones.hpp"
#include "cuffwatch/strain/vocabulary.hpp"

namespace cuffwatch::strain {

// The limits validate() enforces (strain in %, multiplier dimensionless).
inline constexpr double max_unsafe_threshold = 20.0;
inline constexpr double min_multiplier = 0.25;
inline constexpr double max_multiplier = 4.0;

// Indexed by Tendon (index_of). Defaults: unsafe 2 %, damped 1.5 % (maps::ZoneThresholds), multiplier 1.
struct PatientStrainSettings {
  // Each element spelled out: GCC 12 at -O2 left the last element zero with `thresholds{}` in one test TU.
  std::array<maps::ZoneThresholds, tendon_count> thresholds{maps::ZoneThresholds{}, maps::ZoneThresholds{},
                                                            maps::ZoneThresholds{}, maps::ZoneThresholds{}};
  std::array<double, tendon_count> multiplier{1.0, 1.0, 1.0, 1.0};

  const maps::ZoneThresholds& thresholds_of(Tendon t) const { return thresholds[index_of(t)]; }
  double multiplier_of(Tendon t) const { return multiplier[index_of(t)]; }
};

// Throws common::Error (invalid_input, code "invalid_field") naming the first bad field, e.g.
// "thresholds.supraspinatus.damped" or "multipliers.teres_minor", unless every threshold is finite with
// 0 < damped < unsafe <= 20 and every multiplier is finite in [0.25, 4].
void validate(const PatientStrainSettings& s);

// {"supraspinatus": {"unsafe": 2, "damped": 1.5}, ...} and {"supraspinatus": 1, ...}, tendons in vocabulary order.
nlohmann::json thresholds_to_json(const PatientStrainSettings& s);
nlohmann::json multipliers_to_json(const PatientStrainSettings& s);

// Strict readers of those forms: every tendon present, nothing else, numbers only; common::Error (invalid_input,
// "invalid_field" / "missing_field" / "unknown_field") naming the field under `prefix` ("thresholds",
// "multipliers"). They fill `s` and do not validate ranges: call validate() after both.
void read_thresholds_json(const nlohmann::json& j, PatientStrainSettings& s, const std::string& prefix = "thresholds");
void read_multipliers_json(const nlohmann::json& j, PatientStrainSettings& s, const std::string& prefix = "multipliers");

}  // namespace cuffwatch::strain
