// Wrap surfaces against closed-form cases (issue: model core 1/2, item 4): a path over a sphere, over a
// cylinder (OpenSim's construction: circle tangents slid onto the plane through both points and the apex,
// then a helix), an ellipsoid degenerate to a sphere, quadrant restrictions, and the no-wrap cases.
#include <gtest/gtest.h>

#include <numbers>

#include "cuffwatch/model/wrapping.hpp"

using namespace cuffwatch::model;

namespace {

WrapObject sphere(double r, const char* quadrant_axis = nullptr, int sign = 1) {
  WrapObject o;
  o.shape = WrapShape::sphere;
  o.radius = r;
  if (quadrant_axis) o.quadrant_axis = *quadrant_axis - 'x', o.quadrant_sign = sign;
  return o;
}
WrapObject cylinder(double r, double length, const char* quadrant_axis = nullptr, int sign = 1) {
  WrapObject o = sphere(r, quadrant_axis, sign);
  o.shape = WrapShape::cylinder;
  o.length = length;
  return o;
}

// Two points (−d, h, z1), (d, h, z2) around a circle of radius R about the z axis, wrapping on the +y side:
// horizontal tangent length and the arc angle between the tangent points.
struct Planar {
  double tangent, theta;
};
Planar planar(double R, double d, double h) {
  const double rho = std::hypot(d, h), phi2 = std::atan2(h, d), a = std::acos(R / rho);
  return {std::sqrt(rho * rho - R * R), std::numbers::pi - 2 * phi2 - 2 * a};
}

double total(const WrapResult& w, const Vec3& p1, const Vec3& p2) { return (p1 - w.r1).norm() + w.length + (w.r2 - p2).norm(); }

}  // namespace

TEST(Wrapping, SphereClosedForm) {
  const double R = 0.02, d = 0.05, h = 0.008;
  const Vec3 p1(-d, h, 0), p2(d, h, 0);
  const WrapResult w = wrap_sphere(sphere(R), p1, p2);
  ASSERT_TRUE(w.valid);
  EXPECT_EQ(w.code, WrapCode::wrapped);
  const Planar e = planar(R, d, h);
  EXPECT_NEAR(w.length, R * e.theta, 1e-12);
  EXPECT_NEAR(total(w, p1, p2), 2 * e.tangent + R * e.theta, 1e-12);
  EXPECT_NEAR(w.r1.norm(), R, 1e-12);
  EXPECT_GT(w.r1.y(), 0);   // over the side the straight line passes
  // Tangency: the straight piece is perpendicular to the radius.
  EXPECT_NEAR((p1 - w.r1).dot(w.r1), 0, 1e-12);
}

TEST(Wrapping, SphereWrapsOnlyWhenTheSegmentCrossesIt) {
  const WrapObject s = sphere(0.02);
  EXPECT_EQ(wrap_sphere(s, Vec3(-0.05, 0.021, 0), Vec3(0.05, 0.021, 0)).code, WrapCode::no_wrap);   // the line misses
  EXPECT_EQ(wrap_sphere(s, Vec3(-0.05, 0.01, 0), Vec3(-0.03, 0.01, 0)).code, WrapCode::no_wrap);   // the segment stops short
  EXPECT_EQ(wrap_sphere(s, Vec3(-0.01, 0.0, 0), Vec3(0.05, 0.01, 0)).code, WrapCode::inside_radius);
  // A quadrant does not make a sphere wrap a segment that misses it.
  EXPECT_EQ(wrap_sphere(sphere(0.02, "y", -1), Vec3(-0.05, 0.03, 0), Vec3(0.05, 0.03, 0)).code, WrapCode::no_wrap);
}

TEST(Wrapping, SphereQuadrantForcesTheOtherSide) {
  const double R = 0.02, d = 0.05, h = 0.008;
  const Vec3 p1(-d, h, 0), p2(d, h, 0);
  // Quadrant -y: both points lie on +y, so the path must go round the -y side.
  const WrapResult w = wrap_sphere(sphere(R, "y", -1), p1, p2);
  ASSERT_TRUE(w.valid);
  EXPECT_LT(w.r1.y(), 0);
  EXPECT_LT(w.r2.y(), 0);
  const Planar e = planar(R, d, -h);   // mirrored geometry: going round the far side
  EXPECT_NEAR(total(w, p1, p2), 2 * e.tangent + R * e.theta, 1e-12);
  // Quadrant +y: the natural side is allowed and the wrap is mandatory.
  EXPECT_EQ(wrap_sphere(sphere(R, "y", +1), p1, p2).code, WrapCode::mandatory);
}

TEST(Wrapping, CylinderInAPlanePerpendicularToItsAxisIsACircleWrap) {
  const double R = 0.015, d = 0.04, h = 0.005;
  const Vec3 p1(-d, h, 0.001), p2(d, h, 0.001);
  const WrapResult w = wrap_cylinder(cylinder(R, 0.1), p1, p2, true);
  ASSERT_TRUE(w.valid);
  EXPECT_EQ(w.code, WrapCode::mandatory);
  const Planar e = planar(R, d, h);
  EXPECT_NEAR(total(w, p1, p2), 2 * e.tangent + R * e.theta, 1e-12);
}

