// Millard2012EquilibriumMuscle at static equilibrium (fibre velocity 0): the fibre length at which the
// tendon force equals the fibre force along the tendon, for given activation and muscle-tendon length —
// solved as OpenSim solves it (Newton with step halving, clamped at the minimum fibre length).
#pragma once

#include "cuffwatch/model/millard_curves.hpp"
#include "cuffwatch/model/model.hpp"

namespace cuffwatch::model {

struct MillardMuscle {
  double max_isometric_force = 1000, optimal_fiber_length = 0.1, tendon_slack_length = 0.2, pennation_angle_at_optimal = 0;
  double minimum_activation = 0.01;
  double maximum_pennation_angle = 0;   // acos(0.1) by default
  double parallelogram_height = 0;      // l_opt · sin(α_opt)
  double min_fiber_length = 0;          // max(min active length · l_opt, pennation limit)
  SmoothCurve active_force_length, fiber_force_length, tendon_force_length;

  // From a model muscle's properties (Thelen2003Muscle read as Millard on request keeps the common ones).
  static MillardMuscle from(const Muscle& m);
};

struct MuscleEquilibrium {
  double fiber_length = 0, pennation = 0, tendon_length = 0;
  double tendon_strain = 0;        // (l_T − l_TS) / l_TS, a fraction
  double tendon_force = 0;         // N
  bool at_lower_bound = false;     // the fibre is at its minimum length (a slack tendon)
  int iterations = 0;
};

// Static equilibrium at muscle-tendon length l_mt and activation (clamped to [minimum_activation, 1]).
MuscleEquilibrium static_equilibrium(const MillardMuscle& m, double l_mt, double activation);

}  // namespace cuffwatch::model
