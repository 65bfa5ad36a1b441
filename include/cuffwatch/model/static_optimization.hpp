// OpenSim's StaticOptimization analysis: per frame of a motion, the muscle activations and actuator controls that
// minimise Σ|x|^p while muscles and actuators produce the generalised forces the motion needs (Ipopt per frame).
#pragma once

#include <limits>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "cuffwatch/model/coordinate_filter.hpp"
#include "cuffwatch/model/millard_muscle.hpp"
#include "cuffwatch/model/model.hpp"
#include "cuffwatch/model/motion.hpp"
#include "cuffwatch/opt/nlp.hpp"

namespace cuffwatch::model {

// The problem of one frame (docs/model.md, "Static optimisation"):
//
//     minimise   Σ_i |x_i|^p              over the muscles' activations and the CoordinateActuators' controls
//     subject to lower_i ≤ x_i ≤ upper_i  (each actuator's min_control/max_control; a muscle without them: [0, 1],
//                                          OpenSim's Muscle defaults)
//                Σ_i r_ij(q)·F_i(x_i) = τ_j  for every coordinate j that is not locked,
//
// where r is applied_moment_arms (below), F_i = x_i·capacity_i for a muscle (capacity: static_optimization_capacity at the frame's path length and
// lengthening speed with use_muscle_physiology, else max_isometric_force; OpenSim overrides the muscles'
// actuation, so passive fibre forces never enter), F_i = x_i·optimal_force for an actuator (r = 1 on its own
// coordinate), and τ = M q̈ + C + G is inverse dynamics of the frame with gravity. OpenSim constrains the
// accelerations instead (M⁻¹(Σ r F − C − G) = q̈): the same feasible set, hence the same minimiser.
// The generalised forces a path applies per unit tension, as OpenSim applies them (GeometryPath::
// addInEquivalentForces): along every straight segment between nodes on different bodies the tension pulls each
// end towards the other, tangent points held fixed in the wrap body, nothing acting along a wrap's surface. These
// are the moment arms OpenSim's static optimisation works with: the −dl/dq of path_length_derivative for geodesic
// wraps, not for ellipsoids and single-wrap cylinders (kinematics.hpp) — on arm26, BIClong's shoulder moment arm
// over its ellipsoid is 0.0216 m here against 0.0213 m from −dl/dq. Written to `r` (one entry per coordinate);
// `data` must hold forward_kinematics(q). Returns the lengthening speed as GeometryPath::getLengtheningSpeed
// computes it (every segment's stretch rate, tangent points fixed in their wrap body): −r·q̇, plus the stretch of
// segments between two points of one body where one of them is a MovingPathPoint (no force acts along those).
double applied_moment_arms(const Model& model, Data& data, const GeometryPath& path, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot,
                           Eigen::Ref<Eigen::VectorXd> r);

struct StaticOptimizationOptions {
  double activation_exponent = 2.0;    // p; OpenSim's default; must be ≥ 1 (the objective must stay convex)
  bool use_muscle_physiology = true;   // OpenSim's default
  MillardMuscle::Types muscle_types = MillardMuscle::Types::millard_only;   // arm26's standard: rename_to_millard
  double convergence_tolerance = 1e-4; // Ipopt's tol; OpenSim's optimizer_convergence_criterion default
  int max_iterations = 100;            // per frame; OpenSim's optimizer_max_iterations default
  double max_seconds_per_frame = 5.0;  // wall and thread-CPU limit of each solve (ours: every solve is bounded)
  bool warm_start = true;              // start each frame from the previous converged one (ours; OpenSim starts at 0)
};

// How one frame's solve ended. A frame that did not converge keeps the solver's last iterate in the tables.
struct StaticOptimizationFrame {
  opt::SolveStatus status = opt::SolveStatus::error;
  std::string message;
  int iterations = 0;
  double solve_seconds = 0;             // wall time of the Ipopt call
  double constraint_violation = 0;      // max_j |Σ r F − τ_j|, N·m (N for translational coordinates)
  bool converged() const { return status == opt::SolveStatus::solved || status == opt::SolveStatus::acceptable; }
};

// One frame at a time over a fixed model (a per-thread workspace: it holds its own Data and the Nlp).
class StaticOptimizationSolver {
 public:
  // ModelError naming the muscle or actuator at fault: a muscle type refused by options.muscle_types, bounds
  // that are inverted or not finite, an exponent below 1, a model with enforced kinematic constraints (whose
  // coordinates OpenSim would leave out; not modelled here), or fewer controls than unlocked coordinates.
  StaticOptimizationSolver(const Model& model, const StaticOptimizationOptions& options = {});
  ~StaticOptimizationSolver();
  StaticOptimizationSolver(const StaticOptimizationSolver&) = delete;
  StaticOptimizationSolver& operator=(const StaticOptimizationSolver&) = delete;

  // Columns of x: the muscles in model order, then the CoordinateActuators that apply force (OpenSim's labels).
  const std::vector<std::string>& columns() const;
  // The coordinates whose generalised force is matched (model order, locked ones left out).
  const std::vector<int>& constrained_coordinates() const;

  // Solves the frame at (q, q̇) for the generalised forces tau (all coordinates, model order). Writes the
  // controls/activations to `x` and the forces (N, or N·m for rotational actuators) to `forces`. Warm-starts
  // from the previous converged solve when options.warm_start is set; reset() forgets it.
  StaticOptimizationFrame solve(const Eigen::VectorXd& q, const Eigen::VectorXd& qdot, const Eigen::VectorXd& tau,
                                Eigen::Ref<Eigen::VectorXd> x, Eigen::Ref<Eigen::VectorXd> forces);
  void reset();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

struct StaticOptimizationRun {
  // Frames as InverseDynamicsRun picks them: at or before start and end on the analysis grid, both included.
  double start_time = -std::numeric_limits<double>::infinity();
  double end_time = std::numeric_limits<double>::infinity();
  CoordinatePreprocessing preprocessing;   // the AnalyzeTool's (lowpass_cutoff_hz < 0: no filtering)
  StaticOptimizationOptions options;
};

struct StaticOptimizationResult {
  std::vector<std::string> columns;        // StaticOptimizationSolver::columns()
  std::vector<double> time;
  Eigen::MatrixXd activations;             // rows = frames: activations (muscles) and controls (actuators)
  Eigen::MatrixXd forces;                  // rows = frames: N (muscles, translational actuators), N·m (rotational)
  std::vector<StaticOptimizationFrame> frames;
  int failed_frames() const;
};

// The analysis over a motion as OpenSim's AnalyzeTool runs it: coordinates preprocessed as for inverse dynamics
// (motion_dynamics.hpp), then one solve per frame. A frame that fails is marked in `frames` and the run goes on.
// Coordinates the motion lacks keep their default value and are listed in `missing`.
StaticOptimizationResult static_optimization_over_motion(const Model& model, const MotionTable& motion, const StaticOptimizationRun& run,
                                                         std::vector<std::string>* missing = nullptr);

}  // namespace cuffwatch::model
