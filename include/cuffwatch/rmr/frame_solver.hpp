// RMR's solve of one frame: the FrameProblem handed to the dense SOCP solver (opt/dense_socp.hpp), warm-started from
// the previous frame, retried with the authors' wider band when it fails, and the last good solution kept when
// even that fails — a frame never stalls its caller and never yields NaN.
#pragma once

#include <string>
#include <string_view>

#include <Eigen/Core>

#include "cuffwatch/opt/dense_socp.hpp"
#include "cuffwatch/rmr/frame_problem.hpp"
#include "cuffwatch/rmr/rmr_model.hpp"

namespace cuffwatch::rmr {

// Every default is documented in docs/rmr.md ("Solving a frame").
struct FrameSolverOptions {
  // The glenohumeral stability cone (seed-002a eq. 2.3–2.4). Off: RMR without the cone (the seed's comparison,
  // and static optimisation when the activation bounds are off too).
  bool cone = true;
  // The authors' retry (RMRsolver.py): a frame that fails with the frame's own band is solved once more with the
  // equality band widened to this (0.005). 0 or less: no retry.
  double retry_band = 0.005;
  // Warm start from the previous solved frame (its x and multipliers). Off: every frame cold (for checks).
  bool warm_start = true;
  // The SOCP solver's options. max_time is the whole frame's budget (first try + retry): 5 ms, one 200 Hz tick.
  // Two of the solver's defaults differ here, both chosen on real frames (docs/rmr.md, "Solving a frame"): the
  // duality-gap tolerances are 1e-10 (solver: 1e-12) and the KKT solves get up to 10 refinement passes (solver: 3,
  // Clarabel: 10). With the solver's, frames where the cone is active ended in numerical_error — the gap fell to
  // 1e-15 while the dual residual stuck near 1e-6 and the cone's scaling lost its digits — on up to 13 % of the
  // frames of five synthetic 10 s motions and 300 of the 1,260 frames of the test sweep; with these, none.
  opt::DenseSocpOptions socp = default_socp_options();
  static opt::DenseSocpOptions default_socp_options() {
    opt::DenseSocpOptions o;
    o.tolerance_gap_abs = o.tolerance_gap_rel = 1e-10;
    o.refinement_steps = 10;
    return o;
  }
};

enum class SolveOutcome {
  solved,          // converged with the frame's band
  solved_retry,    // converged only with retry_band
  kept_previous,   // neither converged: x is the last good frame's solution (or the bounds' projection of 0 before
                   // any good frame); status_detail says why
  refused,         // the frame itself was not built (FrameProblem::status != ok): x kept as above
};
std::string_view to_string(SolveOutcome o);

// What one frame's solve yields. Sized once for an RmrModel and overwritten by every solve (no allocation then).
struct FrameSolution {
  explicit FrameSolution(const RmrModel& rmr);

  SolveOutcome outcome = SolveOutcome::refused;
  opt::DenseSocpStatus solver_status = opt::DenseSocpStatus::invalid_problem;   // of the last attempt
  std::string message;     // empty when solved; otherwise what failed (the frame's or the solver's message)
  bool converged() const { return outcome == SolveOutcome::solved || outcome == SolveOutcome::solved_retry; }

  Eigen::VectorXd x;                 // [activations; reserve controls] (RmrModel::columns order)
  Eigen::VectorXd activations;       // nm, in [minimum activation, 1]
  Eigen::VectorXd reserves;          // nf: reserve controls (generalised force = optimal_force · control)
  Eigen::Vector3d gh_force = Eigen::Vector3d::Zero();   // N, on the scapula, in ground (FrameProblem::reaction)
  double cone_angle = 0;             // rad, of gh_force from the humeral-head → glenoid axis
  double cone_limit = 0;             // rad, θ_max
  double objective = 0;              // Σ w x² at x
  // max_j distance of (A_acc x)_j outside the band x was solved with (the frame's, or retry_band's), 1/s²
  double acceleration_residual = 0;
  int iterations = 0;                // solver iterations, both attempts
  double solve_seconds = 0;          // wall time of solve(), both attempts
};

// Solves frame after frame for one RmrModel (per thread, allocated once). Not thread-safe; one per stream.
class FrameSolver {
 public:
  explicit FrameSolver(const RmrModel& rmr, const FrameSolverOptions& options = {});

  const FrameSolverOptions& options() const { return options_; }

  // Solves `frame` (built by build_frame for this solver's RmrModel; RmrError otherwise). The frame's band is
  // read from frame.acc_lower/acc_upper; a retry rebuilds them from frame.b with retry_band. Writes and returns
  // `out`; never throws for a bad frame or a failed solve (see SolveOutcome).
  const FrameSolution& solve(const FrameProblem& frame, FrameSolution& out);

  // Forgets the previous frame (warm start and last good solution), e.g. when a motion restarts.
  void reset();

  // Whether a frame has converged since construction or reset(), and its x (the last good solution).
  bool has_last_good() const { return have_last_good_; }
  const Eigen::VectorXd& last_good() const { return last_good_; }

 private:
  // The SOCP in one form of the acceleration rows — two-sided rows (a band), or equalities A_acc x = b when the
  // band is 0 (as two opposite inequalities such rows have no interior: the interior point fails on them,
  // docs/solvers.md) — with its workspace, its last result and the last converged one (its warm start).
  struct Shape {
    Shape(const RmrModel& rmr, bool cone, bool exact);
    opt::DenseSocpProblem problem;
    opt::DenseSocpWorkspace workspace;
    opt::DenseSocpResult result, previous;
    bool have_previous = false;
  };
  bool attempt(const FrameProblem& frame, bool retry, FrameSolution& out, double budget_seconds);
  void keep_previous(const FrameProblem& frame, SolveOutcome outcome, FrameSolution& out) const;
  Shape& last() { return last_exact_ ? exact_ : band_; }

  const RmrModel* rmr_;
  FrameSolverOptions options_;
  Shape band_, exact_;
  bool last_exact_ = false;   // the shape of the last attempt
  Eigen::VectorXd last_good_;
  bool have_last_good_ = false;
  Eigen::VectorXd band_lower_, band_upper_, ax_;   // the band of the last attempt; A_acc x
  Eigen::VectorXd row_scale_;                      // per acceleration row: 1 / its largest |coefficient|
};

}  // namespace cuffwatch::rmr
