// Coordinate preprocessing as OpenSim does it: the Butterworth low-pass of Signal::LowpassIIR (gain, cutoff,
// attenuation, zero phase), reflected padding, and the natural smoothing spline of GCVSPL (what it reproduces
// exactly, how well it differentiates, how its smoothing parameter filters), plus the errors bad input gets.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include "cuffwatch/model/coordinate_filter.hpp"
#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/model/smoothing_spline.hpp"

using namespace cuffwatch::model;

namespace {

constexpr double kPi = std::numbers::pi;

std::vector<double> sampled(std::size_t n, double dt, auto f) {
  std::vector<double> y(n);
  for (std::size_t i = 0; i < n; ++i) y[i] = f(static_cast<double>(i) * dt);
  return y;
}

// Amplitude of the component at frequency f_hz in y[begin, end): least-squares projection on sin and cos
// over a whole number of periods.
double amplitude(const std::vector<double>& y, double dt, double f_hz, std::size_t begin, std::size_t end) {
  double s = 0, c = 0, ss = 0, cc = 0;
  for (std::size_t i = begin; i < end; ++i) {
    const double w = 2 * kPi * f_hz * static_cast<double>(i) * dt;
    s += y[i] * std::sin(w), c += y[i] * std::cos(w);
    ss += std::sin(w) * std::sin(w), cc += std::cos(w) * std::cos(w);
  }
  return std::hypot(s / ss, c / cc);
}

// Steady-state gain of a filter at f_hz: a unit sine through it, measured over the middle of a long record.
double gain(auto filter, double dt, double f_hz, std::size_t n = 24000) {
  const auto x = sampled(n, dt, [&](double t) { return std::sin(2 * kPi * f_hz * t); });
  const std::vector<double> y = filter(x);
  const std::size_t periods = static_cast<std::size_t>(std::floor(0.5 * n * dt * f_hz));
  const auto window = static_cast<std::size_t>(std::llround(periods / (f_hz * dt)));
  const std::size_t begin = n / 4;
  return amplitude(y, dt, f_hz, begin, begin + window);
}

// |H(f)| of OpenSim's digital third-order Butterworth: 1/sqrt(1 + (tan(pi f dt)/tan(pi fc dt))^6).
double butterworth_magnitude(double f, double fc, double dt) {
  return 1.0 / std::sqrt(1.0 + std::pow(std::tan(kPi * f * dt) / std::tan(kPi * fc * dt), 6));
}

}  // namespace

// The arm26 settings: 120 Hz samples, 6 Hz cutoff (arm26_Setup_InverseDynamics.xml).
constexpr double kDt = 1.0 / 120.0, kFc = 6.0;

TEST(CoordinateFilter, OnePassIsMinus3dBAtTheCutoff) {
  const auto pass = [](const std::vector<double>& x) { return butterworth3_pass(x, kDt, kFc); };
  EXPECT_NEAR(gain(pass, kDt, kFc), 1.0 / std::sqrt(2.0), 1e-4);
  EXPECT_NEAR(gain(pass, kDt, 0.2), 1.0, 1e-4);
}

TEST(CoordinateFilter, ForwardBackwardGainIsOneAtDcHalfAtTheCutoffAndTinyWellAbove) {
  const auto filt = [](const std::vector<double>& x) { return lowpass_iir(x, kDt, kFc); };
  // DC: a constant passes unchanged, start-up included (OpenSim copies the first three samples).
  const std::vector<double> flat(500, 3.25);
  for (double v : lowpass_iir(flat, kDt, kFc)) ASSERT_NEAR(v, 3.25, 1e-12);
  // Each pass is -3 dB at the cutoff (OpenSim's definition of the cutoff), so the zero-phase pair is |H|^2 = 1/2.
  EXPECT_NEAR(gain(filt, kDt, kFc), 0.5, 1e-4);
  for (double f : {1.0, 3.0, 9.0, 18.0, 24.0, 40.0}) {
    const double expected = std::pow(butterworth_magnitude(f, kFc, kDt), 2);
    EXPECT_NEAR(gain(filt, kDt, f), expected, 1e-4 * expected + 1e-7) << f << " Hz";
  }
  EXPECT_LT(gain(filt, kDt, 3 * kFc), 1e-3);   // 18 Hz: -60 dB
  EXPECT_LT(gain(filt, kDt, 4 * kFc), 2e-4);   // 24 Hz: -74 dB
  EXPECT_GT(gain(filt, kDt, 1.0), 0.9999);     // 1 Hz: untouched
}

