// The differentiable form of a map slice: a sum of K axis-aligned 2-D Gaussians plus an offset, fitted by least
// squares (the authors' interpolating_strainmaps.py form), with value, gradient and Hessian in closed form.
#pragma once

#include <cstddef>
#include <vector>

#include <Eigen/Core>

#include "cuffwatch/maps/map_slice.hpp"
#include "cuffwatch/maps/scalar_map.hpp"

namespace cuffwatch::maps {

// The authors' normalised axes: x = PE/160, y = SE/144 (PE, SE in degrees). Centres and widths of a component are
// stored on these axes, exactly as in their parameter vectors [A, x0, y0, σx, σy, offset]; the evaluations take
// and differentiate with respect to degrees.
inline constexpr double fit_pe_scale_deg = 160.0;
inline constexpr double fit_se_scale_deg = 144.0;

// A·exp(−(x−x0)²/(2σx²) − (y−y0)²/(2σy²)); A in the map's units (percent for strain), x0, y0, sx, sy normalised.
struct GaussianComponent {
  double A = 0, x0 = 0, y0 = 0, sx = 1, sy = 1;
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
  // Ceres (Levenberg–Marquardt, dense QR) limits, per solve; a fit of K components does K greedy solves plus the
  // warm start's.
  int max_iterations = 200;
  double max_seconds_per_solve = 2.0;
  double function_tolerance = 1e-12, gradient_tolerance = 1e-12, parameter_tolerance = 1e-12;
  // Initial width of each greedily placed component (normalised), before the half-maximum estimate refines it.
  double initial_sigma = 0.15;
};

// Fits K components to every node of `slice`. Initialisation: offset = the slice's median; then K times: a new
// component at the node of largest |residual| (amplitude = that residual, widths from the residual's
// half-maximum extent along PE and SE), and all components and the offset are re-solved jointly. When
// `warm_start` has K components it is solved from as well, and the better of the two results is kept (fit_map
// passes the neighbouring AR slice's fit, as the authors did). Throws common::Error (invalid_input) on K < 1,
// a non-finite value (naming its PE/SE), bad axes, or bad options.
SliceFit fit_slice(const MapSlice& slice, int K, const GaussianFitOptions& options = {},
                   const SliceFit* warm_start = nullptr);

struct MapFit {
  int K = 0;
  int ar_count = 0, level_count = 1;
  std::vector<SliceFit> slices;   // [AR][level], C order
  const SliceFit& at(int i_ar, int level = 0) const {
    return slices[static_cast<std::size_t>(i_ar) * level_count + level];
  }
  double max_rmse_pp() const;
  double mean_rmse_pp() const;
};

// One SliceFit per AR slice and activation level; each slice warm-started from its neighbour (previous AR at the
// same level, else the previous level). Throws MapError on an invalid map, common::Error on K < 1.
MapFit fit_map(const ScalarMap& map, int K, const GaussianFitOptions& options = {});

struct KChoice {
  int K = 0;            // 0 when no K ≤ k_max meets the rule
  MapFit fit;           // the fit at K (or at k_max when none met it)
  std::vector<double> max_rmse_by_k;   // index K−1: the max RMSE over slices at that K
};

// The default rule: the smallest K in 1…k_max whose max RMSE over all slices is ≤ max_rmse_pp.
KChoice choose_k(const ScalarMap& map, double max_rmse_pp = 0.3, int k_max = 8, const GaussianFitOptions& options = {});

}  // namespace cuffwatch::maps
