// Woltring's natural smoothing spline (GCVSPL), the spline behind OpenSim's GCVSpline and GCVSplineSet: values and
// derivatives of sampled coordinates, as OpenSim's analyses differentiate them to get speeds and accelerations.
#pragma once

#include <span>
#include <vector>

namespace cuffwatch::model {

// The natural spline s of odd degree 2m-1 with knots at the samples x_i that minimises
//     sum_i (y_i - s(x_i))^2 + p * integral (s^(m)(t))^2 dt
// (unit weights, as GCVSplineSet uses). p = 0 interpolates. "Natural": s is C^(2m-2), its derivatives of order
// m..2m-2 vanish at both end knots, and beyond them s is the polynomial of degree m-1 that continues it — so only
// polynomials of degree < m are reproduced exactly (for any p); higher ones only away from the ends.
// p is GCVSPL's own smoothing parameter: on uniform samples dt apart the spline acts as the zero-phase filter
// 1 / (1 + (w/w0)^(2m)), w0 = (p*dt)^(-1/(2m)) rad/s (Woltring's memo, quoted in OpenSim's Signal::SmoothSpline).
// The fit is done once in the constructor; evaluation is a binary search and one polynomial, no allocation.
class SmoothingSpline {
 public:
  // x strictly increasing and finite, at least 2m samples (6 for degree 5); degree 1, 3, 5 or 7; p >= 0.
  // Bad input throws ModelError naming the sample at fault.
  SmoothingSpline(std::span<const double> x, std::span<const double> y, int degree = 5, double smoothing = 0.0);

  int degree() const { return 2 * m_ - 1; }
  double smoothing() const { return p_; }
  const std::vector<double>& knots() const { return x_; }

  double value(double t) const { return derivative(t, 0); }
  // d^order s / dt^order at t (order >= 0). At a knot the right-hand interval is used (it matters only for the
  // discontinuous derivative of order 2m-1), as GCVSPL's splder does.
  double derivative(double t, int order) const;

 private:
  int m_ = 3;
  double p_ = 0.0;
  std::vector<double> x_;
  // Per interval i: 2m coefficients e_r of s = sum_r e_r u^r, u = (t - x_i)/(x_{i+1} - x_i).
  std::vector<double> coef_;
  // s^(k) at the first and last knot, k < m: the polynomial continuation beyond the ends.
  std::vector<double> left_, right_;
};

}  // namespace cuffwatch::model
