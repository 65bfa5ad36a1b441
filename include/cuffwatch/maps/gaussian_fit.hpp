// The differentiable form of a map slice: a sum of K axis-aligned 2-D Gaussians plus an offset, fitted by least
// squares (the authors' interpolating_strainmaps.py form), with value, gradient and Hessian in closed form.
#pragma once

#include <atomic>
#include <cstddef>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "cuffwatch/common/pose_grid.hpp"
#include "cuffwatch/maps/map_slice.hpp"
#include "cuffwatch/maps/scalar_map.hpp"

namespace cuffwatch::maps {

// The authors' normalised axes: x = PE/160, y = SE/144 (PE, SE in degrees). Centres and widths of a component are
// stored on these axes, exactly as in their parameter vectors [A, x0, y0, σx, σy, offset]; the evaluations take
// and differentiate with respect to degrees.
inline constexpr double fit_pe_scale_deg = 160.0;
inline constexpr double fit_se_scale_deg = 144.0;

// The K every map-set build fits with: the smallest K whose max RMSE per AR slice of the generic model's passive
// `cuff` map is <= 0.3 pp (choose_k's rule; K = 1/2/3 give 0.653/0.389/0.255 pp, docs/maps.md "Gaussian fit").
inline constexpr int kDefaultFitK = 3;

// A·exp(−(x−x0)²/(2σx²) − (y−y0)²/(2σy²)); A in the map's units (percent for strain), x0, y0, sx, sy normalised.
struct GaussianComponent {
  double A = 0, x0 = 0, y0 = 0, sx = 1, sy = 1;
  bool operator==(const GaussianComponent&) const = default;
};

struct SliceFit {
  std::vector<GaussianComponent> g;
  double offset = 0;
  double rmse_pp = 0;      // root-mean-square of (fit − slice) over the slice's nodes, map units (pp for strain)
  double max_abs_pp = 0;   // largest |fit − slice| over the nodes
  int iterations = 0;      // solver iterations of the final (best) solve
  bool converged = false;  // Ceres reported convergence (not a limit) on the final solve

  // Closed form, allocation-free. Gradient = (∂/∂PE, ∂/∂SE) and Hessian = ∂²/∂(PE, SE)², per degree (and per
  // degree²): the normalised-axis derivatives divided by 160 and 144.
  double value(double pe_deg, double se_deg) const;
  Eigen::Vector2d gradient(double pe_deg, double se_deg) const;
  Eigen::Matrix2d hessian(double pe_deg, double se_deg) const;
  // One pass over the components for all three (what an optimiser needs); any output pointer may be null.
  double evaluate(double pe_deg, double se_deg, Eigen::Vector2d* gradient, Eigen::Matrix2d* hessian = nullptr) const;
  bool operator==(const SliceFit&) const = default;
};

// Defaults (every one documented in docs/maps.md, "Gaussian fit"):
struct GaussianFitOptions {
  // Bounds. σ > 0 is required by the form; the floor keeps a component from collapsing onto one node (a grid step
  // is 4/160 = 0.025 normalised). Amplitudes are signed within the authors' curve_fit bounds (±100), so a dip
  // can be modelled as well as a bump; centres may lie up to `centre_margin` beyond the slice (a bump peaking
  // just off the grid), widths up to `sigma_max`.
  double amplitude_bound = 100.0;
  double sigma_min = 0.01, sigma_max = 5.0;
  double centre_margin = 0.5;
  // Ceres (Levenberg–Marquardt, dense normal equations) limits, per solve; a fit of K components does K greedy
  // solves plus the warm start's.
  int max_iterations = 200;
  double max_seconds_per_solve = 2.0;
  double function_tolerance = 1e-12, gradient_tolerance = 1e-12, parameter_tolerance = 1e-12;
  // Initial width of each greedily placed component (normalised), before the half-maximum estimate refines it.
  double initial_sigma = 0.15;
  bool operator==(const GaussianFitOptions&) const = default;
};

// Throws common::Error (invalid_input, field "gaussian_fit.<option>") on an unusable option.
void validate(const GaussianFitOptions& options);

// Fits K components to every node of `slice`. Initialisation: offset = the slice's median; then K times: a new
// component at the node of largest |residual| (amplitude = that residual, widths from the residual's
// half-maximum extent along PE and SE), and all components and the offset are re-solved jointly. When
// `warm_start` has K components it is solved from as well, and the better of the two results is kept
// (run_map_fit passes the neighbouring slices' fits, as the authors did the previous AR slice's). Throws
// common::Error (invalid_input) on K < 1, a non-finite value (naming its PE/SE), bad axes, or bad options.
SliceFit fit_slice(const MapSlice& slice, int K, const GaussianFitOptions& options = {},
                   const SliceFit* warm_start = nullptr);

// A map's fit evaluated at one pose (MapFit::evaluate).
struct FitSample {
  double value = 0;
  Eigen::Vector3d gradient = Eigen::Vector3d::Zero();   // d value / d(ar, pe, se), per degree (as MapSample)
  Eigen::Matrix2d hessian = Eigen::Matrix2d::Zero();    // d² value / d(pe, se)², per degree²
  double d_activation = 0;                              // 0 on a passive map
  bool clamped = false;                                 // AR or activation outside the fitted slices
};

// Solves from `start` alone (no greedy initialisation): the warm-start solve of a slice from a neighbour's fit.
// `start` must have at least one component; its parameters are moved inside the bounds first. Throws like fit_slice.
SliceFit refit_slice(const MapSlice& slice, const SliceFit& start, const GaussianFitOptions& options = {});

// The fit of a whole map: one SliceFit per AR slice and activation level, with what is needed to evaluate it at
// any pose (the AR axis and the levels) and to reproduce it (K, the normalisation, the fitter's options). Stored
// with its map in the map file (map_file.hpp, docs/maps.md).
struct MapFit {
  int K = 0;
  int ar_count = 0, level_count = 1;
  // The normalisation the components' centres and widths are stored in (fit_pe_scale_deg, fit_se_scale_deg).
  double pe_scale_deg = fit_pe_scale_deg, se_scale_deg = fit_se_scale_deg;
  common::PoseAxis ar;                     // the map's AR axis (ar.count == ar_count)
  std::vector<double> activation_levels;   // the map's levels; empty = passive (level_count 1)
  GaussianFitOptions options;              // what the slices were fitted with
  std::vector<SliceFit> slices;   // [AR][level], C order
  const SliceFit& at(int i_ar, int level = 0) const {
    return slices[static_cast<std::size_t>(i_ar) * level_count + level];
  }
  double max_rmse_pp() const;
  double mean_rmse_pp() const;

