// Wrapping a straight path segment over one wrap surface, with OpenSim's semantics: each function takes
// the segment's two points in the wrap object's frame and returns the tangent points and the length on the
// surface (docs/model.md, "Wrapping", says which of OpenSim's quirks are kept and why).
#pragma once

#include <Eigen/Core>
#include <unsupported/Eigen/AutoDiff>

#include "cuffwatch/model/model.hpp"

namespace cuffwatch::model {

enum class WrapCode {
  no_wrap = 0,        // the segment stays straight
  inside_radius = 1,  // an end point lies inside the surface: no wrap
  wrapped = 2,        // a candidate wrap (used when it lengthens the path least)
  mandatory = 3,      // the segment must wrap here
};

template <typename S>
struct BasicWrapResult {
  WrapCode code = WrapCode::no_wrap;
  Eigen::Matrix<S, 3, 1> r1 = Eigen::Matrix<S, 3, 1>::Zero(), r2 = Eigen::Matrix<S, 3, 1>::Zero();   // tangent points in the wrap frame (r1 on p1's side)
  S length = S(0.0);                          // on the surface (OpenSim reports a long-way sphere wrap as negative)
  bool valid = false;                         // a wrap was found (OpenSim: non-empty wrap points)
  // The algorithm's discrete choices (ellipsoid: polyline points and tangent-solver steps). Where it changes
  // between two poses the length steps slightly, as OpenSim's does: derivatives hold between such events.
  int discrete = 0;
};
using WrapResult = BasicWrapResult<double>;

// The wraps are templates over the scalar so that one code path gives both the numbers and their exact
// derivatives: with dual numbers every operation carries its derivative forward (Eigen's AutoDiff), through the
// iterations as they run, so the derivative is that of the function actually computed — what moment arms need
// (r = −∂l/∂q). WrapDual carries the derivatives with respect to the six inputs (p1, p2 in the wrap frame);
// WrapDualN<N> any N directions the caller seeds, e.g. d/dq of a path with at most N coordinates (geometry_path.cpp),
// so that a path with few columns pays for few. Instantiated for double, WrapDualN<4> and WrapDual.
template <int N>
using WrapDualN = Eigen::AutoDiffScalar<Eigen::Matrix<double, N, 1>>;
using WrapDual = WrapDualN<6>;
// How many directions a scalar carries (0 for double).
template <typename S>
inline constexpr int wrap_dual_width = 0;
template <int N>
inline constexpr int wrap_dual_width<WrapDualN<N>> = N;
template <typename S>
using WrapVec3 = Eigen::Matrix<S, 3, 1>;

template <typename S>
BasicWrapResult<S> wrap_sphere(const WrapObject& object, const WrapVec3<S>& p1, const WrapVec3<S>& p2);
// `single_wrap`: the path has exactly one PathWrap; OpenSim then skips the cylinder's tangent-point sliding.
// (With dual numbers the cylinder is solved on the values and differentiated in closed form: wrap_cylinder.cpp.)
template <typename S>
BasicWrapResult<S> wrap_cylinder(const WrapObject& object, const WrapVec3<S>& p1, const WrapVec3<S>& p2, bool single_wrap);
template <typename S>
BasicWrapResult<S> wrap_ellipsoid(const WrapObject& object, const PathWrap& wrap, const WrapVec3<S>& p1, const WrapVec3<S>& p2);
// The hybrid method's fan (part of wrap_ellipsoid, OpenSim's WrapEllipsoid): the sum over k = 1 … 298 of the unit
// vectors from q_k = r1 + (k/300)·d to their closest points on the ellipsoid of semi-axes s (a point whose Newton
// does not converge contributes from the origin, as in OpenSim); with dual numbers also its derivative through r1
// and d (s held constant). On its own so that tests can check it sample by sample: wrap_ellipsoid.cpp solves it in
// vector lanes with shortcuts. Instantiated for double and WrapDual. `portable`: by the four-lane versions of its
// loops (AVX2 and older processors) whatever the processor, instead of the version it picks (eight lanes with
// AVX-512): every version gives the same bits, which the tests check by comparing the two.
template <typename S>
WrapVec3<S> ellipsoid_fan_sum(const WrapVec3<S>& semi_axes, const WrapVec3<S>& r1, const WrapVec3<S>& d, bool portable = false);

// Dispatch on the object's shape (a torus is refused: not used by any supported model).
template <typename S>
BasicWrapResult<S> wrap_segment(const WrapObject& object, const PathWrap& wrap, const WrapVec3<S>& p1, const WrapVec3<S>& p2,
                                bool single_wrap);

// The scalar's value (a double stays itself; a dual number gives its value part).
inline double scalar_value(double x) { return x; }
template <int N>
inline double scalar_value(const WrapDualN<N>& x) { return x.value(); }

}  // namespace cuffwatch::model