TEST(CoordinateFilter, ZeroPhaseASymmetricPulseStaysSymmetricAndInPlace) {
  const std::size_t n = 2001, mid = 1000;
  const auto x = sampled(n, kDt, [&](double t) {
    const double d = (t - static_cast<double>(mid) * kDt) / 0.05;
    return std::exp(-0.5 * d * d);
  });
  const std::vector<double> y = lowpass_iir(x, kDt, kFc);
  std::size_t peak = 0;
  for (std::size_t i = 0; i < n; ++i)
    if (y[i] > y[peak]) peak = i;
  EXPECT_EQ(peak, mid);
  double asym = 0.0;
  for (std::size_t k = 1; k < 400; ++k) asym = std::max(asym, std::abs(y[mid - k] - y[mid + k]));
  EXPECT_LT(asym, 1e-12) << "largest left/right difference " << asym;
  // A causal single pass would have moved it: its peak lags.
  const std::vector<double> one = butterworth3_pass(x, kDt, kFc);
  std::size_t lag = 0;
  for (std::size_t i = 0; i < n; ++i)
    if (one[i] > one[lag]) lag = i;
  EXPECT_GT(lag, mid);
}

// The live filter is OpenSim's causal pass one sample at a time: identical outputs once both have the same history
// (a signal whose first three samples are equal, where the batch pass's copied start-up is the steady state).
TEST(CoordinateFilter, CausalStreamEqualsTheBatchPassAndStartsInItsSteadyState) {
  const double dt = 0.01;
  std::vector<double> x(400);
  for (std::size_t i = 0; i < x.size(); ++i) {
    const double t = dt * static_cast<double>(i < 3 ? 0 : i);
    x[i] = 0.4 + 0.3 * std::sin(2 * std::numbers::pi * 1.3 * t) + 0.05 * std::sin(2 * std::numbers::pi * 11 * t);
  }
  const std::vector<double> batch = butterworth3_pass(x, dt, 3.0);
  CausalLowpass3 live(dt, 3.0);
  for (std::size_t i = 0; i < x.size(); ++i) EXPECT_NEAR(live.step(x[i]), batch[i], 1e-12) << "sample " << i;

  // A constant stream passes unchanged from its first sample (no start-up transient).
  CausalLowpass3 still(dt, 3.0);
  for (int i = 0; i < 50; ++i) EXPECT_NEAR(still.step(0.7), 0.7, 1e-12);

  // Its lag at low frequencies is the group delay at DC, 2/(2π·3 Hz) ≈ 106 ms: a slow ramp comes out that late.
  CausalLowpass3 ramp(dt, 3.0);
  EXPECT_NEAR(ramp.group_delay_seconds(), 2.0 / (2 * std::numbers::pi * 3.0), 1e-15);
  double y = 0;
  for (int i = 0; i <= 300; ++i) y = ramp.step(0.5 * dt * i);
  EXPECT_NEAR((0.5 * dt * 300 - y) / 0.5, ramp.group_delay_seconds(), 2e-3);   // bilinear warping: within 2 ms

  // Re-designing for another step keeps the history; bad steps and cutoffs are refused.
  live.set_step(0.02);
  EXPECT_NEAR(live.dt(), 0.02, 0);
  EXPECT_TRUE(std::isfinite(live.step(0.4)));
  EXPECT_THROW(CausalLowpass3(0.2, 3.0), ModelError);    // 3 Hz is above the 2.5 Hz Nyquist frequency of 0.2 s steps
  EXPECT_THROW(CausalLowpass3(0.0, 3.0), ModelError);
  EXPECT_THROW(CausalLowpass3(0.01, 0.0), ModelError);
}

