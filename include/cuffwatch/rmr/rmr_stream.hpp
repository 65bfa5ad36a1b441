// RMR live: frames pushed one by one as a session produces them (time, coordinates, optionally their rates, the
// robot's wrench at the brace) → activations, reserves, GH force, cone angle, status and timing, every tick.
#pragma once

#include <optional>
#include <span>
#include <vector>

#include <Eigen/Core>

#include "cuffwatch/model/coordinate_filter.hpp"
#include "cuffwatch/model/dynamics.hpp"
#include "cuffwatch/rmr/frame_problem.hpp"
#include "cuffwatch/rmr/frame_solver.hpp"
#include "cuffwatch/rmr/rmr_model.hpp"

namespace cuffwatch::rmr {

struct StreamOptions {
  FrameOptions frame{};
  FrameSolverOptions solver{};
  // push_raw: the authors' 3 Hz low-pass, here causal (CausalLowpass3: ≈ 106 ms lag at low frequencies), then
  // backward differences of the filtered coordinates for speeds and accelerations (a further ½ and 1 sample).
  double lowpass_hz = 3.0;
  // push_raw: a time step that differs from the filter's by more than this fraction re-designs the filter for it.
  double step_tolerance = 0.01;
  // Smoothing of the published rates: exponential moving average over about this many frames.
  int rate_window = 100;
};

// One frame's result. Overwritten by every push (sized once; no allocation then).
struct StreamFrame {
  explicit StreamFrame(const RmrModel& rmr);

  double time = 0;
  FrameStatus frame_status = FrameStatus::numerical_failure;   // of the frame's problem (bad input → not solved)
  FrameSolution solution;          // activations, reserves, GH force, cone angle, outcome, message, solver timing
  Eigen::VectorXd q, qdot, qddot;  // the free coordinates' kinematics the frame was solved at (filtered for push_raw)
  double build_seconds = 0;        // building the frame's problem from the model
  double compute_seconds = 0;      // build + solve
  double input_rate_hz = 0;        // frames per second of stream time, smoothed (0 until two frames)
  double sustainable_rate_hz = 0;  // 1 / smoothed compute_seconds: the rate this stream could keep up with
  bool ok() const { return solution.converged(); }
};

// One stream per live session (per thread). Keeps the previous frame's activations for the activation-dynamics
// bounds and the solver's warm start. Not thread-safe.
class RmrStream {
 public:
  explicit RmrStream(const RmrModel& rmr, const StreamOptions& options = {});

  // A frame with its kinematics given (free coordinates in RmrModel::free_coordinates order, rad, rad/s, rad/s²).
  // Times must increase; a frame whose time does not follow the previous one is refused (invalid_previous) and
  // leaves the stream as it was. Bad numbers are a status in the frame, never an exception; RmrError only for
  // vectors of the wrong size.
  const StreamFrame& push(double t, const Eigen::Ref<const Eigen::VectorXd>& q, const Eigen::Ref<const Eigen::VectorXd>& qdot,
                          const Eigen::Ref<const Eigen::VectorXd>& qddot, std::span<const model::ExternalForce> external = {});

  // A frame of raw coordinates (e.g. the robot's encoders through the arm's kinematics): filtered causally and
  // differentiated (StreamOptions::lowpass_hz). Speeds and accelerations are 0 on the first frame, accelerations
  // on the second. Non-finite coordinates are refused (invalid_state) without entering the filter.
  const StreamFrame& push_raw(double t, const Eigen::Ref<const Eigen::VectorXd>& q, std::span<const model::ExternalForce> external = {});

  // Starts over: no previous activations, no warm start, filter and rates cleared.
  void reset();

  const StreamFrame& last() const { return frame_; }
  const RmrModel& rmr() const { return *rmr_; }
  const StreamOptions& options() const { return options_; }
  // The filter's low-frequency lag for push_raw, s (0 when lowpass_hz ≤ 0: raw coordinates differentiated).
  double raw_lag_seconds() const;

 private:
  const StreamFrame& solve(double t, std::span<const model::ExternalForce> external);
  bool time_follows(double t);

  const RmrModel* rmr_;
  StreamOptions options_;
  RmrData data_;
  FrameProblem problem_;
  FrameSolver solver_;
  StreamFrame frame_;
  Eigen::VectorXd previous_activations_, no_previous_;
  bool have_previous_ = false;
  double previous_time_ = 0;      // of the last frame accepted in time order
  double activation_time_ = 0;    // of the frame the previous activations come from
  bool have_time_ = false;

  // push_raw's state: one filter per free coordinate, the last filtered values (newest first).
  std::vector<model::CausalLowpass3> filters_;
  Eigen::VectorXd qf_[3];
  int raw_count_ = 0;
  double raw_dt_ = 0, raw_time_ = 0;

  double mean_dt_ = 0, mean_compute_ = 0;
  int frames_ = 0;
};

}  // namespace cuffwatch::rmr
