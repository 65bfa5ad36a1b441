// The model's scalar functions behave as a user of OpenSim expects: SimmSpline passes through every knot, is
// C1 across the knots, reproduces cubics exactly (its end conditions fit third divided differences) and
// extrapolates along the end slopes; the simple functions follow OpenSim's coefficient conventions; bad
// data is refused with std::invalid_argument.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "cuffwatch/model/function.hpp"

using cuffwatch::model::Function;

namespace {

struct Points {
  std::string name;
  std::vector<double> x, y;
};

// The data sets every spline property is checked on: n = 2, 3, 4, 7, 17 with uneven spacing, and the knee
// translation spline of gait1018 (n = 12) and a moving-point spline of it (n = 17, close knots).
std::vector<Points> data_sets() {
  std::vector<Points> sets;
  sets.push_back({"n2", {0.0, 1.5}, {1.0, -2.0}});
  sets.push_back({"n3", {-1.0, 0.3, 2.0}, {0.5, -1.0, 4.0}});
  sets.push_back({"n4", {0.0, 0.1, 0.5, 2.0}, {1.0, 3.0, -2.0, 0.5}});
  sets.push_back({"n7", {-3.0, -2.9, -1.0, 0.0, 0.05, 1.7, 4.0}, {0.2, -0.4, 1.3, 1.0, 0.9, -2.5, 3.0}});
  Points n17{"n17", {}, {}};
  double x = -4.0;
  for (int i = 0; i < 17; ++i) {
    n17.x.push_back(x);
    n17.y.push_back(std::cos(1.3 * x) + 0.1 * x * x - 0.5 * (i % 3));
    x += 0.05 + 0.4 * (1.0 + std::sin(2.7 * i));   // spacing between 0.05 and 0.85
  }
  sets.push_back(n17);
  sets.push_back({"knee_gait1018",
                  {-2.0944, -1.74533, -1.39626, -1.0472, -0.698132, -0.349066, -0.174533, 0.197344, 0.337395, 0.490178, 1.52146, 2.0944},
                  {-0.0032, 0.00179, 0.00411, 0.0041, 0.00212, -0.001, -0.0031, -0.005227, -0.005435, -0.005574, -0.005435, -0.00525}});
  // gait1018's rect_fem_r moving point (x): 17 knots, three of them within 0.00035 of each other.
  sets.push_back({"rect_fem_x_gait1018",
                  {-2.0944, -1.99997, -1.5708, -1.45752, -1.39626, -1.0472, -0.698132, -0.526391, -0.349066, -0.174533, 0,
                   0.00017453, 0.00034907, 0.0279253, 0.0872665, 0.174533, 2.0944},
                  {0.0155805, 0.0179938, 0.0275081, 0.0296564, 0.0307615, 0.0365695, 0.0422074, 0.0450902, 0.048391, 0.0534299,
                   0.0617576, 0.0617669, 0.0617762, 0.0633083, 0.066994, 0.0733035, 0.0573481}});
  return sets;
}

double max_abs(const std::vector<double>& v) {
  double m = 0.0;
  for (double a : v) m = std::max(m, std::abs(a));
  return m;
}

double below(double x) { return std::nextafter(x, -std::numeric_limits<double>::infinity()); }
double above(double x) { return std::nextafter(x, std::numeric_limits<double>::infinity()); }

}  // namespace

// ---- SimmSpline ---------------------------------------------------------------------------------

TEST(ModelFunctionSimmSpline, InterpolatesEveryKnotExactly) {
  for (const auto& s : data_sets()) {
    const Function f = Function::simm_spline(s.x, s.y);
    for (std::size_t i = 0; i < s.x.size(); ++i)
      EXPECT_LT(std::abs(f.value(s.x[i]) - s.y[i]), 1e-12) << s.name << " knot " << i << " x=" << s.x[i];
  }
}

TEST(ModelFunctionSimmSpline, ValueAndSlopeAreContinuousAcrossInteriorKnots) {
  for (const auto& s : data_sets()) {
    const Function f = Function::simm_spline(s.x, s.y);
    // Scales for the relative tolerance: the data's size, and the size of the slopes at the knots.
    std::vector<double> slopes;
    for (double xi : s.x) slopes.push_back(f.derivative(xi));
    const double value_scale = std::max(max_abs(s.y), 1e-300), slope_scale = std::max(max_abs(slopes), 1e-300);
    for (std::size_t i = 1; i + 1 < s.x.size(); ++i) {
      const double xi = s.x[i];
      // One ulp either side: the left and right segments' polynomials at the knot.
      const double left = f.value(below(xi)), right = f.value(above(xi)), at = f.value(xi);
      EXPECT_LE(std::abs(left - right), 1e-9 * value_scale) << s.name << " value jumps at knot " << i;
      EXPECT_LE(std::abs(left - at), 1e-9 * value_scale) << s.name << " knot " << i;
      const double dleft = f.derivative(below(xi)), dright = f.derivative(above(xi));
      EXPECT_LE(std::abs(dleft - dright), 1e-9 * slope_scale)
          << s.name << " slope jumps at knot " << i << ": " << dleft << " vs " << dright;
    }
  }
}

