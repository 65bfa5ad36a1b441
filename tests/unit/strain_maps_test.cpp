// Strain maps built by cuffwatch::strain from the generic shoulder model, against OpenSim's own passive maps
// (../shared/opensim-reference/strain-maps, the authors' SS_0/IS_0; conventions in that README), and the
// properties every map must have: finite, aggregates exactly max/sum of their elements, live strain equal to the
// map at grid nodes, independent of the thread count, cancellable; names outside the vocabulary refused.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>

#include "cuffwatch/maps/npy.hpp"
#include "cuffwatch/maps/render.hpp"
#include "cuffwatch/maps/zones.hpp"
#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/strain/live_strain.hpp"
#include "cuffwatch/strain/map_builder.hpp"

using namespace cuffwatch;
using namespace cuffwatch::strain;

namespace {

const std::string shared_dir = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/";

const model::Model& generic() {
  static const model::Model m = model::read_osim_file(shared_dir + "models/ThoracoscapularShoulderModel.osim");
  return m;
}
const model::Model& scaled() {
  static const model::Model m = model::read_osim_file(shared_dir + "models/right_arm_GH_full_scaled_preservingMass_muscles.osim");
  return m;
}

// A coarse grid over the whole range of the standard one (10 × 9 × 8 = 720 poses), for the property tests.
common::PoseGrid coarse_grid() { return common::PoseGrid({-90, 20, 10}, {-20, 20, 9}, {0, 20, 8}); }

struct Comparison {
  double rmse = 0, max_abs = 0;
  std::string worst;
};

Comparison compare(const maps::ScalarMap& map, const char* npy) {
  const auto ref = maps::read_npy(shared_dir + "opensim-reference/strain-maps/" + npy);
  EXPECT_EQ(ref.shape, (std::vector<std::size_t>{48, 45, 36}));
  Comparison c;
  double sum2 = 0;
  const auto& g = map.grid;
  for (int i = 0; i < g.ar.count; ++i)
    for (int j = 0; j < g.pe.count; ++j)
      for (int k = 0; k < g.se.count; ++k) {
        const double e = map.at(i, j, k) - ref.at(static_cast<std::size_t>(i), static_cast<std::size_t>(j), static_cast<std::size_t>(k));
        sum2 += e * e;
        if (std::abs(e) > c.max_abs) {
          c.max_abs = std::abs(e);
          c.worst = "AR " + std::to_string(static_cast<int>(g.ar.node(i))) + " PE " + std::to_string(static_cast<int>(g.pe.node(j))) +
                    " SE " + std::to_string(static_cast<int>(g.se.node(k))) + " (ours " + std::to_string(map.at(i, j, k)) +
                    ", OpenSim " + std::to_string(ref.at(static_cast<std::size_t>(i), static_cast<std::size_t>(j), static_cast<std::size_t>(k))) + ")";
        }
      }
  c.rmse = std::sqrt(sum2 / static_cast<double>(g.size()));
  std::printf("%s vs %s: %zu poses, RMSE %.4f pp, max |diff| %.4f pp at %s\n", map.info.element.c_str(), npy, g.size(), c.rmse,
              c.max_abs, c.worst.c_str());
  return c;
}

// The passive maps of all 8 elements (+ tendons, cuff) over the whole standard grid, built once (both cores).
class StrainMapsFullGrid : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    built = std::make_unique<MapBuildResult>(build_strain_maps(generic(), MapBuildOptions{}));
    std::printf("full grid, 8 elements: %zu poses in %.2f s on %u threads, %d unconverged equilibria\n", built->poses_done,
                built->seconds, built->threads, built->unconverged);
  }
  static void TearDownTestSuite() { built.reset(); }
  static std::unique_ptr<MapBuildResult> built;
};
std::unique_ptr<MapBuildResult> StrainMapsFullGrid::built;

}  // namespace

// Issue 5, "Must show" 1; pass criterion from ../shared/opensim-reference/README.md: RMSE ≤ 0.05 pp over the grid.
TEST_F(StrainMapsFullGrid, PassiveSupraspinatusMatchesOpenSim) {
  const Comparison c = compare(built->map("supraspinatus"), "SS_0.npy");
  EXPECT_LE(c.rmse, 0.05);
}

