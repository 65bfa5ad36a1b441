// Zones on map slices (issue 5, "Zones" and "Maps besides the model's"): the shared-control seed's map M*,
// recall on random and two-bump maps, the exact closest contour point, the distance field and bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <limits>
#include <numbers>
#include <random>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/maps/synthetic_maps.hpp"
#include "cuffwatch/maps/zones.hpp"

using namespace cuffwatch::maps;
using cuffwatch::common::Error;

namespace {

// M* on a 0.5° grid over the pose grid's PE/SE range (fine enough to see the 1σ ellipse to half a degree).
SliceAxes fine_axes() { return {-20.0, 0.5, 353, 0.0, 0.5, 289}; }

// Seed 003 §2.2 [D]: on M*'s 1σ ellipse the strain is A·e^(−1/2).
const double contour_strain = 5.0 * std::exp(-0.5);  // 3.0327 %

double mahalanobis(double pe, double se) { return std::hypot((pe - 40.0) / 35.0, (se - 90.0) / 25.0); }

// Every cell above `unsafe` lies strictly inside some zone ellipse.
int uncovered_unsafe_cells(const ZoneSet& z) {
  int missed = 0;
  for (int i = 0; i < z.slice.pe_count; ++i)
    for (int j = 0; j < z.slice.se_count; ++j) {
      if (!(z.slice.at(i, j) > z.thresholds.unsafe)) continue;
      bool in = false;
      for (const Zone& zone : z.zones) in = in || inside(zone.ellipse, z.slice.pe_deg(i), z.slice.se_deg(j));
      missed += !in;
    }
  return missed;
}

template <class F>
void expect_invalid(F&& f, const std::string& field) {
  try {
    f();
    ADD_FAILURE() << "expected an invalid_input error on " << field;
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), cuffwatch::common::ErrorKind::invalid_input);
    EXPECT_EQ(e.field(), field) << e.what();
    EXPECT_FALSE(std::string(e.what()).empty());
  }
}

}  // namespace

TEST(SyntheticMaps, SharedControlMapHasTheSeedsValues) {
  // Seed 003 §6 claim 1 (4 decimals given: tolerance 1e-4).
  const GaussianMap m = shared_control_map();
  EXPECT_NEAR(m.value(40, 90), 5.0, 1e-4);
  EXPECT_NEAR(m.value(75, 90), 3.0327, 1e-4);
  EXPECT_NEAR(m.value(80, 60), 1.2667, 1e-4);
  EXPECT_NEAR(m.value(100, 90), 1.1503, 1e-4);
  EXPECT_NEAR(m.value(90, 90), 1.8022, 1e-4);
  EXPECT_NEAR(m.value(90, 60), 0.877, 1e-3);
  // Claim 5: at (80, 90) ∇σ ∝ (−0.085, 0). That figure is the per-degree slope −σ·40/35² (per normalised
  // PE/160 unit it would be 160 times larger); quoted to 3 decimals.
  double dpe, dse;
  m.gradient(80, 90, dpe, dse);
  EXPECT_NEAR(dpe, -0.085, 1e-3);
  EXPECT_NEAR(dse, 0.0, 1e-12);
  // The closed-form gradient against central differences.
  m.gradient(63, 71, dpe, dse);
  EXPECT_NEAR(dpe, (m.value(63 + 1e-5, 71) - m.value(63 - 1e-5, 71)) / 2e-5, 1e-7);
  EXPECT_NEAR(dse, (m.value(63, 71 + 1e-5) - m.value(63, 71 - 1e-5)) / 2e-5, 1e-7);
}

TEST(SyntheticMaps, NamedBuiltInsAndUnknownNames) {
  for (const std::string& name : synthetic_map_names()) {
    const MapSlice s = synthetic_slice(name);
    EXPECT_EQ(s.pe_count, 45);
    EXPECT_EQ(s.se_count, 36);
    EXPECT_NO_THROW(validate_slice(s)) << name;
  }
  EXPECT_NEAR(synthetic_slice("shared_control").at(15, 22), shared_control_map().value(40, 88), 1e-12);
  expect_invalid([] { synthetic_slice("nope"); }, "map");
}

