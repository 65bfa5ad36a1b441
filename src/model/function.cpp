#include "cuffwatch/model/function.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace cuffwatch::model {
namespace {

constexpr double kTinyInterval = 1e-7;   // SIMM floors every interval at this width (TINY_NUMBER)

// The segment k with x[k] <= t <= x[k+1] (t inside the range).
std::size_t segment(const std::vector<double>& x, double t) {
  auto it = std::upper_bound(x.begin(), x.end(), t);
  std::size_t k = it == x.begin() ? 0 : static_cast<std::size_t>(it - x.begin()) - 1;
  return std::min(k, x.size() - 2);
}

void check_xy(const std::vector<double>& x, const std::vector<double>& y, const char* what) {
  if (x.size() != y.size()) throw std::invalid_argument(std::string(what) + ": x and y differ in length");
  if (x.size() < 2) throw std::invalid_argument(std::string(what) + ": needs at least two points");
  for (std::size_t i = 0; i < x.size(); ++i)
    if (!std::isfinite(x[i]) || !std::isfinite(y[i])) throw std::invalid_argument(std::string(what) + ": a point is not finite");
  for (std::size_t i = 1; i < x.size(); ++i)
    if (!(x[i] > x[i - 1])) throw std::invalid_argument(std::string(what) + ": x must increase strictly");
}

}  // namespace

Function Function::constant(double v) { return Function(Constant{v}); }
Function Function::linear(double slope, double intercept) { return Function(Linear{slope, intercept}); }

Function Function::simm_spline(std::vector<double> x, std::vector<double> y) {
  check_xy(x, y, "SimmSpline");
  const std::size_t n = x.size();
  Spline s{x, y, std::vector<double>(n), std::vector<double>(n), std::vector<double>(n), false};
  auto h = [&](std::size_t i, std::size_t j) { return std::max(kTinyInterval, x[i] - x[j]); };
  if (n == 2) {
    s.b[0] = s.b[1] = (y[1] - y[0]) / h(1, 0);
    return Function(std::move(s));
  }
  // Tridiagonal system for the second-derivative-like unknowns sigma_i (Forsythe, Malcolm & Moler):
  // diag[i]·σ_i + off[i-1]·σ_{i-1} + off[i]·σ_{i+1} = Δ_i − Δ_{i-1}, Δ_i the slope of interval i; the end rows
  // match the third derivative to third divided differences of the data.
  std::vector<double> off(n), diag(n), rhs(n), slope(n);
  for (std::size_t i = 0; i + 1 < n; ++i) {
    off[i] = h(i + 1, i);
    slope[i] = (y[i + 1] - y[i]) / off[i];
  }
  for (std::size_t i = 1; i + 1 < n; ++i) {
    diag[i] = 2.0 * (off[i - 1] + off[i]);
    rhs[i] = slope[i] - slope[i - 1];
  }
  diag[0] = -off[0];
  diag[n - 1] = -off[n - 2];
  rhs[0] = rhs[n - 1] = 0.0;
  if (n > 3) {
    const double d31 = h(3, 1), d20 = h(2, 0), d1 = h(n - 1, n - 3), d2 = h(n - 2, n - 4), d30 = h(3, 0), d3 = h(n - 1, n - 4);
    rhs[0] = (rhs[2] / d31 - rhs[1] / d20) * off[0] * off[0] / d30;
    rhs[n - 1] = -(rhs[n - 2] / d1 - rhs[n - 3] / d2) * off[n - 2] * off[n - 2] / d3;
  }
  for (std::size_t i = 1; i < n; ++i) {
    const double t = off[i - 1] / diag[i - 1];
    diag[i] -= t * off[i - 1];
    rhs[i] -= t * rhs[i - 1];
  }
  std::vector<double> sigma(n);
  sigma[n - 1] = rhs[n - 1] / diag[n - 1];
  for (std::size_t k = n - 1; k-- > 0;) sigma[k] = (rhs[k] - off[k] * sigma[k + 1]) / diag[k];

  for (std::size_t i = 0; i + 1 < n; ++i) {
    s.b[i] = slope[i] - off[i] * (sigma[i + 1] + 2.0 * sigma[i]);
    s.c[i] = 3.0 * sigma[i];
    s.d[i] = (sigma[i + 1] - sigma[i]) / off[i];
  }
  s.b[n - 1] = slope[n - 2] + off[n - 2] * (sigma[n - 2] + 2.0 * sigma[n - 1]);
  s.c[n - 1] = 3.0 * sigma[n - 1];
  s.d[n - 1] = s.d[n - 2];
  return Function(std::move(s));
}