TEST(CoordinateFilter, PaddingReflectsThroughTheEndsKeepingValueAndSlope) {
  const std::vector<double> x{1.0, 2.0, 4.0, 7.0, 11.0};
  const std::vector<double> p = pad_reflected(x, 2);
  const std::vector<double> expected{2 * 1.0 - 4.0, 2 * 1.0 - 2.0, 1, 2, 4, 7, 11, 2 * 11.0 - 7.0, 2 * 11.0 - 4.0};
  EXPECT_EQ(p, expected);
  // A straight line (e.g. the time column) runs straight on.
  const std::vector<double> line{0.0, 0.25, 0.5, 0.75};
  EXPECT_EQ(pad_reflected(line, 3), (std::vector<double>{-0.75, -0.5, -0.25, 0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5}));
  EXPECT_THROW(pad_reflected(line, 4), ModelError);
}

TEST(SmoothingSpline, ReproducesQuadraticsExactlyForAnySmoothing) {
  // Polynomials of degree < m = 3 are the penalty's null space: the natural quintic spline returns them exactly,
  // interpolating or smoothing, on uneven knots, inside and beyond the ends.
  std::vector<double> x, y;
  for (int i = 0; i < 40; ++i) x.push_back(0.3 * i + 0.07 * std::sin(1.7 * i));
  const auto f = [](double t) { return 1.5 - 0.8 * t + 0.35 * t * t; };
  for (double t : x) y.push_back(f(t));
  for (double p : {0.0, 1e-6, 1.0, 1e6}) {
    const SmoothingSpline s(x, y, 5, p);
    for (double t = -1.0; t < 13.0; t += 0.0371) {
      ASSERT_NEAR(s.value(t), f(t), 1e-9 * (1 + std::abs(f(t)))) << "p " << p << " t " << t;
      ASSERT_NEAR(s.derivative(t, 1), -0.8 + 0.7 * t, 1e-8) << "p " << p << " t " << t;
      ASSERT_NEAR(s.derivative(t, 2), 0.7, 1e-7) << "p " << p << " t " << t;
      ASSERT_NEAR(s.derivative(t, 3), 0.0, 1e-5) << "p " << p << " t " << t;
    }
  }
}

TEST(SmoothingSpline, CubicsAndQuarticsExactAwayFromTheNaturalEnds) {
  // The natural end conditions (s''' = s'''' = 0 at the end knots) cannot hold for a cubic or quartic, so those are
  // reproduced only where the end effect has died out (it decays ~0.43 per knot) — why OpenSim pads before it
  // differentiates. With negligible smoothing, interior values and all derivatives up to 4 match to rounding.
  const double h = 0.02;
  const auto quartic = [](double t) { return 0.2 + t - 0.5 * t * t + 0.3 * t * t * t - 0.25 * t * t * t * t; };
  const auto d = [](double t, int k) {
    switch (k) {
      case 1: return 1 - t + 0.9 * t * t - t * t * t;
      case 2: return -1 + 1.8 * t - 3 * t * t;
      case 3: return 1.8 - 6 * t;
      default: return -6.0;
    }
  };
  const auto x = sampled(101, h, [](double t) { return t; });
  const auto y = sampled(101, h, quartic);
  const SmoothingSpline s(x, y, 5, 1e-20);
  EXPECT_NEAR(s.derivative(x.front(), 3), 0.0, 1e-6);   // natural: forced to zero at the ends
  EXPECT_NEAR(s.derivative(x.back(), 4), 0.0, 1e-4);
  double worst[5] = {0, 0, 0, 0, 0};
  for (double t = 0.6; t <= 1.4; t += 0.0137) {
    worst[0] = std::max(worst[0], std::abs(s.value(t) - quartic(t)));
    for (int k = 1; k <= 4; ++k) worst[k] = std::max(worst[k], std::abs(s.derivative(t, k) - d(t, k)));
  }
  std::printf("quartic, interior [0.6, 1.4]: max error value %.2g, d1 %.2g, d2 %.2g, d3 %.2g, d4 %.2g\n", worst[0], worst[1],
              worst[2], worst[3], worst[4]);
  EXPECT_LT(worst[0], 1e-12);
  EXPECT_LT(worst[1], 1e-10);
  EXPECT_LT(worst[2], 1e-8);
  EXPECT_LT(worst[3], 1e-6);
  EXPECT_LT(worst[4], 1e-4);
}

