#include "cuffwatch/strain/patient_maps.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "cuffwatch/common/error.hpp"

namespace cuffwatch::strain {
namespace {

common::Error missing(Element e, const StrainTarget& target, const char* what) {
  return common::Error(common::ErrorKind::invalid_input, "missing_element",
                       "patient map of '" + target.name + "': the " + what + " of element " + std::string(name(e)) +
                           " is missing (a " + (target.kind == StrainTarget::Kind::element ? "map" : "tendon or cuff value") +
                           " is computed from its elements)",
                       "element");
}

bool same_axes(const maps::MapSlice& a, const maps::MapSlice& b) {
  return a.pe_start_deg == b.pe_start_deg && a.pe_step_deg == b.pe_step_deg && a.pe_count == b.pe_count &&
         a.se_start_deg == b.se_start_deg && a.se_step_deg == b.se_step_deg && a.se_count == b.se_count;
}

void take_axes(maps::MapSlice& out, double pe_start, double pe_step, int pe_count, double se_start, double se_step, int se_count) {
  out.pe_start_deg = pe_start, out.pe_step_deg = pe_step, out.pe_count = pe_count;
  out.se_start_deg = se_start, out.se_step_deg = se_step, out.se_count = se_count;
  const std::size_t n = static_cast<std::size_t>(pe_count) * se_count;
  if (out.values.size() != n) out.values.resize(n);
}

// The patient's value per node: each covered element's value × its tendon's multiplier, combined in element order
// with the builder's own expressions (std::max(acc, v) / acc + v), so multipliers of 1 give the stored bits.
template <class Get>
void combine(const StrainTarget& target, Aggregate rule, const PatientStrainSettings& s, Get&& get, maps::MapSlice& out) {
  std::array<double, element_count> m{};
  for (Element e : all_elements) m[index_of(e)] = s.multiplier[index_of(tendon_of(e))];
  const auto& es = target.elements;
  const std::size_t count = out.values.size();
  for (std::size_t n = 0; n < count; ++n) {
    double acc = get(es[0], n) * m[index_of(es[0])];
    for (std::size_t q = 1; q < es.size(); ++q) {
      const double v = get(es[q], n) * m[index_of(es[q])];
      acc = rule == Aggregate::max ? std::max(acc, v) : acc + v;
    }
    out.values[n] = acc;
  }
}

// validate() builds its field names as strings on every call; the slices must not allocate, so the same limits
// are checked here first and validate() runs only when one fails (it then throws its own error).
void check_settings(const PatientStrainSettings& s) {
  bool ok = true;
  for (std::size_t t = 0; t < tendon_count; ++t) {
    const maps::ZoneThresholds& th = s.thresholds[t];
    const double m = s.multiplier[t];
    ok = ok && std::isfinite(th.unsafe) && std::isfinite(th.damped) && th.unsafe <= max_unsafe_threshold && th.damped > 0 &&
         th.damped < th.unsafe && std::isfinite(m) && m >= min_multiplier && m <= max_multiplier;
  }
  if (!ok) validate(s);
}

void check_target(const StrainTarget& target) {
  if (target.elements.empty())
    throw common::invalid_field("element", "patient map of '" + target.name + "': the target covers no element");
}

StrainTarget tendon_target(Tendon t) {
  StrainTarget x;
  x.kind = StrainTarget::Kind::tendon;
  x.tendon = t;
  const auto es = elements_of(t);
  x.elements.assign(es.begin(), es.end());
  x.name = std::string(name(t));
  return x;
}

}  // namespace

void scale_for_patient(const maps::MapSlice& stored, std::string_view map_name, const PatientStrainSettings& s,
                       maps::MapSlice& out) {
  check_settings(s);
  // The tendon of the name, found without building a StrainTarget (no allocation); anything else gets the
  // vocabulary's own error.
  int tendon = -1;
  for (Element e : all_elements)
    if (map_name == name(e)) tendon = static_cast<int>(index_of(tendon_of(e)));
  for (Tendon t : all_tendons)
    if (map_name == name(t)) tendon = static_cast<int>(index_of(t));
  if (map_name == cuff_name)
    throw common::Error(common::ErrorKind::invalid_input, "cuff_needs_elements",
                        "the cuff map mixes four tendons with their own multipliers: a patient's cuff slice is recomputed "
                        "from the element slices (patient_slice), never scaled as a whole",
                        "element");
  if (tendon < 0) (void)target_from_name(map_name, "element");   // throws unknown_element listing the names
  const double m = s.multiplier[static_cast<std::size_t>(tendon)];
  const std::size_t n = static_cast<std::size_t>(stored.pe_count) * stored.se_count;
  if (stored.pe_count < 1 || stored.se_count < 1 || stored.values.size() != n)
    throw common::invalid_field("slice", "patient map of '" + std::string(map_name) + "': the slice's values do not match its axes");
  take_axes(out, stored.pe_start_deg, stored.pe_step_deg, stored.pe_count, stored.se_start_deg, stored.se_step_deg, stored.se_count);
  for (std::size_t q = 0; q < n; ++q) out.values[q] = stored.values[q] * m;
}

maps::SliceFit scale_fit_for_patient(const maps::SliceFit& stored, std::string_view map_name, const PatientStrainSettings& s) {
  check_settings(s);
  const StrainTarget t = target_from_name(map_name, "element");   // unknown_element listing the names
  double m = s.multiplier[index_of(tendon_of(t.elements[0]))];
  if (t.kind == StrainTarget::Kind::cuff)
    for (Tendon tn : all_tendons)
      if (s.multiplier_of(tn) != m)
        throw common::Error(common::ErrorKind::invalid_input, "cuff_needs_elements",
                            "the cuff map mixes four tendons with their own multipliers, which differ for this patient: its "
                            "fit is not the stored one scaled; use the tendons' or elements' fits",
                            "element");
  maps::SliceFit f = stored;
  for (auto& c : f.g) c.A *= m;
  f.offset *= m;
  f.rmse_pp *= m;
  f.max_abs_pp *= m;
  return f;
}

void patient_slice(const ElementSlices& elements, const StrainTarget& target, Aggregate rule, const PatientStrainSettings& s,
                   maps::MapSlice& out) {
  check_settings(s);
  check_target(target);
  const maps::MapSlice* first = elements[index_of(target.elements[0])];
  for (Element e : target.elements) {
    const maps::MapSlice* p = elements[index_of(e)];
    if (!p) throw missing(e, target, "slice");
    if (!same_axes(*p, *first))
      throw common::invalid_field("slice", "patient map of '" + target.name + "': the slice of " + std::string(name(e)) +
                                               " has other axes than that of " + std::string(name(target.elements[0])));
    if (p->pe_count < 1 || p->se_count < 1 || p->values.size() != static_cast<std::size_t>(p->pe_count) * p->se_count)
      throw common::invalid_field("slice", "patient map of '" + target.name + "': the slice of " + std::string(name(e)) +
                                               " holds " + std::to_string(p->values.size()) + " values for its " +
                                               std::to_string(p->pe_count) + " × " + std::to_string(p->se_count) + " nodes");
  }
  take_axes(out, first->pe_start_deg, first->pe_step_deg, first->pe_count, first->se_start_deg, first->se_step_deg, first->se_count);
  combine(target, rule, s, [&](Element e, std::size_t n) { return elements[index_of(e)]->values[n]; }, out);
}

void patient_slice(const ElementMaps& elements, int i_ar, int level, const StrainTarget& target, Aggregate rule,
                   const PatientStrainSettings& s, maps::MapSlice& out) {
  check_settings(s);
  check_target(target);
  const maps::ScalarMap* first = elements[index_of(target.elements[0])];
  for (Element e : target.elements) {
    const maps::ScalarMap* p = elements[index_of(e)];
    if (!p) throw missing(e, target, "map");
    if (!(p->grid == first->grid) || p->activation_levels != first->activation_levels)
      throw common::invalid_field("element", "patient map of '" + target.name + "': the map of " + std::string(name(e)) +
                                                 " has another grid or other activation levels than that of " +
                                                 std::string(name(target.elements[0])));
    if (p->values.size() != p->expected_size())
      throw maps::MapError("patient map of '" + target.name + "': the map of " + std::string(name(e)) + " holds " +
                           std::to_string(p->values.size()) + " values, its grid needs " + std::to_string(p->expected_size()));
  }
  const common::PoseGrid& g = first->grid;
  const int L = static_cast<int>(first->level_count());
  if (i_ar < 0 || i_ar >= g.ar.count)
    throw maps::MapError("patient map: AR index " + std::to_string(i_ar) + " outside 0.." + std::to_string(g.ar.count - 1), "ar");
  if (level < 0 || level >= L)
    throw maps::MapError("patient map: activation level " + std::to_string(level) + " outside 0.." + std::to_string(L - 1), "activation");
  take_axes(out, g.pe.start_deg, g.pe.step_deg, g.pe.count, g.se.start_deg, g.se.step_deg, g.se.count);
  const std::size_t base = static_cast<std::size_t>(i_ar) * out.values.size();
  combine(target, rule, s,
          [&](Element e, std::size_t n) { return elements[index_of(e)]->values[(base + n) * static_cast<std::size_t>(L) + level]; }, out);
}

double zone_score(double strain, const maps::ZoneThresholds& t) {
  return strain <= t.damped ? strain / t.damped : 1.0 + (strain - t.damped) / (t.unsafe - t.damped);
}

maps::ZoneSet patient_zones(const ElementSlices& elements, const StrainTarget& target, Aggregate rule,
                            const PatientStrainSettings& s) {
  maps::MapSlice slice;
  if (target.kind != StrainTarget::Kind::cuff) {
    patient_slice(elements, target, rule, s, slice);
    const Tendon t = target.kind == StrainTarget::Kind::element ? tendon_of(target.element) : target.tendon;
    return maps::compute_zones(slice, s.thresholds[index_of(t)]);
  }
  // cuff: the largest zone score over the four tendons, each tendon's patient slice under the set's rule.
  maps::MapSlice tendon;
  bool first = true;
  for (Tendon t : all_tendons) {
    patient_slice(elements, tendon_target(t), rule, s, tendon);
    if (!first && !same_axes(tendon, slice))
      throw common::invalid_field("slice", "patient zones of the cuff: the slices of " + std::string(name(t)) +
                                               " have other axes than those of supraspinatus");
    const maps::ZoneThresholds& th = s.thresholds[index_of(t)];
    if (first) {
      slice = tendon;
      for (double& v : slice.values) v = zone_score(v, th);
      first = false;
      continue;
    }
    for (std::size_t n = 0; n < slice.values.size(); ++n) slice.values[n] = std::max(slice.values[n], zone_score(tendon.values[n], th));
  }
  return maps::compute_zones(slice, cuff_score_thresholds);
}

}  // namespace cuffwatch::strain
