#include "cuffwatch/rmr/activation_bounds.hpp"

#include <algorithm>

namespace cuffwatch::rmr {

ActivationBounds activation_bounds(double a, double dt, double tau_act, double tau_deact, double a_min) {
  const double rate = 0.5 + 1.5 * a;
  ActivationBounds b;
  b.lower = std::clamp(a - a * rate * dt / tau_deact, a_min, 1.0);
  b.upper = std::clamp(a + (1.0 - a) * dt / (tau_act * rate), a_min, 1.0);
  return b;
}

}  // namespace cuffwatch::rmr
