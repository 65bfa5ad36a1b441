// How far a muscle's activation can move in one frame: Thelen's activation dynamics integrated over the frame's
// time step, the bounds RMR puts on each activation given the previous frame's (seed-002a §2, eq. 2.5).
#pragma once

namespace cuffwatch::rmr {

struct ActivationBounds {
  double lower = 0, upper = 1;
};

// With a the previous activation and Δt the step (the authors' RMRsolver.py, which has a_{i,k−1} where the thesis
// drops the index):
//   lower = a − a·(½ + 3/2·a)·Δt/τ_deact,   upper = a + (1 − a)·Δt / (τ_act·(½ + 3/2·a)),
// each clipped to [minimum_activation, 1] (the authors clip to [0, 1]; OpenSim's muscle never goes below its
// minimum activation, so neither do we). lower ≤ upper always. The caller checks that the inputs are finite,
// Δt > 0, τ > 0 and 0 ≤ minimum_activation ≤ 1.
ActivationBounds activation_bounds(double previous, double dt, double tau_act, double tau_deact, double minimum_activation);

}  // namespace cuffwatch::rmr