// OpenSim's NaturalCubicSpline computes its coefficients with the same algorithm as SimmSpline (the end
// rows match third divided differences; despite the name, the ends are not "natural"): reproduce that.
Function Function::natural_cubic_spline(std::vector<double> x, std::vector<double> y) {
  check_xy(x, y, "NaturalCubicSpline");
  Function f = simm_spline(std::move(x), std::move(y));
  std::get<Spline>(f.kind_).natural = true;   // same numbers; the name is kept for writing the function out
  return f;
}

Function Function::polynomial(std::vector<double> c) {
  if (c.empty()) throw std::invalid_argument("PolynomialFunction: no coefficients");
  return Function(Polynomial{std::move(c)});
}

Function Function::piecewise_linear(std::vector<double> x, std::vector<double> y) {
  check_xy(x, y, "PiecewiseLinearFunction");
  return Function(Piecewise{std::move(x), std::move(y)});
}

Function Function::multiplier(double scale, Function inner) {
  return Function(Multiplier{scale, std::make_shared<const Function>(std::move(inner))});
}

bool Function::is_identity() const {
  const auto* l = std::get_if<Linear>(&kind_);
  return l && l->slope == 1.0 && l->intercept == 0.0;
}

double Function::value(double t) const {
  struct V {
    double t;
    double operator()(const Constant& f) const { return f.v; }
    double operator()(const Linear& f) const { return f.slope * t + f.intercept; }
    double operator()(const Spline& s) const {
      // Outside the points: the straight line along the end slope (as SIMM and OpenSim do).
      if (t <= s.x.front()) return s.a.front() + (t - s.x.front()) * s.b.front();
      if (t >= s.x.back()) return s.a.back() + (t - s.x.back()) * s.b.back();
      const std::size_t k = segment(s.x, t);
      const double dx = t - s.x[k];
      return s.a[k] + dx * (s.b[k] + dx * (s.c[k] + dx * s.d[k]));
    }
    double operator()(const Polynomial& p) const {
      double v = 0.0;
      for (double c : p.coefficients) v = v * t + c;
      return v;
    }
    double operator()(const Piecewise& p) const {
      const std::size_t k = t <= p.x.front() ? 0 : t >= p.x.back() ? p.x.size() - 2 : segment(p.x, t);
      const double slope = (p.y[k + 1] - p.y[k]) / (p.x[k + 1] - p.x[k]);
      return p.y[k] + slope * (t - p.x[k]);
    }
    double operator()(const Multiplier& m) const { return m.scale * m.inner->value(t); }
  };
  return std::visit(V{t}, kind_);
}