  // The fit at any pose. In PE/SE each slice's closed form (smooth, not clamped: the form extends beyond the
  // grid); between AR nodes the **linear blend of the two neighbouring slices' fits** (value, gradient and
  // Hessian blended with the same weight), and likewise between the two activation levels around `activation`
  // — so at a given AR (and activation) it is a smooth sum of Gaussians in PE/SE, continuous in AR, and equal to
  // the slice's own fit on an AR node. d/dAR (and d_activation) are those of the blend (one-sided on a node: the
  // interval above, or the last one at the upper end). An AR or activation beyond the ends is evaluated at that
  // end, `clamped` set, that derivative 0. A passive fit ignores `activation`; an active one needs it.
  // Allocation-free; throws MapError on a NaN angle, a missing activation, or an inconsistent fit.
  FitSample evaluate(double ar_deg, double pe_deg, double se_deg,
                     double activation = std::numeric_limits<double>::quiet_NaN()) const;

  // K ≥ 1, counts matching the slices and the axis/levels, every slice with K components and finite numbers,
  // widths > 0, the normalisation the code evaluates with. Throws MapError naming `where` and the fault.
  void validate(const std::string& where = "map fit") const;
  bool operator==(const MapFit&) const = default;
};

struct MapFitProgress {
  int pass = 0;                      // 0: the greedy fit of every slice; 1…: warm-start passes (see run_map_fit)
  std::size_t done = 0, total = 0;   // slices of this pass
  double seconds = 0;                // since the fit started
  double slices_per_second = 0;      // in this pass
};

struct MapFitOptions {
  GaussianFitOptions fit;
  unsigned threads = 0;     // 0: std::thread::hardware_concurrency(); at most one per slice
  // Warm-start passes after the greedy one (each re-solves a slice from its neighbours' fits of the pass before).
  // On the passive cuff map at K = 3 (docs/maps.md): 0 passes max/mean RMSE 0.417/0.197 pp, 1: 0.257/0.180,
  // 2: 0.255/0.177, 3: 0.255/0.175 — each pass costs about as much as the greedy one; 2 is the default.
  int max_warm_passes = 2;
  // Called after each finished slice, from the worker that finished it (calls are serialised).
  std::function<void(const MapFitProgress&)> progress;
  // Checked before each slice; once true the fit stops and reports `cancelled`.
  const std::atomic<bool>* cancel = nullptr;
};

struct MapFitRun {
  MapFit fit;                 // empty slices when cancelled (a partial fit would pass for a whole one)
  bool cancelled = false;
  int passes = 0;             // warm-start passes run
  std::size_t solves = 0;     // warm-start solves run (the greedy pass's are K per slice)
  double seconds = 0;
  unsigned threads = 0;
};

// Every AR slice and level, threaded. Pass 0 fits each slice greedily (fit_slice, no warm start); then each warm
// pass solves every slice from the previous pass's fits of its neighbours (AR ±1 at the same level, level ±1 at
// the same AR) that changed in that pass, keeping a result only when its RMSE is lower, until no slice improves
// or `max_warm_passes` ran. Every pass reads only the one before, so the fit is bit-identical whatever the thread
// count. Throws MapError on an invalid map, common::Error on K < 1 or bad options.
MapFitRun run_map_fit(const ScalarMap& map, int K, const MapFitOptions& options);

// run_map_fit with these fitter options, default threads, no progress or cancel.
MapFit fit_map(const ScalarMap& map, int K, const GaussianFitOptions& options = {});

struct KChoice {
  int K = 0;            // 0 when no K ≤ k_max meets the rule
  MapFit fit;           // the fit at K (or at k_max when none met it)
  std::vector<double> max_rmse_by_k;   // index K−1: the max RMSE over slices at that K
};

// The default rule: the smallest K in 1…k_max whose max RMSE over all slices is ≤ max_rmse_pp.
KChoice choose_k(const ScalarMap& map, double max_rmse_pp = 0.3, int k_max = 8, const GaussianFitOptions& options = {});

}  // namespace cuffwatch::maps
