#include "cuffwatch/strain/map_set_fits.hpp"

#include <cstdio>

#include <algorithm>
#include <chrono>
#include <exception>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>

#include "cuffwatch/common/atomic_file.hpp"
#include "cuffwatch/common/error.hpp"
#include "cuffwatch/common/parallel.hpp"
#include "cuffwatch/maps/map_file.hpp"

namespace cuffwatch::strain {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

constexpr const char* kFitsListing = "fits.json";
constexpr const char* kFitsFormat = "cuffwatch.map_set_fits";
// 2: every level of an active set is fitted (version 1 listed fits of at most 11 levels, which the fitted-level
// check of load_map_set_fit now refuses): a version 1 listing reads as no fits, so its sets are fitted again.
constexpr int kFitsVersion = 2;
// A fit's file: the fit alone (maps::write_map_fit_file). Listings written before it name "<name>.fit.cwmap", the
// map with its fit (maps::write_map_file): those are read still (a refit of an active set costs minutes per map).
const std::string kFitFileSuffix = maps::kMapFitFileExtension;
constexpr const char* kMapAndFitFileSuffix = ".fit.cwmap";
bool is_map_and_fit_file(const MapSetFitEntry& e) { return e.file == e.name + kMapAndFitFileSuffix; }
// A warm fit worse than this against its neighbour's is checked against a greedy fit of the slice (see header).
constexpr double kWarmWorseFactor = 1.5, kWarmWorseMarginPp = 0.02;
// The solves of the level chains stop once an iteration improves the cost by less than this (relative): their
// start is the neighbouring level's optimum, and the rest of the descent creeps along a flat valley of the
// Gaussians' widths and the offset (62 iterations per solve on average at the set's 1e-8). On the standard active
// TeresMinor map 1e-5 takes 38, 1.7 × less time for these solves, with the same max and mean RMSE (0.0497 /
// 0.0234 pp); single slices up to 0.014 pp worse, others up to 0.003 pp better (an earlier stop hands on another start).
constexpr double kLevelChainFunctionTolerance = 1e-5;


// Every listed entry, whether or not its file checks out (the writer keeps them all; readers filter).
std::vector<MapSetFitEntry> read_listing(const fs::path& dir) {
  std::vector<MapSetFitEntry> out;
  std::ifstream f(dir / kFitsListing, std::ios::binary);
  if (!f) return out;
  std::ostringstream s;
  s << f.rdbuf();
  try {
    const json j = json::parse(s.str());
    if (j.at("format") != kFitsFormat || j.at("version") != kFitsVersion) return {};
    for (const json& e : j.at("maps")) {
      MapSetFitEntry x;
      x.name = e.at("name").get<std::string>();
      x.file = e.at("file").get<std::string>();
      x.bytes = e.at("bytes").get<std::uint64_t>();
      x.checksum = e.at("checksum").get<std::string>();
      x.K = e.at("K").get<int>();
      x.max_rmse = e.at("max_rmse").get<double>();
      x.mean_rmse = e.at("mean_rmse").get<double>();
      x.max_abs = e.at("max_abs").get<double>();
      x.seconds = e.at("seconds").get<double>();
      if (x.file != x.name + kFitFileSuffix && !is_map_and_fit_file(x)) continue;   // a listing never points outside its own names
      out.push_back(std::move(x));
    }
  } catch (const std::exception&) {
    return {};   // unreadable listing: no fits (they are fitted again)
  }
  return out;
}

json listing_json(const std::vector<MapSetFitEntry>& entries) {
  json maps = json::array();
  for (const auto& e : entries)
    maps.push_back({{"name", e.name}, {"file", e.file}, {"bytes", e.bytes}, {"checksum", e.checksum}, {"K", e.K},
                    {"max_rmse", e.max_rmse}, {"mean_rmse", e.mean_rmse}, {"max_abs", e.max_abs}, {"seconds", e.seconds}});
  return {{"format", kFitsFormat}, {"version", kFitsVersion}, {"maps", maps}};
}

bool file_matches(const fs::path& dir, const MapSetFitEntry& e) {
  std::error_code ec;
  const auto size = fs::file_size(dir / e.file, ec);
  return !ec && size == e.bytes && map_file_checksum(dir / e.file, size) == e.checksum;
}


}  // namespace

