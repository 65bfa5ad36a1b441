// Dual numbers of any width through the wraps (wrapping.hpp): a narrow dual seeded with N directions of the six
// inputs carries the same values and the six-wide derivatives along those directions — what derivative mode relies
// on when it seeds a path's few columns directly (geometry_path.cpp).
#include <gtest/gtest.h>

#include "cuffwatch/model/wrapping.hpp"

using namespace cuffwatch::model;

namespace {

using Wide = WrapDual;
using Narrow = WrapDualN<4>;

// The wrap with six-wide duals on the inputs, and with four-wide duals seeded with `seed` (6 × 4: d(p1, p2)/d(lane)).
void expect_narrow_matches_wide(const WrapObject& o, const PathWrap& pw, const Vec3& x1, const Vec3& x2, bool single_wrap,
                                const Eigen::Matrix<double, 6, 4>& seed) {
  WrapVec3<Wide> w1, w2;
  WrapVec3<Narrow> n1, n2;
  for (int i = 0; i < 3; ++i) {
    w1[i] = Wide(x1[i], 6, i), w2[i] = Wide(x2[i], 6, 3 + i);
    n1[i] = Narrow(x1[i], seed.row(i).transpose()), n2[i] = Narrow(x2[i], seed.row(3 + i).transpose());
  }
  const BasicWrapResult<Wide> wide = wrap_segment<Wide>(o, pw, w1, w2, single_wrap);
  const BasicWrapResult<Narrow> narrow = wrap_segment<Narrow>(o, pw, n1, n2, single_wrap);
  ASSERT_TRUE(wide.valid && narrow.valid);
  EXPECT_EQ(narrow.code, wide.code);
  EXPECT_EQ(narrow.discrete, wide.discrete);
  // The values are the same operations on the same numbers: equal, not close.
  EXPECT_EQ(narrow.length.value(), wide.length.value());
  const Eigen::Vector4d dlength = seed.transpose() * wide.length.derivatives();
  EXPECT_GT(dlength.head<3>().lpNorm<Eigen::Infinity>(), 1e-3);   // (the directions do move the wrap)
  EXPECT_LT((narrow.length.derivatives() - dlength).lpNorm<Eigen::Infinity>(), 1e-12);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(narrow.r1[i].value(), wide.r1[i].value());
    EXPECT_EQ(narrow.r2[i].value(), wide.r2[i].value());
    EXPECT_LT((narrow.r1[i].derivatives() - seed.transpose() * wide.r1[i].derivatives()).lpNorm<Eigen::Infinity>(), 1e-12);
    EXPECT_LT((narrow.r2[i].derivatives() - seed.transpose() * wide.r2[i].derivatives()).lpNorm<Eigen::Infinity>(), 1e-12);
  }
}

Eigen::Matrix<double, 6, 4> some_directions() {
  Eigen::Matrix<double, 6, 4> seed;
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c < 4; ++c) seed(r, c) = 0.1 * ((3 * r + 5 * c) % 7) - 0.3 + (c == 3 ? 0.0 : 0.05 * r);
  seed.col(3).setZero();   // an unused lane stays zero
  return seed;
}

}  // namespace

TEST(WrapDualWidth, EllipsoidNarrowDualsCarryTheSeededDirections) {
  WrapObject e;
  e.shape = WrapShape::ellipsoid;
  e.dimensions = Vec3(0.03, 0.02, 0.025);
  PathWrap pw;
  for (const char* method : {"hybrid", "midpoint", "axial"}) {
    pw.method = method;
    SCOPED_TRACE(method);
    // Across the long axis (the axial candidate) and obliquely (the fan's blend).
    expect_narrow_matches_wide(e, pw, Vec3(-0.06, 0.011, 0.004), Vec3(0.05, 0.012, -0.003), false, some_directions());
    expect_narrow_matches_wide(e, pw, Vec3(-0.04, 0.035, 0.02), Vec3(0.04, -0.015, -0.01), false, some_directions());
  }
  e.quadrant_axis = 1, e.quadrant_sign = -1;   // mirrored to the other side
  pw.method = "hybrid";
  expect_narrow_matches_wide(e, pw, Vec3(-0.06, 0.011, 0.004), Vec3(0.05, 0.012, -0.003), false, some_directions());
}

TEST(WrapDualWidth, CylinderNarrowDualsCarryTheSeededDirections) {
  WrapObject c;
  c.shape = WrapShape::cylinder;
  c.radius = 0.02;
  c.length = 0.2;
  const PathWrap pw;
  for (bool single_wrap : {true, false}) {
    SCOPED_TRACE(single_wrap);
    expect_narrow_matches_wide(c, pw, Vec3(-0.05, 0.01, 0.01), Vec3(0.05, 0.012, -0.02), single_wrap, some_directions());
  }
}
