#include "cuffwatch/strain/map_set.hpp"

#include "cuffwatch/maps/cache_key.hpp"

#include <sodium.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <mutex>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/maps/map_file.hpp"

namespace cuffwatch::strain {
namespace {

using nlohmann::json;

bool is_lower_hex64(const std::string& s) {
  return s.size() == 64 && std::all_of(s.begin(), s.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

json axis_json(const common::PoseAxis& a) { return {{"start_deg", a.start_deg}, {"step_deg", a.step_deg}, {"count", a.count}}; }

common::PoseAxis axis_from_json(const json& grid, const char* name) {
  const std::string field = std::string("grid.") + name;
  const auto it = grid.find(name);
  if (it == grid.end()) throw common::missing_field(field);
  const json& a = *it;
  if (!a.is_object()) throw common::invalid_field(field, "'" + field + "' must be an object {start_deg, step_deg, count}");
  common::PoseAxis axis;
  for (const char* k : {"start_deg", "step_deg", "count"}) {
    const auto v = a.find(k);
    if (v == a.end()) throw common::missing_field(field + "." + k);
    if (!v->is_number()) throw common::invalid_field(field + "." + k, "'" + field + "." + k + "' must be a number");
  }
  axis.start_deg = a["start_deg"].get<double>();
  axis.step_deg = a["step_deg"].get<double>();
  if (!a["count"].is_number_integer() || a["count"].get<std::int64_t>() < 2 || a["count"].get<std::int64_t>() > 100000)
    throw common::invalid_field(field + ".count", "'" + field + ".count' must be a whole number 2 … 100000");
  axis.count = static_cast<int>(a["count"].get<std::int64_t>());
  return axis;
}

}  // namespace

void MapSetSpec::validate() const {
  if (!is_lower_hex64(model_sha256))
    throw common::invalid_field("model_sha256", "map set: 'model_sha256' must be the model file's SHA-256, 64 lower-case hex digits (got '" +
                                                    model_sha256.substr(0, 80) + "')");
  if (elements.empty()) throw common::invalid_field("elements", "map set: 'elements' must name at least one rotator-cuff element");
  for (std::size_t a = 0; a < elements.size(); ++a) {
    if (index_of(elements[a]) >= element_count) throw common::invalid_field("elements", "map set: 'elements' holds a value outside the vocabulary");
    for (std::size_t b = 0; b < a; ++b)
      if (elements[a] == elements[b])
        throw common::invalid_field("elements", "map set: 'elements' names " + std::string(name(elements[a])) + " twice");
  }
  if (aggregate != Aggregate::max && aggregate != Aggregate::sum) throw common::invalid_field("aggregate", "map set: 'aggregate' must be max or sum");
  grid.validate();
  for (std::size_t l = 0; l < activation_levels.size(); ++l) {
    const double a = activation_levels[l];
    if (!std::isfinite(a) || a < 0 || a > 1 || (l > 0 && a <= activation_levels[l - 1])) {
      char msg[200];
      std::snprintf(msg, sizeof msg, "map set: activation level %zu (%g) must be finite, in [0, 1] and above the one before", l, a);
      throw common::invalid_field("activation_levels", msg);
    }
  }
  const double values = static_cast<double>(grid.size()) * static_cast<double>(activation_levels.empty() ? 1 : activation_levels.size());
  if (values > static_cast<double>(kMaxMapSetMapValues)) {
    char msg[240];
    std::snprintf(msg, sizeof msg, "map set: one map would hold %.0f values (%d x %d x %d poses x %zu levels), more than the %zu allowed",
                  values, grid.ar.count, grid.pe.count, grid.se.count, std::max<std::size_t>(1, activation_levels.size()),
                  kMaxMapSetMapValues);
    throw common::invalid_field("activation_levels", msg);
  }
}

MapSetSpec MapSetSpec::canonical() const {
  MapSetSpec s = *this;
  std::sort(s.elements.begin(), s.elements.end());
  return s;
}

std::size_t MapSetSpec::values_per_map() const { return grid.size() * (activation_levels.empty() ? 1 : activation_levels.size()); }

std::string map_set_key(const MapSetSpec& spec_in) {
  const MapSetSpec spec = spec_in.canonical();
  spec.validate();
  // The encoding of maps::map_cache_key (maps/cache_key.hpp), under the builder's version.
  maps::CacheKeyEncoder k(kMapSetBuilderVersion);
  k.field(spec.model_sha256).count(spec.elements.size());
  for (Element e : spec.elements) k.field(name(e));
  return k.field(name(spec.aggregate)).grid(spec.grid).numbers(spec.activation_levels).hex();
}

std::vector<std::string> map_set_map_names(const MapSetSpec& spec_in) {
  const MapSetSpec spec = spec_in.canonical();
  std::vector<std::string> names;
  for (Element e : spec.elements) names.emplace_back(name(e));
  for (Tendon t : all_tendons) {
    const auto es = elements_of(t);
    if (std::all_of(es.begin(), es.end(), [&](Element e) { return std::find(spec.elements.begin(), spec.elements.end(), e) != spec.elements.end(); }))
      names.emplace_back(name(t));
  }
  if (spec.elements.size() == element_count) names.emplace_back(cuff_name);
  return names;
}

json map_set_spec_json(const MapSetSpec& spec) {
  json elements = json::array();
  for (Element e : spec.elements) elements.push_back(std::string(name(e)));
  return {{"model_sha256", spec.model_sha256},
          {"elements", elements},
          {"aggregate", std::string(name(spec.aggregate))},
          {"grid", {{"ar", axis_json(spec.grid.ar)}, {"pe", axis_json(spec.grid.pe)}, {"se", axis_json(spec.grid.se)}}},
          {"activation_levels", spec.activation_levels}};
}

MapSetSpec map_set_spec_from_json(const json& j) {
  if (!j.is_object()) throw common::invalid_field("spec", "a map-set spec must be a JSON object");
  MapSetSpec s;
  const auto sha = j.find("model_sha256");
  if (sha == j.end()) throw common::missing_field("model_sha256");
  if (!sha->is_string()) throw common::invalid_field("model_sha256", "'model_sha256' must be a string of 64 hex digits");
  s.model_sha256 = sha->get<std::string>();
  const auto el = j.find("elements");
  if (el == j.end()) throw common::missing_field("elements");
  if (!el->is_array()) throw common::invalid_field("elements", "'elements' must be an array of element, tendon or cuff names");
  for (const json& n : *el) {
    if (!n.is_string()) throw common::invalid_field("elements", "'elements' must hold names (strings), not " + n.dump());
    for (Element e : target_from_name(n.get<std::string>(), "elements").elements)
      if (std::find(s.elements.begin(), s.elements.end(), e) == s.elements.end()) s.elements.push_back(e);
  }
  if (const auto ag = j.find("aggregate"); ag != j.end()) {
    if (!ag->is_string()) throw common::invalid_field("aggregate", "'aggregate' must be \"max\" or \"sum\"");
    s.aggregate = aggregate_from_name(ag->get<std::string>(), "aggregate");
  }
  if (const auto g = j.find("grid"); g != j.end()) {
    if (!g->is_object()) throw common::invalid_field("grid", "'grid' must be an object {ar, pe, se}");
    s.grid.ar = axis_from_json(*g, "ar");
    s.grid.pe = axis_from_json(*g, "pe");
    s.grid.se = axis_from_json(*g, "se");
  }
  if (const auto lv = j.find("activation_levels"); lv != j.end()) {
    if (!lv->is_array()) throw common::invalid_field("activation_levels", "'activation_levels' must be an array of numbers");
    for (const json& a : *lv) {
      if (!a.is_number()) throw common::invalid_field("activation_levels", "'activation_levels' must hold numbers only, not " + a.dump());
      s.activation_levels.push_back(a.get<double>());
    }
  }
  for (const auto& [k, v] : j.items())
    if (k != "model_sha256" && k != "elements" && k != "aggregate" && k != "grid" && k != "activation_levels")
      throw common::invalid_field(k, "unknown map-set spec field '" + k + "' (accepted: model_sha256, elements, aggregate, grid, activation_levels)");
  s = s.canonical();
  s.validate();
  return s;
}

const MapSetEntry* MapSetManifest::entry(std::string_view name) const {
  for (const auto& e : maps)
    if (e.name == name) return &e;
  return nullptr;
}

struct MapSet::Shared {
  std::string directory;
  MapSetManifest manifest;
  // Per manifest entry: its lock (held while that map is read, so two readers never read it twice, and readers
  // of other maps do not wait) and the map while someone holds it.
  mutable std::vector<std::mutex> locks;
  mutable std::vector<std::weak_ptr<const maps::ScalarMap>> loaded;
};

MapSet::MapSet(std::string directory, MapSetManifest manifest) : shared_(std::make_shared<Shared>()) {
  shared_->directory = std::move(directory);
  shared_->manifest = std::move(manifest);
  shared_->locks = std::vector<std::mutex>(shared_->manifest.maps.size());
  shared_->loaded.resize(shared_->manifest.maps.size());
}

const std::string& MapSet::key() const { return shared_->manifest.key; }
const MapSetSpec& MapSet::spec() const { return shared_->manifest.spec; }
const MapSetManifest& MapSet::manifest() const { return shared_->manifest; }
const std::string& MapSet::directory() const { return shared_->directory; }

std::vector<std::string> MapSet::names() const {
  std::vector<std::string> out;
  for (const auto& e : shared_->manifest.maps) out.push_back(e.name);
  return out;
}

bool MapSet::contains(std::string_view name) const { return shared_->manifest.entry(name) != nullptr; }

bool MapSet::is_loaded(std::string_view name) const {
  const MapSetEntry* e = shared_->manifest.entry(name);
  if (!e) return false;
  const std::size_t slot = static_cast<std::size_t>(e - shared_->manifest.maps.data());
  std::lock_guard lock(shared_->locks[slot]);
  return !shared_->loaded[slot].expired();
}

std::shared_ptr<const maps::ScalarMap> MapSet::map(std::string_view name) const {
  const StrainTarget t = target_from_name(name);   // a name outside the vocabulary: unknown_element, listing them
  const MapSetManifest& mf = shared_->manifest;
  const MapSetEntry* e = mf.entry(t.name);
  if (!e) throw common::not_found("map '" + t.name + "' in map set " + mf.key + " (it holds: " + [&] {
    std::string s;
    for (const auto& m : mf.maps) s += (s.empty() ? "" : ", ") + m.name;
    return s;
  }() + ")");
  const std::size_t slot = static_cast<std::size_t>(e - mf.maps.data());
  std::lock_guard lock(shared_->locks[slot]);
  if (auto have = shared_->loaded[slot].lock()) return have;
  const std::string path = (std::filesystem::path(shared_->directory) / e->file).string();
  auto m = std::make_shared<maps::ScalarMap>(maps::read_map_file(path));   // MapError naming the file
  // The file is the map the manifest says (a file swapped in from another set would pass its own checksum).
  const auto wrong = [&](const std::string& what) { throw maps::MapError(path + ": not the map the manifest of set " + mf.key + " lists: " + what); };
  if (m->info.element != e->name) wrong("it holds '" + m->info.element + "'");
  if (m->info.aggregate != e->aggregate) wrong("aggregate '" + m->info.aggregate + "', the manifest says '" + e->aggregate + "'");
  if (!(m->grid == mf.spec.grid)) wrong("another grid");
  if (m->activation_levels != mf.spec.activation_levels) wrong("other activation levels");
  if (m->info.model_sha256 != mf.spec.model_sha256) wrong("built from model " + m->info.model_sha256);
  shared_->loaded[slot] = m;
  return m;
}

}  // namespace cuffwatch::strain
