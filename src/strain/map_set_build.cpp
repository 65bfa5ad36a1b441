#include "cuffwatch/strain/map_set_build.hpp"

#include <algorithm>
#include <chrono>
#include <map>
#include <mutex>

#include "cuffwatch/maps/map_file.hpp"

namespace cuffwatch::strain {

namespace {

// Single-core seconds, measured on the development machine (docs/strain.md, "Fits of a set"): one pose of one
// element passive (the default set's maps: ≈ 6 CPU-s for 8 elements × 77,760 poses), each further activation level
// of it (one element, 100 levels: ≈ 9 s on 2 cores), and one slice fit of a pass: a fixed part (the solver's
// iterations) and a part per slice node and Gaussian component (the default set's 1,248 fits of 45 × 36 slices at
// K = 3: ≈ 78 CPU-s; coarse 12 × 9 slices ≈ 15 ms each).
constexpr double kSecondsPerPoseElement = 10e-6;
constexpr double kSecondsPerPoseElementLevel = 2.3e-6;
constexpr double kSecondsPerFit = 12e-3;
constexpr double kSecondsPerFitNodeComponent = 10e-6;

}  // namespace

int map_set_fit_warm_passes(const MapSetSpec& spec) { return spec.is_active() ? 0 : 1; }

maps::ScalarMap map_set_fit_input(const maps::ScalarMap& map, const MapSetSpec& spec) {
  const auto levels = map_set_fit_levels(spec);
  if (!spec.is_active() || levels.size() == map.level_count()) return map;
  std::vector<double> lv;
  for (std::size_t l : levels) lv.push_back(map.activation_levels[l]);
  maps::ScalarMap sub(map.grid, std::move(lv), map.info);
  const std::size_t L = map.level_count(), n = levels.size();
  for (std::size_t p = 0; p < map.grid.size(); ++p)
    for (std::size_t q = 0; q < n; ++q) sub.values[p * n + q] = map.values[p * L + levels[q]];
  return sub;
}

MapSetWork map_set_work(const MapSetSpec& spec_in, std::size_t memory_budget_bytes) {
  const MapSetSpec spec = spec_in.canonical();
  MapSetWork w;
  w.build_passes = map_set_build_passes(spec, memory_budget_bytes);
  w.poses_total = spec.grid.size() * w.build_passes;
  const double levels = static_cast<double>(spec.activation_levels.size());
  const std::size_t slices = static_cast<std::size_t>(spec.grid.ar.count) * std::max<std::size_t>(1, map_set_fit_levels(spec).size());
  const std::size_t passes = 1 + static_cast<std::size_t>(map_set_fit_warm_passes(spec));
  w.fits_total = map_set_map_names(spec).size() * slices * passes;
  w.build_cost = static_cast<double>(spec.grid.size()) * static_cast<double>(spec.elements.size()) *
                 (kSecondsPerPoseElement + kSecondsPerPoseElementLevel * levels);
  w.fit_cost = static_cast<double>(w.fits_total) *
               (kSecondsPerFit + static_cast<double>(spec.grid.pe.count) * spec.grid.se.count * spec.fit_k * kSecondsPerFitNodeComponent);
  return w;
}

std::size_t map_set_build_passes(const MapSetSpec& spec, std::size_t memory_budget_bytes) {
  const double bytes = static_cast<double>(spec.values_per_map()) * sizeof(double) * static_cast<double>(map_set_map_names(spec).size());
  return bytes <= static_cast<double>(memory_budget_bytes) || spec.elements.size() == 1 ? 1 : spec.elements.size();
}

MapSetBuildOutcome build_map_set(const model::Model& model, const MapSetSpec& spec_in, MapSetCache& cache,
                                 const MapSetBuildOptions& options) {
  const MapSetSpec spec = spec_in.canonical();
  spec.validate();
  using SteadyClock = std::chrono::steady_clock;
  const auto start = SteadyClock::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(SteadyClock::now() - start).count(); };
  const auto cancelled = [&] { return options.cancel && options.cancel->load(); };

