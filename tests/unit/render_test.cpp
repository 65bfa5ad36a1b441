// Rendering of map slices (issue 5, "Rendering"): the PNG decodes to the documented size, a hot cell and a cold
// cell get different colours, zones are drawn, a fixed scale makes slices comparable, and the float32 block
// for the browser round-trips the values; bad options are refused.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/maps/render.hpp"
#include "cuffwatch/maps/synthetic_maps.hpp"

using namespace cuffwatch::maps;
using cuffwatch::common::Error;

namespace {

cv::Mat decode(const std::string& png) {
  const std::vector<std::uint8_t> buf(png.begin(), png.end());
  return cv::imdecode(buf, cv::IMREAD_COLOR);
}

// Pixel at the centre of grid cell (i_pe, j_se): the layout render.cpp documents (margins 46 left, 36 top; SE up).
cv::Vec3b cell_colour(const cv::Mat& img, const MapSlice& s, int cell_px, int i_pe, int j_se) {
  return img.at<cv::Vec3b>(36 + (s.se_count - 1 - j_se) * cell_px + cell_px / 2, 46 + i_pe * cell_px + cell_px / 2);
}

int distance(cv::Vec3b a, cv::Vec3b b) {
  return std::abs(a[0] - b[0]) + std::abs(a[1] - b[1]) + std::abs(a[2] - b[2]);
}

}  // namespace

TEST(RenderTest, PngDecodesToThePlotPlusMarginsAndHotDiffersFromCold) {
  const MapSlice s = sample(shared_control_map());   // 45 × 36 standard axes; peak 5 % at PE 40°, SE 90°
  RenderOptions o;
  o.title = "M*  AR -2 deg  passive";
  const std::string png = render_slice_png(s, o);
  ASSERT_GE(png.size(), 8u);
  EXPECT_EQ(0, std::memcmp(png.data(), "\x89PNG\r\n\x1a\n", 8));
  const cv::Mat img = decode(png);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, 46 + 45 * 8 + 92);
  EXPECT_EQ(img.rows, 36 + 36 * 8 + 38);
  const cv::Vec3b hot = cell_colour(img, s, 8, 15, 22);   // PE 40°, SE 88°: near the peak
  const cv::Vec3b cold = cell_colour(img, s, 8, 44, 0);   // PE 156°, SE 0°: ~0 %
  EXPECT_GT(distance(hot, cold), 200) << "hot " << hot << " cold " << cold;
}

TEST(RenderTest, FixedScaleMakesEqualValuesEqualColoursAcrossSlices) {
  const MapSlice a = flat_slice(1.0), b = sample(shared_control_map());
  RenderOptions o;
  o.scale_min = 0.0;
  o.scale_max = 5.0;
  o.show_zones = false;
  const cv::Mat ia = decode(render_slice_png(a, o)), ib = decode(render_slice_png(b, o));
  // Find a cell of M* whose value is ~1 %: it must look like the flat 1 % slice under the same scale.
  int best_i = 0, best_j = 0;
  for (int i = 0; i < b.pe_count; ++i)
    for (int j = 0; j < b.se_count; ++j)
      if (std::abs(b.at(i, j) - 1.0) < std::abs(b.at(best_i, best_j) - 1.0)) best_i = i, best_j = j;
  ASSERT_LT(std::abs(b.at(best_i, best_j) - 1.0), 0.02);
  EXPECT_LE(distance(cell_colour(ia, a, 8, best_i, best_j), cell_colour(ib, b, 8, best_i, best_j)), 12);
  // Without the fixed scale the flat slice is drawn at the bottom of its own range: a different colour.
  RenderOptions auto_scale;
  auto_scale.show_zones = false;
  const cv::Mat ia_auto = decode(render_slice_png(a, auto_scale));
  EXPECT_GT(distance(cell_colour(ia_auto, a, 8, best_i, best_j), cell_colour(ib, b, 8, best_i, best_j)), 30);
}