double Function::derivative(double t) const {
  struct D {
    double t;
    double operator()(const Constant&) const { return 0.0; }
    double operator()(const Linear& f) const { return f.slope; }
    double operator()(const Spline& s) const {
      if (t <= s.x.front()) return s.b.front();
      if (t >= s.x.back()) return s.b.back();
      const std::size_t k = segment(s.x, t);
      const double dx = t - s.x[k];
      return s.b[k] + dx * (2.0 * s.c[k] + 3.0 * dx * s.d[k]);
    }
    double operator()(const Polynomial& p) const {
      double v = 0.0;
      const std::size_t n = p.coefficients.size();
      for (std::size_t i = 0; i + 1 < n; ++i) v = v * t + p.coefficients[i] * static_cast<double>(n - 1 - i);
      return v;
    }
    double operator()(const Piecewise& p) const {
      const std::size_t k = t <= p.x.front() ? 0 : t >= p.x.back() ? p.x.size() - 2 : segment(p.x, t);
      return (p.y[k + 1] - p.y[k]) / (p.x[k + 1] - p.x[k]);
    }
    double operator()(const Multiplier& m) const { return m.scale * m.inner->derivative(t); }
  };
  return std::visit(D{t}, kind_);
}

double Function::second_derivative(double t) const {
  struct D2 {
    double t;
    double operator()(const Constant&) const { return 0.0; }
    double operator()(const Linear&) const { return 0.0; }
    double operator()(const Spline& s) const {
      if (t <= s.x.front() || t >= s.x.back()) return 0.0;   // the straight extrapolation, as value() has it
      const std::size_t k = segment(s.x, t);
      return 2.0 * s.c[k] + 6.0 * s.d[k] * (t - s.x[k]);
    }
    double operator()(const Polynomial& p) const {
      double v = 0.0;
      const std::size_t n = p.coefficients.size();
      for (std::size_t i = 0; i + 2 < n; ++i) {
        const double power = static_cast<double>(n - 1 - i);
        v = v * t + p.coefficients[i] * power * (power - 1.0);
      }
      return v;
    }
    double operator()(const Piecewise&) const { return 0.0; }
    double operator()(const Multiplier& m) const { return m.scale * m.inner->second_derivative(t); }
  };
  return std::visit(D2{t}, kind_);
}

Function::Description Function::describe() const {
  Description d;
  struct W {
    Description& d;
    void operator()(const Constant& f) const { d.type = "Constant", d.coefficients = {f.v}; }
    void operator()(const Linear& f) const { d.type = "LinearFunction", d.coefficients = {f.slope, f.intercept}; }
    void operator()(const Spline& s) const { d.type = s.natural ? "NaturalCubicSpline" : "SimmSpline", d.x = s.x, d.y = s.a; }
    void operator()(const Polynomial& p) const { d.type = "PolynomialFunction", d.coefficients = p.coefficients; }
    void operator()(const Piecewise& p) const { d.type = "PiecewiseLinearFunction", d.x = p.x, d.y = p.y; }
    void operator()(const Multiplier& m) const {
      d.type = "MultiplierFunction", d.scale = m.scale, d.inner = std::make_shared<const Description>(m.inner->describe());
    }
  };
  std::visit(W{d}, kind_);
  return d;
}

Function Function::from_description(const Description& d) {
  // The coefficients checked to number n; returns them.
  auto coefficients = [&](std::size_t n) -> const std::vector<double>& {
    if (d.coefficients.size() != n)
      throw std::invalid_argument(d.type + ": expected " + std::to_string(n) + " coefficients, found " + std::to_string(d.coefficients.size()));
    return d.coefficients;
  };
  if (d.type == "Constant") return constant(coefficients(1)[0]);
  if (d.type == "LinearFunction") return linear(coefficients(2)[0], coefficients(2)[1]);
  if (d.type == "SimmSpline") return simm_spline(d.x, d.y);
  if (d.type == "NaturalCubicSpline") return natural_cubic_spline(d.x, d.y);
  if (d.type == "PolynomialFunction") return polynomial(d.coefficients);
  if (d.type == "PiecewiseLinearFunction") return piecewise_linear(d.x, d.y);
  if (d.type == "MultiplierFunction") {
    if (!d.inner) throw std::invalid_argument("MultiplierFunction: no inner function");
    return multiplier(d.scale, from_description(*d.inner));
  }
  throw std::invalid_argument("unknown function type '" + d.type + "'");
}

}  // namespace cuffwatch::model
