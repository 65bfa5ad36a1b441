#include "cuffwatch/rmr/rmr_stream.hpp"

#include <chrono>
#include <cmath>
#include <string>

#include "cuffwatch/model/model.hpp"

namespace cuffwatch::rmr {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_between(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

void check_size(const char* what, Eigen::Index got, Eigen::Index want) {
  if (got != want)
    throw RmrError(std::string("RmrStream: ") + what + " has " + std::to_string(got) + " entries; expected " + std::to_string(want));
}

// A smoothed mean that starts as the plain mean of the first frames, then forgets over `window` frames.
double smoothed(double mean, double value, int count, int window) {
  const double alpha = 1.0 / std::min(count, std::max(window, 1));
  return mean + alpha * (value - mean);
}

}  // namespace

StreamFrame::StreamFrame(const RmrModel& rmr) : solution(rmr) {
  q.setZero(rmr.num_free()), qdot.setZero(rmr.num_free()), qddot.setZero(rmr.num_free());
}

RmrStream::RmrStream(const RmrModel& rmr, const StreamOptions& options)
    : rmr_(&rmr), options_(options), data_(rmr), problem_(rmr), solver_(rmr, options.solver), frame_(rmr) {
  if (!std::isfinite(options.lowpass_hz) || !(options.step_tolerance > 0) || options.rate_window < 1)
    throw RmrError("RmrStream: lowpass_hz must be finite, step_tolerance > 0 and rate_window ≥ 1");
  previous_activations_.setZero(rmr.num_muscles());
  for (Eigen::VectorXd& v : qf_) v.setZero(rmr.num_free());
  filters_.reserve(static_cast<std::size_t>(rmr.num_free()));
}

void RmrStream::reset() {
  solver_.reset();
  have_previous_ = false;
  have_time_ = false;
  raw_count_ = 0;
  filters_.clear();
  mean_dt_ = mean_compute_ = 0;
  frames_ = 0;
}

double RmrStream::raw_lag_seconds() const {
  return options_.lowpass_hz > 0 ? 2.0 / (2.0 * 3.14159265358979323846 * options_.lowpass_hz) : 0.0;
}

// A frame whose time is not finite or does not follow the last one is refused without touching the stream.
bool RmrStream::time_follows(double t) {
  if (std::isfinite(t) && (!have_time_ || t > previous_time_)) return true;
  frame_.time = t;
  frame_.frame_status = FrameStatus::invalid_previous;
  frame_.solution.outcome = SolveOutcome::refused;
  frame_.solution.message.assign("frame not solved: time ").append(std::to_string(t)).append(" s does not follow the previous frame's ")
      .append(std::to_string(previous_time_)).append(" s");
  frame_.build_seconds = frame_.compute_seconds = 0;
  return false;
}

const StreamFrame& RmrStream::push(double t, const Eigen::Ref<const Eigen::VectorXd>& q, const Eigen::Ref<const Eigen::VectorXd>& qdot,
                                   const Eigen::Ref<const Eigen::VectorXd>& qddot, std::span<const model::ExternalForce> external) {
  const Eigen::Index nf = rmr_->num_free();
  check_size("q", q.size(), nf), check_size("qdot", qdot.size(), nf), check_size("qddot", qddot.size(), nf);
  if (!time_follows(t)) return frame_;
  frame_.q = q, frame_.qdot = qdot, frame_.qddot = qddot;
  return solve(t, external);
}

const StreamFrame& RmrStream::solve(double t, std::span<const model::ExternalForce> external) {
  const Clock::time_point start = Clock::now();
  const double dt = have_previous_ ? t - activation_time_ : 1.0;   // since the activations were last estimated
  build_frame(*rmr_, data_, frame_.q, frame_.qdot, frame_.qddot, external, have_previous_ ? previous_activations_ : no_previous_, dt,
              options_.frame, problem_);
  const Clock::time_point built = Clock::now();
  solver_.solve(problem_, frame_.solution);
  const Clock::time_point done = Clock::now();

  frame_.time = t;
  frame_.frame_status = problem_.status;
  frame_.build_seconds = seconds_between(start, built);
  frame_.compute_seconds = seconds_between(start, done);

  // The rates: stream time between accepted frames, and what the computation alone could sustain.
  ++frames_;
  if (have_time_ && frames_ > 1) mean_dt_ = smoothed(mean_dt_, t - previous_time_, frames_ - 1, options_.rate_window);
  mean_compute_ = smoothed(mean_compute_, frame_.compute_seconds, frames_, options_.rate_window);
  frame_.input_rate_hz = mean_dt_ > 0 ? 1.0 / mean_dt_ : 0.0;
  frame_.sustainable_rate_hz = mean_compute_ > 0 ? 1.0 / mean_compute_ : 0.0;

  // The activation bounds of the next frame start from the activations the caller now holds — solved, or the
  // last good ones kept — and time runs on either way; a refused frame (bad input) changes neither.
  if (frame_.solution.outcome != SolveOutcome::refused) {
    previous_activations_ = frame_.solution.activations;
    have_previous_ = true;
    activation_time_ = t;
  }
  previous_time_ = t;
  have_time_ = true;
  return frame_;
}

const StreamFrame& RmrStream::push_raw(double t, const Eigen::Ref<const Eigen::VectorXd>& q, std::span<const model::ExternalForce> external) {
  const Eigen::Index nf = rmr_->num_free();
  check_size("q", q.size(), nf);
  if (!time_follows(t)) return frame_;
  if (!q.allFinite()) {   // refused by build_frame (invalid_state, naming the coordinate); the filter never sees it
    frame_.q = q, frame_.qdot.setZero(), frame_.qddot.setZero();
    return solve(t, external);
  }

  const double dt = raw_count_ > 0 ? t - raw_time_ : 0.0;
  const bool filtering = options_.lowpass_hz > 0;
  // A step the filter cannot take (the cutoff at or above its Nyquist frequency, e.g. after a pause in the
  // stream) restarts the filter and the differences at this sample.
  if (raw_count_ > 0 && filtering && !(options_.lowpass_hz < 0.5 / dt)) raw_count_ = 0;
  if (raw_count_ == 0) {
    filters_.clear();   // designed at the second sample, which gives the step; until then output = input
  } else if (filtering && filters_.empty()) {
    for (Eigen::Index k = 0; k < nf; ++k) {
      filters_.emplace_back(dt, options_.lowpass_hz);
      filters_.back().step(qf_[0][k]);   // the first sample is its steady state
    }
    raw_dt_ = dt;
  } else if (filtering && std::abs(dt - raw_dt_) > options_.step_tolerance * raw_dt_) {
    for (model::CausalLowpass3& f : filters_) f.set_step(dt);
    raw_dt_ = dt;
  }

  qf_[2] = qf_[1], qf_[1] = qf_[0];
  if (raw_count_ > 0 && filtering) {
    for (Eigen::Index k = 0; k < nf; ++k) qf_[0][k] = filters_[static_cast<std::size_t>(k)].step(q[k]);
  } else {
    qf_[0] = q;
  }
  frame_.q = qf_[0];
  if (raw_count_ >= 1) {
    frame_.qdot = (qf_[0] - qf_[1]) / dt;
  } else {
    frame_.qdot.setZero();
  }
  if (raw_count_ >= 2) {
    frame_.qddot = (qf_[0] - 2.0 * qf_[1] + qf_[2]) / (dt * dt);
  } else {
    frame_.qddot.setZero();
  }
  ++raw_count_;
  raw_time_ = t;
  return solve(t, external);
}

}  // namespace cuffwatch::rmr