TEST(Wrapping, CylinderHelixFollowsOpenSimsConstruction) {
  // Points at different heights: OpenSim slides the circle tangent points along the axis onto the plane through
  // both points and the apex (here z = (c/d)·x by symmetry), then joins them by a helix.
  const double R = 0.015, d = 0.04, h = 0.005, c = 0.02;
  const Vec3 p1(-d, h, -c), p2(d, h, c);
  const WrapResult w = wrap_cylinder(cylinder(R, 0.2), p1, p2, true);
  ASSERT_TRUE(w.valid);
  const Planar e = planar(R, d, h);
  EXPECT_NEAR(w.r1.z(), c / d * w.r1.x(), 1e-12);
  EXPECT_NEAR(w.r2.z(), c / d * w.r2.x(), 1e-12);
  EXPECT_NEAR(std::hypot(w.r1.x(), w.r1.y()), R, 1e-12);
  EXPECT_NEAR(w.length, std::hypot(R * e.theta, w.r2.z() - w.r1.z()), 1e-12);
  // Close to, but not the same as, the geodesic (the unrolled straight line).
  const double geodesic = std::hypot(2 * e.tangent + R * e.theta, 2 * c);
  EXPECT_NEAR(total(w, p1, p2), geodesic, 0.01 * geodesic);
  EXPECT_GE(total(w, p1, p2), geodesic - 1e-12);
}

TEST(Wrapping, CylinderQuadrantWrapsTheLongWayRound) {
  // Quadrant -y with both points on +y and the line clear of the cylinder: OpenSim still wraps, round -y.
  const double R = 0.015, d = 0.04, h = 0.03;
  const Vec3 p1(-d, h, 0.001), p2(d, h, 0.001);
  const WrapResult w = wrap_cylinder(cylinder(R, 0.1, "y", -1), p1, p2, true);
  ASSERT_TRUE(w.valid);
  EXPECT_EQ(w.code, WrapCode::wrapped);
  EXPECT_LT(w.r1.y(), 0);
  EXPECT_LT(w.r2.y(), 0);
  // Around the far side: the arc is the complement of the near-side tangents' arc.
  const double rho = std::hypot(d, h), a = std::acos(R / rho), phi2 = std::atan2(h, d);
  const double tangent = std::sqrt(rho * rho - R * R);
  const double arc = std::numbers::pi + 2 * phi2 - 2 * a;   // from p1's far tangent point round through -y
  EXPECT_NEAR(total(w, p1, p2), 2 * tangent + R * arc, 1e-9);
  // Without the quadrant the same points do not wrap.
  EXPECT_EQ(wrap_cylinder(cylinder(R, 0.1), p1, p2, true).code, WrapCode::no_wrap);
  // A cylinder shorter than where the tangent points land does not wrap.
  EXPECT_EQ(wrap_cylinder(cylinder(R, 0.1), Vec3(-d, 0.005, 0.2), Vec3(d, 0.005, 0.2), true).code, WrapCode::no_wrap);
}

TEST(Wrapping, EllipsoidDegenerateToASphereMatchesTheSphere) {
  const double R = 0.02;
  WrapObject e;
  e.shape = WrapShape::ellipsoid;
  e.dimensions = Vec3(R, R, R);
  PathWrap pw;
  for (const char* method : {"hybrid", "midpoint", "axial"}) {
    pw.method = method;
    for (const auto& [p1, p2] : {std::pair{Vec3(-0.05, 0.008, 0.001), Vec3(0.05, 0.008, -0.002)},
                                 std::pair{Vec3(-0.03, 0.004, 0.02), Vec3(0.04, -0.002, -0.01)}}) {
      const WrapResult s = wrap_sphere(sphere(R), p1, p2);
      const WrapResult w = wrap_ellipsoid(e, pw, p1, p2);
      ASSERT_TRUE(s.valid && w.valid) << method;
      EXPECT_EQ(w.code, WrapCode::mandatory);
      // OpenSim's ellipsoid path is a polyline of ≤ 1 mm chords and its tangent points converge to ~1e-4 in
      // normalised units, so it agrees with the exact sphere to a few micrometres, not to rounding.
      EXPECT_NEAR(total(w, p1, p2), total(s, p1, p2), 2e-5) << method;
      EXPECT_NEAR(w.r1.norm(), R, 2e-5) << method;
    }
  }
  EXPECT_EQ(wrap_ellipsoid(e, pw, Vec3(-0.05, 0.03, 0), Vec3(0.05, 0.03, 0)).code, WrapCode::no_wrap);
  EXPECT_EQ(wrap_ellipsoid(e, pw, Vec3(-0.01, 0, 0), Vec3(0.05, 0.03, 0)).code, WrapCode::inside_radius);
}