TEST(SmoothingSpline, DifferentiatesSinToStatedTolerance) {
  // sin(2 pi t) at 120 Hz (the arm26 rate) for 3 s, interpolated: the errors of s', s'' in the interior
  // (0.5 .. 2.5 s) stay below 1e-7 and 1e-4 of the true amplitudes (2 pi, 4 pi^2).
  const double dt = kDt, w = 2 * kPi;
  const auto x = sampled(361, dt, [](double t) { return t; });
  const auto y = sampled(361, dt, [&](double t) { return std::sin(w * t); });
  const SmoothingSpline s(x, y);
  double e1 = 0, e2 = 0, e0 = 0;
  for (double t = 0.5; t <= 2.5; t += 0.00317) {
    e0 = std::max(e0, std::abs(s.value(t) - std::sin(w * t)));
    e1 = std::max(e1, std::abs(s.derivative(t, 1) - w * std::cos(w * t)) / w);
    e2 = std::max(e2, std::abs(s.derivative(t, 2) + w * w * std::sin(w * t)) / (w * w));
  }
  std::printf("sin at 120 Hz: max error value %.2g, relative d1 %.2g, d2 %.2g\n", e0, e1, e2);
  EXPECT_LT(e0, 1e-9);
  EXPECT_LT(e1, 1e-7);
  EXPECT_LT(e2, 1e-4);
}

TEST(SmoothingSpline, SmoothingParameterIsGcvsplsHalfGainAtW0) {
  // Woltring's memo (quoted in OpenSim's Signal::SmoothSpline): on uniform samples dt apart the smoothing spline
  // is the zero-phase filter 1/(1 + (w/w0)^(2m)) with w0 = (p dt)^(-1/(2m)). So at w0 a sine comes out halved.
  const double dt = 0.01, f0 = 4.0, w0 = 2 * kPi * f0;
  const double p = 1.0 / (dt * std::pow(w0, 6));
  const auto spline_filter = [&](const std::vector<double>& y) {
    std::vector<double> x(y.size());
    for (std::size_t i = 0; i < y.size(); ++i) x[i] = static_cast<double>(i) * dt;
    const SmoothingSpline s(x, y, 5, p);
    std::vector<double> out(y.size());
    for (std::size_t i = 0; i < y.size(); ++i) out[i] = s.value(x[i]);
    return out;
  };
  const double at_w0 = gain(spline_filter, dt, f0, 4000), below = gain(spline_filter, dt, 0.5 * f0, 4000),
               above = gain(spline_filter, dt, 2 * f0, 4000);
  std::printf("smoothing spline as a filter: gain %.4f at w0/2, %.4f at w0, %.4f at 2 w0 (memo: %.4f, 0.5, %.4f)\n", below,
              at_w0, above, 1.0 / (1.0 + std::pow(0.5, 6)), 1.0 / (1.0 + std::pow(2.0, 6)));
  EXPECT_NEAR(at_w0, 0.5, 0.002);
  EXPECT_NEAR(below, 1.0 / (1.0 + std::pow(0.5, 6)), 0.002);
  EXPECT_NEAR(above, 1.0 / (1.0 + std::pow(2.0, 6)), 0.002);
}

TEST(SmoothingSpline, HugeSmoothingTendsToTheLeastSquaresQuadratic) {
  std::vector<double> x, y;
  for (int i = 0; i < 30; ++i) x.push_back(i * 0.1), y.push_back(std::cos(3.0 * i * 0.1) + 0.1 * ((i * 7) % 5));
  Eigen::MatrixXd a(30, 3);
  Eigen::VectorXd b(30);
  for (int i = 0; i < 30; ++i) a(i, 0) = 1, a(i, 1) = x[i], a(i, 2) = x[i] * x[i], b(i) = y[i];
  const Eigen::Vector3d c = a.colPivHouseholderQr().solve(b);
  const SmoothingSpline s(x, y, 5, 1e12);
  for (int i = 0; i < 30; ++i) EXPECT_NEAR(s.value(x[i]), c(0) + c(1) * x[i] + c(2) * x[i] * x[i], 1e-6) << i;
}

