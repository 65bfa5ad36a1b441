// The on-disk cache of finished strain-map sets: one directory per cache key, written so that a killed build
// never leaves a set that looks finished, and found again by any later process over the same root.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "cuffwatch/common/clock.hpp"
#include "cuffwatch/strain/map_set.hpp"

namespace cuffwatch::strain {

// Layout under `root` (docs/strain.md, "Build jobs and the map-set cache"):
//   <root>/<key>/<name>.cwmap    one map file per map (maps::write_map_file: checksummed, atomic)
//   <root>/<key>/manifest.json   written last: spec, key, maps (file, bytes, checksum, min/max), build figures
//   <root>/.staging-<key>-…/     a build in progress (locked with flock while its writer lives)
// A set is built in a staging directory, its manifest written last (temp + fsync + rename), and the directory
// renamed to <key> (then the root fsync'd): a set is complete iff <root>/<key>/manifest.json exists and every file
// it lists is there with its size and checksum. Opening the cache removes staging directories nobody holds
// (a killed build), <key> directories without a manifest, and leftovers of a remove.
class MapSetCache {
 public:
  // Creates `root` if needed and cleans it as above. common::Error (internal) when it cannot be created.
  explicit MapSetCache(std::string root, const common::Clock* clock = nullptr);

  const std::string& root() const { return root_; }
  std::string directory_of(const std::string& key) const;   // <root>/<key>

  // What is on disk under a key: complete, or why not (no directory, no manifest, a file missing or damaged...).
  struct Check {
    bool complete = false;
    std::string problem;   // empty when complete; else names the file and what is wrong
  };
  // Cheap: reads the manifest and, per listed file, its size and last 32 bytes (the file's own checksum). The
  // full checksum of a file is checked when the map is read (MapSet::map, verify).
  Check check(const std::string& key) const;
  // The manifest of a complete set, or nullopt (absent, incomplete or damaged: see check()).
  std::optional<MapSetManifest> find(const std::string& key) const;
  bool contains(const std::string& key) const { return find(key).has_value(); }
  // A complete set, maps loaded lazily. common::Error not_found (naming the key and check()'s problem) otherwise.
  MapSet load(const std::string& key) const;
  // Reads every map of the set in full (checksums, headers, values); maps::MapError naming the first bad file.
  void verify(const std::string& key) const;
  // Complete sets, ordered by key.
  std::vector<MapSetManifest> list() const;
  // Removes the set (renamed aside first, so a reader sees all of it or none); false when there was none.
  bool remove(const std::string& key);

  // Build figures stored in the manifest.
  struct BuildFigures {
    double seconds = 0;
    unsigned threads = 0;
    int unconverged = 0;
  };

  // Writes one set: add() each map of map_set_map_names (in any order; the manifest lists them in that order),
  // then commit(). Destroyed without commit() (an
  // exception, a cancelled build), it removes its staging directory: nothing is left that looks like a set.
  class Writer {
   public:
    Writer(Writer&&) noexcept;
    Writer& operator=(Writer&&) = delete;
    ~Writer();
    const std::string& key() const { return key_; }
    const MapSetSpec& spec() const { return spec_; }
    // maps::MapError when the map is not one the spec needs (name, grid, levels, model hash, aggregate), was
    // added already, or cannot be written.
    void add(const maps::ScalarMap& map);
    // The file a map added earlier was written to (the builder reads elements back to make aggregates).
    std::string staged_path(const std::string& name) const;
    // Writes the manifest and moves the set into place. If a complete set of this key appeared meanwhile (another
    // process built the same spec), that one is kept and this one dropped. Returns the set's manifest.
    MapSetManifest commit(const BuildFigures& figures);
    // Removes the staging directory now (also done by the destructor).
    void abort() noexcept;

   private:
    friend class MapSetCache;
    Writer(const MapSetCache& cache, MapSetSpec spec, std::string key);
    const MapSetCache* cache_;
    MapSetSpec spec_;
    std::string key_, staging_;
    std::vector<std::string> names_;   // the maps the spec needs, in order
    std::vector<MapSetEntry> entries_;
    int lock_fd_ = -1;
    bool done_ = false;
  };
  // Validates the spec (common::Error naming the field) and creates a staging directory.
  Writer begin(const MapSetSpec& spec) const;

  // Stores a whole set held in memory (e.g. a build_strain_maps result): begin + add each + commit.
  MapSetManifest store(const MapSetSpec& spec, const std::vector<maps::ScalarMap>& maps, const BuildFigures& figures);

  // How many leftovers the constructor removed (killed builds, manifest-less directories).
  std::size_t cleaned_on_open() const { return cleaned_; }

 private:
  std::string root_;
  const common::Clock* clock_;
  std::size_t cleaned_ = 0;
};

// A map file's own checksum (its last 32 bytes: BLAKE2b-256 over everything before, docs/maps.md) as hex, for a
// file of `size` bytes; empty when the file is shorter or unreadable. What manifests record and compare.
std::string map_file_checksum(const std::filesystem::path& path, std::uint64_t size);

}  // namespace cuffwatch::strain
