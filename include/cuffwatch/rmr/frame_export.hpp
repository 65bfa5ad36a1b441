// One RMR frame's problem and our solution as one line of JSON (JSON Lines), for solving the identical problem
// elsewhere (tools/rmr_slsqp.py, the authors' SciPy formulation) and comparing. Layout in docs/rmr.md
// ("Cross-check with SciPy").
#pragma once

#include <cstddef>
#include <ostream>
#include <string>

#include "cuffwatch/rmr/frame_problem.hpp"
#include "cuffwatch/rmr/frame_solver.hpp"
#include "cuffwatch/rmr/rmr_model.hpp"

namespace cuffwatch::rmr {

// What the exporter needs besides the frame: the settings the frame was solved with.
struct FrameExportContext {
  bool cone = true;           // FrameSolverOptions::cone
  double retry_band = 0.005;  // FrameSolverOptions::retry_band (the SciPy script retries with it, as the authors do)
  double band = 0.001;        // FrameOptions::acceleration_band the frame was built with
};

// One JSON object, no newline: frame index, time, status (and message), columns, weights, A_acc (rows), b,
// acc_lower, acc_upper, lower, upper, A_F (3 rows), F0, cone_axis, normal_plane (2 rows), theta_max (rad), cone,
// band, retry_band, and "ours": x, outcome, solver_status, iterations, solve_seconds, gh_force, cone_angle. Numbers
// are written with the fewest digits that read back to the same double (nlohmann's); a non-finite one as null.
// A refused frame (status != ok) carries its status and message and no matrices.
std::string frame_json(const RmrModel& rmr, std::size_t frame, double time, const FrameProblem& problem, const FrameSolution& solution,
                       const FrameExportContext& context);

// frame_json and a newline to `out`.
void write_frame_jsonl(std::ostream& out, const RmrModel& rmr, std::size_t frame, double time, const FrameProblem& problem,
                       const FrameSolution& solution, const FrameExportContext& context);

}  // namespace cuffwatch::rmr
