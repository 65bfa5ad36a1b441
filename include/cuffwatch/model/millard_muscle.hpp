// Millard2012EquilibriumMuscle as OpenSim computes it: the static (fibre velocity 0) compliant-tendon
// equilibrium that strain needs, and the rigid-tendon force, affine in activation, that static optimisation and RMR need.
#pragma once

#include <vector>

#include "cuffwatch/model/millard_curves.hpp"
#include "cuffwatch/model/model.hpp"

namespace cuffwatch::model {

struct MillardMuscle {
  double max_isometric_force = 1000, optimal_fiber_length = 0.1, tendon_slack_length = 0.2, pennation_angle_at_optimal = 0;
  double max_contraction_velocity = 10;   // optimal fibre lengths per second
  double minimum_activation = 0.01;
  double maximum_pennation_angle = 0;     // acos(0.1) by default
  double fiber_damping = 0.1;             // OpenSim's damped model by default; below 0.001 it is 0 (classic Hill)
  bool ignore_tendon_compliance = false;
  double parallelogram_height = 0;        // l_opt · sin(α_opt)
  double min_fiber_length = 0;            // max(min active length · l_opt, pennation limit)
  SmoothCurve active_force_length, fiber_force_length, tendon_force_length, force_velocity;

  // Which muscle types `from` accepts. OpenSim's own static-optimisation test reads arm26's Thelen2003Muscles
  // with the type renamed to Millard2012EquilibriumMuscle (Object::renameType): the properties both types
  // share by name are kept, the rest take Millard's defaults. `rename_to_millard` does the same for any type.
  enum class Types { millard_only, rename_to_millard };

  // From a model muscle's properties, with OpenSim's finalize rules (damped/rigid vs classic Hill curves).
  // ModelError naming the muscle when its type is refused or a property is out of OpenSim's range.
  static MillardMuscle from(const Muscle& m, Types types = Types::millard_only);
};

struct MuscleEquilibrium {
  double fiber_length = 0, pennation = 0, tendon_length = 0;
  double tendon_strain = 0;        // (l_T − l_TS) / l_TS, a fraction
  double tendon_force = 0;         // N
  double residual = 0;             // fibre force along the tendon − tendon force, N (≈ 0 unless at_lower_bound)
  bool at_lower_bound = false;     // the fibre is at its minimum length (a slack tendon)
  bool converged = true;           // false: no equilibrium found (OpenSim throws MuscleCannotEquilibrate)
  int iterations = 0;
};

// Static equilibrium at muscle-tendon length l_mt and activation (clamped to [minimum_activation, 1]).
MuscleEquilibrium static_equilibrium(const MillardMuscle& m, double l_mt, double activation);

// Fibre lengths to start static equilibria from, for a muscle solved many times (live strain, strain maps):
// OpenSim's own roots (cold start) on a grid of 160 path lengths × 33 activations, built once per muscle (5,280
// solves, ~4–8 ms, 42 KB), interpolated bilinearly. From there the damped Newton needs ~3 trials instead of ~4.4. It is a
// function of the muscle alone: no state is carried from one solve to the next.
class EquilibriumStarts {
 public:
  EquilibriumStarts() = default;   // no table: every solve starts where OpenSim does
  explicit EquilibriumStarts(const MillardMuscle& m);
  // The interpolated root at (l_mt, activation already clamped), or NaN where the solve must start cold (a cell
  // with a slack-tendon or unconverged node, or l_mt outside the table).
  double start(double l_mt, double activation) const;

 private:
  int n_l_ = 0, n_a_ = 0;
  double l0_ = 0, inv_dl_ = 0, a0_ = 0, inv_da_ = 0;
  std::vector<double> root_;   // [l index][a index]
};

// The same equilibrium as static_equilibrium(m, l_mt, activation) — the same root, the same flags, the strain
// within 3e-12 percentage points — started from `starts`. It falls back to OpenSim's cold start (the result is
// then bit for bit the other overload's) where the table has no start, where the solve from it does not end
// converged above the minimum fibre length, and where the root is too ill-conditioned for the two starts to
// agree that closely (near slack: the polish stops at |residual| ≤ 1e-13·F_iso, which leaves the strain
// uncertain by 100·1e-13·F_iso/(|d residual/dl|·l_TS) pp; accepted up to 3e-12). `iterations` counts the
// Newton iterations from the start used (fewer from the table).
MuscleEquilibrium static_equilibrium(const MillardMuscle& m, const EquilibriumStarts& starts, double l_mt, double activation);

// The muscle with a rigid tendon (OpenSim's ignore_tendon_compliance) at path length l_mt and lengthening speed
// v_mt: the force along the tendon is a·active + passive, as Millard2012EquilibriumMuscle computes it then —
// exactly affine for activations in [minimum_activation, 1] (OpenSim clamps activation to that range) as long
// as the total stays ≥ 0 (it saturates at 0 when damping in fast shortening would make the fibre push).
struct RigidTendonForce {
  double active = 0;               // A = F_iso·f_L·f_V·cos φ, N per unit activation
  double passive = 0;              // P = F_iso·(f_PE + β·ṽ)·cos φ, N (elastic + damping; β = fiber_damping)
  double fiber_length = 0, pennation = 0;
  double norm_fiber_velocity = 0;  // ṽ = v_fibre / (v_max·l_opt); 0 when the tendon buckles
  bool clamped = false;            // fibre at its minimum length and not lengthening: no force (A = P = 0)
  // The affine model the optimisers use (activation bounds are theirs to impose).
  double affine(double activation) const { return activation * active + passive; }
};
RigidTendonForce rigid_tendon_force(const MillardMuscle& m, double l_mt, double v_mt);

// The tendon force (N) that OpenSim's muscle with a rigid tendon applies at this activation, computed as its
// calcMuscleDynamicsInfo does (activation clamped, fibre force saturated at 0): what the coefficients model.
double rigid_tendon_tension(const MillardMuscle& m, double l_mt, double v_mt, double activation);

// OpenSim's StaticOptimization with use_muscle_physiology: each muscle applies a·capacity, where capacity is
// calcInextensibleTendonActiveFiberForce(s, 1) — the active force along a rigid tendon only (passive fibre
// forces do not enter: the muscles' actuation is overridden). Quirk kept from OpenSim 4.x: that function
// takes cos φ from the pennation angle at the *normalised* fibre length l/l_opt, not at l.
double static_optimization_capacity(const MillardMuscle& m, double l_mt, double v_mt);

}  // namespace cuffwatch::model
