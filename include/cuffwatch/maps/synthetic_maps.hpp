// Built-in maps that do not come from a model, for tests and demonstrations: the shared-control seed's M*
// (one Gaussian) and a few other shapes (two bumps, flat, ridge, random smooth fields).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "cuffwatch/maps/map_slice.hpp"

namespace cuffwatch::maps {

// A·exp(−[(PE−x0)²/(2σx²) + (SE−y0)²/(2σy²)]), in degrees and %, the form of the authors' fits
// (seed 003 §2.2; their normalisation by 160/144 cancels).
struct Gaussian2d {
  double amplitude = 0.0;
  double centre_pe_deg = 0.0, centre_se_deg = 0.0;
  double sigma_pe_deg = 1.0, sigma_se_deg = 1.0;
};

struct GaussianMap {
  std::vector<Gaussian2d> bumps;
  double offset = 0.0;
  double value(double pe_deg, double se_deg) const;
  // ∂/∂PE, ∂/∂SE per degree, in closed form (what the seed's direction test uses).
  void gradient(double pe_deg, double se_deg, double& d_pe, double& d_se) const;
};

// The shared-control seed's experimental map M*: A = 5 %, centre PE 40°, SE 90°, σ = 35° (PE) / 25° (SE),
// offset 0 (seed 003 §2.2, from param_updater.py / plot_results.py).
GaussianMap shared_control_map();
// Two separated bumps (3 % at PE 10°/SE 40°, 4 % at PE 110°/SE 100°): two unsafe regions at 2 %.
GaussianMap two_bump_map();

// K random bumps drawn from `seed` (deterministic): amplitudes 0.5–4 %, centres over the axes, σ 10–40°.
GaussianMap random_gaussian_map(std::uint32_t seed, int bumps, const SliceAxes& axes = {});

MapSlice sample(const GaussianMap& map, const SliceAxes& axes = {});
MapSlice flat_slice(double value, const SliceAxes& axes = {});
// A straight ridge: `amplitude`·exp(−d²/(2·width²)), d the distance to the line through (PE, SE) at
// `angle_deg` from the +PE axis: a long, thin, tilted unsafe zone that leaves the grid at both ends.
MapSlice ridge_slice(double amplitude, double pe_deg, double se_deg, double angle_deg, double width_deg,
                     const SliceAxes& axes = {});

// The named built-ins for demos and the API: "shared_control" (M*), "two_bumps", "flat" (1 %), "ridge".
std::vector<std::string> synthetic_map_names();
// Throws common::Error (invalid_input, field "map") for an unknown name, listing the known ones.
MapSlice synthetic_slice(std::string_view name, const SliceAxes& axes = {});

}  // namespace cuffwatch::maps