// KNOWN GAP (docs/model.md "Known gaps", issue 3 open): where the hheadInfra ellipsoid wraps the infraspinatus
// paths our lengths still differ from OpenSim's; over the full grid RMSE ≈ 0.48 pp against the bar of 0.05 pp.
// This does NOT meet the criterion: it only holds the line at what is reached now so it cannot get worse
// unnoticed.
TEST_F(StrainMapsFullGrid, PassiveInfraspinatusWithinTheKnownGap) {
  const Comparison c = compare(built->map("infraspinatus"), "IS_0.npy");
  EXPECT_LE(c.rmse, 0.5);
}

TEST_F(StrainMapsFullGrid, MapsAreFiniteAndTendonsAreTheMaxOfTheirBundles) {
  ASSERT_FALSE(built->cancelled);
  EXPECT_EQ(built->poses_done, built->poses_total);
  ASSERT_EQ(built->maps.size(), 8u + 4u + 1u);   // 8 elements, 4 tendons, cuff
  for (const auto& m : built->maps) EXPECT_NO_THROW(m.validate(m.info.element, true)) << m.info.element;
  auto max_of = [&](std::string_view target, std::span<const Element> es) {
    const auto& t = built->map(target);
    EXPECT_EQ(t.info.aggregate, "max");
    std::size_t differing = 0;
    for (std::size_t n = 0; n < t.values.size(); ++n) {
      double acc = built->map(name(es[0])).values[n];
      for (std::size_t q = 1; q < es.size(); ++q) acc = std::max(acc, built->map(name(es[q])).values[n]);
      differing += t.values[n] != acc;
    }
    EXPECT_EQ(differing, 0u) << target;
  };
  for (Tendon t : all_tendons) max_of(name(t), elements_of(t));
  max_of("cuff", all_elements);
  // Issue 5, Must show 4 asks for these ranges (the authors' sum-of-tendons map spans ≈ 1.1–10.9 %): reported.
  double lo = 1e9, hi = -1e9, sum_lo = 1e9, sum_hi = -1e9;
  const auto& cuff = built->map("cuff");
  for (std::size_t n = 0; n < cuff.values.size(); ++n) {
    lo = std::min(lo, cuff.values[n]), hi = std::max(hi, cuff.values[n]);
    double sum = 0;
    for (Tendon t : all_tendons) sum += built->map(name(t)).values[n];
    sum_lo = std::min(sum_lo, sum), sum_hi = std::max(sum_hi, sum);
  }
  std::printf("passive cuff (max) over the grid: %.3f … %.3f %%; sum of the 4 tendons: %.3f … %.3f %%\n", lo, hi, sum_lo, sum_hi);
  // Largest step between neighbouring nodes (4° apart) per axis, reported for the continuity bound of Must show 2.
  const auto& g = cuff.grid;
  double step[3] = {0, 0, 0};
  for (int i = 0; i < g.ar.count; ++i)
    for (int j = 0; j < g.pe.count; ++j)
      for (int k = 0; k < g.se.count; ++k) {
        const double v = cuff.at(i, j, k);
        if (i + 1 < g.ar.count) step[0] = std::max(step[0], std::abs(cuff.at(i + 1, j, k) - v));
        if (j + 1 < g.pe.count) step[1] = std::max(step[1], std::abs(cuff.at(i, j + 1, k) - v));
        if (k + 1 < g.se.count) step[2] = std::max(step[2], std::abs(cuff.at(i, j, k + 1) - v));
      }
  std::printf("passive cuff, largest step between neighbouring nodes: AR %.3f, PE %.3f, SE %.3f pp\n", step[0], step[1], step[2]);
  EXPECT_GT(hi, 0.0);
  // The continuity bound we state (Must show 2): between neighbouring nodes 4° apart the passive cuff map changes
  // by at most 2 pp along any axis (measured ≈ 1.6 pp; the max over 8 elements has kinks, not jumps).
  for (double s_ : step) EXPECT_LE(s_, 2.0);
}