TEST(ModelFunctionSimmSpline, DerivativeMatchesCentralDifferenceInsideSegments) {
  for (const auto& s : data_sets()) {
    const Function f = Function::simm_spline(s.x, s.y);
    for (std::size_t i = 0; i + 1 < s.x.size(); ++i) {
      const double width = s.x[i + 1] - s.x[i];
      const double h = std::min(1e-6, width / 100.0);
      for (double frac : {0.1, 0.37, 0.5, 0.81, 0.9}) {
        const double x = s.x[i] + frac * width;
        const double fd = (f.value(x + h) - f.value(x - h)) / (2.0 * h);
        EXPECT_NEAR(f.derivative(x), fd, 1e-6) << s.name << " segment " << i << " x=" << x;
      }
    }
  }
}

TEST(ModelFunctionSimmSpline, ReproducesCubicsExactly) {
  const auto p = [](double x) { return ((0.7 * x - 1.2) * x + 0.3) * x - 2.0; };
  const auto dp = [](double x) { return (2.1 * x - 2.4) * x + 0.3; };
  const std::vector<std::vector<double>> knot_sets = {
      {-1.5, -0.2, 0.9, 2.0},                              // n = 4, the fewest for a cubic
      {-1.5, -1.4, 0.0, 0.35, 2.0},                        // n = 5, uneven
      {-1.0, -0.7, -0.65, 0.1, 0.4, 1.1, 1.2, 1.9, 2.3},   // n = 9
  };
  for (const auto& xs : knot_sets) {
    std::vector<double> ys;
    for (double x : xs) ys.push_back(p(x));
    const Function f = Function::simm_spline(xs, ys);
    for (std::size_t i = 0; i + 1 < xs.size(); ++i)
      for (double frac : {0.13, 0.5, 0.77}) {
        const double x = xs[i] + frac * (xs[i + 1] - xs[i]);
        EXPECT_NEAR(f.value(x), p(x), 1e-10) << "n=" << xs.size() << " x=" << x;
        EXPECT_NEAR(f.derivative(x), dp(x), 1e-9) << "n=" << xs.size() << " x=" << x;
      }
    // The end slopes are the cubic's.
    EXPECT_NEAR(f.derivative(xs.front()), dp(xs.front()), 1e-9);
    EXPECT_NEAR(f.derivative(xs.back()), dp(xs.back()), 1e-9);
  }
}

TEST(ModelFunctionSimmSpline, ThreePointsGiveTheParabolaThroughThem) {
  const std::vector<double> x = {-1.0, 0.3, 2.0}, y = {0.5, -1.0, 4.0};
  // Lagrange form of the parabola through the three points.
  const auto q = [&](double t) {
    double v = 0.0;
    for (int i = 0; i < 3; ++i) {
      double l = 1.0;
      for (int j = 0; j < 3; ++j)
        if (j != i) l *= (t - x[j]) / (x[i] - x[j]);
      v += y[i] * l;
    }
    return v;
  };
  const auto dq = [&](double t) { return (q(t + 1e-4) - q(t - 1e-4)) / 2e-4; };   // exact for a parabola
  const Function f = Function::simm_spline(x, y);
  for (double t : {-0.9, -0.5, 0.0, 0.3, 0.6, 1.2, 1.99}) {
    EXPECT_NEAR(f.value(t), q(t), 1e-10) << "x=" << t;
    EXPECT_NEAR(f.derivative(t), dq(t), 1e-8) << "x=" << t;
  }
}

TEST(ModelFunctionSimmSpline, TwoPointsGiveAStraightLine) {
  const Function f = Function::simm_spline({0.5, 2.5}, {1.0, -3.0});   // slope -2
  for (double t : {-1.0, 0.5, 0.9, 1.5, 2.2, 2.5, 4.0}) {
    EXPECT_NEAR(f.value(t), 1.0 - 2.0 * (t - 0.5), 1e-12) << "x=" << t;
    EXPECT_NEAR(f.derivative(t), -2.0, 1e-12) << "x=" << t;
  }
}

