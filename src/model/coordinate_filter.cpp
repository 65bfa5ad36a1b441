#include "cuffwatch/model/coordinate_filter.hpp"

#include <algorithm>
#include <array>
#include <cfloat>
#include <cmath>
#include <cstdio>
#include <numbers>

#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/model/smoothing_spline.hpp"

namespace cuffwatch::model {

namespace {

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}

// y[i] = sum_k a_k x[i-k] - sum_{k>=1} b_k y[i-k], b_0 = 1.
struct Iir3 {
  std::array<double, 4> a{}, b{};
};

// The product of two polynomials in z^-1 (coefficients lowest power first).
template <std::size_t N, std::size_t M>
std::array<double, N + M - 1> times(const std::array<double, N>& p, const std::array<double, M>& q) {
  std::array<double, N + M - 1> r{};
  for (std::size_t i = 0; i < N; ++i)
    for (std::size_t j = 0; j < M; ++j) r[i + j] += p[i] * q[j];
  return r;
}

// The analogue third-order Butterworth 1/((s+1)(s^2+s+1)) = 1/(s^3 + 2s^2 + 2s + 1) mapped by the bilinear transform
// s = (1/wa)(1 - z^-1)/(1 + z^-1) with the cutoff pre-warped, wa = tan(wc*dt/2), so the digital filter has its
// -3 dB point exactly at the requested cutoff. Multiplying through by wa^3 (1 + z^-1)^3 gives polynomials in z^-1.
Iir3 butterworth3(double dt, double cutoff_hz) {
  const double wa = std::tan(std::numbers::pi * cutoff_hz * dt);
  const std::array<double, 2> minus{1.0, -1.0}, plus{1.0, 1.0};
  const std::array<double, 4> prototype{1.0, 2.0, 2.0, 1.0};   // coefficient of s^k
  // (f0 + f1 z^-1)^k, k <= 3
  auto power = [](const std::array<double, 2>& f, int k) {
    std::array<double, 4> r{1.0, 0.0, 0.0, 0.0};
    for (int i = 0; i < k; ++i) {
      std::array<double, 4> next{};
      for (std::size_t j = 0; j < 4; ++j) {
        next[j] += r[j] * f[0];
        if (j + 1 < 4) next[j + 1] += r[j] * f[1];
      }
      r = next;
    }
    return r;
  };
  std::array<double, 4> den{};
  for (int k = 0; k <= 3; ++k) {
    // s^k -> wa^(3-k) (1 - z^-1)^k (1 + z^-1)^(3-k)
    const auto term = times(power(minus, k), power(plus, 3 - k));
    for (std::size_t j = 0; j < 4; ++j) den[j] += prototype[static_cast<std::size_t>(k)] * std::pow(wa, 3 - k) * term[j];
  }
  const auto num3 = power(plus, 3);
  Iir3 f;
  for (std::size_t j = 0; j < 4; ++j) {
    f.a[j] = std::pow(wa, 3) * num3[j] / den[0];
    f.b[j] = den[j] / den[0];
  }
  return f;
}

void check_filter_input(std::span<const double> x, double dt, double cutoff_hz, const char* who) {
  const std::string w = who;
  if (!(std::isfinite(dt) && dt > 0.0)) throw ModelError(w + ": time step " + num(dt) + " s must be positive");
  if (!(std::isfinite(cutoff_hz) && cutoff_hz > 0.0))
    throw ModelError(w + ": cutoff frequency " + num(cutoff_hz) + " Hz must be positive");
  const double nyquist = 0.5 / dt;
  if (cutoff_hz >= nyquist)
    throw ModelError(w + ": cutoff frequency " + num(cutoff_hz) + " Hz is not below the Nyquist frequency " + num(nyquist) +
                     " Hz of samples " + num(dt) + " s apart");
  if (x.size() < 4)
    throw ModelError(w + ": " + std::to_string(x.size()) + " samples; the filter needs at least 4");
  for (std::size_t i = 0; i < x.size(); ++i)
    if (!std::isfinite(x[i])) throw ModelError(w + ": sample " + std::to_string(i) + " is not a finite number");
}

std::string column_label(std::span<const std::string> names, Eigen::Index c) {
  if (static_cast<std::size_t>(c) < names.size()) return "'" + names[static_cast<std::size_t>(c)] + "'";
  return "column " + std::to_string(c);
}

}  // namespace

