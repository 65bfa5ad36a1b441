// cuffwatch-strain: rotator-cuff strain maps from the command line.
//   cuffwatch-strain build MODEL --out DIR [--elements a,b,...] [--active] [--threads N]
//   cuffwatch-strain export-npy DIR --element NAME --out FILE.npy
//   cuffwatch-strain render DIR --element NAME --ar DEG [--activation A] [--scale MIN,MAX] [--cividis] --out FILE.png
//   cuffwatch-strain route DIR --ar DEG --waypoints "PE,SE;PE,SE;..." [--threshold PCT] [--element NAME]
//   cuffwatch-strain fit MAPFILE [--k K] [--along-ar] [--threads N] --out FILE   (the map with its Gaussian fit stored in it)
//   build also takes --aggregate max|sum (how tendon and cuff maps combine their elements; default max)
//   and --cache DIR (a map-set cache: reused when the set's key is there, else built into it, then copied to --out)
// DIR holds one map file per element/tendon/cuff (DIR/<name>.cwmap, the vocabulary's spelling) and DIR/index.json.
// Exit codes: 0 done, 1 failure (unknown element, AR out of range, missing file, bad model), 2 usage,
// 3 route: the waypoints cannot be joined below the threshold, 130 build cancelled (Ctrl-C).
#include <algorithm>
#include <atomic>
#include <chrono>
#include <ctime>
#include <optional>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <filesystem>
#include <fstream>
#include <memory>
#include <queue>
#include <sstream>
#include <string>
#include <unistd.h>
#include <vector>

#include <nlohmann/json.hpp>

#include "cuffwatch/common/text.hpp"
#include "cuffwatch/common/error.hpp"
#include "cuffwatch/maps/gaussian_fit.hpp"
#include "cuffwatch/maps/map_file.hpp"
#include "cuffwatch/maps/render.hpp"
#include "cuffwatch/model/model_file.hpp"
#include "cuffwatch/strain/map_build_jobs.hpp"
#include "cuffwatch/common/allocator_tuning.hpp"
#include "cuffwatch/strain/map_builder.hpp"
#include "cuffwatch/strain/map_set_cache.hpp"
#include "cuffwatch/strain/map_set_fits.hpp"
#include "cuffwatch/strain/vocabulary.hpp"

using namespace cuffwatch;
namespace fs = std::filesystem;

namespace {

constexpr const char* kUsage =
    "usage: cuffwatch-strain build MODEL --out DIR [--elements NAME,NAME,...] [--active] [--threads N]\n"
    "       cuffwatch-strain export-npy DIR --element NAME --out FILE.npy\n"
    "       cuffwatch-strain render DIR --element NAME --ar DEG [--activation A] [--scale MIN,MAX] [--cividis] --out FILE.png\n"
    "       cuffwatch-strain route DIR --ar DEG --waypoints \"PE,SE;PE,SE;...\" [--threshold PCT] [--element NAME]\n"
    "       cuffwatch-strain fit MAPFILE [--k K] [--along-ar] [--threads N] --out FILE\n"
    "build also takes --aggregate max|sum (tendon and cuff maps: maximum or sum over their elements; default max)\n"
    "  and --cache DIR (reuse the map set cached there under its key, else build it into that cache first;\n"
    "  --fit: then fit its maps in the cache too, waiting for the fits)\n"
    "NAME: an element (Supraspinatus_A, ...), a tendon (supraspinatus, infraspinatus, subscapularis, teres_minor) or cuff\n";

// Set by SIGINT/SIGTERM; the builder checks it before each AR slice (lock-free atomic: safe in a handler).
std::atomic<bool> g_cancel{false};
extern "C" void on_signal(int) { g_cancel.store(true); }

struct Usage {
  std::string message;
};

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::string item;
  std::istringstream in(s);
  while (std::getline(in, item, sep)) out.push_back(item);
  return out;
}