// Must show 3 on the real map: on every AR slice of the passive cuff map, every cell above `unsafe` (2 %) lies
// inside some zone ellipse (recall 100 %); precision and IoU per zone are reported.
TEST_F(StrainMapsFullGrid, ZonesOfEveryCuffSliceHoldEveryUnsafeCell) {
  const auto& cuff = built->map("cuff");
  int zones = 0, slices_with_zones = 0;
  double min_precision = 1, min_iou = 1, sum_precision = 0, sum_iou = 0;
  for (int i = 0; i < cuff.grid.ar.count; ++i) {
    const maps::ZoneSet z = maps::compute_zones(maps::slice_of(cuff, i));
    for (std::size_t c = 0; c < z.unsafe_mask.size(); ++c) {
      if (z.unsafe_mask[c]) {
        ASSERT_TRUE(z.zone_mask[c]) << "AR slice " << i << ": an unsafe cell outside every zone ellipse";
      }
    }
    slices_with_zones += !z.zones.empty();
    for (const auto& zone : z.zones) {
      EXPECT_EQ(zone.recall(), 1.0);
      ++zones;
      min_precision = std::min(min_precision, zone.precision), min_iou = std::min(min_iou, zone.iou);
      sum_precision += zone.precision, sum_iou += zone.iou;
    }
  }
  std::printf("passive cuff zones (unsafe 2 %%): %d zones on %d of %d AR slices, recall 100 %%; precision min %.3f mean %.3f, "
              "IoU min %.3f mean %.3f\n", zones, slices_with_zones, cuff.grid.ar.count, min_precision,
              zones ? sum_precision / zones : 0.0, min_iou, zones ? sum_iou / zones : 0.0);
  EXPECT_GT(zones, 0);
}

// Only what was built can be asked for: a tendon whose elements were not all built is refused, not invented.
TEST(StrainMaps, AggregatesOnlyWhenTheirElementsWereBuilt) {
  MapBuildOptions o;
  o.grid = common::PoseGrid({-90, 60, 4}, {-20, 60, 3}, {0, 60, 3});
  o.elements = {Element::supraspinatus_a, Element::supraspinatus_p, Element::infraspinatus_s};
  const MapBuildResult r = build_strain_maps(generic(), o);
  ASSERT_EQ(r.maps.size(), 4u);   // 3 elements + supraspinatus
  EXPECT_NO_THROW(r.map("supraspinatus"));
  EXPECT_THROW(r.map("infraspinatus"), common::Error);
  EXPECT_THROW(r.map("cuff"), common::Error);
  EXPECT_THROW(r.map("Supraspinatus"), common::Error);
}

// Every element and aggregate on both shoulder models, max and sum: finite, and the aggregates exactly the
// max / sum of their elements.
TEST(StrainMaps, AllElementsFiniteAndAggregatesExactOnBothModels) {
  for (const model::Model* m : {&generic(), &scaled()})
    for (Aggregate agg : {Aggregate::max, Aggregate::sum}) {
      MapBuildOptions o;
      o.grid = coarse_grid();
      o.aggregate = agg;
      const MapBuildResult r = build_strain_maps(*m, o);
      ASSERT_EQ(r.maps.size(), 8u + 4u + 1u) << m->name;
      for (const auto& map : r.maps) EXPECT_NO_THROW(map.validate(map.info.element, true)) << m->name << " " << map.info.element;
      auto check = [&](const std::string& target, std::span<const Element> es) {
        const auto& t = r.map(target);
        EXPECT_EQ(t.info.aggregate, std::string(name(agg)));
        std::size_t differing = 0;
        for (std::size_t n = 0; n < t.values.size(); ++n) {
          double acc = r.map(name(es[0])).values[n];
          for (std::size_t q = 1; q < es.size(); ++q) {
            const double v = r.map(name(es[q])).values[n];
            acc = agg == Aggregate::max ? std::max(acc, v) : acc + v;
          }
          differing += t.values[n] != acc;
        }
        EXPECT_EQ(differing, 0u) << m->name << " " << target << " " << name(agg);
      };
      for (Tendon t : all_tendons) check(std::string(name(t)), elements_of(t));
      check("cuff", all_elements);
      double lo = 1e9, hi = -1e9;
      for (double v : r.map("cuff").values) lo = std::min(lo, v), hi = std::max(hi, v);
      std::printf("%s, cuff (%s) on the coarse grid: %.3f … %.3f %%, %d unconverged\n", m->name.c_str(), std::string(name(agg)).c_str(),
                  lo, hi, r.unconverged);
      EXPECT_GT(hi, 0.0);   // a map of zeros would pass the rest
    }
}