std::vector<std::size_t> fit_anchor_levels(std::size_t level_count) {
  const std::size_t L = level_count;
  std::vector<std::size_t> out;
  if (L <= kFitAnchorLevels) {
    for (std::size_t l = 0; l < L; ++l) out.push_back(l);
    return out;
  }
  const std::size_t step = (L - 1 + kFitAnchorLevels - 2) / (kFitAnchorLevels - 1);
  for (std::size_t l = 0; l < L - 1; l += step) out.push_back(l);
  out.push_back(L - 1);
  return out;
}

std::vector<std::size_t> map_set_fit_levels(const MapSetSpec& spec) {
  std::vector<std::size_t> out(spec.activation_levels.size());
  for (std::size_t l = 0; l < out.size(); ++l) out[l] = l;
  return out;
}

maps::GaussianFitOptions map_set_fit_options() {
  maps::GaussianFitOptions o;
  o.function_tolerance = 1e-8;
  o.parameter_tolerance = 1e-8;
  o.gradient_tolerance = 1e-10;
  return o;
}

const MapSetFitEntry* MapSetFits::entry(std::string_view name) const {
  for (const auto& e : maps)
    if (e.name == name) return &e;
  return nullptr;
}

bool MapSetFits::complete(const MapSetManifest& manifest) const {
  return std::all_of(manifest.maps.begin(), manifest.maps.end(), [&](const MapSetEntry& m) { return entry(m.name) != nullptr; });
}

MapSetFits read_map_set_fits(const MapSetCache& cache, const std::string& key) {
  const fs::path dir = cache.directory_of(key);
  MapSetFits out;
  for (auto& e : read_listing(dir))
    if (e.K == kMapSetFitK && file_matches(dir, e)) out.maps.push_back(std::move(e));
  return out;
}

MapSetFitEntry store_map_set_fit(const MapSetCache& cache, const MapSetManifest& manifest, const maps::ScalarMap& fitted,
                                 const maps::MapFit& fit, double seconds) {
  const std::string& name = fitted.info.element;
  const std::string where = "map set " + manifest.key + ": fit of '" + name + "'";
  const MapSetEntry* m = manifest.entry(name);
  if (!m) throw maps::MapError(where + ": the set holds no such map");
  if (fit.K != kMapSetFitK) throw maps::MapError(where + ": K = " + std::to_string(fit.K) + ", sets are fitted at " + std::to_string(kMapSetFitK));
  if (!(fitted.grid == manifest.spec.grid) || fitted.info.model_sha256 != manifest.spec.model_sha256)
    throw maps::MapError(where + ": not a map of this set (grid or model)");
  const fs::path dir = cache.directory_of(manifest.key);
  MapSetFitEntry e;
  e.name = name;
  e.file = name + kFitFileSuffix;
  // Validates that the fit belongs to the map; atomic. The map file's checksum ties the fit to the file it is of.
  maps::write_map_fit_file((dir / e.file).string(), fitted, fit, m->checksum);
  e.bytes = fs::file_size(dir / e.file);
  e.checksum = map_file_checksum(dir / e.file, e.bytes);
  e.K = fit.K;
  e.max_rmse = fit.max_rmse_pp();
  e.mean_rmse = fit.mean_rmse_pp();
  for (const auto& s : fit.slices) e.max_abs = std::max(e.max_abs, s.max_abs_pp);
  e.seconds = seconds;
  // The listing after the file: a fit is there only once listed, and the listing is replaced whole.
  auto entries = read_listing(dir);
  entries.erase(std::remove_if(entries.begin(), entries.end(), [&](const MapSetFitEntry& x) { return x.name == name; }), entries.end());
  entries.push_back(e);
  try {
    common::write_file_atomically(dir / kFitsListing, listing_json(entries).dump(2) + "\n");
  } catch (const common::Error& err) {
    throw maps::MapError(where + ": " + err.what());
  }
  // A map and fit file listed before is no longer listed: gone with it, its 62 MB (an active map's) with it.
  std::error_code ignored;
  fs::remove(dir / (name + kMapAndFitFileSuffix), ignored);
  return e;
}