// Written beside `path` and renamed over it: a reader never sees half a file (the map files do the same).
void write_atomically(const std::string& path, const std::string& bytes) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  {
    std::ofstream f(tmp, std::ios::binary);
    f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    f.flush();
    if (!f) {
      std::error_code ec;
      fs::remove(tmp, ec);
      throw common::Error(common::ErrorKind::internal, "write_failed", "cannot write " + path);
    }
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) {
    fs::remove(tmp, ec);
    throw common::Error(common::ErrorKind::internal, "write_failed", "cannot write " + path + ": " + ec.message());
  }
}

// The map of a vocabulary name in DIR; the name is checked first so a typo gets the list of accepted names.
maps::ScalarMap read_named_map(const std::string& dir, const std::string& name) {
  const strain::StrainTarget t = strain::target_from_name(name);
  if (!fs::is_directory(dir)) throw common::not_found("map directory " + dir);
  const std::string path = (fs::path(dir) / (t.name + maps::kMapFileExtension)).string();
  if (!fs::exists(path)) {
    std::string have;
    for (const auto& e : fs::directory_iterator(dir))
      if (e.path().extension() == maps::kMapFileExtension) have += (have.empty() ? "" : ", ") + e.path().stem().string();
    throw common::Error(common::ErrorKind::not_found, "not_found",
                        path + " not found (maps in " + dir + ": " + (have.empty() ? "none" : have) + ")");
  }
  return maps::read_map_file(path);
}

// The AR node for `ar_deg`: out of the grid (beyond half a step past either end) is an error; off-node snaps,
// said on stderr.
int ar_index(const maps::ScalarMap& m, double ar_deg) {
  const auto& a = m.grid.ar;
  if (ar_deg < a.start_deg - a.step_deg / 2 || ar_deg > a.last_deg() + a.step_deg / 2) {
    char msg[160];
    std::snprintf(msg, sizeof msg, "AR %g deg is outside the map's grid (%g ... %g deg)", ar_deg, a.start_deg, a.last_deg());
    throw common::invalid_field("ar", msg);
  }
  bool clamped = false;
  const int i = common::nearest_index(a, ar_deg, &clamped);
  if (std::abs(a.node(i) - ar_deg) > 1e-9)
    std::fprintf(stderr, "cuffwatch-strain: AR %g deg is not a grid node; using the nearest, %g deg\n", ar_deg, a.node(i));
  return i;
}

// A bar redrawn in place on a terminal; on a pipe or file, one line per tenth (a log stays readable).
void print_progress(const strain::MapBuildProgress& p) {
  const double frac = p.total ? double(p.done) / p.total : 0.0;
  static const bool tty = ::isatty(2) != 0;
  static int last_tenth = -1;
  if (!tty) {
    const int tenth = static_cast<int>(frac * 10);
    if (tenth == last_tenth) return;
    last_tenth = tenth;
    const double eta_s = p.poses_per_second > 0 ? (p.total - p.done) / p.poses_per_second : 0.0;
    std::fprintf(stderr, "progress %5.1f %%  %8.0f poses/s  ETA %4.0f s\n", 100.0 * frac, p.poses_per_second, eta_s);
    return;
  }
  const int width = 30, filled = static_cast<int>(frac * width + 0.5);
  const double eta = p.poses_per_second > 0 ? (p.total - p.done) / p.poses_per_second : 0.0;
  std::fprintf(stderr, "\r[%.*s%*s] %5.1f %%  %8.0f poses/s  ETA %4.0f s", filled, "##############################",
               width - filled, "", 100.0 * frac, p.poses_per_second, eta);
  std::fflush(stderr);
}

// --cache DIR: the set comes from the map-set cache when its key is there (said on stderr), else it is built
// through MapBuildJobs into the cache (the same progress bar; Ctrl-C cancels, nothing stored) and read back.
// --fit (with --cache): then the set's fit phase too (the fits missing from the cache), waited for with a progress
// line; Ctrl-C stops the fit only (the maps and the fits stored so far stay).
bool g_fit_too = false;

