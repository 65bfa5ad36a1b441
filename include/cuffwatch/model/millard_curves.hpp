// The Millard2012EquilibriumMuscle's curves as OpenSim builds them: smooth curves made of quintic Bézier
// "corner" segments between knots with given values and slopes, evaluated by inverting x(u) on the segment,
// extrapolated linearly outside their domain. The force-velocity curve is built here too.
#pragma once

#include <array>
#include <vector>

namespace cuffwatch::model {

class SmoothCurve {
 public:
  struct Knot {
    double x, y, slope;
  };
  // A segment between consecutive knots for each pair; `curviness` in [0, 1] (OpenSim scales it to 0.1 + 0.8 c).
  SmoothCurve(const std::vector<Knot>& knots, double curviness);
  // As above with one curviness per segment (the force-velocity curve bends differently on each side of 0).
  SmoothCurve(const std::vector<Knot>& knots, const std::vector<double>& curviness);

  double value(double x) const;
  double derivative(double x) const;
  double value(double x, double& dydx) const;   // both from one inversion of x(u): the equilibrium's inner loop
  // As value(x, dydx) with the polynomials evaluated by Estrin's scheme instead of Horner's: a shorter chain of
  // dependent operations (~15 % less time per call in a Newton iteration), the same values to a few ulps but not
  // bit for bit (static_equilibrium keeps Horner's where it must reproduce OpenSim's cold-start path exactly).
  double value_estrin(double x, double& dydx) const;
  double x_min() const { return segments_.front().x[0]; }
  double x_max() const { return segments_.back().x[5]; }
  std::vector<double> knots() const;            // x of every knot, ends included: where segments join

 private:
  // A quintic Bézier segment: control points of x(u) and y(u); the same polynomials in power form (Horner: a
  // third of the Bernstein form's work); and u with du/dx sampled at evenly spaced x, so that a cubic Hermite guess lands within ~1e-9 of
  // the root and one Newton step finishes the inversion (it took 2.5–3 evaluations of x(u) from a linear guess).
  // 64 samples (1.7 KB per segment): measured 0.6 µs less for live strain's 8 equilibria than 16, the same results
  // to 8e-11 relative (docs/performance.md, "Strain").
  static constexpr int kGuesses = 64;
  struct Segment {
    std::array<double, 6> x, y;
    // Power form about u = 0 for u ≤ ½ and about u = 1 beyond: exact at both ends (the knots), and |u − centre| ≤ ½.
    std::array<double, 6> x_at0, y_at0;         // x(u) = Σ x_at0[i] uⁱ
    std::array<double, 6> x_at1, y_at1;         // x(u) = Σ x_at1[i] (u − 1)ⁱ
    std::array<double, kGuesses + 1> u_at;       // u at x = x0 + k (x5 − x0) / kGuesses
    std::array<double, kGuesses + 1> dudx_at;    // du/dx there
  };
  const Segment& segment(double x) const;
  template <bool kEstrin>
  double evaluate(double x, double& dydx) const;   // value (Horner) or value_estrin
  static double solve_u(const Segment& s, double x, double guess, double* dxdu);   // dx/du at the answer, or NaN
  static double guess_u(const Segment& s, double x);
  static double x_of(const Segment& s, double u, double& dxdu);
  static double y_of(const Segment& s, double u, double& dydu);
  std::vector<Segment> segments_;
  std::vector<double> knot_x_;
  double y0_, slope0_, y1_, slope1_;
};

// Defaults as OpenSim's ActiveForceLengthCurve, FiberForceLengthCurve and TendonForceLengthCurve.
struct ActiveForceLengthParams {
  double min_norm_active_fiber_length = 0.4441;
  double transition_norm_fiber_length = 0.73;
  double max_norm_active_fiber_length = 1.8123;
  double shallow_ascending_slope = 0.8616;
  double minimum_value = 0.1;
};
struct FiberForceLengthParams {
  double strain_at_zero_force = 0.0;
  double strain_at_one_norm_force = 0.7;
  double stiffness_at_low_force = -1;       // < 0: OpenSim's default (0.2)
  double stiffness_at_one_norm_force = -1;  // < 0: 2 / (e1 − e0)
  double curviness = -1;                    // < 0: 0.75
};
struct TendonForceLengthParams {
  double strain_at_one_norm_force = 0.049;
  double stiffness_at_one_norm_force = -1;  // < 0: 1.375 / e0
  double norm_force_at_toe_end = -1;        // < 0: 2/3
  double curviness = -1;                    // < 0: 0.5
};

// OpenSim's ForceVelocityCurve (4.x property names and defaults). The curve passes through (−1, 0),
// (−0.9, ·), (0, 1), (0.9, ·), (1, fmaxE) of normalised fibre velocity v/(v_max·l_opt) (lengthening > 0)
// and is linear beyond ±1 with the slopes "at vmax".
struct ForceVelocityParams {
  double concentric_slope_at_vmax = 0.0;
  double concentric_slope_near_vmax = 0.25;
  double isometric_slope = 5.0;
  double eccentric_slope_at_vmax = 0.0;
  double eccentric_slope_near_vmax = 0.15;
  double max_eccentric_velocity_force_multiplier = 1.4;
  double concentric_curviness = 0.6;
  double eccentric_curviness = 0.9;
};

SmoothCurve active_force_length_curve(const ActiveForceLengthParams& p);
SmoothCurve fiber_force_length_curve(const FiberForceLengthParams& p);
SmoothCurve tendon_force_length_curve(const TendonForceLengthParams& p);
// std::invalid_argument (naming the parameter) when the parameters break OpenSim's checks in
// SmoothSegmentedFunctionFactory::createFiberForceVelocityCurve.
SmoothCurve force_velocity_curve(const ForceVelocityParams& p);

}  // namespace cuffwatch::model