maps::MapFit load_map_set_fit(const MapSetCache& cache, const MapSetManifest& manifest, std::string_view name) {
  const MapSetFits fits = read_map_set_fits(cache, manifest.key);
  const MapSetFitEntry* e = fits.entry(name);
  if (!e)
    throw common::Error(common::ErrorKind::conflict, "fits_pending",
                        "map set " + manifest.key + ": the Gaussian fit of '" + std::string(name) + "' is not stored yet");
  const std::string path = (fs::path(cache.directory_of(manifest.key)) / e->file).string();
  const auto wrong = [&](const std::string& what) { throw maps::MapError(path + ": not the fit set " + manifest.key + " lists: " + what); };
  const MapSetEntry* m = manifest.entry(e->name);
  if (!m) wrong("the set holds no map '" + e->name + "'");
  // The map the fit is of (its identity, from either kind of file) and the fit; MapError naming the file.
  maps::ScalarMap of;
  maps::MapFit fit;
  if (is_map_and_fit_file(*e)) {
    maps::MapFileContents c = maps::read_map_file_with_fit(path);
    if (!c.fit) wrong("it holds no Gaussian fit");
    of = std::move(c.map);
    fit = std::move(*c.fit);
  } else {
    maps::MapFitFileContents c = maps::read_map_fit_file(path);
    if (c.map_checksum != m->checksum) wrong("fitted from another file of '" + e->name + "' than the set's (checksum " + c.map_checksum + ")");
    of = std::move(c.map);
    fit = std::move(c.fit);
  }
  if (of.info.element != e->name) wrong("it holds '" + of.info.element + "'");
  if (of.info.aggregate != m->aggregate) wrong("a map of aggregate '" + of.info.aggregate + "'");
  if (!(of.grid == manifest.spec.grid)) wrong("another grid");
  if (of.info.model_sha256 != manifest.spec.model_sha256) wrong("built from model " + of.info.model_sha256);
  if (fit.K != kMapSetFitK) wrong("K = " + std::to_string(fit.K));
  std::vector<double> fitted;
  for (std::size_t l : map_set_fit_levels(manifest.spec)) fitted.push_back(manifest.spec.activation_levels[l]);
  if (fit.activation_levels != fitted) wrong("its fit covers other activation levels than the set's fits do");
  return fit;
}