void fit_in_cache(const model::Model& m, strain::MapSetCache& cache, const strain::MapSetSpec& spec, unsigned threads) {
  const std::string key = strain::map_set_key(spec);
  strain::MapBuildJobsOptions jo;
  jo.threads = threads;
  strain::MapBuildJobs jobs(cache, jo);
  const auto t0 = std::chrono::steady_clock::now();
  std::clock_t c0 = std::clock();
  jobs.start(std::shared_ptr<const model::Model>(&m, [](const model::Model*) {}), spec);
  std::optional<strain::JobStatus> s;
  for (int tick = 0;; ++tick) {
    s = jobs.wait_fits(key, std::chrono::milliseconds(200));
    if (!s) throw common::Error(common::ErrorKind::internal, "internal", "map set " + key + ": the job vanished");
    if (g_cancel.load()) jobs.cancel(key);
    if (s->fits.status != "pending" && s->fits.status != "fitting") break;
    if (tick % 25 == 0)
      std::fprintf(stderr, "fits: %5.1f %%  %zu/%zu maps  %6.1f slices/s\n", s->fits.percent, s->fits.maps_done, s->fits.maps_total,
                   s->fits.slices_per_second);
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double cpu = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
  std::fprintf(stderr, "cuffwatch-strain: fits %s (%zu/%zu maps) in %.1f s wall, %.1f s CPU\n", s->fits.status.c_str(), s->fits.maps_done,
               s->fits.maps_total, wall, cpu);
  for (const auto& e : strain::read_map_set_fits(cache, key).maps)
    std::fprintf(stderr, "  fit %-16s K = %d  RMSE per slice max %.3f, mean %.3f pp  (%.1f s)\n", e.name.c_str(), e.K, e.max_rmse, e.mean_rmse,
                 e.seconds);
}

// The maps are not read here: `set` gets the cached set, whose maps build_cmd then reads one at a time.
strain::MapBuildResult build_through_cache(const model::Model& m, const strain::MapBuildOptions& o, strain::MapSetCache& cache,
                                           std::optional<strain::MapSet>& set) {
  strain::MapSetSpec spec;
  spec.model_sha256 = o.model_sha256;
  spec.elements = o.elements;
  spec.aggregate = o.aggregate;
  spec.grid = o.grid;
  spec.activation_levels = o.activation_levels;
  const std::string& cache_dir = cache.root();
  const std::string key = strain::map_set_key(spec);
  strain::MapBuildResult r;
  r.poses_total = spec.grid.size();
  if (cache.contains(key)) {
    std::fprintf(stderr, "cuffwatch-strain: map set %s is in the cache %s: reused, not rebuilt\n", key.c_str(), cache_dir.c_str());
  } else {
    strain::MapBuildJobsOptions jo;
    jo.threads = o.threads;
    strain::MapBuildJobs jobs(cache, jo);
    jobs.start(std::shared_ptr<const model::Model>(&m, [](const model::Model*) {}), spec);   // m outlives jobs
    for (;;) {
      const auto s = jobs.wait(key, std::chrono::milliseconds(200));
      if (!s) throw common::Error(common::ErrorKind::internal, "internal", "map set " + key + ": the build job vanished");
      if (g_cancel.load() && !strain::is_final(s->state)) jobs.cancel(key);
      if (s->poses_done > 0 || s->state == strain::JobState::ready) {
        strain::MapBuildProgress p;
        p.done = s->state == strain::JobState::ready ? s->poses_total : s->poses_done;
        p.total = s->poses_total;
        p.poses_per_second = s->poses_per_second;
        print_progress(p);
      }
      if (s->state == strain::JobState::cancelled) {
        r.cancelled = true;
        r.poses_done = s->poses_done, r.poses_total = s->poses_total;
        return r;
      }
      if (s->state == strain::JobState::failed) throw common::Error(common::ErrorKind::internal, s->error_code, s->error);
      if (s->state == strain::JobState::ready) break;
    }
    std::fprintf(stderr, "%scuffwatch-strain: map set %s built into the cache %s\n", ::isatty(2) ? "\n" : "", key.c_str(), cache_dir.c_str());
  }
  if (g_fit_too) fit_in_cache(m, cache, spec, o.threads);
  set.emplace(cache.load(key));
  r.poses_done = r.poses_total;
  r.seconds = set->manifest().build_seconds;
  r.threads = set->manifest().build_threads;
  r.unconverged = set->manifest().unconverged;
  return r;
}

int build_cmd(const std::string& model_path, const std::string& out_dir, const std::string& elements, bool active,
              unsigned threads, strain::Aggregate aggregate, const std::string& cache_dir = {}) {
  strain::MapBuildOptions o;
  o.aggregate = aggregate;
  if (!elements.empty()) {
    o.elements.clear();
    for (const std::string& n : split(elements, ','))
      for (strain::Element e : strain::target_from_name(n, "elements").elements)
        if (std::find(o.elements.begin(), o.elements.end(), e) == o.elements.end()) o.elements.push_back(e);
    std::sort(o.elements.begin(), o.elements.end());
  }
  if (active) o.activation_levels = maps::default_activation_levels();
  o.threads = threads;
  std::ifstream f(model_path, std::ios::binary);
  if (!f) throw common::not_found("model file " + model_path);
  const std::string bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  o.model_sha256 = model::sha256_hex(bytes);
  const model::Model m = model::load_model_string(bytes, fs::path(model_path).filename().string()).model;

  o.progress = print_progress;
  o.cancel = &g_cancel;
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  std::optional<strain::MapSetCache> cache;
  std::optional<strain::MapSet> cached;
  if (!cache_dir.empty()) cache.emplace(cache_dir);
  const strain::MapBuildResult r = cache ? build_through_cache(m, o, *cache, cached) : strain::build_strain_maps(m, o);
  if (::isatty(2)) std::fputc('\n', stderr);
  if (r.cancelled) {
    std::fprintf(stderr, "cuffwatch-strain: build cancelled after %zu of %zu poses; nothing written\n", r.poses_done, r.poses_total);
    return 130;
  }
  fs::create_directories(out_dir);
  nlohmann::json index = {{"format", "cuffwatch-map-index"}, {"version", 1}, {"model", fs::path(model_path).filename().string()},
                          {"model_sha256", o.model_sha256}, {"active", active}, {"threads", r.threads},
                          {"seconds", r.seconds}, {"unconverged", r.unconverged}, {"maps", nlohmann::json::array()}};
  std::size_t with_fit = 0;
  auto write_one = [&](const maps::ScalarMap& map, const maps::MapFit* fit) {
    const std::string file = map.info.element + maps::kMapFileExtension;
    maps::write_map_file((fs::path(out_dir) / file).string(), map, fit);
    const auto [lo, hi] = std::minmax_element(map.values.begin(), map.values.end());
    nlohmann::json entry = {{"name", map.info.element}, {"file", file}, {"aggregate", map.info.aggregate},
                            {"cache_key", maps::map_cache_key(map)}, {"min", *lo}, {"max", *hi}};
    if (fit) entry["fit_K"] = fit->K, ++with_fit;
    index["maps"].push_back(std::move(entry));
    std::printf("%-16s %-8s %8.3f … %7.3f %%  %s%s\n", map.info.element.c_str(), map.info.aggregate.c_str(), *lo, *hi, file.c_str(),
                fit ? "  (with its Gaussian fit)" : "");
  };
  if (cached) {
    // From the cache one map at a time (the set loads a map when asked and frees it when dropped), each with its
    // stored fit when the set has one: what is written equals what the API serves.
    for (const std::string& name : cached->names()) {
      std::optional<maps::MapFit> fit;
      try {
        fit = strain::load_map_set_fit(*cache, cached->manifest(), name);
      } catch (const common::Error& e) {
        if (e.code() != "fits_pending") throw;
      }
      write_one(*cached->map(name), fit ? &*fit : nullptr);
    }
  } else {
    for (const maps::ScalarMap& map : r.maps) write_one(map, nullptr);
  }
  write_atomically((fs::path(out_dir) / "index.json").string(), index.dump(2) + "\n");
  if (with_fit) std::fprintf(stderr, "cuffwatch-strain: %zu of %zu maps written with their Gaussian fits\n", with_fit, index["maps"].size());
  std::printf("built %zu maps (%zu poses, %u threads, %.2f s, %.0f poses/s, %d unconverged) into %s\n", index["maps"].size(),
              r.poses_total, r.threads, r.seconds, r.seconds > 0 ? r.poses_total / r.seconds : 0.0, r.unconverged, out_dir.c_str());
  return 0;
}

int render_cmd(const std::string& dir, const std::string& name, double ar_deg, const double* activation,
               const std::string& scale, bool cividis, const std::string& out) {
  const maps::ScalarMap m = read_named_map(dir, name);
  const int i = ar_index(m, ar_deg);
  int l = 0;
  char title[160];
  if (m.is_active()) {
    const auto& lv = m.activation_levels;
    const double a = activation ? *activation : lv.front();
    if (!(a >= lv.front() - 1e-12 && a <= lv.back() + 1e-12))
    {
      char msg[160];
      std::snprintf(msg, sizeof msg, "activation %g is outside the map's levels (%g ... %g)", a, lv.front(), lv.back());
      throw common::invalid_field("activation", msg);
    }
    l = static_cast<int>(std::min_element(lv.begin(), lv.end(), [&](double x, double y) { return std::abs(x - a) < std::abs(y - a); }) - lv.begin());
    if (!activation || std::abs(lv[l] - a) > 1e-12)
      std::fprintf(stderr, "cuffwatch-strain: using activation level %g\n", lv[l]);
    std::snprintf(title, sizeof title, "%s  AR %g deg  activation %g", name.c_str(), m.grid.ar.node(i), lv[l]);
  } else {
    if (activation) throw common::invalid_field("activation", dir + "/" + name + ".cwmap is a passive map: it has no activation levels");
    std::snprintf(title, sizeof title, "%s  AR %g deg  passive", name.c_str(), m.grid.ar.node(i));
  }
  maps::RenderOptions o;
  o.title = title;
  o.units = m.info.units;
  if (cividis) o.colormap = maps::Colormap::cividis;
  if (!scale.empty()) {
    const auto parts = split(scale, ',');
    double lo = 0, hi = 0;
    if (parts.size() != 2 || !common::parse_finite_number(parts[0], lo) || !common::parse_finite_number(parts[1], hi))
      throw Usage{"--scale needs MIN,MAX, not '" + scale + "'"};
    o.scale_min = lo;
    o.scale_max = hi;
  }
  const std::string png = maps::render_slice_png(maps::slice_of(m, i, l), o);
  write_atomically(out, png);
  std::printf("wrote %s (%zu bytes)\n", out.c_str(), png.size());
  return 0;
}

// The build's bar for the fit, once per pass: pass 0 fits every slice on its own, later passes warm-start slices
// from their neighbours' fits (maps/gaussian_fit.hpp).
void print_fit_progress(const maps::MapFitProgress& p) {
  const double frac = p.total ? double(p.done) / p.total : 0.0;
  static const bool tty = ::isatty(2) != 0;
  static int last_pass = -1, last_tenth = -1;
  const double eta = p.slices_per_second > 0 ? (p.total - p.done) / p.slices_per_second : 0.0;
  if (!tty) {
    const int tenth = static_cast<int>(frac * 10);
    if (p.pass == last_pass && tenth == last_tenth) return;
    last_pass = p.pass, last_tenth = tenth;
    std::fprintf(stderr, "fit pass %d: %5.1f %%  %6.1f slices/s  ETA %4.0f s\n", p.pass, 100.0 * frac, p.slices_per_second, eta);
    return;
  }
  if (p.pass != last_pass && last_pass >= 0) std::fputc('\n', stderr);
  last_pass = p.pass;
  const int width = 30, filled = static_cast<int>(frac * width + 0.5);
  std::fprintf(stderr, "\rfit pass %d [%.*s%*s] %5.1f %%  %6.1f slices/s  ETA %4.0f s", p.pass, filled,
               "##############################", width - filled, "", 100.0 * frac, p.slices_per_second, eta);
  std::fflush(stderr);
}

// Fits K Gaussians to every AR slice (and level) of a map file and writes the map with the fit stored in it.
// --along-ar: the map-set fit (strain::fit_map_along_ar: the middle slice greedily, then each slice outwards from
// its neighbour's converged fit) instead of run_map_fit's greedy pass + warm passes.
int fit_cmd(const std::string& map_path, int K, unsigned threads, const std::string& out, bool along_ar) {
  const maps::ScalarMap m = maps::read_map_file(map_path);
  maps::MapFitOptions o;
  o.threads = threads;
  o.progress = print_fit_progress;
  o.cancel = &g_cancel;
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  if (along_ar) o.fit = strain::map_set_fit_options();
  const maps::MapFitRun r = along_ar ? strain::fit_map_along_ar(m, K, o) : maps::run_map_fit(m, K, o);
  if (::isatty(2)) std::fputc('\n', stderr);
  if (r.cancelled) {
    std::fprintf(stderr, "cuffwatch-strain: fit cancelled; nothing written\n");
    return 130;
  }
  maps::write_map_file(out, m, &r.fit);
  std::size_t worst = 0;
  for (std::size_t n = 0; n < r.fit.slices.size(); ++n)
    if (r.fit.slices[n].rmse_pp > r.fit.slices[worst].rmse_pp) worst = n;
  const int i_worst = static_cast<int>(worst) / r.fit.level_count;
  std::printf("%s: K = %d, %zu slices, RMSE per slice max %.4f %s (AR %g deg%s), mean %.4f %s\n", m.info.element.c_str(), K,
              r.fit.slices.size(), r.fit.max_rmse_pp(), m.info.units.c_str(), m.grid.ar.node(i_worst),
              m.is_active() ? (", activation " + std::to_string(m.activation_levels[worst % r.fit.level_count])).c_str() : "",
              r.fit.mean_rmse_pp(), m.info.units.c_str());
  std::printf("fitted in %.2f s (%u threads, %d warm passes, %zu warm solves); wrote %s\n", r.seconds, r.threads, r.passes,
              r.solves, out.c_str());
  return 0;
}

// Joins consecutive waypoints through cells strictly below `threshold` (4-connected BFS, shortest in cells).
// When a leg cannot be joined, the lowest threshold that would join it is found too (minimax path, Dijkstra on the
// max value) with the cell where that path peaks: where the route is blocked.
int route_cmd(const std::string& dir, const std::string& name, double ar_deg, const std::string& waypoints, double threshold) {
  std::vector<std::pair<double, double>> wp_deg;   // parsed first: a malformed list is a usage error before any I/O
  for (const std::string& w : split(waypoints, ';')) {
    const auto xy = split(w, ',');
    double pe = 0, se = 0;
    if (xy.size() != 2 || !common::parse_finite_number(xy[0], pe) || !common::parse_finite_number(xy[1], se))
      throw Usage{"--waypoints needs \"PE,SE;PE,SE;...\" in degrees, not '" + waypoints + "'"};
    wp_deg.emplace_back(pe, se);
  }
  if (wp_deg.size() < 2) throw Usage{"--waypoints needs at least two waypoints"};
  const maps::ScalarMap m = read_named_map(dir, name);
  const int i_ar = ar_index(m, ar_deg);
  const maps::MapSlice s = maps::slice_of(m, i_ar, 0);
  if (m.is_active()) std::fprintf(stderr, "cuffwatch-strain: an active map: using its lowest activation level %g\n", m.activation_levels.front());
  const int np = s.pe_count, ns = s.se_count;
  struct Cell { int i, j; };
  std::vector<Cell> wp;
  for (const auto& [pe, se] : wp_deg) {
    char w[64];
    std::snprintf(w, sizeof w, "%g,%g", pe, se);
    bool c1 = false, c2 = false;
    const int i = common::nearest_index(m.grid.pe, pe, &c1), j = common::nearest_index(m.grid.se, se, &c2);
    if (c1 || c2) throw common::invalid_field("waypoints", "waypoint (" + std::string(w) + ") lies outside the grid");
    if (std::abs(s.pe_deg(i) - pe) > 1e-9 || std::abs(s.se_deg(j) - se) > 1e-9)
      std::fprintf(stderr, "cuffwatch-strain: waypoint (%s) snapped to the nearest node (%g, %g)\n", w, s.pe_deg(i), s.se_deg(j));
    wp.push_back({i, j});
  }
  const auto [lo, hi] = std::minmax_element(s.values.begin(), s.values.end());
  const auto [glo, ghi] = std::minmax_element(m.values.begin(), m.values.end());
  std::printf("map %s: %.3f … %.3f %% over the whole map; %.3f … %.3f %% at AR %g deg\n", name.c_str(), *glo, *ghi, *lo, *hi,
              m.grid.ar.node(i_ar));
  const int di[4] = {1, -1, 0, 0}, dj[4] = {0, 0, 1, -1};
  auto id = [&](int i, int j) { return i * ns + j; };
  bool all = true;
  for (std::size_t leg = 0; leg + 1 < wp.size(); ++leg) {
    const Cell a = wp[leg], b = wp[leg + 1];
    std::printf("leg %zu: (%g, %g) %.3f %% -> (%g, %g) %.3f %%: ", leg + 1, s.pe_deg(a.i), s.se_deg(a.j), s.at(a.i, a.j),
                s.pe_deg(b.i), s.se_deg(b.j), s.at(b.i, b.j));
    std::vector<int> prev(np * ns, -2);
    std::deque<int> q;
    if (s.at(a.i, a.j) < threshold) q.push_back(id(a.i, a.j)), prev[id(a.i, a.j)] = -1;
    while (!q.empty() && prev[id(b.i, b.j)] == -2) {
      const int c = q.front();
      q.pop_front();
      for (int d = 0; d < 4; ++d) {
        const int i = c / ns + di[d], j = c % ns + dj[d];
        if (i < 0 || j < 0 || i >= np || j >= ns || prev[id(i, j)] != -2 || !(s.at(i, j) < threshold)) continue;
        prev[id(i, j)] = c;
        q.push_back(id(i, j));
      }
    }
    if (prev[id(b.i, b.j)] != -2) {
      std::vector<int> path;
      for (int c = id(b.i, b.j); c != -1; c = prev[c]) path.push_back(c);
      std::reverse(path.begin(), path.end());
      double peak = 0;
      for (int c : path) peak = std::max(peak, s.values[c]);
      std::printf("joined below %g %% in %zu cells (peak %.3f %%):", threshold, path.size(), peak);
      for (int c : path) std::printf(" (%g,%g)", s.pe_deg(c / ns), s.se_deg(c % ns));
      std::printf("\n");
      continue;
    }
    all = false;
    // Minimax path: the smallest possible peak on any 4-connected path, and where it is reached.
    std::vector<double> best(np * ns, INFINITY);
    using Item = std::pair<double, int>;
    std::priority_queue<Item, std::vector<Item>, std::greater<>> pq;
    best[id(a.i, a.j)] = s.at(a.i, a.j);
    pq.push({best[id(a.i, a.j)], id(a.i, a.j)});
    while (!pq.empty()) {
      const auto [v, c] = pq.top();
      pq.pop();
      if (v > best[c]) continue;
      for (int d = 0; d < 4; ++d) {
        const int i = c / ns + di[d], j = c % ns + dj[d];
        if (i < 0 || j < 0 || i >= np || j >= ns) continue;
        const double nv = std::max(v, s.at(i, j));
        if (nv < best[id(i, j)]) best[id(i, j)] = nv, pq.push({nv, id(i, j)});
      }
    }
    const double need = best[id(b.i, b.j)];
    int where = id(a.i, a.j);
    for (int c = 0; c < np * ns; ++c)   // a cell of value `need` on the minimax frontier: where the route is blocked
      if (s.values[c] == need && best[c] == need) { where = c; break; }
    std::printf("NOT joined below %g %%: every path peaks at >= %.3f %% (at PE %g, SE %g deg)\n", threshold, need,
                s.pe_deg(where / ns), s.se_deg(where % ns));
  }
  std::printf("route: %s\n", all ? "joined" : "blocked");
  return all ? 0 : 3;
}

}  // namespace

