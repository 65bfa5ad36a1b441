// Maps on disk: the self-describing, checksummed binary map file (written atomically), .npy export/import in the
// authors' layout, and the cache key under which identical builds find the same file. Format: docs/maps.md.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "cuffwatch/maps/gaussian_fit.hpp"
#include "cuffwatch/maps/scalar_map.hpp"

namespace cuffwatch::maps {

inline constexpr int kMapFileVersion = 1;
inline constexpr const char* kMapFileExtension = ".cwmap";

// A map and, when the file has one, the Gaussian fit stored with it (the optional "fit" section, docs/maps.md).
struct MapFileContents {
  ScalarMap map;
  std::optional<MapFit> fit;
};

// The file's bytes (magic, version, JSON header, float64 LE values, [fit block,] BLAKE2b-256 checksum) and back.
// `source` names the bytes in error messages. Both throw MapError (the map is validated, values must be finite;
// a fit must be valid and belong to the map: its AR axis and activation levels are the map's). Without a fit the
// bytes are exactly those of a file written before fits were stored.
std::string encode_map(const ScalarMap& map, const MapFit* fit = nullptr);
MapFileContents decode_map_file(const std::string& bytes, const std::string& source);
// The map alone (a stored fit is checked with the rest of the file, then dropped).
ScalarMap decode_map(const std::string& bytes, const std::string& source);

// Written to a temp file beside `path`, fsync'd, renamed over `path`, the directory fsync'd: a reader sees the old
// file or the new one, never half of one. Throws MapError naming the file.
void write_map_file(const std::string& path, const ScalarMap& map, const MapFit* fit = nullptr);
ScalarMap read_map_file(const std::string& path);
MapFileContents read_map_file_with_fit(const std::string& path);

// The fit file (docs/maps.md, "The fit file"): a map's Gaussian fit without the map. Its header names the map
// (grid, activation levels, info, and the map file's own trailing checksum) and holds the fit section's header;
// the fit's float64 block follows, laid out as in a map file's fit section, then the BLAKE2b-256 checksum. For a
// standard active map 0.77 MB instead of the 63 MB of the map with its fit.
inline constexpr int kMapFitFileVersion = 1;
inline constexpr const char* kMapFitFileExtension = ".cwfit";

struct MapFitFileContents {
  ScalarMap map;              // the map the fit is of: grid, activation levels and info; no values
  std::string map_checksum;   // the trailing BLAKE2b-256 of that map's file, 64 lower-case hex digits
  MapFit fit;
};

// MapError when the fit does not belong to the map (as encode_map) or the checksum is not 64 lower-case hex
// digits; `map`'s values are neither needed nor stored. Decoding checks what decode_map_file checks of a fit.
std::string encode_map_fit(const ScalarMap& map, const MapFit& fit, const std::string& map_checksum);
MapFitFileContents decode_map_fit(const std::string& bytes, const std::string& source);
// Atomic like write_map_file; errors name the file.
void write_map_fit_file(const std::string& path, const ScalarMap& map, const MapFit& fit, const std::string& map_checksum);
MapFitFileContents read_map_fit_file(const std::string& path);

// .npy, float64 C order, shape [AR, PE, SE] (passive) or [AR, PE, SE, L] (active); written atomically too.
void export_npy(const ScalarMap& map, const std::string& path);
// A .npy has no axes or provenance: the caller supplies them, and the shape must match them.
ScalarMap import_npy(const std::string& path, const common::PoseGrid& grid, std::vector<double> activation_levels,
                     MapInfo info);

// 64 lower-case hex digits (BLAKE2b-256) over a canonical encoding of everything a build depends on: the info
// (quantity, units, element, aggregate, model hash, build parameters), the grid and the activation levels
// (doubles by their bits). Stable across runs and builds; any change of any part changes it.
std::string map_cache_key(const MapInfo& info, const common::PoseGrid& grid, const std::vector<double>& activation_levels);
inline std::string map_cache_key(const ScalarMap& map) { return map_cache_key(map.info, map.grid, map.activation_levels); }
// "<key>.cwmap": the file name of a cached map.
inline std::string map_cache_file_name(const std::string& key) { return key + kMapFileExtension; }

}  // namespace cuffwatch::maps
