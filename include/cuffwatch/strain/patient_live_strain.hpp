// A patient's live strain: LiveStrain's element strains as that patient's maps show them (each element × its
// tendon's multiplier, the tendon and cuff aggregates — maxima — recomputed from the scaled elements), and where
// each tendon stands against the patient's own thresholds. What a live session shows every tick, maps or not.
#pragma once

#include <array>

#include "cuffwatch/maps/zones.hpp"
#include "cuffwatch/strain/live_strain.hpp"
#include "cuffwatch/strain/patient_settings.hpp"

namespace cuffwatch::strain {

struct PatientLiveStrain {
  StrainResult strain;   // percent, scaled; NaN where the evaluator has no element (as StrainResult)
  // By the value itself: unsafe above the tendon's `unsafe` threshold, damped above its `damped` one, else safe
  // (the maps' zones are the ellipses around such cells, so a pose can be inside a zone and still below
  // `unsafe`). A tendon with no evaluated element is safe. The cuff: the worst of its tendons.
  std::array<maps::ZoneClass, tendon_count> tendon_zone{};
  maps::ZoneClass cuff_zone = maps::ZoneClass::safe;
};

// `raw` from LiveStrain::evaluate; `s` must be valid (validate()). Allocation-free.
void scale_for_patient(const StrainResult& raw, const PatientStrainSettings& s, PatientLiveStrain& out);

// Where a strain value stands against thresholds (the rule above).
maps::ZoneClass zone_of(double strain_percent, const maps::ZoneThresholds& t);
const char* name(maps::ZoneClass z);   // "safe", "damped", "unsafe"

}  // namespace cuffwatch::strain