maps::MapFitRun fit_map_along_ar(const maps::ScalarMap& map, int K, const maps::MapFitOptions& o) {
  if (K < 1) throw common::invalid_field("K", "Gaussian fit: K must be >= 1 (got " + std::to_string(K) + ")");
  maps::validate(o.fit);
  map.validate("Gaussian fit map");
  const auto start = Clock::now();
  maps::MapFitRun run;
  maps::MapFit& fit = run.fit;
  fit.K = K;
  fit.ar = map.grid.ar;
  fit.ar_count = map.grid.ar.count;
  fit.activation_levels = map.activation_levels;
  fit.level_count = static_cast<int>(map.level_count());
  fit.options = o.fit;
  const int A = fit.ar_count, L = fit.level_count;
  const std::size_t n = static_cast<std::size_t>(A) * L;
  fit.slices.resize(n);
  run.threads = o.threads ? o.threads : std::max(1u, std::thread::hardware_concurrency());

  const auto slice_at = [&](int i_ar, int level) {
    const auto& g = map.grid;
    maps::MapSlice s;
    s.pe_start_deg = g.pe.start_deg, s.pe_step_deg = g.pe.step_deg, s.pe_count = g.pe.count;
    s.se_start_deg = g.se.start_deg, s.se_step_deg = g.se.step_deg, s.se_count = g.se.count;
    s.values.resize(static_cast<std::size_t>(s.pe_count) * s.se_count);
    for (int j = 0; j < s.pe_count; ++j)
      for (int k = 0; k < s.se_count; ++k)
        s.values[static_cast<std::size_t>(j) * s.se_count + k] = map.values[g.index(i_ar, j, k) * L + static_cast<std::size_t>(level)];
    return s;
  };

  std::mutex progress_mutex;
  std::size_t done = 0;
  std::atomic<bool> cancelled{false};
  const auto report = [&] {
    std::lock_guard lock(progress_mutex);
    ++done;
    if (!o.progress) return;
    maps::MapFitProgress p;
    p.done = done / 2, p.total = n;   // two chains: each slice is fitted twice
    p.seconds = std::chrono::duration<double>(Clock::now() - start).count();
    p.slices_per_second = p.seconds > 0 ? static_cast<double>(done) / p.seconds : 0;
    o.progress(p);
  };
  std::atomic<std::size_t> solves{0};
  const auto stop = [&] {
    if (o.cancel && o.cancel->load()) cancelled.store(true);
    return cancelled.load();
  };
  // One solve from a neighbour's converged fit (along AR or along the levels); checked against a greedy fit when
  // clearly worse than that neighbour's.
  maps::GaussianFitOptions level_fit = o.fit;
  level_fit.function_tolerance = std::max(o.fit.function_tolerance, kLevelChainFunctionTolerance);
  const auto warm_from = [&](const maps::MapSlice& s, const maps::SliceFit& prev, const maps::GaussianFitOptions& fo) {
    maps::SliceFit warm = maps::refit_slice(s, prev, fo);
    solves.fetch_add(1);
    if (warm.rmse_pp > kWarmWorseFactor * prev.rmse_pp + kWarmWorseMarginPp) {
      maps::SliceFit greedy = maps::fit_slice(s, K, o.fit);
      if (greedy.rmse_pp < warm.rmse_pp) warm = std::move(greedy);
    }
    return warm;
  };
  const auto better = [](maps::SliceFit& a, maps::SliceFit& b) -> maps::SliceFit& { return b.rmse_pp < a.rmse_pp ? b : a; };   // a tie: a

  // Phase 1, the anchor levels along AR: two chains per level, upwards from AR index 0 and downwards from the
  // last, each starting greedily; every slice then keeps the better of its two fits. One chain alone can carry a
  // poor start a long way (on the passive cuff map: max RMSE 0.37 pp against 0.26 with both).
  const std::vector<std::size_t> anchors = fit_anchor_levels(static_cast<std::size_t>(L));
  std::vector<std::vector<maps::SliceFit>> chains(2 * anchors.size(), std::vector<maps::SliceFit>(static_cast<std::size_t>(A)));
  common::run_parallel(chains.size(), run.threads, nullptr, [&](std::size_t t) {
    const int l = static_cast<int>(anchors[t / 2]);
    const bool up = t % 2 == 0;
    std::vector<maps::SliceFit>& out = chains[t];
    for (int step = 0; step < A; ++step) {
      if (stop()) return;
      const int i = up ? step : A - 1 - step;
      const maps::MapSlice s = slice_at(i, l);
      out[static_cast<std::size_t>(i)] =
          step == 0 ? maps::fit_slice(s, K, o.fit) : warm_from(s, out[static_cast<std::size_t>(up ? i - 1 : i + 1)], o.fit);
      report();
    }
  });
  if (!cancelled.load())
    for (std::size_t a = 0; a < anchors.size(); ++a)
      for (int i = 0; i < A; ++i)
        fit.slices[static_cast<std::size_t>(i) * L + anchors[a]] =
            std::move(better(chains[2 * a][static_cast<std::size_t>(i)], chains[2 * a + 1][static_cast<std::size_t>(i)]));
  chains.clear();

  // Phase 2, the levels between two anchors along the levels: per AR slice and gap two chains, upwards from the
  // lower anchor's fit and downwards from the upper one's, one solve per level from the level before (neighbouring
  // levels differ little; no greedy start at all), stopping at kLevelChainFunctionTolerance; each slice keeps the
  // better of its two fits (one chain alone: up to 0.015 pp worse on a slice of TeresMinor). Each chain reads
  // only phase 1's fits and its own, so the result does not depend on the thread count either.
  struct Gap {
    int lo, hi;   // consecutive anchor levels, hi − lo > 1
  };
  std::vector<Gap> gaps;
  for (std::size_t a = 0; a + 1 < anchors.size(); ++a)
    if (anchors[a + 1] - anchors[a] > 1) gaps.push_back({static_cast<int>(anchors[a]), static_cast<int>(anchors[a + 1])});
  const std::size_t per_gap = 2 * static_cast<std::size_t>(A);   // task t: gap t / per_gap, AR (t / 2) % A, up if t even
  std::vector<std::vector<maps::SliceFit>> level_chains(cancelled.load() ? 0 : gaps.size() * per_gap);
  common::run_parallel(level_chains.size(), run.threads, nullptr, [&](std::size_t t) {
    const Gap g = gaps[t / per_gap];
    const int i = static_cast<int>((t / 2) % static_cast<std::size_t>(A));
    const bool up = t % 2 == 0;
    std::vector<maps::SliceFit>& out = level_chains[t];
    out.resize(static_cast<std::size_t>(g.hi - g.lo - 1));   // out[q]: level lo + 1 + q (up) or hi − 1 − q (down)
    for (std::size_t q = 0; q < out.size(); ++q) {
      if (stop()) return;
      const int l = up ? g.lo + 1 + static_cast<int>(q) : g.hi - 1 - static_cast<int>(q);
      out[q] = warm_from(slice_at(i, l), q == 0 ? fit.at(i, up ? g.lo : g.hi) : out[q - 1], level_fit);
      report();
    }
  });
  if (!cancelled.load())
    for (std::size_t t = 0; t < level_chains.size(); t += 2) {
      const Gap g = gaps[t / per_gap];
      const int i = static_cast<int>((t / 2) % static_cast<std::size_t>(A));
      const std::size_t m = static_cast<std::size_t>(g.hi - g.lo - 1);
      for (std::size_t q = 0; q < m; ++q)
        fit.slices[static_cast<std::size_t>(i) * L + static_cast<std::size_t>(g.lo + 1) + q] =
            std::move(better(level_chains[t][q], level_chains[t + 1][m - 1 - q]));
    }
  run.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  run.solves = solves.load();
  if (cancelled.load()) {
    run.cancelled = true;
    fit.slices.clear();
  }
  return run;
}