std::vector<double> pad_reflected(std::span<const double> x, std::size_t pad) {
  const std::size_t n = x.size();
  if (pad == 0) return {x.begin(), x.end()};
  if (pad >= n)
    throw ModelError("padding: " + std::to_string(pad) + " samples asked at each end of a series of " + std::to_string(n) +
                     " (at most " + std::to_string(n == 0 ? 0 : n - 1) + ")");
  std::vector<double> out(n + 2 * pad);
  for (std::size_t i = 0; i < pad; ++i) out[i] = 2.0 * x[0] - x[pad - i];
  std::copy(x.begin(), x.end(), out.begin() + static_cast<std::ptrdiff_t>(pad));
  for (std::size_t k = 0; k < pad; ++k) out[pad + n + k] = 2.0 * x[n - 1] - x[n - 2 - k];
  return out;
}

std::vector<double> butterworth3_pass(std::span<const double> x, double dt, double cutoff_hz) {
  check_filter_input(x, dt, cutoff_hz, "low-pass filter");
  const Iir3 f = butterworth3(dt, cutoff_hz);
  std::vector<double> y(x.begin(), x.end());
  for (std::size_t i = 3; i < x.size(); ++i)
    y[i] = f.a[0] * x[i] + f.a[1] * x[i - 1] + f.a[2] * x[i - 2] + f.a[3] * x[i - 3] - f.b[1] * y[i - 1] - f.b[2] * y[i - 2] -
           f.b[3] * y[i - 3];
  return y;
}

CausalLowpass3::CausalLowpass3(double dt, double cutoff_hz) : dt_(dt), cutoff_(cutoff_hz) { set_step(dt); }

void CausalLowpass3::set_step(double dt) {
  const double zeros[4] = {0, 0, 0, 0};
  check_filter_input(std::span<const double>(zeros, 4), dt, cutoff_, "causal low-pass filter");
  const Iir3 f = butterworth3(dt, cutoff_);
  for (int k = 0; k < 4; ++k) a_[k] = f.a[static_cast<std::size_t>(k)], b_[k] = f.b[static_cast<std::size_t>(k)];
  dt_ = dt;
}

// A third-order Butterworth's delay at DC is the sum of its normalised poles' 1/|Re|-weighted terms: 2/ωc for
// 1/((s+1)(s²+s+1)) (1 from the real pole, 1 from the pair).
double CausalLowpass3::group_delay_seconds() const { return 2.0 / (2.0 * std::numbers::pi * cutoff_); }

double CausalLowpass3::step(double x) {
  if (!started_) {
    for (int k = 0; k < 3; ++k) x_[k] = x, y_[k] = x;   // unit DC gain: the steady state of a constant x
    started_ = true;
    return x;
  }
  const double y = a_[0] * x + a_[1] * x_[0] + a_[2] * x_[1] + a_[3] * x_[2] - b_[1] * y_[0] - b_[2] * y_[1] - b_[3] * y_[2];
  x_[2] = x_[1], x_[1] = x_[0], x_[0] = x;
  y_[2] = y_[1], y_[1] = y_[0], y_[0] = y;
  return y;
}

std::vector<double> lowpass_iir(std::span<const double> x, double dt, double cutoff_hz) {
  std::vector<double> forward = butterworth3_pass(x, dt, cutoff_hz);
  std::reverse(forward.begin(), forward.end());
  std::vector<double> out = butterworth3_pass(forward, dt, cutoff_hz);
  std::reverse(out.begin(), out.end());
  return out;
}

double uniform_time_step(std::span<const double> time, double relative_tolerance) {
  const std::size_t n = time.size();
  if (n < 2) throw ModelError("time series: " + std::to_string(n) + " samples; a time step needs at least 2");
  double dt_min = INFINITY;
  for (std::size_t i = 1; i < n; ++i) {
    if (!(std::isfinite(time[i]) && std::isfinite(time[i - 1]) && time[i] > time[i - 1]))
      throw ModelError("time series: time[" + std::to_string(i) + "] = " + num(time[i]) + " does not follow time[" +
                       std::to_string(i - 1) + "] = " + num(time[i - 1]) + " (times must increase strictly)");
    dt_min = std::min(dt_min, time[i] - time[i - 1]);
  }
  const double mean = (time[n - 1] - time[0]) / static_cast<double>(n - 1);
  for (std::size_t i = 1; i < n; ++i) {
    const double step = time[i] - time[i - 1];
    if (std::abs(step - mean) > relative_tolerance * mean)
      throw ModelError("time series: not uniformly sampled: step " + std::to_string(i) + " (t = " + num(time[i - 1]) + " to " +
                       num(time[i]) + ") is " + num(step) + " s, the mean step " + num(mean) + " s; resample it first");
  }
  return dt_min;
}

