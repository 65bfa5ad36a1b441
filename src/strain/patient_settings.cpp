#include "cuffwatch/strain/patient_settings.hpp"

#include <cmath>
#include <sstream>

#include "cuffwatch/common/error.hpp"

namespace cuffwatch::strain {
namespace {

std::string number(double v) {
  std::ostringstream o;
  o << v;
  return o.str();
}

common::Error unknown_field(const std::string& field) {
  return common::Error(common::ErrorKind::invalid_input, "unknown_field", "unknown field '" + field + "'", field);
}

const nlohmann::json& object_at(const nlohmann::json& j, const std::string& field) {
  if (!j.is_object()) throw common::invalid_field(field, "'" + field + "' must be an object with one entry per tendon");
  return j;
}

// Every key must be a tendon; every tendon must be there.
void check_tendon_keys(const nlohmann::json& j, const std::string& prefix) {
  for (const auto& [key, value] : j.items()) {
    bool known = false;
    for (Tendon t : all_tendons) known = known || key == name(t);
    if (!known) throw unknown_field(prefix + "." + key);
  }
  for (Tendon t : all_tendons)
    if (!j.contains(std::string(name(t)))) throw common::missing_field(prefix + "." + std::string(name(t)));
}

double number_at(const nlohmann::json& j, const std::string& key, const std::string& field) {
  auto it = j.find(key);
  if (it == j.end()) throw common::missing_field(field);
  if (!it->is_number()) throw common::invalid_field(field, "'" + field + "' must be a number");
  return it->get<double>();
}

}  // namespace

void validate(const PatientStrainSettings& s) {
  for (Tendon t : all_tendons) {
    const std::string tendon(name(t));
    const auto& th = s.thresholds[index_of(t)];
    const std::string unsafe = "thresholds." + tendon + ".unsafe", damped = "thresholds." + tendon + ".damped";
    if (!std::isfinite(th.unsafe)) throw common::invalid_field(unsafe, "'" + unsafe + "' must be a finite number (strain %)");
    if (!std::isfinite(th.damped)) throw common::invalid_field(damped, "'" + damped + "' must be a finite number (strain %)");
    if (!(th.unsafe <= max_unsafe_threshold))
      throw common::invalid_field(unsafe, "'" + unsafe + "' must be at most " + number(max_unsafe_threshold) + " % strain, got " +
                                              number(th.unsafe));
    if (!(th.damped > 0.0)) throw common::invalid_field(damped, "'" + damped + "' must be above 0 % strain, got " + number(th.damped));
    if (!(th.damped < th.unsafe))
      throw common::invalid_field(damped, "'" + damped + "' (" + number(th.damped) + " %) must be below '" + unsafe + "' (" +
                                              number(th.unsafe) + " %)");
    const std::string mult = "multipliers." + tendon;
    const double m = s.multiplier[index_of(t)];
    if (!std::isfinite(m) || m < min_multiplier || m > max_multiplier)
      throw common::invalid_field(mult, "'" + mult + "' must be a number from " + number(min_multiplier) + " to " +
                                            number(max_multiplier) + ", got " + number(m));
  }
}

nlohmann::json thresholds_to_json(const PatientStrainSettings& s) {
  nlohmann::json j = nlohmann::json::object();
  for (Tendon t : all_tendons)
    j[std::string(name(t))] = {{"unsafe", s.thresholds[index_of(t)].unsafe}, {"damped", s.thresholds[index_of(t)].damped}};
  return j;
}

nlohmann::json multipliers_to_json(const PatientStrainSettings& s) {
  nlohmann::json j = nlohmann::json::object();
  for (Tendon t : all_tendons) j[std::string(name(t))] = s.multiplier[index_of(t)];
  return j;
}

void read_thresholds_json(const nlohmann::json& j, PatientStrainSettings& s, const std::string& prefix) {
  check_tendon_keys(object_at(j, prefix), prefix);
  for (Tendon t : all_tendons) {
    const std::string field = prefix + "." + std::string(name(t));
    const auto& entry = object_at(j.at(std::string(name(t))), field);
    for (const auto& [key, value] : entry.items())
      if (key != "unsafe" && key != "damped") throw unknown_field(field + "." + key);
    auto& th = s.thresholds[index_of(t)];
    th.unsafe = number_at(entry, "unsafe", field + ".unsafe");
    th.damped = number_at(entry, "damped", field + ".damped");
  }
}

void read_multipliers_json(const nlohmann::json& j, PatientStrainSettings& s, const std::string& prefix) {
  check_tendon_keys(object_at(j, prefix), prefix);
  for (Tendon t : all_tendons) s.multiplier[index_of(t)] = number_at(j, std::string(name(t)), prefix + "." + std::string(name(t)));
}

}  // namespace cuffwatch::strain
