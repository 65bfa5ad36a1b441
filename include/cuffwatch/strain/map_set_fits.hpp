// The Gaussian fits of a stored map set: the second phase of a set's job, run after its maps are ready (a
// clinician sees the maps at once; the controllers need the fits and can wait). Each map's fit is a file of its
// own beside the maps, listed in <set>/fits.json, both written atomically: a set without fits, with some, and
// with all of them are told apart by that listing alone, and a stopped fit loses only the map it was on.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "cuffwatch/maps/gaussian_fit.hpp"
#include "cuffwatch/maps/scalar_map.hpp"
#include "cuffwatch/strain/map_set.hpp"
#include "cuffwatch/strain/map_set_cache.hpp"

namespace cuffwatch::strain {

// Every map of a set is fitted with this many components (maps::kDefaultFitK: the smallest K with max RMSE
// ≤ 0.3 pp per slice on the generic passive cuff map). Not part of the set's key: the maps do not depend on it.
inline constexpr int kMapSetFitK = maps::kDefaultFitK;

// Every level of an active set is fitted: map_set_fit_levels is 0 … L − 1 (empty for a passive set).
std::vector<std::size_t> map_set_fit_levels(const MapSetSpec& spec);
// The levels fit_map_along_ar fits along AR (the others are chained along the levels from them): every level
// when there are at most kFitAnchorLevels, else 0, s, 2s, … and the last, s = ⌈(L − 1) / (kFitAnchorLevels − 1)⌉
// (the standard 100: 0, 0.05, …, 0.45 and 0.495 — the levels the sets' fits covered before every level was).
inline constexpr std::size_t kFitAnchorLevels = 11;
std::vector<std::size_t> fit_anchor_levels(std::size_t level_count);

// One stored fit as fits.json lists it.
struct MapSetFitEntry {
  std::string name;          // the map's vocabulary name
  std::string file;          // "<name>.cwfit" in the set's directory: the fit alone (maps::write_map_fit_file);
                             // "<name>.fit.cwmap", the map with its fit, in a listing written before
  std::uint64_t bytes = 0;   // that file's size
  std::string checksum;      // its trailing BLAKE2b-256, 64 hex digits
  int K = 0;
  double max_rmse = 0, mean_rmse = 0, max_abs = 0;   // over its AR slices (and levels), pp
  double seconds = 0;                                // the fit's wall time
};
// The fits a set has now: only entries whose file is there with the listed size and checksum.
struct MapSetFits {
  std::vector<MapSetFitEntry> maps;   // in the order they were fitted
  const MapSetFitEntry* entry(std::string_view name) const;
  // Every map of the manifest has its fit.
  bool complete(const MapSetManifest& manifest) const;
};

// <cache>/<key>/fits.json (absent = no fit yet) and the files it lists.
MapSetFits read_map_set_fits(const MapSetCache& cache, const std::string& key);
// Writes <name>.cwfit (maps::write_map_fit_file: checksummed, atomic, naming the map file's checksum from the
// manifest) and then fits.json with the entry added (common::write_file_atomically); a <name>.fit.cwmap it
// replaces is removed. maps::MapError when the fit is not of `fitted` (one of the set's maps) or not of
// kMapSetFitK components.
MapSetFitEntry store_map_set_fit(const MapSetCache& cache, const MapSetManifest& manifest, const maps::ScalarMap& fitted,
                                 const maps::MapFit& fit, double seconds);
// The stored fit of one map, read and checked against the manifest (element, aggregate, grid, model, levels, K;
// for a .cwfit also the map file's checksum); either kind of file (MapSetFitEntry::file).
// common::Error (conflict, code "fits_pending") when that map's fit is not stored yet; maps::MapError for a
// damaged file.
maps::MapFit load_map_set_fit(const MapSetCache& cache, const MapSetManifest& manifest, std::string_view name);

// The fit of a whole map, every AR slice and level, chained from neighbour to neighbour. At the anchor levels
// (fit_anchor_levels; every level of a map with at most kFitAnchorLevels) along AR: per level two chains, one
// upwards from the first AR slice and one downwards from the last, each fitting its first slice greedily
// (maps::fit_slice) and every next one from its neighbour's converged fit (maps::refit_slice: slices vary
// smoothly along AR, so one solve from there replaces the K greedy solves). Then the levels between two anchors
// along the levels: per AR slice two chains, one up from the lower anchor's fit and one down from the upper one's,
// one solve per level from the level before (neighbouring levels differ less than neighbouring AR slices),
// stopped at a relative cost change of 1e-5 (the options' function tolerance when larger; MapFit::options are the
// anchors'). Each slice keeps the better of its two fits; a warm fit clearly worse than its neighbour's (RMSE
// over 1.5 × its neighbour's + 0.02 pp) is checked against a greedy fit of the slice and the better kept. So the
// anchor levels get exactly the fit a map of those levels alone gets. The chains run in parallel (`threads`); bit-identical
// whatever the thread count. Cancel: checked before each slice (then `cancelled`, no slices).
maps::MapFitRun fit_map_along_ar(const maps::ScalarMap& map, int K, const maps::MapFitOptions& options);

// The fitter options of a set's fits: maps::GaussianFitOptions' bounds, with tolerances of 1e-8 (relative cost
// change and step) instead of 1e-12: a solve from a neighbour's fit then stops when it no longer improves the
// RMSE in the 4th digit instead of running to its iteration limit (docs/strain.md, "Fits of a set": same max RMSE,
// a fraction of the time). Stored with every fit (MapFit::options).
maps::GaussianFitOptions map_set_fit_options();

struct MapSetFitProgress {
  std::size_t maps_done = 0, maps_total = 0;       // maps with a stored fit (including ones stored before)
  std::size_t slices_done = 0, slices_total = 0;   // slice fits of the maps this run fits
  double seconds = 0;                              // since this run started
  double slices_per_second = 0;
  double fraction = 0;                             // of every map's fit (maps fitted before count as done)
  double eta_seconds = -1;                         // at this run's rate; -1 until there is one
};

struct MapSetFitOptions {
  unsigned threads = 0;   // fit workers (0: hardware concurrency)
  std::function<void(const MapSetFitProgress&)> progress;   // after each slice (serialised)
  const std::atomic<bool>* cancel = nullptr;                // checked before each slice
  // Asked between maps: true stops the run there (a map build is waiting for the worker); the fits stored so
  // far stay, and a later run fits the rest.
  std::function<bool()> yield;
};

struct MapSetFitOutcome {
  bool cancelled = false, yielded = false;   // either way the maps fitted before stay stored
  bool complete = false;                     // every map of the set has its fit now
  std::size_t fitted = 0;                    // maps this run fitted and stored
  double seconds = 0;
};

// Fits every map of the (complete) set `key` that has no stored fit yet, one map at a time, each stored as soon
// as it is done. common::Error not_found when the set is not complete; maps::MapError when a file cannot be
// read or written.
MapSetFitOutcome fit_map_set(const MapSetCache& cache, const std::string& key, const MapSetFitOptions& options = {});

}  // namespace cuffwatch::strain
