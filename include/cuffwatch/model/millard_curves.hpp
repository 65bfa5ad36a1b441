// The Millard2012EquilibriumMuscle's curves as OpenSim builds them: smooth curves made of quintic Bézier
// "corner" segments between knots with given values and slopes, evaluated by inverting x(u) on the segment,
// extrapolated linearly outside their domain.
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

  double value(double x) const;
  double derivative(double x) const;
  double x_min() const { return segments_.front().x[0]; }
  double x_max() const { return segments_.back().x[5]; }

 private:
  struct Segment {
    std::array<double, 6> x, y;
  };
  double solve_u(const Segment& s, double x) const;
  std::vector<Segment> segments_;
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

SmoothCurve active_force_length_curve(const ActiveForceLengthParams& p);
SmoothCurve fiber_force_length_curve(const FiberForceLengthParams& p);
SmoothCurve tendon_force_length_curve(const TendonForceLengthParams& p);

}  // namespace cuffwatch::model
