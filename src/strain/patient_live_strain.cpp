#include "cuffwatch/strain/patient_live_strain.hpp"

#include <algorithm>
#include <cmath>

namespace cuffwatch::strain {

maps::ZoneClass zone_of(double v, const maps::ZoneThresholds& t) {
  if (v > t.unsafe) return maps::ZoneClass::unsafe;
  return v > t.damped ? maps::ZoneClass::damped : maps::ZoneClass::safe;
}

const char* name(maps::ZoneClass z) {
  switch (z) {
    case maps::ZoneClass::unsafe: return "unsafe";
    case maps::ZoneClass::damped: return "damped";
    case maps::ZoneClass::safe: break;
  }
  return "safe";
}

void scale_for_patient(const StrainResult& raw, const PatientStrainSettings& s, PatientLiveStrain& out) {
  out.strain = StrainResult{};
  out.strain.unconverged = raw.unconverged;
  // In element order, as the maps' aggregates are combined, so that with every multiplier 1 this is `raw`.
  for (Element e : all_elements) {
    const double v0 = raw.element[index_of(e)];
    if (std::isnan(v0)) continue;
    const Tendon t = tendon_of(e);
    const double v = v0 * s.multiplier_of(t);
    out.strain.element[index_of(e)] = v;
    double& agg = out.strain.tendon[index_of(t)];
    agg = std::isnan(agg) ? v : std::max(agg, v);
    out.strain.cuff = std::isnan(out.strain.cuff) ? v : std::max(out.strain.cuff, v);
  }
  out.cuff_zone = maps::ZoneClass::safe;
  for (Tendon t : all_tendons) {
    const double v = out.strain.tendon[index_of(t)];
    const maps::ZoneClass z = std::isnan(v) ? maps::ZoneClass::safe : zone_of(v, s.thresholds_of(t));
    out.tendon_zone[index_of(t)] = z;
    out.cuff_zone = std::max(out.cuff_zone, z);   // safe < damped < unsafe
  }
}

}  // namespace cuffwatch::strain
