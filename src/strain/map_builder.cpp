#include "cuffwatch/strain/map_builder.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <mutex>
#include <thread>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/strain/live_strain.hpp"

namespace cuffwatch::strain {
namespace {

using Clock = std::chrono::steady_clock;

void check_options(const MapBuildOptions& o) {
  o.grid.validate();
  if (o.elements.empty()) throw common::invalid_field("elements", "strain map build: no element chosen");
  for (std::size_t l = 0; l < o.activation_levels.size(); ++l) {
    const double a = o.activation_levels[l];
    if (!std::isfinite(a) || a < 0 || a > 1 || (l > 0 && a <= o.activation_levels[l - 1]))
      throw common::invalid_field("activation_levels", "strain map build: activation level " + std::to_string(l) + " (" +
                                                           std::to_string(a) + ") must be in [0, 1] and above the one before");
  }
}

maps::MapInfo info_for(const model::Model& m, const MapBuildOptions& o, std::string element, std::string aggregate) {
  maps::MapInfo info;
  info.quantity = "tendon_strain";
  info.units = "percent";
  info.element = std::move(element);
  info.aggregate = std::move(aggregate);
  info.model_sha256 = o.model_sha256;
  info.build_parameters = {
      {"model", m.name},
      {"equilibrium", "compliant tendon, static (fibre speed 0), Millard2012EquilibriumMuscle default curves"},
      {"activation", o.activation_levels.empty() ? "excitation 0 (each muscle at its minimum_activation)"
                                                 : "levels below minimum_activation evaluated at minimum_activation"},
      {"slack", "slack tendon stored as 0"},
      {"girdle", "model default coordinates"},
      {"axial_rotation", "not clamped to the coordinate range"},
  };
  return info;
}

}  // namespace

const maps::ScalarMap& MapBuildResult::map(std::string_view name) const {
  const StrainTarget t = target_from_name(name);   // throws on a name outside the vocabulary
  for (const auto& m : maps)
    if (m.info.element == t.name) return m;
  throw common::not_found("strain map '" + t.name + "' (not among the elements built)");
}

MapBuildResult build_strain_maps(const model::Model& m, const MapBuildOptions& o) {
  check_options(o);
  const LiveStrain strain(m, o.elements);
  const auto elements = strain.elements();
  const std::size_t n_el = elements.size();
  const common::PoseGrid& g = o.grid;
  const bool active = !o.activation_levels.empty();
  // Passive: one "level", activation 0, which every muscle evaluates at its minimum activation.
  const std::vector<double> levels = active ? o.activation_levels : std::vector<double>{0.0};
  const std::size_t n_lv = levels.size();

  MapBuildResult r;
  r.poses_total = g.size();
  r.threads = o.threads ? o.threads : std::max(1u, std::thread::hardware_concurrency());
  r.threads = std::min(r.threads, static_cast<unsigned>(g.ar.count));   // a worker per AR slice at most

  // Which aggregates the chosen elements complete.
  std::vector<Tendon> tendons;
  for (Tendon t : all_tendons) {
    const auto es = elements_of(t);
    if (std::all_of(es.begin(), es.end(), [&](Element e) { return std::find(elements.begin(), elements.end(), e) != elements.end(); }))
      tendons.push_back(t);
  }
  const bool cuff = n_el == element_count;
  const std::string aggregate(name(o.aggregate));
  for (Element e : elements) r.maps.emplace_back(g, o.activation_levels, info_for(m, o, std::string(name(e)), "element"));
  for (Tendon t : tendons) r.maps.emplace_back(g, o.activation_levels, info_for(m, o, std::string(name(t)), aggregate));
  if (cuff) r.maps.emplace_back(g, o.activation_levels, info_for(m, o, std::string(cuff_name), aggregate));

  // Slot of each element in `elements` (for the aggregates).
  std::array<int, element_count> slot_of{};
  slot_of.fill(-1);
  for (std::size_t s = 0; s < n_el; ++s) slot_of[index_of(elements[s])] = static_cast<int>(s);

  const auto start = Clock::now();
  std::atomic<int> next_slice{0};
  std::atomic<std::size_t> done{0};
  std::atomic<int> unconverged{0};
  std::atomic<bool> failed{false}, cancelled{false};
  std::exception_ptr error;
  std::mutex mutex;   // guards `error` and serialises the progress callback

  auto combine = [&](double acc, double v) { return o.aggregate == Aggregate::max ? std::max(acc, v) : acc + v; };

  auto worker = [&] {
    try {
      LiveStrain::Workspace ws(strain);
      std::vector<double> s(n_el * n_lv);   // this pose's strains [slot][level]
      int my_unconverged = 0;
      for (;;) {
        if (failed.load()) break;
        if (o.cancel && o.cancel->load()) {
          cancelled.store(true);
          break;
        }
        const int i = next_slice.fetch_add(1);
        if (i >= g.ar.count) break;
        for (int j = 0; j < g.pe.count; ++j)
          for (int k = 0; k < g.se.count; ++k) {
            strain.set_pose(ws, common::to_theta_rad(g.pose(i, j, k)));
            for (std::size_t e = 0; e < n_el; ++e)
              for (std::size_t l = 0; l < n_lv; ++l) s[e * n_lv + l] = strain.slot_strain(ws, e, levels[l], &my_unconverged);
            const std::size_t base = g.index(i, j, k) * n_lv;
            std::size_t out = 0;
            for (std::size_t e = 0; e < n_el; ++e, ++out)
              std::copy_n(&s[e * n_lv], n_lv, r.maps[out].values.begin() + static_cast<std::ptrdiff_t>(base));
            // Aggregates in element order, so max and sum are the same bits however the build was split.
            auto aggregate_into = [&](maps::ScalarMap& map, std::span<const Element> es) {
              for (std::size_t l = 0; l < n_lv; ++l) {
                double acc = s[static_cast<std::size_t>(slot_of[index_of(es[0])]) * n_lv + l];
                for (std::size_t q = 1; q < es.size(); ++q) acc = combine(acc, s[static_cast<std::size_t>(slot_of[index_of(es[q])]) * n_lv + l]);
                map.values[base + l] = acc;
              }
            };
            for (Tendon t : tendons) aggregate_into(r.maps[out++], elements_of(t));
            if (cuff) aggregate_into(r.maps[out++], all_elements);
          }
        const std::size_t now_done = done.fetch_add(static_cast<std::size_t>(g.pe.count) * g.se.count) +
                                     static_cast<std::size_t>(g.pe.count) * g.se.count;
        if (o.progress) {
          std::lock_guard lock(mutex);
          MapBuildProgress p;
          p.done = now_done, p.total = g.size();
          p.seconds = std::chrono::duration<double>(Clock::now() - start).count();
          p.poses_per_second = p.seconds > 0 ? static_cast<double>(now_done) / p.seconds : 0;
          o.progress(p);
        }
      }
      unconverged.fetch_add(my_unconverged);
    } catch (...) {
      std::lock_guard lock(mutex);
      if (!error) error = std::current_exception();
      failed.store(true);
    }
  };

  std::vector<std::thread> pool;
  for (unsigned t = 1; t < r.threads; ++t) pool.emplace_back(worker);
  worker();   // the calling thread is one of the workers
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);

  r.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  r.poses_done = done.load();
  r.unconverged = unconverged.load();
  r.cancelled = cancelled.load() && r.poses_done < r.poses_total;
  if (r.cancelled) r.maps.clear();
  return r;
}

}  // namespace cuffwatch::strain
