// Wrapping a straight path segment over one wrap surface, with OpenSim's semantics: each function takes
// the segment's two points in the wrap object's frame and returns the tangent points and the length on the
// surface (docs/model.md, "Wrapping", says which of OpenSim's quirks are kept and why).
#pragma once

#include "cuffwatch/model/model.hpp"

namespace cuffwatch::model {

enum class WrapCode {
  no_wrap = 0,        // the segment stays straight
  inside_radius = 1,  // an end point lies inside the surface: no wrap
  wrapped = 2,        // a candidate wrap (used when it lengthens the path least)
  mandatory = 3,      // the segment must wrap here
};

struct WrapResult {
  WrapCode code = WrapCode::no_wrap;
  Vec3 r1 = Vec3::Zero(), r2 = Vec3::Zero();   // tangent points in the wrap frame (r1 on p1's side)
  double length = 0.0;                         // on the surface (OpenSim reports a long-way sphere wrap as negative)
  bool valid = false;                          // a wrap was found (OpenSim: non-empty wrap points)
};

WrapResult wrap_sphere(const WrapObject& object, const Vec3& p1, const Vec3& p2);
// `single_wrap`: the path has exactly one PathWrap; OpenSim then skips the cylinder's tangent-point sliding.
WrapResult wrap_cylinder(const WrapObject& object, const Vec3& p1, const Vec3& p2, bool single_wrap);
WrapResult wrap_ellipsoid(const WrapObject& object, const PathWrap& wrap, const Vec3& p1, const Vec3& p2);

// Dispatch on the object's shape (a torus is refused: not used by any supported model).
WrapResult wrap_segment(const WrapObject& object, const PathWrap& wrap, const Vec3& p1, const Vec3& p2, bool single_wrap);

}  // namespace cuffwatch::model