std::vector<double> lowpass_iir_series(std::span<const double> time, std::span<const double> x, double cutoff_hz) {
  if (time.size() != x.size())
    throw ModelError("low-pass filter: " + std::to_string(time.size()) + " times but " + std::to_string(x.size()) + " samples");
  return lowpass_iir(x, uniform_time_step(time), cutoff_hz);
}

SampledSeries resample_uniform(std::span<const double> time, const Eigen::MatrixXd& values, double dt, int degree) {
  if (static_cast<Eigen::Index>(time.size()) != values.rows())
    throw ModelError("resampling: " + std::to_string(time.size()) + " times but " + std::to_string(values.rows()) + " rows");
  if (!(std::isfinite(dt) && dt > 0.0)) throw ModelError("resampling: time step " + num(dt) + " s must be positive");
  if (time.empty()) throw ModelError("resampling: no samples");
  const double span_s = time.back() - time.front();
  if (!(span_s / dt <= 1e6))
    throw ModelError("resampling: " + num(span_s) + " s at " + num(dt) + " s steps is more than 1,000,000 samples");
  std::vector<SmoothingSpline> splines;
  splines.reserve(static_cast<std::size_t>(values.cols()));
  for (Eigen::Index c = 0; c < values.cols(); ++c) {
    const Eigen::VectorXd column = values.col(c);
    splines.emplace_back(time, std::span<const double>(column.data(), static_cast<std::size_t>(column.size())), degree, 0.0);
  }
  SampledSeries out;
  // Accumulated like GCVSplineSet::constructStorage (x += dx), not t0 + k*dt: the times then match OpenSim's bit for bit.
  for (double t = time.front(); t <= time.back(); t += dt) out.time.push_back(t);
  out.values.resize(static_cast<Eigen::Index>(out.time.size()), values.cols());
  for (Eigen::Index c = 0; c < values.cols(); ++c)
    for (std::size_t k = 0; k < out.time.size(); ++k)
      out.values(static_cast<Eigen::Index>(k), c) = splines[static_cast<std::size_t>(c)].value(out.time[k]);
  return out;
}

