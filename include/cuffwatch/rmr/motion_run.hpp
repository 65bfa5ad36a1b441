// RMR over a whole motion (batch): the free coordinates preprocessed as the authors do (3 Hz zero-phase low-pass,
// spline derivatives), an optional external load sampled over time, then one frame after another, each frame's
// activation-dynamics bounds from the previous solved frame. What cuffwatch-rmr runs; docs/rmr.md, "Batch runs".
#pragma once

#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "cuffwatch/model/coordinate_filter.hpp"
#include "cuffwatch/model/motion.hpp"
#include "cuffwatch/rmr/frame_problem.hpp"
#include "cuffwatch/rmr/frame_solver.hpp"
#include "cuffwatch/rmr/rmr_model.hpp"

namespace cuffwatch::rmr {

// A force at a point fixed in one body, with an optional free couple, sampled over time (the loads file,
// docs/rmr.md): force and torque in ground (N, N·m), the point in the body's frame (m). Rows = samples.
struct LoadTrack {
  std::string source;            // the file (or table) it came from, for messages
  int body = -1;                 // model body index
  std::vector<double> time;
  Eigen::MatrixXd force, torque, point;   // samples × 3 each; torque 0 and point 0 (the body origin) when absent

  // The load at time t, linear between samples. t must lie within [time.front(), time.back()] (the run checks).
  model::ExternalForce at(double t) const;
};

// A loads table: columns force_x force_y force_z (required), torque_x torque_y torque_z and point_x point_y point_z
// (each triple optional, all three or none), on `body_name`; `source` names the table (its file). RmrError naming it and the column or body at
// fault: a missing force column, an incomplete triple, a body the model does not have (or ground), times that do
// not increase. Non-finite values are kept: the frames they reach are refused with invalid_load.
LoadTrack load_track_from_table(const model::Model& model, const model::MotionTable& table, const std::string& body_name,
                                const std::string& source = "loads");

struct MotionRunOptions {
  // The authors' preprocessing: low-pass the coordinates at 3 Hz (seed-002a §2, "4th-order Butterworth at 3 Hz"; here
  // OpenSim's zero-phase third-order pass applied forward and backward, coordinate_filter.hpp), then splines. < 0: no
  // filtering (the samples as given, differentiated by splines); 0 is refused.
  double lowpass_cutoff_hz = 3.0;
  int spline_degree = 5;
  // Static optimisation's scheme (OpenSim's AnalyzeTool), so RMR and static optimisation see the same frames.
  model::DerivativeScheme derivatives = model::DerivativeScheme::analyze_tool;
  FrameOptions frame{};
  // solver.cone: the GH cone on or off. A batch run has no control tick to keep: each frame may take up to 1 s
  // (the live default, 5 ms, would let a loaded machine change the results).
  FrameSolverOptions solver = [] {
    FrameSolverOptions o;
    o.socp.max_time = 1.0;
    return o;
  }();
  std::string motion_source = "motion";   // names the motion in messages (cuffwatch-rmr: its file)
};

// One frame's record. Refused and kept frames hold the numbers FrameSolver gives them (never NaN).
struct MotionFrameRecord {
  FrameStatus frame_status = FrameStatus::numerical_failure;
  SolveOutcome outcome = SolveOutcome::refused;
  opt::DenseSocpStatus solver_status = opt::DenseSocpStatus::invalid_problem;
  std::string message;           // empty when solved with the frame's band
  int iterations = 0;
  double solve_seconds = 0, build_seconds = 0;
  double acceleration_residual = 0;   // 1/s², FrameSolution's
};

struct MotionRunResult {
  std::vector<std::string> muscles, reserves;   // RmrModel::columns split: muscle names, reserve names
  std::vector<double> time;                     // the frames run (the motion's samples, or its uniform resampling)
  Eigen::MatrixXd q, qdot, qddot;               // frames × free coordinates, what each frame was built at (rad, …);
                                                // q is NaN where a refused frame's motion sample was not finite
  Eigen::MatrixXd activations;                  // frames × muscles
  Eigen::MatrixXd reserve_controls;             // frames × free coordinates (generalised force = optimal force · c)
  Eigen::MatrixXd gh_force;                     // frames × 3: on the scapula, in ground, N
  Eigen::VectorXd cone_angle, cone_limit;       // rad
  std::vector<MotionFrameRecord> frames;
  std::vector<std::string> notes;               // what the run assumed (coordinates held, columns ignored)

  int count(SolveOutcome o) const;
  int converged_frames() const { return count(SolveOutcome::solved) + count(SolveOutcome::solved_retry); }
};

// Called after every frame with its index, its problem and its solution (e.g. to export it, or report progress).
using MotionFrameCallback = std::function<void(std::size_t frame, double time, const FrameProblem&, const FrameSolution&)>;

// Runs RMR over `motion` (coordinates by name or state path, degrees or radians as its header says: motion.hpp),
// with `load` (may be null) interpolated to the frames' times. Each free coordinate must be in the motion; the
// locked ones are held at their defaults (a column for them is noted, not used). A sample that is not finite is
// bridged linearly for the filter and the splines, and its frame is refused (invalid_state) with the coordinate
// named; the run goes on. The activation bounds of frame k come from the last frame before it that was not refused
// (solved or kept, as in RmrStream), with Δt the time since that frame. RmrError / ModelError for what makes the whole run impossible, naming the input:
// a free coordinate without a column, too few samples, times that do not increase, a load whose times do not
// cover the motion's, options out of their domain.
MotionRunResult run_motion(const RmrModel& rmr, const model::MotionTable& motion, const LoadTrack* load, const MotionRunOptions& options = {},
                           const MotionFrameCallback& on_frame = {});

}  // namespace cuffwatch::rmr