TEST(RenderTest, ZonesAreOutlined) {
  const MapSlice s = sample(shared_control_map());
  RenderOptions with, without;
  without.show_zones = false;
  const cv::Mat a = decode(render_slice_png(s, with)), b = decode(render_slice_png(s, without));
  // The outline passes through the right end of the zone's ellipse (on this 4° grid compute_zones grows M*'s 1σ
  // ellipse to hold every unsafe cell): pixels near that point change when zones are drawn.
  const ZoneSet zs = compute_zones(s);
  ASSERT_EQ(zs.zones.size(), 1u);
  const ZoneEllipse& e = zs.zones[0].ellipse;
  ASSERT_NEAR(e.angle_deg, 0.0, 1e-6);
  const int x = 46 + static_cast<int>((e.centre_pe_deg + e.semi_axis_a_deg + 20.0) / 4.0 * 8) + 4;
  const int y = 36 + static_cast<int>((35 - e.centre_se_deg / 4.0) * 8) + 4;
  int changed = 0;
  for (int dy = -3; dy <= 3; ++dy)
    for (int dx = -3; dx <= 3; ++dx) changed += distance(a.at<cv::Vec3b>(y + dy, x + dx), b.at<cv::Vec3b>(y + dy, x + dx)) > 60;
  EXPECT_GT(changed, 3);
}

TEST(RenderTest, Float32BlockRoundTripsTheValues) {
  const MapSlice s = sample(random_gaussian_map(7, 4));
  const SliceF32 f = slice_f32(s, {.element = "cuff", .ar_deg = -2.0, .activation = std::nullopt});
  const auto h = nlohmann::json::parse(f.header);
  EXPECT_EQ(h["format"], "cuffwatch-slice-f32");
  EXPECT_EQ(h["dtype"], "<f4");
  EXPECT_EQ(h["pe"]["count"], 45);
  EXPECT_EQ(h["se"]["count"], 36);
  EXPECT_EQ(h["bytes"], f.data.size());
  EXPECT_TRUE(h["activation"].is_null());
  ASSERT_EQ(f.data.size(), s.values.size() * 4);
  for (std::size_t n = 0; n < s.values.size(); ++n) {
    const auto* p = reinterpret_cast<const std::uint8_t*>(f.data.data() + 4 * n);
    const std::uint32_t bits = p[0] | (p[1] << 8) | (p[2] << 16) | (std::uint32_t(p[3]) << 24);   // little-endian
    float v;
    std::memcpy(&v, &bits, 4);
    ASSERT_EQ(v, static_cast<float>(s.values[n])) << n;
  }
}

TEST(RenderTest, SliceOfAMapTakesThatArAndLevel) {
  ScalarMap m(cuffwatch::common::PoseGrid::standard(), {}, {"tendon_strain", "percent", "cuff", "max", "", {}});
  for (int i = 0; i < m.grid.ar.count; ++i)
    for (int j = 0; j < m.grid.pe.count; ++j)
      for (int k = 0; k < m.grid.se.count; ++k) m.set(i, j, k, 100.0 * i + 10.0 * j + k);
  const MapSlice s = slice_of(m, 22);
  EXPECT_EQ(s.at(3, 5), 2200.0 + 30.0 + 5.0);
  EXPECT_THROW(slice_of(m, 48), MapError);
}

TEST(RenderTest, BadOptionsAreRefused) {
  const MapSlice s = flat_slice(1.0);
  RenderOptions o;
  o.cell_px = 0;
  EXPECT_THROW(render_slice_png(s, o), Error);
  RenderOptions scale;
  scale.scale_min = 3.0;
  scale.scale_max = 1.0;
  EXPECT_THROW(render_slice_png(s, scale), Error);
  MapSlice bad = s;
  bad.values[5] = std::nan("");
  EXPECT_THROW(render_slice_png(bad), Error);
}
