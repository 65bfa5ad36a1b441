// A patient's view of a strain-map slice: element and tendon values scaled by their tendon's multiplier, tendon
// and cuff aggregates recomputed from the scaled elements, and zones against the patient's per-tendon thresholds.
#pragma once

#include <array>
#include <string_view>

#include "cuffwatch/maps/gaussian_fit.hpp"
#include "cuffwatch/maps/map_slice.hpp"
#include "cuffwatch/maps/scalar_map.hpp"
#include "cuffwatch/maps/zones.hpp"
#include "cuffwatch/strain/patient_settings.hpp"
#include "cuffwatch/strain/vocabulary.hpp"

namespace cuffwatch::strain {

// One AR slice (and activation level) of a set's element maps, indexed by Element (index_of); nullptr where the
// set has no map of that element. All given slices must share their axes.
using ElementSlices = std::array<const maps::MapSlice*, element_count>;
// The element maps themselves (a patient slice then reads the AR slice and level straight from them, no copy).
using ElementMaps = std::array<const maps::ScalarMap*, element_count>;

// A stored element or tendon slice (`map_name`: the vocabulary name of the map it was cut from) times that
// tendon's multiplier. For a tendon this equals patient_slice (recomputed from the scaled elements) bit for bit
// under the max rule (scaling by m > 0 commutes with max), and up to rounding under the sum rule. `cuff` mixes
// tendons with different multipliers, so it is refused (common::Error invalid_input, code "cuff_needs_elements"):
// use patient_slice. `out` takes the input's axes; its values are reused when the size matches (no allocation).
void scale_for_patient(const maps::MapSlice& stored, std::string_view map_name, const PatientStrainSettings& s,
                       maps::MapSlice& out);

// A stored slice's Gaussian fit as the patient sees that map: the patient's values are the stored ones × the
// tendon's multiplier m > 0 (for a tendon also under max and sum: m·max = max of m·values), so the fit of them is
// the stored fit with A, offset, RMSE and max error × m (centres and widths unchanged) — exactly, not refitted.
// `cuff` mixes tendons: scaled only when all four multipliers are equal; otherwise common::Error (invalid_input,
// code "cuff_needs_elements"). Other names and bad settings: as scale_for_patient.
maps::SliceFit scale_fit_for_patient(const maps::SliceFit& stored, std::string_view map_name, const PatientStrainSettings& s);

// The patient's slice of `target` (an element, a tendon or cuff): per node, each covered element's value × its
// tendon's multiplier, and for a tendon or cuff their aggregate under `rule` (the set's: max or sum), combined in
// element order as the builder does — so with every multiplier 1 it is the stored map's slice bit for bit. Never
// the stored cuff map × one multiplier. Throws common::Error (invalid_input) when `s` is invalid (validate()'s
// error, field "multipliers.<tendon>" / "thresholds.<tendon>.*"), a covered element's slice or map is missing
// (code "missing_element", naming it), or the slices' axes differ; maps::MapError for an AR index or level out of
// range. `out` as above: no allocation once it has the slice's size.
void patient_slice(const ElementSlices& elements, const StrainTarget& target, Aggregate rule, const PatientStrainSettings& s,
                   maps::MapSlice& out);
void patient_slice(const ElementMaps& elements, int i_ar, int level, const StrainTarget& target, Aggregate rule,
                   const PatientStrainSettings& s, maps::MapSlice& out);

// The zone score of the cuff (docs/zones.md, "Per patient"): a tendon's strain v mapped so that its own damped
// threshold d goes to 1 and its own unsafe threshold u to 2 — v/d up to d, then 1 + (v − d)/(u − d) — continuous
// and increasing; the cuff's score at a node is the largest over the four tendons.
inline constexpr maps::ZoneThresholds cuff_score_thresholds{2.0, 1.0};
double zone_score(double strain, const maps::ZoneThresholds& t);

// The zones of the patient's slice of `target`.
// - An element or a tendon: maps::compute_zones of its patient slice with that tendon's thresholds (ZoneSet.slice
//   holds the patient's strain values).
// - cuff: one ZoneSet of the zone score above with thresholds {unsafe 2, damped 1} — a node is unsafe where ANY
//   tendon's patient strain exceeds that tendon's own unsafe threshold, in the damped band where any exceeds its
//   own damped threshold (outside the zones). ZoneSet.slice then holds scores, not strain; every ZoneSet query
//   (classify, distances, closest contour point) is consistent with it. With all thresholds equal and the max
//   rule the masks are those of compute_zones on the patient's cuff slice (so are the ellipses).
// Throws like patient_slice, and like compute_zones on a bad slice.
maps::ZoneSet patient_zones(const ElementSlices& elements, const StrainTarget& target, Aggregate rule,
                            const PatientStrainSettings& s);

}  // namespace cuffwatch::strain