  MapSetBuildOutcome out;
  const MapSetWork work = map_set_work(spec, options.memory_budget_bytes);
  out.passes = work.build_passes;
  out.poses_total = work.poses_total;
  // Progress over both phases. `fraction` weights them by their estimated costs (fixed, so it never goes back);
  // the ETA is the time left at the rate of the phase running (its estimated cost scaled by how fast the machine
  // has been on it so far).
  const double build_share = work.build_cost + work.fit_cost > 0 ? work.build_cost / (work.build_cost + work.fit_cost) : 1.0;
  MapSetBuildProgress prog;
  prog.poses_total = work.poses_total;
  prog.fits_total = work.fits_total;
  double fit_start = 0;
  std::mutex progress_mutex;   // the fit's and the builder's callbacks come from their workers
  const auto report = [&] {
    if (!options.progress) return;
    prog.seconds = elapsed();
    const double fb = prog.poses_total ? static_cast<double>(prog.poses_done) / static_cast<double>(prog.poses_total) : 1.0;
    const double ff = prog.fits_total ? static_cast<double>(prog.fits_done) / static_cast<double>(prog.fits_total) : 1.0;
    prog.fraction = std::min(1.0, build_share * fb + (1 - build_share) * ff);
    prog.eta_seconds = -1;
    if (!prog.fitting) {
      prog.poses_per_second = prog.seconds > 0 ? static_cast<double>(prog.poses_done) / prog.seconds : 0;
      // Seconds per estimated second, so far; the fit's estimate is scaled the same way.
      if (fb > 0 && work.build_cost > 0) prog.eta_seconds = prog.seconds / (fb * work.build_cost) * ((1 - fb) * work.build_cost + work.fit_cost);
    } else {
      const double in_fit = prog.seconds - fit_start;
      prog.fits_per_second = in_fit > 0 ? static_cast<double>(prog.fits_done) / in_fit : 0;
      if (prog.fits_per_second > 0) prog.eta_seconds = static_cast<double>(prog.fits_total - prog.fits_done) / prog.fits_per_second;
    }
    options.progress(prog);
  };

  MapBuildOptions o;
  o.grid = spec.grid;
  o.elements = spec.elements;
  o.aggregate = spec.aggregate;
  o.activation_levels = spec.activation_levels;
  o.threads = options.threads;
  o.model_sha256 = spec.model_sha256;
  o.cancel = options.cancel;
  std::size_t pass = 0;
  o.progress = [&](const MapBuildProgress& p) {
    std::lock_guard lock(progress_mutex);
    out.poses_done = pass * spec.grid.size() + p.done;
    prog.poses_done = out.poses_done;
    report();
  };

  // The fit phase: one map at a time (each threaded over its slices), in map_set_map_names order.
  const std::size_t slices_per_map = static_cast<std::size_t>(spec.grid.ar.count) * std::max<std::size_t>(1, map_set_fit_levels(spec).size());
  const int warm = map_set_fit_warm_passes(spec);
  std::size_t fits_before = 0;   // fits_done when the current map's fit started
  const auto fit_of = [&](const maps::ScalarMap& m) -> std::optional<maps::MapFit> {
    maps::MapFitOptions fo;
    fo.threads = options.threads;
    fo.max_warm_passes = warm;
    fo.cancel = options.cancel;
    fo.progress = [&](const maps::MapFitProgress& p) {
      std::lock_guard lock(progress_mutex);
      const double in_pass = p.total ? static_cast<double>(p.done) / static_cast<double>(p.total) : 1.0;
      prog.fits_done = fits_before + static_cast<std::size_t>((p.pass + in_pass) * static_cast<double>(slices_per_map));
      report();
    };
    maps::MapFitRun r = maps::run_map_fit(map_set_fit_input(m, spec), spec.fit_k, fo);
    if (r.cancelled) return std::nullopt;
    std::lock_guard lock(progress_mutex);
    fits_before += slices_per_map * (1 + static_cast<std::size_t>(warm));   // warm passes it skipped are done too
    prog.fits_done = fits_before;
    report();
    return std::move(r.fit);
  };
  const auto begin_fitting = [&] {
    std::lock_guard lock(progress_mutex);
    out.poses_done = out.poses_total;
    prog.poses_done = prog.poses_total;
    prog.poses_per_second = elapsed() > 0 ? static_cast<double>(prog.poses_total) / elapsed() : 0;
    report();
    prog.fitting = true;
    fit_start = elapsed();
  };