CoordinateTrajectories preprocess_coordinates(std::span<const double> time, const Eigen::MatrixXd& q,
                                              const CoordinatePreprocessing& options, std::span<const std::string> column_names) {
  const std::string w = "coordinate preprocessing";
  const std::size_t n = time.size();
  if (static_cast<Eigen::Index>(n) != q.rows())
    throw ModelError(w + ": " + std::to_string(n) + " times but " + std::to_string(q.rows()) + " rows of coordinates");
  const int degree = options.spline_degree;
  if (degree != 1 && degree != 3 && degree != 5 && degree != 7)
    throw ModelError(w + ": spline degree " + std::to_string(degree) + " is not one of 1, 3, 5, 7");
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(time[i])) throw ModelError(w + ": time of frame " + std::to_string(i) + " is not a finite number");
    if (i > 0 && !(time[i] > time[i - 1]))
      throw ModelError(w + ": time of frame " + std::to_string(i) + " (" + num(time[i]) + " s) does not follow " +
                       num(time[i - 1]) + " s (times must increase strictly)");
  }
  for (Eigen::Index c = 0; c < q.cols(); ++c)
    for (Eigen::Index f = 0; f < q.rows(); ++f)
      if (!std::isfinite(q(f, c)))
        throw ModelError(w + ": " + column_label(column_names, c) + " at frame " + std::to_string(f) + " (t = " +
                         num(time[static_cast<std::size_t>(f)]) + " s) is not a finite number");

  CoordinateTrajectories out;
  Eigen::MatrixXd coords;
  const bool filtering = options.lowpass_cutoff_hz >= 0.0;
  if (filtering) {
    const double fc = options.lowpass_cutoff_hz;
    if (!(fc > 0.0) || !std::isfinite(fc))
      throw ModelError(w + ": low-pass cutoff " + num(fc) + " Hz must be positive (a negative cutoff means no filtering)");
    if (n < 4) throw ModelError(w + ": " + std::to_string(n) + " frames; filtering needs at least 4");
    // AnalyzeTool and InverseDynamicsTool: coordinatesStore.pad(size/2), then lowpassIIR.
    const std::size_t pad = n / 2;
    out.time = pad_reflected(time, pad);
    coords.resize(static_cast<Eigen::Index>(out.time.size()), q.cols());
    for (Eigen::Index c = 0; c < q.cols(); ++c) {
      const Eigen::VectorXd column = q.col(c);
      const std::vector<double> padded = pad_reflected({column.data(), n}, pad);
      coords.col(c) = Eigen::Map<const Eigen::VectorXd>(padded.data(), static_cast<Eigen::Index>(padded.size()));
    }
    // Storage::lowpassIIR: resample at the smallest step unless the steps are uniform to SimTK::Eps.
    double dt_min = INFINITY;
    for (std::size_t i = 1; i < out.time.size(); ++i) dt_min = std::min(dt_min, out.time[i] - out.time[i - 1]);
    const double dt_mean = (out.time.back() - out.time.front()) / static_cast<double>(out.time.size() - 1);
    if (dt_mean - dt_min > DBL_EPSILON) {
      SampledSeries resampled = resample_uniform(out.time, coords, dt_min, 5);
      out.time = std::move(resampled.time);
      coords = std::move(resampled.values);
    }
    if (fc >= 0.5 / dt_min)
      throw ModelError(w + ": low-pass cutoff " + num(fc) + " Hz is not below the Nyquist frequency " + num(0.5 / dt_min) +
                       " Hz of the coordinates (steps of " + num(dt_min) + " s)");
    for (Eigen::Index c = 0; c < coords.cols(); ++c) {
      const Eigen::VectorXd column = coords.col(c);
      const std::vector<double> filtered =
          lowpass_iir({column.data(), static_cast<std::size_t>(column.size())}, dt_min, fc);
      coords.col(c) = Eigen::Map<const Eigen::VectorXd>(filtered.data(), static_cast<Eigen::Index>(filtered.size()));
    }
  } else {
    out.time.assign(time.begin(), time.end());
    coords = q;
  }

  const auto frames = static_cast<Eigen::Index>(out.time.size());
  if (frames < degree + 1)
    throw ModelError(w + ": " + std::to_string(frames) + " frames; a degree-" + std::to_string(degree) + " spline needs at least " +
                     std::to_string(degree + 1));
  out.q = coords;
  out.qdot.resize(frames, coords.cols());
  out.qddot.resize(frames, coords.cols());
  for (Eigen::Index c = 0; c < coords.cols(); ++c) {
    const Eigen::VectorXd column = coords.col(c);
    const SmoothingSpline qs(out.time, {column.data(), static_cast<std::size_t>(frames)}, degree, 0.0);
    for (Eigen::Index f = 0; f < frames; ++f) out.qdot(f, c) = qs.derivative(out.time[static_cast<std::size_t>(f)], 1);
    if (options.derivatives == DerivativeScheme::inverse_dynamics_tool) {
      for (Eigen::Index f = 0; f < frames; ++f) out.qddot(f, c) = qs.derivative(out.time[static_cast<std::size_t>(f)], 2);
    } else {
      const Eigen::VectorXd speeds = out.qdot.col(c);
      const SmoothingSpline us(out.time, {speeds.data(), static_cast<std::size_t>(frames)}, degree, 0.0);
      for (Eigen::Index f = 0; f < frames; ++f) out.qddot(f, c) = us.derivative(out.time[static_cast<std::size_t>(f)], 1);
    }
  }
  return out;
}

std::size_t frame_at_or_before(std::span<const double> time, double t) {
  const auto after = std::upper_bound(time.begin(), time.end(), t);
  const auto i = static_cast<std::size_t>(after - time.begin());
  return i == 0 ? 0 : i - 1;
}

}  // namespace cuffwatch::model