int main(int argc, char** argv) {
  cuffwatch::common::tune_allocator();   // the fit phase (build --fit) allocates per solve
  if (argc < 3) return std::fputs(kUsage, stderr), 2;
  const std::string command = argv[1], target = argv[2];
  std::string out, elements, element, waypoints, scale, cache_dir;
  strain::Aggregate aggregate = strain::Aggregate::max;
  double k_fit = 3;
  bool active = false, cividis = false, along_ar = false, have_ar = false, have_activation = false;
  double ar = 0, activation = 0, threshold = 2.0, threads_d = 0;
  auto need_number = [&](int& i, double& v) {
    const std::string flag = argv[i];
    if (i + 1 >= argc || !common::parse_finite_number(argv[i + 1], v))
      throw Usage{flag + " needs a number" + (i + 1 < argc ? std::string(", not '") + argv[i + 1] + "'" : std::string())};
    ++i;
  };
  try {
    for (int i = 3; i < argc; ++i) {
      const std::string a = argv[i];
      const bool has_value = i + 1 < argc;
      if (a == "--out" && has_value) out = argv[++i];
      else if (a == "--cache" && has_value) cache_dir = argv[++i];
      else if (a == "--elements" && has_value) elements = argv[++i];
      else if (a == "--element" && has_value) element = argv[++i];
      else if (a == "--waypoints" && has_value) waypoints = argv[++i];
      else if (a == "--scale" && has_value) scale = argv[++i];
      else if (a == "--active") active = true;
      else if (a == "--cividis") cividis = true;
      else if (a == "--along-ar") along_ar = true;
      else if (a == "--fit") g_fit_too = true;
      else if (a == "--ar") need_number(i, ar), have_ar = true;
      else if (a == "--activation") need_number(i, activation), have_activation = true;
      else if (a == "--threshold") need_number(i, threshold);
      else if (a == "--aggregate" && has_value) aggregate = strain::aggregate_from_name(argv[++i], "aggregate");
      else if (a == "--k") {
        need_number(i, k_fit);
        if (k_fit < 1 || k_fit > 20 || k_fit != std::floor(k_fit)) throw Usage{"--k needs a whole number 1 … 20"};
      }
      else if (a == "--threads") {
        need_number(i, threads_d);
        if (threads_d < 1 || threads_d > 256 || threads_d != std::floor(threads_d)) throw Usage{"--threads needs a whole number 1 … 256"};
      }
      else throw Usage{"unknown option " + a + " (or it lacks its value)"};
    }
    if (command == "build") {
      if (out.empty()) throw Usage{"build needs --out DIR"};
      if (g_fit_too && cache_dir.empty()) throw Usage{"--fit needs --cache DIR (the fits are stored in the map-set cache)"};
      return build_cmd(target, out, elements, active, static_cast<unsigned>(threads_d), aggregate, cache_dir);
    }
    if (command == "fit") {
      if (out.empty()) throw Usage{"fit needs --out FILE"};
      return fit_cmd(target, static_cast<int>(k_fit), static_cast<unsigned>(threads_d), out, along_ar);
    }
    if (command == "export-npy") {
      if (out.empty() || element.empty()) throw Usage{"export-npy needs --element NAME and --out FILE.npy"};
      const maps::ScalarMap m = read_named_map(target, element);
      maps::export_npy(m, out);
      std::printf("wrote %s (%s, %s)\n", out.c_str(), m.info.element.c_str(), m.is_active() ? "active" : "passive");
      return 0;
    }
    if (command == "render") {
      if (out.empty() || element.empty() || !have_ar) throw Usage{"render needs --element NAME, --ar DEG and --out FILE.png"};
      return render_cmd(target, element, ar, have_activation ? &activation : nullptr, scale, cividis, out);
    }
    if (command == "route") {
      if (!have_ar || waypoints.empty()) throw Usage{"route needs --ar DEG and --waypoints"};
      return route_cmd(target, element.empty() ? std::string(strain::cuff_name) : element, ar, waypoints, threshold);
    }
    throw Usage{"unknown command " + command};
  } catch (const Usage& u) {
    std::fprintf(stderr, "cuffwatch-strain: %s\n%s", u.message.c_str(), kUsage);
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "cuffwatch-strain: %s\n", e.what());
    return 1;
  }
}