TEST(CoordinatePreprocessing, SlowMotionKeepsItsDerivativesThroughPadFilterAndSplines) {
  // 0.5 Hz motions sampled at 120 Hz with 8-decimal time stamps (as arm26's .mot): padded, resampled, filtered at
  // 6 Hz (gain 1 - 3e-7 at 0.5 Hz), then differentiated. Reflected padding keeps value and slope across the ends
  // but flips the curvature, so:
  //  - q0 = 0.1 + 0.4 sin(pi t) (no curvature at t = 0 and t = 1) keeps speeds to 1e-4 and accelerations to 1e-3
  //    of their amplitude over the whole window;
  //  - q1 = 1.2 - 0.3 cos(pi t) (curvature at both ends) has accelerations wrong by their full size at the ends —
  //    OpenSim's results carry the same artefact — but right to 5e-4 in the middle fifth (0.4 .. 0.6 s).
  std::vector<double> t;
  for (int i = 0; i <= 120; ++i) t.push_back(std::round(i / 120.0 * 1e8) / 1e8);
  const double w = kPi;
  Eigen::MatrixXd q(121, 2);
  for (int i = 0; i <= 120; ++i) q(i, 0) = 0.4 * std::sin(w * t[i]) + 0.1, q(i, 1) = 1.2 - 0.3 * std::cos(w * t[i]);
  CoordinatePreprocessing options;
  options.lowpass_cutoff_hz = 6.0;
  for (DerivativeScheme scheme : {DerivativeScheme::analyze_tool, DerivativeScheme::inverse_dynamics_tool}) {
    options.derivatives = scheme;
    const CoordinateTrajectories r = preprocess_coordinates(t, q, options);
    ASSERT_EQ(r.time.size(), 241u);   // 121 + 2 * 60 padded samples, resampled on the same count
    EXPECT_DOUBLE_EQ(r.time.front(), -0.5);
    const std::size_t first = frame_at_or_before(r.time, 0.0), last = frame_at_or_before(r.time, 1.0);
    EXPECT_EQ(last - first, 120u);
    double eq = 0, ev = 0, ea = 0, ev_mid = 0, ea_mid = 0, ea_end = 0;
    for (std::size_t f = first; f <= last; ++f) {
      const double s = r.time[f];
      const auto row = static_cast<Eigen::Index>(f);
      eq = std::max(eq, std::abs(r.q(row, 0) - (0.4 * std::sin(w * s) + 0.1)));
      ev = std::max(ev, std::abs(r.qdot(row, 0) - 0.4 * w * std::cos(w * s)) / (0.4 * w));
      ea = std::max(ea, std::abs(r.qddot(row, 0) + 0.4 * w * w * std::sin(w * s)) / (0.4 * w * w));
      const double e1 = std::abs(r.qddot(row, 1) - 0.3 * w * w * std::cos(w * s)) / (0.3 * w * w);
      ea_end = std::max(ea_end, e1);
      if (s >= 0.4 && s <= 0.6) {
        ev_mid = std::max(ev_mid, std::abs(r.qdot(row, 1) - 0.3 * w * std::sin(w * s)) / (0.3 * w));
        ea_mid = std::max(ea_mid, e1);
      }
    }
    std::printf("0.5 Hz motion, %s: sine q %.2g rad, qdot %.2g, qddot %.2g; cosine (curved ends) qdot %.2g, qddot %.2g "
                "(0.4..0.6 s), qddot at the ends %.2g (relative)\n",
                scheme == DerivativeScheme::analyze_tool ? "analyze tool" : "inverse dynamics tool", eq, ev, ea, ev_mid,
                ea_mid, ea_end);
    EXPECT_LT(eq, 2e-6);
    EXPECT_LT(ev, 1e-4);
    EXPECT_LT(ea, 1e-3);
    EXPECT_LT(ev_mid, 1e-4);
    EXPECT_LT(ea_mid, 5e-4);
    EXPECT_GT(ea_end, 0.5);   // the padding artefact is there, as in OpenSim
  }
}