// The seed's zone is M*'s 1σ ellipse, whose contour strain is 3.03 %, and its damped zone is where the strain
// exceeds 1.5 % outside it. With `unsafe` set to that contour strain (the RA-L default of 2 % would give a
// larger ellipse, next test), the thresholded zone is the 1σ ellipse and the band the seed's annulus.
TEST(Zones, SharedControlMapZoneIsTheOneSigmaEllipse) {
  const ZoneSet z = compute_zones(sample(shared_control_map(), fine_axes()), {contour_strain, 1.5});
  ASSERT_EQ(z.zones.size(), 1u);
  const ZoneEllipse& e = z.zones[0].ellipse;
  // Seed 003 §2.2: centre (40°, 90°), semi-axes σ = 35° × 25°, axis-aligned. Tolerance: one grid step (0.5°),
  // since the ellipse passes through the outermost cells above the threshold, which lie inside the true one.
  EXPECT_NEAR(e.centre_pe_deg, 40.0, 0.05);
  EXPECT_NEAR(e.centre_se_deg, 90.0, 0.05);
  EXPECT_NEAR(e.semi_axis_a_deg, 35.0, 0.5);
  EXPECT_NEAR(e.semi_axis_b_deg, 25.0, 0.5);
  EXPECT_NEAR(e.angle_deg, 0.0, 0.5);
  EXPECT_EQ(uncovered_unsafe_cells(z), 0);
  EXPECT_EQ(z.zones[0].recall(), 1.0);
  std::cout << "M* 1-sigma zone: a " << e.semi_axis_a_deg << " b " << e.semi_axis_b_deg << " angle " << e.angle_deg
            << " precision " << z.zones[0].precision << " IoU " << z.zones[0].iou << "\n";
  EXPECT_GT(z.zones[0].iou, 0.98);
  // The strain on the zone's contour is the seed's 3.03 % (within 0.07: half a step times the gradient).
  for (int k = 0; k < 72; ++k) {
    const double t = k * std::numbers::pi / 36;
    const double pe = e.centre_pe_deg + e.semi_axis_a_deg * std::cos(t), se = e.centre_se_deg + e.semi_axis_b_deg * std::sin(t);
    EXPECT_NEAR(shared_control_map().value(pe, se), 3.0327, 0.07) << "at " << pe << ", " << se;
  }
  // Damped band: the annulus from the zone out to strain 1.5 %, i.e. Mahalanobis radius √(2 ln(5/1.5)) =
  // 1.5518, semi-axes 54.31° × 38.79° (seed 003 §6 claim 3).
  const double r_out = std::sqrt(2 * std::log(5.0 / 1.5));
  EXPECT_NEAR(r_out, 1.5518, 1e-4);
  double max_dpe = 0, max_dse = 0;
  for (int i = 0; i < z.slice.pe_count; ++i)
    for (int j = 0; j < z.slice.se_count; ++j) {
      const double pe = z.slice.pe_deg(i), se = z.slice.se_deg(j), r = mahalanobis(pe, se);
      const bool band = z.damped_band[z.cell(i, j)];
      if (band) {
        EXPECT_LE(r, r_out + 1e-9);
        EXPECT_GE(r, 1.0 - 0.02);
        EXPECT_FALSE(inside(e, pe, se));
        if (std::abs(se - 90) < 1e-9) max_dpe = std::max(max_dpe, std::abs(pe - 40));
        if (std::abs(pe - 40) < 1e-9) max_dse = std::max(max_dse, std::abs(se - 90));
      }
      if (r > 1.02 && r < r_out - 0.02) {
        EXPECT_TRUE(band) << pe << ", " << se;
      }
    }
  EXPECT_NEAR(max_dpe, 54.31, 0.5);
  EXPECT_NEAR(max_dse, 38.79, 0.5);
  // Seed 003 §6 claim 2: (40,90) unsafe; (80,90), (90,90) damped; (100,90), (80,60), (90,60) safe. Its
  // (75,90) lies exactly on the true contour (E = 1, not unsafe by the strict test): that holds for the exact
  // 1σ ellipse; the fitted one is only good to the grid, so the computed zone is checked either side of it.
  EXPECT_FALSE(inside(ZoneEllipse{40, 90, 35, 25, 0}, 75, 90));
  EXPECT_EQ(z.classify(40, 90), ZoneClass::unsafe);
  EXPECT_EQ(z.classify(74.5, 90), ZoneClass::unsafe);
  EXPECT_EQ(z.classify(75.5, 90), ZoneClass::damped);
  EXPECT_EQ(z.classify(80, 90), ZoneClass::damped);
  EXPECT_EQ(z.classify(90, 90), ZoneClass::damped);
  EXPECT_EQ(z.classify(100, 90), ZoneClass::safe);
  EXPECT_EQ(z.classify(80, 60), ZoneClass::safe);
  EXPECT_EQ(z.classify(90, 60), ZoneClass::safe);
}

