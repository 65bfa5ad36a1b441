// The fit of a whole map (every AR slice and level, threaded) and its evaluation at any pose.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <mutex>
#include <string>
#include <thread>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/common/parallel.hpp"
#include "cuffwatch/maps/gaussian_fit.hpp"

namespace cuffwatch::maps {

namespace {

using Clock = std::chrono::steady_clock;

// The PE × SE slice at one AR index and level.
MapSlice slice_at(const ScalarMap& map, int i_ar, int level) {
  const auto& g = map.grid;
  MapSlice s;
  s.pe_start_deg = g.pe.start_deg, s.pe_step_deg = g.pe.step_deg, s.pe_count = g.pe.count;
  s.se_start_deg = g.se.start_deg, s.se_step_deg = g.se.step_deg, s.se_count = g.se.count;
  s.values.resize(static_cast<std::size_t>(s.pe_count) * s.se_count);
  const std::size_t L = map.level_count();
  for (int j = 0; j < s.pe_count; ++j)
    for (int k = 0; k < s.se_count; ++k)
      s.values[static_cast<std::size_t>(j) * s.se_count + k] = map.values[g.index(i_ar, j, k) * L + static_cast<std::size_t>(level)];
  return s;
}


void check_k(int K) {
  if (K < 1)
    throw common::invalid_field("K", "Gaussian fit: the number of components K must be >= 1 (got " + std::to_string(K) + ")");
}

// Bracket of x on a uniform axis: lower index, weight of the upper node, derivative factor (0 when clamped).
struct Bracket {
  int i0 = 0;
  double t = 0;
  double inv_step = 0;
  bool clamped = false;
};

Bracket bracket_uniform(double x, const common::PoseAxis& a) {
  Bracket b;
  const double u = (x - a.start_deg) / a.step_deg;
  const int last = a.count - 1;
  if (u < 0) return {0, 0.0, 0.0, true};
  if (u > last) return {last - 1, 1.0, 0.0, true};
  b.i0 = std::min(static_cast<int>(std::floor(u)), last - 1);
  b.t = u - b.i0;
  b.inv_step = 1.0 / a.step_deg;
  return b;
}

Bracket bracket_levels(double x, const std::vector<double>& lv) {
  const int n = static_cast<int>(lv.size());
  if (n == 1) return {0, 0.0, 0.0, x != lv[0]};
  if (x < lv.front()) return {0, 0.0, 0.0, true};
  if (x > lv.back()) return {n - 2, 1.0, 0.0, true};
  // The interval [lv[i0], lv[i0+1]] holding x; on a level, the interval above it (the last one at the top).
  int i0 = static_cast<int>(std::upper_bound(lv.begin(), lv.end(), x) - lv.begin()) - 1;
  i0 = std::clamp(i0, 0, n - 2);
  const double w = lv[i0 + 1] - lv[i0];
  return {i0, (x - lv[i0]) / w, 1.0 / w, false};
}

}  // namespace

double MapFit::max_rmse_pp() const {
  double m = 0;
  for (const auto& s : slices) m = std::max(m, s.rmse_pp);
  return m;
}

double MapFit::mean_rmse_pp() const {
  double sum = 0;
  for (const auto& s : slices) sum += s.rmse_pp;
  return slices.empty() ? 0.0 : sum / static_cast<double>(slices.size());
}

void MapFit::validate(const std::string& where) const {
  auto fail = [&](const std::string& what) { throw MapError(where + ": " + what, "fit"); };
  if (K < 1) fail("K must be >= 1 (got " + std::to_string(K) + ")");
  if (pe_scale_deg != fit_pe_scale_deg || se_scale_deg != fit_se_scale_deg)
    fail("normalisation PE/" + std::to_string(pe_scale_deg) + ", SE/" + std::to_string(se_scale_deg) +
         " is not the one this build evaluates (PE/160, SE/144)");
  if (!std::isfinite(ar.start_deg) || !std::isfinite(ar.step_deg) || !(ar.step_deg > 0) || ar.count < 2)
    fail("AR axis must have a finite start, a finite step > 0 and at least 2 nodes");
  if (ar_count != ar.count) fail("ar_count " + std::to_string(ar_count) + " differs from the AR axis's " + std::to_string(ar.count));
  for (std::size_t l = 0; l < activation_levels.size(); ++l)
    if (!std::isfinite(activation_levels[l]) || (l > 0 && !(activation_levels[l] > activation_levels[l - 1])))
      fail("activation levels must be finite and strictly increasing");
  const int want_levels = activation_levels.empty() ? 1 : static_cast<int>(activation_levels.size());
  if (level_count != want_levels)
    fail("level_count " + std::to_string(level_count) + " differs from the " + std::to_string(want_levels) + " activation level(s)");
  if (slices.size() != static_cast<std::size_t>(ar_count) * level_count)
    fail("holds " + std::to_string(slices.size()) + " slice fits, AR × levels need " + std::to_string(ar_count * level_count));
  try {
    maps::validate(options);
  } catch (const common::Error& e) {
    fail(std::string("options: ") + e.what());
  }
  for (std::size_t n = 0; n < slices.size(); ++n) {
    const SliceFit& f = slices[n];
    const std::string at = "slice " + std::to_string(n) + " (AR index " + std::to_string(n / level_count) + ", level " +
                           std::to_string(n % level_count) + ")";
    if (static_cast<int>(f.g.size()) != K) fail(at + " has " + std::to_string(f.g.size()) + " components, not K = " + std::to_string(K));
    bool finite = std::isfinite(f.offset) && std::isfinite(f.rmse_pp) && std::isfinite(f.max_abs_pp);
    for (const auto& c : f.g)
      finite = finite && std::isfinite(c.A) && std::isfinite(c.x0) && std::isfinite(c.y0) && std::isfinite(c.sx) && std::isfinite(c.sy);
    if (!finite) fail(at + " holds a non-finite number");
    for (const auto& c : f.g)
      if (!(c.sx > 0) || !(c.sy > 0)) fail(at + " has a width <= 0");
    if (f.rmse_pp < 0 || f.max_abs_pp < 0) fail(at + " has a negative error");
  }
}

FitSample MapFit::evaluate(double ar_deg, double pe_deg, double se_deg, double activation) const {
  if (std::isnan(ar_deg) || std::isnan(pe_deg) || std::isnan(se_deg)) throw MapError("map fit: NaN pose", "pose");
  if (slices.size() != static_cast<std::size_t>(ar_count) * level_count || ar_count < 2 || ar.count != ar_count)
    throw MapError("map fit: inconsistent (" + std::to_string(slices.size()) + " slice fits for " + std::to_string(ar_count) +
                   " AR × " + std::to_string(level_count) + " levels)", "fit");
  FitSample out;
  const Bracket a = bracket_uniform(ar_deg, ar);
  Bracket l;   // passive: one level, weight 0
  if (!activation_levels.empty()) {
    if (std::isnan(activation)) throw MapError("map fit: an active map's fit needs an activation", "activation");
    l = bracket_levels(activation, activation_levels);
  }
  out.clamped = a.clamped || l.clamped;
  const int l1 = activation_levels.size() > 1 ? l.i0 + 1 : l.i0;
  // The four (or two) corner slices, each evaluated once in closed form.
  double v[2][2];
  Eigen::Vector2d g[2][2];
  Eigen::Matrix2d h[2][2];
  for (int da = 0; da < 2; ++da)
    for (int dl = 0; dl < 2; ++dl) {
      if (dl == 1 && l1 == l.i0) {
        v[da][1] = v[da][0], g[da][1] = g[da][0], h[da][1] = h[da][0];
        continue;
      }
      v[da][dl] = at(a.i0 + da, dl ? l1 : l.i0).evaluate(pe_deg, se_deg, &g[da][dl], &h[da][dl]);
    }
  const double wa[2] = {1 - a.t, a.t}, wl[2] = {1 - l.t, l.t};
  Eigen::Vector2d grad = Eigen::Vector2d::Zero();
  for (int da = 0; da < 2; ++da)
    for (int dl = 0; dl < 2; ++dl) {
      const double w = wa[da] * wl[dl];
      out.value += w * v[da][dl];
      grad += w * g[da][dl];
      out.hessian += w * h[da][dl];
    }
  out.gradient = {(wl[0] * (v[1][0] - v[0][0]) + wl[1] * (v[1][1] - v[0][1])) * a.inv_step, grad[0], grad[1]};
  out.d_activation = (wa[0] * (v[0][1] - v[0][0]) + wa[1] * (v[1][1] - v[1][0])) * l.inv_step;
  return out;
}

MapFitRun run_map_fit(const ScalarMap& map, int K, const MapFitOptions& o) {
  check_k(K);
  validate(o.fit);
  if (o.max_warm_passes < 0)
    throw common::invalid_field("max_warm_passes", "map fit: max_warm_passes must be >= 0 (got " + std::to_string(o.max_warm_passes) + ")");
  map.validate("Gaussian fit map");
  const auto start = Clock::now();
  MapFitRun run;
  MapFit& fit = run.fit;
  fit.K = K;
  fit.ar = map.grid.ar;
  fit.ar_count = map.grid.ar.count;
  fit.activation_levels = map.activation_levels;
  fit.level_count = static_cast<int>(map.level_count());
  fit.options = o.fit;
  const std::size_t n = static_cast<std::size_t>(fit.ar_count) * fit.level_count;
  run.threads = o.threads ? o.threads : std::max(1u, std::thread::hardware_concurrency());
  run.threads = static_cast<unsigned>(std::min<std::size_t>(run.threads, n));

  std::mutex progress_mutex;
  auto report = [&](int pass, std::size_t done, std::size_t total, Clock::time_point pass_start) {
    if (!o.progress) return;
    std::lock_guard lock(progress_mutex);
    MapFitProgress p;
    p.pass = pass, p.done = done, p.total = total;
    const auto now = Clock::now();
    p.seconds = std::chrono::duration<double>(now - start).count();
    const double in_pass = std::chrono::duration<double>(now - pass_start).count();
    p.slices_per_second = in_pass > 0 ? static_cast<double>(done) / in_pass : 0;
    o.progress(p);
  };
  auto cancelled = [&] {
    run.cancelled = true;
    fit.slices.clear();
    run.seconds = std::chrono::duration<double>(Clock::now() - start).count();
    return run;
  };

  // Pass 0: every slice on its own (greedy).
  std::vector<SliceFit> cur(n);
  {
    std::atomic<std::size_t> done{0};
    const auto pass_start = Clock::now();
    const bool ok = common::run_parallel(n, run.threads, o.cancel, [&](std::size_t s) {
      cur[s] = fit_slice(slice_at(map, static_cast<int>(s / fit.level_count), static_cast<int>(s % fit.level_count)), K, o.fit);
      report(0, done.fetch_add(1) + 1, n, pass_start);
    });
    if (!ok) return cancelled();
  }

  // Warm passes: each slice from the previous pass's fits of its neighbours that changed in that pass.
  std::vector<char> changed(n, 1);
  std::atomic<std::size_t> solves{0};
  for (int pass = 1; pass <= o.max_warm_passes; ++pass) {
    const int L = fit.level_count;
    auto neighbours = [&](std::size_t s, std::size_t out[4]) {
      const int i = static_cast<int>(s) / L, l = static_cast<int>(s) % L;
      int m = 0;
      if (i > 0) out[m++] = s - L;
      if (i + 1 < fit.ar_count) out[m++] = s + L;
      if (l > 0) out[m++] = s - 1;
      if (l + 1 < L) out[m++] = s + 1;
      return m;
    };
    std::vector<std::size_t> work;
    for (std::size_t s = 0; s < n; ++s) {
      std::size_t nb[4];
      const int m = neighbours(s, nb);
      for (int q = 0; q < m; ++q)
        if (changed[nb[q]]) {
          work.push_back(s);
          break;
        }
    }
    if (work.empty()) break;
    std::vector<SliceFit> next = cur;
    std::vector<char> next_changed(n, 0);
    std::atomic<std::size_t> done{0};
    const auto pass_start = Clock::now();
    const bool ok = common::run_parallel(work.size(), run.threads, o.cancel, [&](std::size_t w) {
      const std::size_t s = work[w];
      const MapSlice slice = slice_at(map, static_cast<int>(s) / L, static_cast<int>(s) % L);
      std::size_t nb[4];
      const int m = neighbours(s, nb);
      for (int q = 0; q < m; ++q) {
        if (!changed[nb[q]]) continue;
        SliceFit warm = refit_slice(slice, cur[nb[q]], o.fit);
        solves.fetch_add(1);
        if (warm.rmse_pp < next[s].rmse_pp) {
          next[s] = std::move(warm);
          next_changed[s] = 1;
        }
      }
      report(pass, done.fetch_add(1) + 1, work.size(), pass_start);
    });
    if (!ok) return cancelled();
    cur = std::move(next);
    changed = std::move(next_changed);
    run.passes = pass;
  }
  fit.slices = std::move(cur);
  run.solves = solves.load();
  run.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return run;
}

MapFit fit_map(const ScalarMap& map, int K, const GaussianFitOptions& options) {
  MapFitOptions o;
  o.fit = options;
  return run_map_fit(map, K, o).fit;
}

}  // namespace cuffwatch::maps
