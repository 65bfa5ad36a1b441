#include "cuffwatch/strain/map_set_build.hpp"

#include <algorithm>
#include <chrono>
#include <map>

#include "cuffwatch/maps/map_file.hpp"

namespace cuffwatch::strain {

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
  out.passes = map_set_build_passes(spec, options.memory_budget_bytes);
  out.poses_total = spec.grid.size() * out.passes;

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
    out.poses_done = pass * spec.grid.size() + p.done;
    if (!options.progress) return;
    MapBuildProgress q;
    q.done = out.poses_done, q.total = out.poses_total;
    q.seconds = elapsed();
    q.poses_per_second = q.seconds > 0 ? static_cast<double>(q.done) / q.seconds : 0;
    options.progress(q);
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
    for (const auto& m : r.maps) writer.add(m);
    figures.threads = r.threads, figures.unconverged = r.unconverged;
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
  }
  if (cancelled()) return finish_cancelled();
  figures.seconds = elapsed();
  out.poses_done = out.poses_total;
  out.manifest = writer.commit(figures);
  out.seconds = elapsed();
  return out;
}

}  // namespace cuffwatch::strain