  MapSetCache::Writer writer = cache.begin(spec);   // removed again unless committed
  MapSetCache::BuildFigures figures;
  const auto finish_cancelled = [&] {
    out.cancelled = true;
    out.seconds = elapsed();
    return out;   // the writer's destructor removes the staging directory
  };

  if (out.passes == 1) {
    MapBuildResult r = build_strain_maps(model, o);
    if (r.cancelled) return finish_cancelled();
    figures.threads = r.threads, figures.unconverged = r.unconverged;
    begin_fitting();
    for (const auto& m : r.maps) {
      const auto fit = fit_of(m);
      if (!fit) return finish_cancelled();
      writer.add(m, &*fit);
    }
  } else {
    // One element per pass: only that element's map is in memory, and it goes to disk before the next.
    for (pass = 0; pass < spec.elements.size(); ++pass) {
      if (cancelled()) return finish_cancelled();
      o.elements = {spec.elements[pass]};
      MapBuildResult r = build_strain_maps(model, o);
      if (r.cancelled) return finish_cancelled();
      writer.add(r.maps.front());   // a lone teres minor also yields its tendon's map: made below like the others
      figures.threads = r.threads, figures.unconverged += r.unconverged;
    }
    pass = spec.elements.size() - 1;
    if (cancelled()) return finish_cancelled();
    // The aggregates from the written element maps, each element read once, in element order, combined exactly
    // as build_strain_maps does (acc = first; acc = combine(acc, next)), so max and sum are the same bits. In
    // memory at once: the element read (its file bytes and values), the cuff accumulator and one tendon's.
    const auto names = map_set_map_names(spec);
    const bool cuff = std::find(names.begin(), names.end(), cuff_name) != names.end();
    std::map<std::string, maps::ScalarMap> acc;
    std::map<Tendon, std::size_t> remaining;   // elements still to combine per complete tendon
    for (Tendon t : all_tendons)
      if (std::find(names.begin(), names.end(), name(t)) != names.end()) remaining[t] = elements_of(t).size();
    for (Element e : spec.elements) {
      if (cancelled()) return finish_cancelled();
      maps::ScalarMap m = maps::read_map_file(writer.staged_path(std::string(name(e))));
      const auto combine_into = [&](const std::string& target) {
        auto it = acc.find(target);
        if (it == acc.end()) {
          maps::ScalarMap a = m;
          a.info.element = target;
          a.info.aggregate = std::string(name(spec.aggregate));
          acc.emplace(target, std::move(a));
          return;
        }
        std::vector<double>& v = it->second.values;
        if (spec.aggregate == Aggregate::max)
          for (std::size_t n = 0; n < v.size(); ++n) v[n] = std::max(v[n], m.values[n]);
        else
          for (std::size_t n = 0; n < v.size(); ++n) v[n] = v[n] + m.values[n];
      };
      const Tendon t = tendon_of(e);
      if (remaining.count(t)) {
        const std::string tn(name(t));
        combine_into(tn);
        if (--remaining[t] == 0) {
          writer.add(acc.at(tn));
          acc.erase(tn);
        }
      }
      if (cuff) combine_into(std::string(cuff_name));
    }
    if (cuff) writer.add(acc.at(std::string(cuff_name)));
    acc.clear();
    // Each map read back from its file, fitted, and written again with its fit: one map in memory at a time.
    begin_fitting();
    for (const std::string& n : names) {
      const maps::ScalarMap m = maps::read_map_file(writer.staged_path(n));
      const auto fit = fit_of(m);
      if (!fit) return finish_cancelled();
      writer.add_fit(m, *fit);
    }
  }
  out.fit_seconds = figures.fit_seconds = elapsed() - fit_start;
  if (cancelled()) return finish_cancelled();
  figures.seconds = elapsed();
  out.poses_done = out.poses_total;
  out.manifest = writer.commit(figures);
  out.seconds = elapsed();
  return out;
}

}  // namespace cuffwatch::strain
