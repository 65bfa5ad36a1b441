// Scalar functions of one variable as OpenSim models use them (joint couplings, moving path points):
// Constant, LinearFunction, SimmSpline, NaturalCubicSpline, PolynomialFunction, PiecewiseLinearFunction
// and MultiplierFunction, each with its exact first derivative.
#pragma once

#include <memory>
#include <string>
#include <variant>
#include <vector>

namespace cuffwatch::model {

class Function {
 public:
  static Function constant(double value);
  // value = slope·x + intercept (OpenSim's LinearFunction coefficients are [slope, intercept]).
  static Function linear(double slope, double intercept);
  // Cubic spline through (x, y) with SIMM's end conditions (OpenSim's SimmSpline).
  static Function simm_spline(std::vector<double> x, std::vector<double> y);
  // OpenSim's NaturalCubicSpline (computed exactly as SimmSpline is, as OpenSim does).
  static Function natural_cubic_spline(std::vector<double> x, std::vector<double> y);
  // coefficients from the highest power down, as OpenSim's PolynomialFunction stores them.
  static Function polynomial(std::vector<double> coefficients_high_to_low);
  static Function piecewise_linear(std::vector<double> x, std::vector<double> y);
  static Function multiplier(double scale, Function inner);

  double value(double x) const;
  // y = x exactly (a LinearFunction with slope 1 and intercept 0).
  bool is_identity() const;
  double derivative(double x) const;
  // d²f/dx², exact (the joints' velocity-product terms need it); 0 where f is linear, including a spline's
  // straight extrapolation (from its end knots outwards); at an interior knot, that of the segment starting there.
  double second_derivative(double x) const;

  // A function's defining data, for writing it out (the product's model files) and building it again:
  // from_description(f.describe()) evaluates bit-identically to f (splines are refitted from their points by
  // the same code, so their coefficients come out the same).
  struct Description {
    std::string type;                   // the OpenSim name: Constant, LinearFunction, SimmSpline, ...
    std::vector<double> x, y;           // SimmSpline, NaturalCubicSpline, PiecewiseLinearFunction
    std::vector<double> coefficients;   // Constant {value}; LinearFunction {slope, intercept}; PolynomialFunction high to low
    double scale = 1.0;                 // MultiplierFunction
    std::shared_ptr<const Description> inner;   // MultiplierFunction
  };
  Description describe() const;
  // std::invalid_argument when the data make no function of that type (as the factories above say).
  static Function from_description(const Description& d);

 private:
  struct Constant { double v; };
  struct Linear { double slope, intercept; };
  // On [x_i, x_i+1]: a + b·t + c·t² + d·t³, t = x - x_i; `natural`: built as NaturalCubicSpline (same numbers).
  struct Spline { std::vector<double> x, a, b, c, d; bool natural = false; };
  struct Polynomial { std::vector<double> coefficients; };
  struct Piecewise { std::vector<double> x, y; };
  struct Multiplier { double scale; std::shared_ptr<const Function> inner; };
  using Kind = std::variant<Constant, Linear, Spline, Polynomial, Piecewise, Multiplier>;

  explicit Function(Kind k) : kind_(std::move(k)) {}
  Kind kind_;
};

}  // namespace cuffwatch::model