// Live strain is what the map stores at its nodes (same equilibrium, same pose): within 1e-9 (issue 5, Must show 2),
// passive and active; an activation below minimum (0.01) evaluates at the minimum.
TEST(StrainMaps, LiveStrainEqualsTheMapAtGridNodes) {
  for (const model::Model* m : {&generic(), &scaled()}) {
  SCOPED_TRACE(m->name);
  MapBuildOptions o;
  o.grid = common::PoseGrid({-90, 30, 7}, {-20, 40, 5}, {0, 35, 5});
  const MapBuildResult passive = build_strain_maps(*m, o);
  o.activation_levels = {0.0, 0.005, 0.2};
  const MapBuildResult active = build_strain_maps(*m, o);
  const LiveStrain live(*m);
  LiveStrain::Workspace ws(live);
  StrainResult res;
  const std::array<double, element_count> zero{}, a02{0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2};
  double worst = 0, worst_active = 0, below_min = 0;
  const auto& g = o.grid;
  for (int i = 0; i < g.ar.count; ++i)
    for (int j = 0; j < g.pe.count; ++j)
      for (int k = 0; k < g.se.count; ++k) {
        const Eigen::Vector3d theta = common::to_theta_rad(g.pose(i, j, k));
        live.evaluate(ws, theta, zero, res);
        for (Element e : all_elements) worst = std::max(worst, std::abs(res.element[index_of(e)] - passive.map(name(e)).at(i, j, k)));
        for (Tendon t : all_tendons) worst = std::max(worst, std::abs(res.tendon[index_of(t)] - passive.map(name(t)).at(i, j, k)));
        worst = std::max(worst, std::abs(res.cuff - passive.map("cuff").at(i, j, k)));
        for (Element e : all_elements)
          below_min = std::max({below_min, std::abs(active.map(name(e)).at(i, j, k, 0) - passive.map(name(e)).at(i, j, k)),
                                std::abs(active.map(name(e)).at(i, j, k, 1) - passive.map(name(e)).at(i, j, k))});
        live.evaluate(ws, theta, a02, res);
        for (Element e : all_elements)
          worst_active = std::max(worst_active, std::abs(res.element[index_of(e)] - active.map(name(e)).at(i, j, k, 2)));
        worst_active = std::max(worst_active, std::abs(res.cuff - active.map("cuff").at(i, j, k, 2)));
      }
  EXPECT_LE(worst, 1e-9);
  EXPECT_LE(worst_active, 1e-9);
  EXPECT_EQ(below_min, 0.0);   // levels 0 and 0.005 are below minimum_activation 0.01: the passive map exactly
  // Activation must matter somewhere, or the active check above is the passive one again.
  double change = 0;
  for (std::size_t n = 0; n < passive.map("cuff").values.size(); ++n)
    change = std::max(change, std::abs(active.map("cuff").values[3 * n + 2] - passive.map("cuff").values[n]));
  EXPECT_GT(change, 0.01);
  }
}

TEST(StrainMaps, ThreadCountDoesNotChangeResults) {
  MapBuildOptions o;
  o.grid = coarse_grid();
  o.threads = 1;
  const MapBuildResult one = build_strain_maps(generic(), o);
  o.threads = 2;
  const MapBuildResult two = build_strain_maps(generic(), o);
  EXPECT_EQ(two.threads, 2u);
  o.threads = 64;   // more workers than AR slices: capped at one per slice
  const MapBuildResult many = build_strain_maps(generic(), o);
  EXPECT_EQ(many.threads, static_cast<unsigned>(o.grid.ar.count));
  ASSERT_EQ(one.maps.size(), many.maps.size());
  for (std::size_t n = 0; n < one.maps.size(); ++n) EXPECT_EQ(one.maps[n].values, many.maps[n].values) << one.maps[n].info.element;
  ASSERT_EQ(one.maps.size(), two.maps.size());
  for (std::size_t n = 0; n < one.maps.size(); ++n) {
    ASSERT_EQ(one.maps[n].values.size(), two.maps[n].values.size());
    EXPECT_EQ(std::memcmp(one.maps[n].values.data(), two.maps[n].values.data(), one.maps[n].values.size() * sizeof(double)), 0)
        << one.maps[n].info.element;
  }
}