TEST(CoordinatePreprocessing, WithoutACutoffTheSamplesAreUsedAsGiven) {
  const auto t = sampled(50, 0.01, [](double s) { return s; });
  Eigen::MatrixXd q(50, 1);
  for (int i = 0; i < 50; ++i) q(i, 0) = 2.0 + 0.5 * t[i] - t[i] * t[i];
  const CoordinateTrajectories r = preprocess_coordinates(t, q);
  ASSERT_EQ(r.time, t);
  for (int i = 0; i < 50; ++i) {
    EXPECT_DOUBLE_EQ(r.q(i, 0), q(i, 0));
    EXPECT_NEAR(r.qdot(i, 0), 0.5 - 2 * t[i], 1e-9);
    EXPECT_NEAR(r.qddot(i, 0), -2.0, 1e-6);
  }
}

TEST(CoordinatePreprocessing, BadInputGetsAClearError) {
  const auto expect_error = [](auto&& f, const std::string& fragment) {
    try {
      f();
      ADD_FAILURE() << "no error; expected one mentioning '" << fragment << "'";
    } catch (const ModelError& e) {
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
  };
  const auto t = sampled(100, kDt, [](double s) { return s; });
  const auto x = sampled(100, kDt, [](double s) { return std::sin(s); });
  // Non-uniform steps: the plain filter refuses (the preprocessing resamples such data first, as OpenSim does).
  auto uneven = t;
  uneven[40] += 0.3 * kDt;
  expect_error([&] { lowpass_iir_series(uneven, x, kFc); }, "not uniformly sampled");
  expect_error([&] { lowpass_iir(std::vector<double>{1, 2, 3}, kDt, kFc); }, "at least 4");
  expect_error([&] { lowpass_iir(x, kDt, 60.0); }, "Nyquist");
  expect_error([&] { lowpass_iir(x, kDt, 75.0); }, "Nyquist");
  expect_error([&] { lowpass_iir(x, kDt, 0.0); }, "must be positive");
  auto with_nan = x;
  with_nan[17] = std::nan("");
  expect_error([&] { lowpass_iir(with_nan, kDt, kFc); }, "sample 17");
  expect_error([&] { SmoothingSpline(std::vector<double>{0, 1, 2, 3, 4}, std::vector<double>{0, 1, 0, 1, 0}); }, "at least 6");
  expect_error([&] { SmoothingSpline(std::vector<double>{0, 1, 1, 3, 4, 5}, std::vector<double>(6, 0.0)); }, "increase strictly");
  expect_error([&] { SmoothingSpline(t, x, 4); }, "degree 4");

  Eigen::MatrixXd q(100, 2);
  for (int i = 0; i < 100; ++i) q(i, 0) = x[static_cast<std::size_t>(i)], q(i, 1) = 0.5;
  const std::vector<std::string> names{"r_shoulder_elev", "r_elbow_flex"};
  CoordinatePreprocessing filtered;
  filtered.lowpass_cutoff_hz = kFc;
  Eigen::MatrixXd q_nan = q;
  q_nan(33, 1) = std::nan("");
  expect_error([&] { preprocess_coordinates(t, q_nan, filtered, names); }, "'r_elbow_flex' at frame 33");
  expect_error([&] { preprocess_coordinates(t, q_nan, {}, names); }, "'r_elbow_flex' at frame 33");
  filtered.lowpass_cutoff_hz = 61.0;
  expect_error([&] { preprocess_coordinates(t, q, filtered, names); }, "Nyquist");
  filtered.lowpass_cutoff_hz = 0.0;
  expect_error([&] { preprocess_coordinates(t, q, filtered, names); }, "must be positive");
  filtered.lowpass_cutoff_hz = kFc;
  expect_error([&] { preprocess_coordinates(std::span(t).first(3), q.topRows(3), filtered); }, "at least 4");
  expect_error([&] { preprocess_coordinates(std::span(t).first(5), q.topRows(5)); }, "at least 6");
  auto backwards = t;
  std::swap(backwards[10], backwards[11]);
  expect_error([&] { preprocess_coordinates(backwards, q, filtered); }, "frame 11");
}