// At the defaults (2 %, 1.5 %) on the pose grid's 4° cells, M*'s zone is the ellipse at Mahalanobis radius
// √(2 ln(5/2)) = 1.354: semi-axes 47.4° × 33.8° (tolerance one 4° step).
TEST(Zones, SharedControlMapAtDefaultThresholds) {
  const ZoneSet z = compute_zones(synthetic_slice("shared_control"));
  ASSERT_EQ(z.zones.size(), 1u);
  const double r = std::sqrt(2 * std::log(5.0 / 2.0));
  const ZoneEllipse& e = z.zones[0].ellipse;
  EXPECT_NEAR(e.semi_axis_a_deg, 35 * r, 4.0);
  EXPECT_NEAR(e.semi_axis_b_deg, 25 * r, 4.0);
  EXPECT_NEAR(e.centre_pe_deg, 40.0, 2.0);
  EXPECT_NEAR(e.centre_se_deg, 90.0, 2.0);
  EXPECT_EQ(uncovered_unsafe_cells(z), 0);
  std::cout << "M* at 2 %, 4 deg grid: a " << e.semi_axis_a_deg << " b " << e.semi_axis_b_deg << " (exact " << 35 * r
            << " x " << 25 * r << ") precision " << z.zones[0].precision << " IoU " << z.zones[0].iou << "\n";
}

TEST(Zones, RecallIsCompleteOnRandomSmoothMaps) {
  double sum_precision = 0, sum_iou = 0, min_iou = 1;
  int zones = 0;
  for (std::uint32_t seed = 1; seed <= 300; ++seed) {
    const MapSlice s = sample(random_gaussian_map(seed, 1 + seed % 6));
    const ZoneSet z = compute_zones(s);
    ASSERT_EQ(uncovered_unsafe_cells(z), 0) << "seed " << seed;
    int region_cells = 0;
    for (const Zone& zone : z.zones) {
      EXPECT_EQ(zone.recall(), 1.0) << "seed " << seed;
      region_cells += zone.unsafe_cells;
      sum_precision += zone.precision;
      sum_iou += zone.iou;
      min_iou = std::min(min_iou, zone.iou);
      ++zones;
    }
    int unsafe = 0;
    for (auto m : z.unsafe_mask) unsafe += m;
    EXPECT_EQ(region_cells, unsafe) << "every unsafe cell belongs to exactly one region, seed " << seed;
  }
  ASSERT_GT(zones, 100);
  std::cout << zones << " zones on 300 random maps: mean precision " << sum_precision / zones << ", mean IoU "
            << sum_iou / zones << ", min IoU " << min_iou << "\n";
  // Not a bound from a source: a floor well under what this rule gives, so a regression to loose ellipses shows.
  EXPECT_GT(sum_iou / zones, 0.75);
}

TEST(Zones, TwoBumpsGiveTwoEllipses) {
  const ZoneSet z = compute_zones(synthetic_slice("two_bumps"));
  ASSERT_EQ(z.zones.size(), 2u);
  EXPECT_EQ(uncovered_unsafe_cells(z), 0);
  // One ellipse around each bump (3 % at (10, 40), 4 % at (110, 100)), neither reaching the other.
  int at_first = -1, at_second = -1;
  for (int k = 0; k < 2; ++k) {
    if (inside(z.zones[k].ellipse, 10, 40)) at_first = k;
    if (inside(z.zones[k].ellipse, 110, 100)) at_second = k;
    std::cout << "two bumps, zone " << k << ": precision " << z.zones[k].precision << " IoU " << z.zones[k].iou << "\n";
  }
  ASSERT_GE(at_first, 0);
  ASSERT_GE(at_second, 0);
  EXPECT_NE(at_first, at_second);
  EXPECT_FALSE(inside(z.zones[at_first].ellipse, 110, 100));
  EXPECT_FALSE(inside(z.zones[at_second].ellipse, 10, 40));
  // PE 110° falls between nodes: the peak is at the two neighbours, PE 108° and 112°.
  EXPECT_NEAR(z.zones[at_second].peak, two_bump_map().value(108, 100), 1e-12);
  EXPECT_EQ(z.zones[at_second].peak_se_deg, 100.0);
}

