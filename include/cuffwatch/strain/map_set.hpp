// What a strain-map set is: the spec a build is asked for (model hash, elements, aggregate, grid, activation
// levels), the cache key that names it on disk and in the database, and the set of maps a finished build holds.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "cuffwatch/common/pose_grid.hpp"
#include "cuffwatch/maps/scalar_map.hpp"
#include "cuffwatch/strain/vocabulary.hpp"

namespace cuffwatch::strain {

// Everything a set's values depend on. The thread count and the memory strategy are not part of it: the builder
// gives the same bits whatever they are.
struct MapSetSpec {
  std::string model_sha256;                // of the model file's bytes: 64 lower-case hex digits (required)
  std::vector<Element> elements;           // at least one; order is irrelevant (canonical() sorts), no duplicates
  Aggregate aggregate = Aggregate::max;    // how tendon and cuff maps combine their elements
  common::PoseGrid grid = common::PoseGrid::standard();
  std::vector<double> activation_levels;   // empty = passive (3-D maps); else finite, strictly increasing, in [0, 1]

  // common::Error (invalid_input) naming the field: "model_sha256", "elements", "grid.ar|pe|se",
  // "activation_levels" (also when one map would exceed kMaxMapSetMapValues values).
  void validate() const;
  // The same spec with the elements in vocabulary order (the order every map set and key uses).
  MapSetSpec canonical() const;
  bool is_active() const { return !activation_levels.empty(); }
  // Values of one map (grid size × levels).
  std::size_t values_per_map() const;
  bool operator==(const MapSetSpec&) const = default;
};

// One map of a set may hold at most this many values (2^25 float64 = 256 MiB); the standard active map holds
// 7,776,000 (59 MiB). A spec over this is refused by validate() rather than allowed to exhaust memory.
inline constexpr std::size_t kMaxMapSetMapValues = std::size_t{1} << 25;

// 64 lower-case hex digits: BLAKE2b-256 over a canonical, length-prefixed encoding of the canonical spec (doubles
// by their bits, −0 as +0, as maps::map_cache_key does) and kMapSetBuilderVersion. Stable across runs and
// machines; any change of any part changes it; the elements' order does not. Validates the spec first.
std::string map_set_key(const MapSetSpec& spec);
// Bumped whenever the strain code would build different values from the same spec, so that old cached sets are
// no longer found (they are rebuilt under their new key).
inline constexpr const char* kMapSetBuilderVersion = "cuffwatch.strain.map_set/1";

// The maps a set of these elements holds, in build order: the elements, each tendon all of whose elements are
// in, then `cuff` when all 8 are (what build_strain_maps returns).
std::vector<std::string> map_set_map_names(const MapSetSpec& spec);

// The spec as JSON (the manifest's and the API's form), and back:
//   {"model_sha256": "…", "elements": ["Supraspinatus_A", …], "aggregate": "max",
//    "grid": {"ar": {"start_deg": -90, "step_deg": 4, "count": 48}, "pe": {…}, "se": {…}},
//    "activation_levels": []}
// spec_from_json: "grid" and "aggregate" and "activation_levels" may be omitted (standard grid, max, passive);
// "elements" also takes tendon names and "cuff" (their elements). common::Error naming the field otherwise; the
// result is canonical and validated.
nlohmann::json map_set_spec_json(const MapSetSpec& spec);
MapSetSpec map_set_spec_from_json(const nlohmann::json& j);

// One map of a set as its manifest lists it.
struct MapSetEntry {
  std::string name;         // vocabulary name: element, tendon or "cuff"
  std::string file;         // file name inside the set's directory ("<name>.cwmap")
  std::string aggregate;    // "element", "max" or "sum"
  std::uint64_t bytes = 0;  // the file's size
  std::string checksum;     // the file's own BLAKE2b-256 (its last 32 bytes), 64 hex digits
  std::string map_key;      // maps::map_cache_key of the map
  double min = 0, max = 0;  // over all its values
};

// What the manifest says about a finished set.
struct MapSetManifest {
  std::string key;
  MapSetSpec spec;
  std::vector<MapSetEntry> maps;   // in build order (map_set_map_names)
  std::string created_at;          // ISO-8601 UTC, when the set was stored
  double build_seconds = 0;
  unsigned build_threads = 0;
  int unconverged = 0;             // equilibria that did not converge (their values are the solver's last iterate)

  const MapSetEntry* entry(std::string_view name) const;   // nullptr when the set has no such map
};

// A finished set, loaded lazily: map(name) reads and verifies that one map's file on first use (so one slice of
// a 4-D map costs one map's read, not the whole set's). Copies share the loaded maps; thread-safe. A loaded map
// is kept while someone holds it (weak cache): the caller decides what stays in memory.
class MapSet {
 public:
  MapSet(std::string directory, MapSetManifest manifest);

  const std::string& key() const;
  const MapSetSpec& spec() const;
  const MapSetManifest& manifest() const;
  const std::string& directory() const;
  std::vector<std::string> names() const;
  bool contains(std::string_view name) const;

  // The map of a vocabulary name. common::Error "unknown_element" for a name outside the vocabulary, not_found
  // when the set does not hold it; maps::MapError naming the file when it is missing, damaged (checksum) or not
  // the map the manifest says (element, grid, levels, model hash).
  std::shared_ptr<const maps::ScalarMap> map(std::string_view name) const;
  // Whether map(name) would be served from memory now (for tests of the lazy loading).
  bool is_loaded(std::string_view name) const;

 private:
  struct Shared;
  std::shared_ptr<Shared> shared_;
};

}  // namespace cuffwatch::strain
