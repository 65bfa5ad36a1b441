// The pose grid of DESIGN.md §3: the authors' np.arange nodes, C-order indices [AR][PE][SE], the documented
// nearest-node rule (ties to the lower node, clamped beyond the ends), validation with errors naming the axis,
// and the degree/radian edge conversion in the core's θ = [PE, SE, AR] order.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/common/pose_grid.hpp"

using namespace cuffwatch::common;
using ::testing::HasSubstr;

namespace {

TEST(PoseGrid, StandardGridIsTheAuthorsArangeGrid) {
  // ../shared/opensim-reference/README.md: AR = −90 + 4i, PE = −20 + 4j, SE = 4k; upper bounds 102, 160, 144 excluded.
  const PoseGrid g = PoseGrid::standard();
  EXPECT_EQ(g.ar.count, 48);
  EXPECT_EQ(g.pe.count, 45);
  EXPECT_EQ(g.se.count, 36);
  EXPECT_EQ(g.size(), 48u * 45u * 36u);
  EXPECT_EQ(g.ar.node(0), -90.0);
  EXPECT_EQ(g.ar.last_deg(), 98.0);
  EXPECT_EQ(g.pe.node(0), -20.0);
  EXPECT_EQ(g.pe.last_deg(), 156.0);
  EXPECT_EQ(g.se.node(0), 0.0);
  EXPECT_EQ(g.se.last_deg(), 140.0);
  for (int i = 0; i < g.ar.count; ++i) EXPECT_EQ(g.ar.node(i), -90.0 + 4 * i);
}

TEST(PoseGrid, IndicesAreCOrderArPeSe) {
  const PoseGrid g;
  EXPECT_EQ(g.index(0, 0, 0), 0u);
  EXPECT_EQ(g.index(0, 0, 1), 1u);
  EXPECT_EQ(g.index(0, 1, 0), 36u);
  EXPECT_EQ(g.index(1, 0, 0), 45u * 36u);
  EXPECT_EQ(g.index(47, 44, 35), g.size() - 1);
  std::size_t expected = 0;   // every node, in the order numpy's C order visits them
  for (int i = 0; i < g.ar.count; ++i)
    for (int j = 0; j < g.pe.count; ++j)
      for (int k = 0; k < g.se.count; ++k) ASSERT_EQ(g.index(i, j, k), expected++);
  EXPECT_EQ(g.pose(22, 17, 25), (GridPose{-2.0, 48.0, 100.0}));
}

TEST(PoseGrid, IndexOutsideTheGridIsAClearError) {
  const PoseGrid g;
  for (auto [i, j, k] : {std::tuple{48, 0, 0}, {0, 45, 0}, {0, 0, 36}, {-1, 0, 0}}) {
    try {
      (void)g.index(i, j, k);
      ADD_FAILURE() << "no error for " << i << "," << j << "," << k;
    } catch (const Error& e) {
      EXPECT_THAT(e.what(), HasSubstr("outside the pose grid (48 x 45 x 36)"));
    }
  }
  EXPECT_THROW((void)g.pose(0, -1, 0), Error);
}

TEST(PoseGrid, NearestNodeOfEveryNodeIsItself) {
  const PoseGrid g;
  for (int i = 0; i < g.ar.count; ++i)
    for (int j = 0; j < g.pe.count; ++j)
      for (int k = 0; k < g.se.count; ++k) {
        const GridPose p = g.pose(i, j, k);
        ASSERT_EQ(g.nearest_node(p.ar_deg, p.pe_deg, p.se_deg), (GridNode{i, j, k, false}));
      }
}

TEST(PoseGrid, NearestNodeSnapsTiesDownAndClampsBeyondTheEnds) {
  const PoseGrid g;
  // The seed's route at AR −2° (issue 5, "Must show" 4): PE 50° lies half-way between 48° and 52° -> 48° (lower);
  // SE 110° half-way between 108° and 112° -> 108°.
  EXPECT_EQ(g.nearest_node(-2, 50, 110), (GridNode{22, 17, 27, false}));
  EXPECT_EQ(g.nearest_node(0, 50.01, 109.99), (GridNode{22, 18, 27, false}));   // AR 0 -> −2 (tie, lower)
  EXPECT_EQ(g.nearest_node(1.9, 49.99, 0.1), (GridNode{23, 17, 0, false}));
  // Beyond the last node: the end node and the flag; at the end node exactly: no flag.
  EXPECT_EQ(g.nearest_node(98, 156, 140), (GridNode{47, 44, 35, false}));
  EXPECT_EQ(g.nearest_node(98.5, 100, 100), (GridNode{47, 30, 25, true}));
  EXPECT_EQ(g.nearest_node(0, -21, 100), (GridNode{22, 0, 25, true}));
  EXPECT_EQ(g.nearest_node(0, 100, std::numeric_limits<double>::infinity()), (GridNode{22, 30, 35, true}));
  EXPECT_EQ(g.nearest_node(-1e9, 100, 100).i_ar, 0);
  EXPECT_THROW((void)g.nearest_node(0, std::nan(""), 0), Error);
}

TEST(PoseGrid, ValidationNamesTheAxisAndTheFault) {
  const PoseAxis ok{0, 4, 10};
  const auto message = [](PoseAxis ar, PoseAxis pe, PoseAxis se) -> std::pair<std::string, std::string> {
    try {
      PoseGrid g(ar, pe, se);
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::invalid_input);
      return {e.field(), e.what()};
    }
    return {"", "no error"};
  };
  EXPECT_EQ(message({0, 0, 10}, ok, ok).first, "grid.ar");
  EXPECT_THAT(message({0, 0, 10}, ok, ok).second, HasSubstr("step_deg must be a finite number > 0"));
  EXPECT_EQ(message(ok, {0, -4, 10}, ok).first, "grid.pe");
  EXPECT_EQ(message(ok, ok, {0, std::nan(""), 10}).first, "grid.se");
  EXPECT_THAT(message(ok, {0, 4, 1}, ok).second, HasSubstr("count must be at least 2 (got 1)"));
  EXPECT_THAT(message(ok, ok, {std::numeric_limits<double>::infinity(), 4, 3}).second, HasSubstr("start_deg must be finite"));
  EXPECT_EQ(message(ok, ok, ok).second, "no error");
  PoseGrid hand_made;   // public axes edited by hand are caught by validate()
  hand_made.se.count = 0;
  EXPECT_THROW(hand_made.validate(), Error);
}

TEST(PoseGrid, DegreesAtTheEdgeRadiansInTheCoreInThetaOrder) {
  const GridPose p{-90, 45, 180};
  const Eigen::Vector3d theta = to_theta_rad(p);   // [PE, SE, AR]
  EXPECT_DOUBLE_EQ(theta[0], M_PI / 4);
  EXPECT_DOUBLE_EQ(theta[1], M_PI);
  EXPECT_DOUBLE_EQ(theta[2], -M_PI / 2);
  const GridPose back = from_theta_rad(theta);
  EXPECT_NEAR(back.ar_deg, -90, 1e-12);
  EXPECT_NEAR(back.pe_deg, 45, 1e-12);
  EXPECT_NEAR(back.se_deg, 180, 1e-12);
  EXPECT_DOUBLE_EQ(rad_to_deg(deg_to_rad(37.5)), 37.5);
}

}  // namespace