TEST(Zones, TiltedRidgeLeavingTheGrid) {
  // A 30° ridge of 3 %, 8° wide: the cells above 2 % form one long band cut by the grid's edges.
  const ZoneSet z = compute_zones(synthetic_slice("ridge"));
  ASSERT_GE(z.zones.size(), 1u);
  EXPECT_EQ(uncovered_unsafe_cells(z), 0);
  EXPECT_NEAR(z.zones[0].ellipse.angle_deg, 30.0, 5.0);
  EXPECT_GT(z.zones[0].ellipse.semi_axis_a_deg, 4 * z.zones[0].ellipse.semi_axis_b_deg);
}

TEST(Zones, FlatMapsAndSingleCells) {
  const ZoneSet low = compute_zones(flat_slice(1.0));
  EXPECT_TRUE(low.zones.empty());
  for (auto b : low.damped_band) EXPECT_EQ(b, 0);
  for (double d : low.distance_deg) EXPECT_EQ(d, std::numeric_limits<double>::infinity());
  EXPECT_EQ(low.classify(50, 50), ZoneClass::safe);
  EXPECT_FALSE(low.nearest_contour_point(50, 50).has_value());

  const ZoneSet mid = compute_zones(flat_slice(1.8));
  EXPECT_TRUE(mid.zones.empty());
  for (auto b : mid.damped_band) EXPECT_EQ(b, 1);

  const ZoneSet high = compute_zones(flat_slice(2.5));
  ASSERT_EQ(high.zones.size(), 1u);
  EXPECT_EQ(uncovered_unsafe_cells(high), 0);
  for (auto b : high.damped_band) EXPECT_EQ(b, 0);

  // One cell above the threshold still gets a zone (axes floored at half a step) containing it.
  MapSlice one = flat_slice(0.0);
  one.values[static_cast<std::size_t>(10) * one.se_count + 7] = 3.0;
  const ZoneSet z = compute_zones(one);
  ASSERT_EQ(z.zones.size(), 1u);
  EXPECT_TRUE(inside(z.zones[0].ellipse, one.pe_deg(10), one.se_deg(7)));
  EXPECT_NEAR(z.zones[0].ellipse.semi_axis_a_deg, 2.0, 1e-9);
  EXPECT_EQ(z.zones[0].covered_cells, 1);
  EXPECT_EQ(z.zones[0].iou, 1.0);
}