TEST(StrainMaps, CancellationStopsTheBuildAndSaysSo) {
  std::atomic<bool> cancel{false};
  std::vector<MapBuildProgress> seen;
  MapBuildOptions o;
  o.grid = coarse_grid();
  o.threads = 1;
  o.cancel = &cancel;
  o.progress = [&](const MapBuildProgress& p) {
    seen.push_back(p);
    cancel.store(true);   // cancel after the first AR slice
  };
  const MapBuildResult r = build_strain_maps(generic(), o);
  EXPECT_TRUE(r.cancelled);
  EXPECT_TRUE(r.maps.empty());   // no partial map that would pass for a whole one
  const std::size_t slice = static_cast<std::size_t>(o.grid.pe.count) * o.grid.se.count;
  EXPECT_EQ(r.poses_done, slice);
  EXPECT_EQ(r.poses_total, o.grid.size());
  ASSERT_EQ(seen.size(), 1u);
  EXPECT_EQ(seen[0].done, slice);
  EXPECT_EQ(seen[0].total, o.grid.size());
  EXPECT_GT(seen[0].poses_per_second, 0.0);

  // Uncancelled: progress reaches total, once per AR slice, monotonically.
  seen.clear();
  o.cancel = nullptr;
  o.progress = [&](const MapBuildProgress& p) { seen.push_back(p); };
  const MapBuildResult whole = build_strain_maps(generic(), o);
  EXPECT_FALSE(whole.cancelled);
  ASSERT_EQ(seen.size(), static_cast<std::size_t>(o.grid.ar.count));
  for (std::size_t n = 1; n < seen.size(); ++n) EXPECT_GT(seen[n].done, seen[n - 1].done);
  EXPECT_EQ(seen.back().done, o.grid.size());
}

TEST(StrainMaps, UnknownNamesAndMissingMusclesAreClearErrors) {
  try {
    element_from_name("Supraspinatus");
    FAIL() << "accepted an unknown element";
  } catch (const common::Error& e) {
    EXPECT_EQ(e.code(), "unknown_element");
    EXPECT_EQ(e.field(), "element");
    EXPECT_NE(std::string(e.what()).find("'Supraspinatus'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("Supraspinatus_A"), std::string::npos) << e.what();   // lists what is accepted
  }
  EXPECT_THROW(tendon_from_name("Supraspinatus_A"), common::Error);
  EXPECT_THROW(aggregate_from_name("mean"), common::Error);
  EXPECT_THROW(target_from_name("rotator_cuff"), common::Error);
  EXPECT_EQ(target_from_name("cuff").elements.size(), 8u);
  EXPECT_EQ(target_from_name("subscapularis").elements.size(), 3u);
  EXPECT_EQ(target_from_name("TeresMinor").tendon, Tendon::teres_minor);
  for (Element e : all_elements) EXPECT_EQ(element_from_name(name(e)), e);
  for (Tendon t : all_tendons) EXPECT_EQ(tendon_from_name(name(t)), t);

  // A model without the rotator-cuff muscles: ModelError naming the element.
  const model::Model bare = model::read_osim_file(shared_dir + "models/right_arm_GH_full_scaled_preservingMass.osim");
  try {
    LiveStrain s(bare);
    FAIL() << "built live strain on a model without the muscles";
  } catch (const model::ModelError& e) {
    EXPECT_NE(std::string(e.what()).find("Supraspinatus_A"), std::string::npos) << e.what();
  }
  MapBuildOptions o;
  o.grid = coarse_grid();
  EXPECT_THROW(build_strain_maps(bare, o), model::ModelError);
  o.activation_levels = {0.1, 0.05};
  EXPECT_THROW(build_strain_maps(generic(), o), common::Error);   // levels must increase
}