TEST(ModelFunctionSimmSpline, ExtrapolatesLinearlyAlongTheEndSlopes) {
  for (const auto& s : data_sets()) {
    const Function f = Function::simm_spline(s.x, s.y);
    const double x0 = s.x.front(), xn = s.x.back();
    // The end slopes as the one-sided limits from inside the range.
    const double s0 = f.derivative(above(x0)), sn = f.derivative(below(xn));
    for (double d : {1e-3, 0.5, 3.0, 100.0}) {
      EXPECT_NEAR(f.value(x0 - d), s.y.front() - d * s0, 1e-10 * (1.0 + d)) << s.name << " below by " << d;
      EXPECT_NEAR(f.value(xn + d), s.y.back() + d * sn, 1e-10 * (1.0 + d)) << s.name << " above by " << d;
      EXPECT_NEAR(f.derivative(x0 - d), s0, 1e-9 * std::max(1.0, std::abs(s0))) << s.name;
      EXPECT_NEAR(f.derivative(xn + d), sn, 1e-9 * std::max(1.0, std::abs(sn))) << s.name;
    }
  }
  // For a cubic the end slopes are the cubic's own, so the extrapolation is its tangent line.
  const auto p = [](double x) { return ((0.7 * x - 1.2) * x + 0.3) * x - 2.0; };
  const auto dp = [](double x) { return (2.1 * x - 2.4) * x + 0.3; };
  const std::vector<double> xs = {-1.5, -0.2, 0.4, 0.9, 2.0};
  std::vector<double> ys;
  for (double x : xs) ys.push_back(p(x));
  const Function f = Function::simm_spline(xs, ys);
  EXPECT_NEAR(f.value(-2.5), p(-1.5) - 1.0 * dp(-1.5), 1e-9);
  EXPECT_NEAR(f.value(5.0), p(2.0) + 3.0 * dp(2.0), 1e-9);
  EXPECT_NEAR(f.derivative(-2.5), dp(-1.5), 1e-9);
  EXPECT_NEAR(f.derivative(5.0), dp(2.0), 1e-9);
}

TEST(ModelFunctionSimmSpline, NaturalCubicSplineIsComputedAsSimmSplineIs) {
  const auto s = data_sets().back();
  const Function a = Function::simm_spline(s.x, s.y), b = Function::natural_cubic_spline(s.x, s.y);
  for (double t = -3.0; t <= 3.0; t += 0.0137) {
    EXPECT_EQ(a.value(t), b.value(t)) << t;
    EXPECT_EQ(a.derivative(t), b.derivative(t)) << t;
  }
}

// ---- the simple functions ---------------------------------------------------------------------

TEST(ModelFunction, LinearCoefficientsAreSlopeThenIntercept) {
  const Function f = Function::linear(2.5, -1.0);
  EXPECT_DOUBLE_EQ(f.value(0.0), -1.0);
  EXPECT_DOUBLE_EQ(f.value(2.0), 4.0);
  EXPECT_DOUBLE_EQ(f.derivative(-7.0), 2.5);
  EXPECT_TRUE(Function::linear(1.0, 0.0).is_identity());
  EXPECT_FALSE(Function::linear(1.0, 0.1).is_identity());
  EXPECT_FALSE(Function::linear(0.5, 0.0).is_identity());
  EXPECT_FALSE(Function::constant(1.0).is_identity());
}

TEST(ModelFunction, PolynomialCoefficientsAreHighestPowerFirst) {
  const Function f = Function::polynomial({2.0, -3.0, 1.0});   // 2x² − 3x + 1
  for (double x : {-2.0, -0.5, 0.0, 0.5, 1.0, 3.0}) {
    EXPECT_DOUBLE_EQ(f.value(x), 2 * x * x - 3 * x + 1) << x;
    EXPECT_DOUBLE_EQ(f.derivative(x), 4 * x - 3) << x;
  }
  const Function cubic = Function::polynomial({1.0, 0.0, 0.0, -8.0});   // x³ − 8
  EXPECT_DOUBLE_EQ(cubic.value(2.0), 0.0);
  EXPECT_DOUBLE_EQ(cubic.derivative(2.0), 12.0);
  const Function c = Function::polynomial({4.0});   // a constant
  EXPECT_DOUBLE_EQ(c.value(9.0), 4.0);
  EXPECT_DOUBLE_EQ(c.derivative(9.0), 0.0);
}