TEST(ClosestPoint, SeedReferencePoints) {
  // Seed 003 §6 claim 6, the 1σ ellipse of M*; values given to 2 decimals (tolerance 0.01°).
  const ZoneEllipse e{40, 90, 35, 25, 0};
  ContourPoint p = closest_contour_point(e, 50, 100);
  EXPECT_NEAR(p.pe_deg, 54.03, 0.01);
  EXPECT_NEAR(p.se_deg, 112.90, 0.01);
  EXPECT_NEAR(p.signed_distance_deg, -13.52, 0.01);  // inside the zone: the seed's 13.52° with our sign
  p = closest_contour_point(e, 30, 80);
  EXPECT_NEAR(p.pe_deg, 25.97, 0.01);
  EXPECT_NEAR(p.se_deg, 67.10, 0.01);
  EXPECT_LT(p.signed_distance_deg, 0);
  p = closest_contour_point(e, 60, 95);
  EXPECT_NEAR(p.pe_deg, 69.46, 0.01);
  EXPECT_NEAR(p.se_deg, 103.50, 0.01);
  EXPECT_NEAR(p.signed_distance_deg, -12.72, 0.01);
  // (50, 90) lies on the major axis: either mirror point, but on the contour (the seed's sign(0) bug
  // returned (60.42, 90), inside the zone).
  p = closest_contour_point(e, 50, 90);
  EXPECT_NEAR(p.pe_deg, 60.42, 0.01);
  EXPECT_NEAR(std::abs(p.se_deg - 90), 20.30, 0.01);
  EXPECT_NEAR(p.signed_distance_deg, -22.82, 0.01);
  EXPECT_NEAR(ellipse_level(e, p.pe_deg, p.se_deg), 1.0, 1e-12);
  // A hair off the axis the root sits next to the pole of the secular equation; the answer is continuous.
  for (double dv : {1e-10, -1e-10, 1e-5, -1e-5}) {
    p = closest_contour_point(e, 50, 90 + dv);
    EXPECT_NEAR(p.pe_deg, 60.42, 0.01) << dv;
    EXPECT_NEAR(p.se_deg - 90, dv > 0 ? 20.30 : -20.30, 0.01) << dv;
    EXPECT_NEAR(ellipse_level(e, p.pe_deg, p.se_deg), 1.0, 1e-12);
  }
  // The centre: the nearest contour points are the ends of the minor axis, b away.
  p = closest_contour_point(e, 40, 90);
  EXPECT_NEAR(p.signed_distance_deg, -25.0, 1e-12);
  EXPECT_NEAR(ellipse_level(e, p.pe_deg, p.se_deg), 1.0, 1e-12);
  // A circle (a = b), from inside and outside, and an ellipse given with b > a (normalised internally).
  p = closest_contour_point({0, 0, 10, 10, 0}, 3, 4);
  EXPECT_NEAR(p.pe_deg, 6, 1e-12);
  EXPECT_NEAR(p.se_deg, 8, 1e-12);
  EXPECT_NEAR(p.signed_distance_deg, -5, 1e-12);
  p = closest_contour_point({0, 0, 10, 10, 0}, 0, -30);
  EXPECT_NEAR(p.se_deg, -10, 1e-12);
  EXPECT_NEAR(p.signed_distance_deg, 20, 1e-12);
  p = closest_contour_point({40, 90, 25, 35, 90}, 50, 100);  // M*'s ellipse again, axes swapped
  EXPECT_NEAR(p.pe_deg, 54.03, 0.01);
  EXPECT_NEAR(p.se_deg, 112.90, 0.01);
  // Beyond the end of the major axis: the vertex.
  p = closest_contour_point(e, 90, 90);
  EXPECT_NEAR(p.pe_deg, 75.0, 1e-12);
  EXPECT_NEAR(p.signed_distance_deg, 15.0, 1e-12);
}

TEST(ClosestPoint, MatchesADenseSearchOnRandomEllipses) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> axis(2, 60), ang(-180, 180), off(-100, 100);
  constexpr int samples = 200000;
  double worst = 0;
  for (int trial = 0; trial < 300; ++trial) {
    const ZoneEllipse e{off(rng), off(rng), axis(rng), axis(rng), ang(rng)};
    const double pe = e.centre_pe_deg + off(rng) * (trial % 3 == 0 ? 0.2 : 1.0);
    const double se = e.centre_se_deg + off(rng) * (trial % 3 == 0 ? 0.2 : 1.0);
    const ContourPoint p = closest_contour_point(e, pe, se);
    EXPECT_NEAR(ellipse_level(e, p.pe_deg, p.se_deg), 1.0, 1e-9);
    EXPECT_NEAR(std::hypot(p.pe_deg - pe, p.se_deg - se), std::abs(p.signed_distance_deg), 1e-9);
    EXPECT_EQ(p.signed_distance_deg < 0, ellipse_level(e, pe, se) < 1.0);
    // Brute force: the contour sampled densely in its parameter.
    const double c = std::cos(e.angle_deg * std::numbers::pi / 180), s = std::sin(e.angle_deg * std::numbers::pi / 180);
    double best = std::numeric_limits<double>::infinity();
    for (int k = 0; k < samples; ++k) {
      const double t = 2 * std::numbers::pi * k / samples;
      const double u = e.semi_axis_a_deg * std::cos(t), v = e.semi_axis_b_deg * std::sin(t);
      best = std::min(best, std::hypot(e.centre_pe_deg + c * u - s * v - pe, e.centre_se_deg + s * u + c * v - se));
    }
    EXPECT_LE(std::abs(p.signed_distance_deg), best + 1e-9) << "trial " << trial;  // never worse than sampling
    worst = std::max(worst, best - std::abs(p.signed_distance_deg));
  }
  EXPECT_LT(worst, 1e-6);  // sampling spacing ≤ 2e-3°, so the dense search is off by < (2e-3)²·curvature
}