MapSetFitOutcome fit_map_set(const MapSetCache& cache, const std::string& key, const MapSetFitOptions& options) {
  const auto start = Clock::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(Clock::now() - start).count(); };
  const MapSet set = cache.load(key);   // not_found unless complete
  const MapSetManifest& mf = set.manifest();
  MapSetFitOutcome out;
  const MapSetFits have = read_map_set_fits(cache, key);
  std::vector<std::string> todo;
  for (const auto& e : mf.maps)
    if (!have.entry(e.name)) todo.push_back(e.name);
  MapSetFitProgress prog;
  prog.maps_total = mf.maps.size();
  prog.maps_done = mf.maps.size() - todo.size();
  const std::size_t per_map = static_cast<std::size_t>(mf.spec.grid.ar.count) * std::max<std::size_t>(1, map_set_fit_levels(mf.spec).size());
  prog.slices_total = per_map * todo.size();
  const double before = static_cast<double>(prog.maps_done);
  std::size_t slices_before = 0;   // of the maps this run finished
  const auto report = [&](std::size_t in_map) {
    if (!options.progress) return;
    prog.slices_done = slices_before + in_map;
    prog.seconds = elapsed();
    prog.slices_per_second = prog.seconds > 0 ? static_cast<double>(prog.slices_done) / prog.seconds : 0;
    prog.fraction = prog.maps_total
                        ? (before + static_cast<double>(prog.slices_done) / static_cast<double>(per_map)) / static_cast<double>(prog.maps_total)
                        : 1.0;
    prog.eta_seconds = prog.slices_per_second > 0 ? static_cast<double>(prog.slices_total - prog.slices_done) / prog.slices_per_second : -1;
    options.progress(prog);
  };
  report(0);
  for (const std::string& name : todo) {
    if (options.cancel && options.cancel->load()) return out.cancelled = true, out.seconds = elapsed(), out;
    if (options.yield && options.yield()) return out.yielded = true, out.seconds = elapsed(), out;
    const auto map_start = Clock::now();
    const std::shared_ptr<const maps::ScalarMap> map = set.map(name);
    const maps::ScalarMap& input = *map;
    maps::MapFitOptions fo;
    fo.fit = map_set_fit_options();
    fo.threads = options.threads;
    fo.cancel = options.cancel;
    fo.progress = [&](const maps::MapFitProgress& p) { report(p.done); };
    maps::MapFitRun r = fit_map_along_ar(input, kMapSetFitK, fo);
    if (r.cancelled) return out.cancelled = true, out.seconds = elapsed(), out;
    store_map_set_fit(cache, mf, input, r.fit, std::chrono::duration<double>(Clock::now() - map_start).count());
    ++out.fitted;
    ++prog.maps_done;
    slices_before += per_map;
    report(0);
  }
  out.complete = true;
  out.seconds = elapsed();
  return out;
}

}  // namespace cuffwatch::strain
