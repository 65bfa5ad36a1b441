// Coordinate preprocessing as OpenSim's analyses do it before inverse dynamics or static optimisation: reflected
// padding, resampling to a uniform step, the zero-phase Butterworth low-pass, speeds and accelerations by splines.
#pragma once

#include <cstddef>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace cuffwatch::model {

// OpenSim's Signal::Pad: `pad` samples prepended and appended, each an inner sample reflected through the end point
// (2 x_0 - x_k before, 2 x_last - x_{last-k} after), so value and slope run on across both ends. Times are padded
// the same way. Needs pad < size (OpenSim pads repeatedly beyond that; nothing here asks for it).
std::vector<double> pad_reflected(std::span<const double> x, std::size_t pad);

// One causal pass of OpenSim's third-order Butterworth low-pass (bilinear transform, cutoff pre-warped; gain
// 1/sqrt(2), i.e. -3 dB, at the cutoff). As in Signal::LowpassIIR the first three outputs copy the inputs and the
// recursion starts at the fourth sample.
std::vector<double> butterworth3_pass(std::span<const double> x, double dt, double cutoff_hz);

// That filter one sample at a time, for live streams (no look-ahead): the same coefficients as butterworth3_pass
// for the step dt. Its lag at low frequencies (the group delay at DC) is 2/(2π·cutoff): 106 ms at 3 Hz. Unlike
// OpenSim's batch pass it starts in the steady state of its first input (a constant stream passes unchanged), so
// the first outputs carry no transient. ModelError for dt ≤ 0, a cutoff ≤ 0 or at/above Nyquist.
class CausalLowpass3 {
 public:
  CausalLowpass3(double dt, double cutoff_hz);
  double dt() const { return dt_; }
  double cutoff_hz() const { return cutoff_; }
  double group_delay_seconds() const;   // at DC
  // The next output for input x (finite). The first call sets the steady state.
  double step(double x);
  // Re-designs the filter for a new time step, keeping its history (a stream whose rate drifts). ModelError as above.
  void set_step(double dt);
  void reset() { started_ = false; }

 private:
  double dt_, cutoff_;
  double a_[4]{}, b_[4]{};
  double x_[3]{}, y_[3]{};   // the last three inputs and outputs, newest first
  bool started_ = false;
};

// Signal::LowpassIIR: that pass forward, then again over the reversed result — zero phase, magnitude |H|^2, so
// 1/2 (-6 dB) at the cutoff. dt > 0, 0 < cutoff < Nyquist (1/(2 dt)), at least 4 finite samples; otherwise
// ModelError (OpenSim instead moves a cutoff at or above Nyquist to 0.49 fs with a warning).
std::vector<double> lowpass_iir(std::span<const double> x, double dt, double cutoff_hz);

// The step of a uniformly sampled series: OpenSim's smallest step. ModelError naming the first step that differs
// from the mean step by more than `relative_tolerance` (OpenSim would resample such a series; see below), or
// when the series is shorter than two samples or its times do not increase.
double uniform_time_step(std::span<const double> time, double relative_tolerance = 1e-9);

// OpenSim's Storage::lowpassIIR on one series: uniform_time_step, then lowpass_iir.
std::vector<double> lowpass_iir_series(std::span<const double> time, std::span<const double> x, double cutoff_hz);

struct SampledSeries {
  std::vector<double> time;
  Eigen::MatrixXd values;   // rows = samples, cols = channels
};

// Storage::resample(dt, degree): each column through an interpolating natural spline (GCVSplineSet with error
// variance 0), sampled at t_0, t_0 + dt, ... while t <= t_last, the times accumulated by repeated addition as
// OpenSim does (which is why OpenSim's result times read -2.0000000500175e-07, 0.00833313, ...). ModelError
// beyond 1,000,000 samples (OpenSim coarsens the step there with a warning).
SampledSeries resample_uniform(std::span<const double> time, const Eigen::MatrixXd& values, double dt, int degree = 5);

// How speeds and accelerations come from the (filtered) coordinates.
enum class DerivativeScheme {
  // AnalyzeTool (the InverseDynamics and StaticOptimization analyses): speeds are the first derivative of a
  // degree-5 spline through the coordinates (SimbodyEngine::formCompleteStorages); accelerations the first
  // derivative of a spline through those speed samples (the analyses' _statesSplineSet).
  analyze_tool,
  // InverseDynamicsTool: one spline through the coordinates, differentiated once and twice.
  inverse_dynamics_tool,
};

struct CoordinatePreprocessing {
  double lowpass_cutoff_hz = -1.0;   // < 0: no filtering, OpenSim's default (-1); 0 is refused
  int spline_degree = 5;             // GCVSplineSet's degree in every OpenSim tool
  DerivativeScheme derivatives = DerivativeScheme::analyze_tool;
};

struct CoordinateTrajectories {
  std::vector<double> time;        // the analysis grid: with filtering, padded and (if needed) resampled
  Eigen::MatrixXd q, qdot, qddot;  // rows = frames of `time`, cols = the input's columns
};

// What OpenSim does to a coordinates file before an analysis. With a cutoff: pad size/2 samples at each end
// (Storage::pad), resample at the smallest step when the steps are not uniform to 1 ulp (Storage::lowpassIIR),
// filter forward and backward; then differentiate by `derivatives`. Without: the samples as given, differentiated.
// The padding stays in the result (OpenSim keeps it in its states too); pick frames with frame_at_or_before.
// `q` has one row per time; `column_names` (optional) name the columns in error messages. ModelError for times
// that do not increase, fewer than 4 samples (filtering) or 2m samples (spline), non-finite values, a cutoff of 0
// or at/above Nyquist.
CoordinateTrajectories preprocess_coordinates(std::span<const double> time, const Eigen::MatrixXd& q,
                                              const CoordinatePreprocessing& options = {},
                                              std::span<const std::string> column_names = {});

// Storage::findIndex: the last frame whose time is <= t (frame 0 when t precedes them all). OpenSim's tools run
// from findIndex(start) to findIndex(end), both included.
std::size_t frame_at_or_before(std::span<const double> time, double t);

}  // namespace cuffwatch::model