TEST(ZoneSet, NearestContourPointOverZones) {
  const ZoneSet z = compute_zones(synthetic_slice("two_bumps"));
  ASSERT_EQ(z.zones.size(), 2u);
  const auto near_first = z.nearest_contour_point(20, 45);
  ASSERT_TRUE(near_first);
  EXPECT_TRUE(inside(z.zones[near_first->zone].ellipse, 10, 40));
  EXPECT_LT(near_first->point.signed_distance_deg, 0);  // (20, 45) is inside the first zone
  const auto near_second = z.nearest_contour_point(150, 120);
  ASSERT_TRUE(near_second);
  EXPECT_TRUE(inside(z.zones[near_second->zone].ellipse, 110, 100));
  EXPECT_GT(near_second->point.signed_distance_deg, 0);
}

TEST(ZoneSet, DistanceFieldIsZeroInsideAndGrowsOutside) {
  const ZoneSet z = compute_zones(synthetic_slice("two_bumps"));
  const MapSlice& s = z.slice;
  for (int i = 0; i < s.pe_count; ++i)
    for (int j = 0; j < s.se_count; ++j) {
      const double d = z.distance_deg[z.cell(i, j)];
      if (z.zone_mask[z.cell(i, j)]) {
        EXPECT_EQ(d, 0.0);
        continue;
      }
      EXPECT_GT(d, 0.0);
      // Exact on the grid: the distance from this cell centre to the nearest zone cell centre (float field).
      double best = std::numeric_limits<double>::infinity();
      for (int a = 0; a < s.pe_count; ++a)
        for (int b = 0; b < s.se_count; ++b)
          if (z.zone_mask[z.cell(a, b)]) best = std::min(best, std::hypot((a - i) * s.pe_step_deg, (b - j) * s.se_step_deg));
      EXPECT_NEAR(d, best, 1e-3) << "at cell " << i << ", " << j;
    }
  // Walking away from the 4 % bump along +PE the distance never decreases.
  const int j = 25;  // SE 100°
  for (int i = 33; i + 1 < s.pe_count; ++i) EXPECT_GE(z.distance_deg[z.cell(i + 1, j)], z.distance_deg[z.cell(i, j)]);
}

TEST(Zones, BadInputIsAClearError) {
  const MapSlice good = synthetic_slice("shared_control");
  expect_invalid([&] { compute_zones(good, {2.0, 2.0}); }, "thresholds.damped");
  expect_invalid([&] { compute_zones(good, {1.5, 2.0}); }, "thresholds.damped");
  expect_invalid([&] { compute_zones(good, {std::nan(""), 1.0}); }, "thresholds.unsafe");
  expect_invalid([&] { compute_zones(good, {2.0, std::numeric_limits<double>::infinity()}); }, "thresholds.damped");
  MapSlice bad = good;
  bad.values.pop_back();
  expect_invalid([&] { compute_zones(bad); }, "slice.values");
  bad = good;
  bad.values[100] = std::nan("");
  expect_invalid([&] { compute_zones(bad); }, "slice.values");
  bad = good;
  bad.pe_step_deg = 0;
  expect_invalid([&] { compute_zones(bad); }, "slice.pe_step_deg");
  bad = good;
  bad.se_count = 0;
  expect_invalid([&] { compute_zones(bad); }, "slice.se_count");
  bad = good;
  bad.se_step_deg = 5;
  expect_invalid([&] { compute_zones(bad); }, "slice.se_step_deg");
  expect_invalid([] { closest_contour_point({0, 0, 0, 1, 0}, 1, 1); }, "ellipse");
  expect_invalid([] { make_slice({0, 1, -3, 0, 1, 3}); }, "axes.pe_count");
}