TEST(ModelFunction, PiecewiseLinearInterpolatesAndExtrapolatesAlongEndSegments) {
  const Function f = Function::piecewise_linear({0.0, 1.0, 3.0}, {0.0, 2.0, -2.0});
  EXPECT_DOUBLE_EQ(f.value(0.0), 0.0);
  EXPECT_DOUBLE_EQ(f.value(0.25), 0.5);
  EXPECT_DOUBLE_EQ(f.value(1.0), 2.0);
  EXPECT_DOUBLE_EQ(f.value(2.0), 0.0);
  EXPECT_DOUBLE_EQ(f.value(3.0), -2.0);
  EXPECT_DOUBLE_EQ(f.derivative(0.5), 2.0);
  EXPECT_DOUBLE_EQ(f.derivative(2.5), -2.0);
  // Outside: the first and last segments continued.
  EXPECT_DOUBLE_EQ(f.value(-1.0), -2.0);
  EXPECT_DOUBLE_EQ(f.derivative(-1.0), 2.0);
  EXPECT_DOUBLE_EQ(f.value(4.0), -4.0);
  EXPECT_DOUBLE_EQ(f.derivative(4.0), -2.0);
}

TEST(ModelFunction, MultiplierScalesValueAndDerivative) {
  const Function inner = Function::simm_spline({-1.0, 0.0, 0.5, 2.0}, {1.0, 0.0, 0.3, -1.0});
  const Function f = Function::multiplier(1.14724, inner);
  for (double x : {-3.0, -0.5, 0.25, 1.0, 2.0, 5.0}) {
    EXPECT_DOUBLE_EQ(f.value(x), 1.14724 * inner.value(x)) << x;
    EXPECT_DOUBLE_EQ(f.derivative(x), 1.14724 * inner.derivative(x)) << x;
  }
  const Function nested = Function::multiplier(-2.0, Function::multiplier(0.5, Function::linear(3.0, 1.0)));
  EXPECT_DOUBLE_EQ(nested.value(1.0), -4.0);
  EXPECT_DOUBLE_EQ(nested.derivative(1.0), -3.0);
}

TEST(ModelFunction, ConstantHasZeroDerivative) {
  const Function f = Function::constant(-0.0032);
  for (double x : {-1e6, -1.0, 0.0, 3.0, 1e6}) {
    EXPECT_DOUBLE_EQ(f.value(x), -0.0032);
    EXPECT_EQ(f.derivative(x), 0.0);
  }
}

// ---- invalid data -------------------------------------------------------------------------------

TEST(ModelFunction, InvalidPointDataIsRefused) {
  using Maker = std::function<Function(std::vector<double>, std::vector<double>)>;
  const std::vector<std::pair<std::string, Maker>> makers = {
      {"SimmSpline", Function::simm_spline},
      {"NaturalCubicSpline", Function::natural_cubic_spline},
      {"PiecewiseLinearFunction", Function::piecewise_linear},
  };
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  const std::vector<std::tuple<std::string, std::vector<double>, std::vector<double>>> bad = {
      {"x decreasing", {0.0, 2.0, 1.0, 3.0}, {0.0, 1.0, 2.0, 3.0}},
      {"x repeated", {0.0, 1.0, 1.0, 3.0}, {0.0, 1.0, 2.0, 3.0}},
      {"x reversed (n=2)", {1.0, 0.0}, {0.0, 1.0}},
      {"x longer than y", {0.0, 1.0, 2.0}, {0.0, 1.0}},
      {"y longer than x", {0.0, 1.0}, {0.0, 1.0, 2.0}},
      {"one point", {0.0}, {1.0}},
      {"no points", {}, {}},
      {"NaN in x", {0.0, nan, 2.0, 3.0}, {0.0, 1.0, 2.0, 3.0}},
      {"NaN in x (first)", {nan, 1.0, 2.0}, {0.0, 1.0, 2.0}},
      {"NaN in y", {0.0, 1.0, 2.0, 3.0}, {0.0, 1.0, nan, 3.0}},
      {"infinite y", {0.0, 1.0, 2.0}, {0.0, inf, 2.0}},
      {"infinite x", {0.0, 1.0, inf}, {0.0, 1.0, 2.0}},
  };
  for (const auto& [type, make] : makers)
    for (const auto& [what, x, y] : bad) EXPECT_THROW(make(x, y), std::invalid_argument) << type << ": " << what;
  EXPECT_THROW(Function::polynomial({}), std::invalid_argument);
}
