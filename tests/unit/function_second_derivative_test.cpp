// Function::second_derivative, which the joints' velocity-product terms (dynamics) rest on: exact for
// polynomials and for the cubics a SimmSpline reproduces, the derivative of derivative() inside spline segments,
// continuous across a spline's interior knots (a cubic spline is C²), zero along the straight extrapolation and
// for the piecewise-linear functions, scaled by a MultiplierFunction.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "cuffwatch/model/function.hpp"

using cuffwatch::model::Function;

namespace {

double below(double x) { return std::nextafter(x, -std::numeric_limits<double>::infinity()); }
double above(double x) { return std::nextafter(x, std::numeric_limits<double>::infinity()); }

// gait1018's knee translation spline (the tibia's x offset against knee_angle_r), the coupling whose second
// derivative enters the knee's Coriolis terms.
const std::vector<double> kKneeX = {-2.0944, -1.74533, -1.39626, -1.0472, -0.698132, -0.349066, -0.174533, 0.197344, 0.337395, 0.490178, 1.52146, 2.0944};
const std::vector<double> kKneeY = {-0.0032, 0.00179, 0.00411, 0.0041, 0.00212, -0.001, -0.0031, -0.005227, -0.005435, -0.005574, -0.005435, -0.00525};

}  // namespace

TEST(FunctionSecondDerivative, PolynomialIsExact) {
  const Function f = Function::polynomial({2.0, -3.0, 0.0, 1.0, -5.0});   // 2x⁴ − 3x³ + x − 5
  for (double x : {-2.0, -0.3, 0.0, 0.7, 1.9}) EXPECT_NEAR(f.second_derivative(x), 24.0 * x * x - 18.0 * x, 1e-12) << x;
  EXPECT_EQ(Function::polynomial({4.0, 1.0}).second_derivative(3.0), 0.0);   // a line
  EXPECT_EQ(Function::polynomial({7.0}).second_derivative(3.0), 0.0);        // a constant
  EXPECT_NEAR(Function::polynomial({1.5, 0.0, 0.0}).second_derivative(-8.0), 3.0, 1e-15);
}

TEST(FunctionSecondDerivative, SimmSplineOfACubicHasTheCubicsSecondDerivative) {
  // p = 0.7x³ − 1.2x² + 0.3x − 2, p'' = 4.2x − 2.4; a SimmSpline reproduces cubics exactly (its end rows fit
  // third divided differences), so its second derivative is the cubic's everywhere inside the knots.
  const auto p = [](double x) { return ((0.7 * x - 1.2) * x + 0.3) * x - 2.0; };
  for (const std::vector<double>& xs : {std::vector<double>{-1.5, -0.2, 0.9, 2.0}, std::vector<double>{-1.0, -0.7, -0.65, 0.1, 0.4, 1.1, 1.9, 2.3}}) {
    std::vector<double> ys;
    for (double x : xs) ys.push_back(p(x));
    const Function f = Function::simm_spline(xs, ys);
    for (std::size_t i = 0; i + 1 < xs.size(); ++i)
      for (double frac : {0.0, 0.21, 0.5, 0.93}) {
        const double x = xs[i] + frac * (xs[i + 1] - xs[i]);
        if (i == 0 && frac == 0.0) continue;   // the first knot belongs to the extrapolation
        EXPECT_NEAR(f.second_derivative(x), 4.2 * x - 2.4, 1e-8) << "n=" << xs.size() << " x=" << x;
      }
  }
}

TEST(FunctionSecondDerivative, SplineSecondDerivativeIsTheSlopeOfItsDerivative) {
  const Function f = Function::simm_spline(kKneeX, kKneeY);
  for (std::size_t i = 0; i + 1 < kKneeX.size(); ++i) {
    const double width = kKneeX[i + 1] - kKneeX[i], h = width * 1e-5;
    for (double frac : {0.1, 0.5, 0.9}) {
      const double x = kKneeX[i] + frac * width;
      const double fd = (f.derivative(x + h) - f.derivative(x - h)) / (2.0 * h);   // exact up to rounding for a cubic's derivative
      EXPECT_NEAR(f.second_derivative(x), fd, 1e-6 * (1.0 + std::abs(fd))) << "segment " << i << " x=" << x;
    }
  }
}

TEST(FunctionSecondDerivative, SplineIsTwiceContinuouslyDifferentiableAtInteriorKnots) {
  const Function f = Function::simm_spline(kKneeX, kKneeY);
  double scale = 0.0;
  for (double x : kKneeX) scale = std::max(scale, std::abs(f.second_derivative(above(x))));
  ASSERT_GT(scale, 1e-3);   // the spline really bends
  for (std::size_t i = 1; i + 1 < kKneeX.size(); ++i)
    EXPECT_NEAR(f.second_derivative(below(kKneeX[i])), f.second_derivative(above(kKneeX[i])), 1e-9 * scale) << "knot " << i;
}

TEST(FunctionSecondDerivative, StraightPiecesHaveNone) {
  const Function spline = Function::simm_spline(kKneeX, kKneeY);
  for (double x : {-5.0, kKneeX.front(), kKneeX.back(), 3.0}) EXPECT_EQ(spline.second_derivative(x), 0.0) << x;   // extrapolation lines
  EXPECT_EQ(Function::linear(2.0, 1.0).second_derivative(0.4), 0.0);
  EXPECT_EQ(Function::constant(3.0).second_derivative(0.4), 0.0);
  const Function pl = Function::piecewise_linear({0.0, 1.0, 3.0}, {0.0, 2.0, -1.0});
  for (double x : {-1.0, 0.5, 1.0, 2.0, 4.0}) EXPECT_EQ(pl.second_derivative(x), 0.0) << x;
}

TEST(FunctionSecondDerivative, MultiplierScalesTheInnerFunction) {
  const Function inner = Function::simm_spline(kKneeX, kKneeY);
  const Function f = Function::multiplier(-2.5, inner);
  for (double x : {-1.9, -0.5, 0.25, 1.0}) EXPECT_DOUBLE_EQ(f.second_derivative(x), -2.5 * inner.second_derivative(x)) << x;
  const Function nested = Function::multiplier(2.0, Function::multiplier(3.0, Function::polynomial({1.0, 0.0, 0.0})));
  EXPECT_NEAR(nested.second_derivative(0.7), 12.0, 1e-14);
}
