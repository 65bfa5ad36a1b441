// MapLookup, the float32 bricked copy of a ScalarMap: every lookup agrees with ScalarMap::sample — value, gradient,
// d_activation within the precision the header states (float32 rounding of the stored values), `clamped` exactly —
// at random poses, on nodes, on cell faces, outside the grid, and at activations below, on and above the levels,
// on passive, one-level and active maps with odd and even axis counts; the batched form gives the same samples;
// bad maps and bad queries are MapErrors.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "cuffwatch/maps/map_lookup.hpp"
#include "cuffwatch/maps/scalar_map.hpp"

using namespace cuffwatch::maps;
using cuffwatch::common::PoseAxis;
using cuffwatch::common::PoseGrid;
using ::testing::HasSubstr;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

MapInfo info() { return {"tendon_strain", "percent", "Supraspinatus_A", "element", "", {}}; }

// Independent random values at every node and level, so that any mix-up of corners or levels shows as an O(1) error.
ScalarMap random_map(const PoseGrid& grid, std::vector<double> levels, unsigned seed) {
  ScalarMap m(grid, std::move(levels), info());
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-3, 12);
  for (double& v : m.values) v = u(rng);
  return m;
}

// The header's bounds, with M = the largest |value| of the whole map (≥ the cell's own M), plus a few double ulps
// of the interpolation itself (ScalarMap's and ours round differently once the corners differ).
struct Tolerance {
  double value, grad_ar, grad_pe, grad_se, d_activation;
};

Tolerance tolerance(const ScalarMap& m) {
  double M = 0;
  for (double v : m.values) M = std::max(M, std::abs(v));
  const double slack = 1e-14 * M;
  double min_spacing = std::numeric_limits<double>::infinity();
  for (std::size_t l = 1; l < m.activation_levels.size(); ++l)
    min_spacing = std::min(min_spacing, m.activation_levels[l] - m.activation_levels[l - 1]);
  const double g = 0x1p-23 * M;
  return {0x1p-24 * M + slack, g / m.grid.ar.step_deg + slack, g / m.grid.pe.step_deg + slack,
          g / m.grid.se.step_deg + slack, std::isinf(min_spacing) ? 0.0 : g / min_spacing + slack / min_spacing};
}

void expect_same(const ScalarMap& m, const MapLookup& l, double ar, double pe, double se, double a,
                 const Tolerance& tol) {
  const MapSample want = m.sample(ar, pe, se, a);
  const MapSample got = l.sample(ar, pe, se, a);
  SCOPED_TRACE("query ar " + std::to_string(ar) + " pe " + std::to_string(pe) + " se " + std::to_string(se) +
               " activation " + std::to_string(a));
  ASSERT_EQ(got.clamped, want.clamped);
  ASSERT_NEAR(got.value, want.value, tol.value);
  ASSERT_NEAR(got.gradient[0], want.gradient[0], tol.grad_ar);
  ASSERT_NEAR(got.gradient[1], want.gradient[1], tol.grad_pe);
  ASSERT_NEAR(got.gradient[2], want.gradient[2], tol.grad_se);
  ASSERT_NEAR(got.d_activation, want.d_activation, tol.d_activation);
  // A clamped axis has derivative exactly 0 in both.
  for (int d = 0; d < 3; ++d) {
    if (want.gradient[d] == 0.0) {
      ASSERT_EQ(got.gradient[d], 0.0) << "axis " << d;
    }
  }
}

// Values along one axis worth probing: every node, the midpoints, just inside/outside both ends, far outside.
std::vector<double> probes(const PoseAxis& a) {
  std::vector<double> x;
  for (int i = 0; i < a.count; ++i) x.push_back(a.node(i));
  for (int i = 0; i + 1 < a.count; ++i) x.push_back(a.node(i) + 0.5 * a.step_deg);
  x.insert(x.end(), {a.start_deg - 1e-9, a.start_deg - a.step_deg, a.last_deg() + 1e-9, a.last_deg() + 3 * a.step_deg,
                     a.start_deg + 1e-12, a.last_deg() - 1e-12, -1e300, 1e300});
  return x;
}

std::vector<double> activation_probes(const std::vector<double>& lv) {
  std::vector<double> a(lv.begin(), lv.end());
  for (std::size_t l = 0; l + 1 < lv.size(); ++l) a.push_back(0.5 * (lv[l] + lv[l + 1]));
  for (std::size_t l = 0; l < lv.size(); ++l) a.push_back(std::nextafter(lv[l], 1e9)), a.push_back(std::nextafter(lv[l], -1e9));
  a.insert(a.end(), {lv.front() - 1.0, lv.back() + 1.0, -1e300, 1e300});
  return a;
}

// Odd counts on PE and SE: the last brick of those axes is half empty.
const PoseGrid kOdd(PoseAxis{-10, 5, 4}, PoseAxis{0, 2.5, 3}, PoseAxis{20, 10, 5});
const std::vector<double> kUneven{0.0, 0.01, 0.03, 0.1, 0.25, 0.5};

TEST(MapLookup, ActiveMapOnEveryNodeFaceAndOutsideMatchesScalarMap) {
  const ScalarMap m = random_map(kOdd, kUneven, 1);
  const MapLookup l(m);
  const Tolerance tol = tolerance(m);
  const std::vector<double> acts = activation_probes(kUneven);
  for (double ar : probes(kOdd.ar))
    for (double pe : probes(kOdd.pe))
      for (double se : probes(kOdd.se))
        for (double a : acts) expect_same(m, l, ar, pe, se, a, tol);
}

TEST(MapLookup, PassiveAndOneLevelMapsMatchScalarMap) {
  const ScalarMap passive = random_map(kOdd, {}, 2);
  const MapLookup lp(passive);
  EXPECT_FALSE(lp.is_active());
  const ScalarMap one = random_map(kOdd, {0.2}, 3);
  const MapLookup l1(one);
  const Tolerance tp = tolerance(passive), t1 = tolerance(one);
  for (double ar : probes(kOdd.ar))
    for (double pe : probes(kOdd.pe))
      for (double se : probes(kOdd.se)) {
        expect_same(passive, lp, ar, pe, se, kNaN, tp);   // a passive map ignores the activation, NaN included
        expect_same(passive, lp, ar, pe, se, 0.3, tp);
        for (double a : {0.2, 0.1, 0.3}) expect_same(one, l1, ar, pe, se, a, t1);   // off the level: clamped
      }
}

TEST(MapLookup, StandardGridHundredLevelsRandomQueriesMatchScalarMap) {
  const ScalarMap m = random_map(PoseGrid::standard(), default_activation_levels(), 4);
  const MapLookup l(m);
  const Tolerance tol = tolerance(m);
  std::mt19937_64 rng(5);
  // Mostly inside, partly outside every axis and the levels.
  std::uniform_real_distribution<double> ar(-100, 108), pe(-30, 166), se(-10, 150), act(-0.05, 0.55);
  for (int n = 0; n < 200000; ++n) expect_same(m, l, ar(rng), pe(rng), se(rng), act(rng), tol);
  // Every node at a few levels: the stored value, rounded to float32 once.
  for (int i = 0; i < 48; ++i)
    for (int j = 0; j < 45; ++j)
      for (int k = 0; k < 36; ++k)
        for (int lv : {0, 37, 98, 99}) {
          const double want = m.at(i, j, k, lv);
          const MapSample s = l.sample(-90 + 4 * i, -20 + 4 * j, 4 * k, m.activation_levels[lv]);
          ASSERT_EQ(s.value, static_cast<double>(static_cast<float>(want))) << i << " " << j << " " << k << " " << lv;
          ASSERT_FALSE(s.clamped);
        }
}

// On a map whose values are already float32 the copy rounds nothing, and its interpolation is ScalarMap::sample's
// operation for operation (a power-of-two step's 1/step multiplies to the very u the division gives): every sample
// equals ScalarMap's exactly, in the multiply path (the standard grid's 4° steps) and the division one (kOdd's).
TEST(MapLookup, FloatValuedMapsGiveExactlyScalarMapsSamples) {
  for (const PoseGrid& grid : {PoseGrid::standard(), kOdd}) {
    ScalarMap m = random_map(grid, grid == kOdd ? kUneven : default_activation_levels(), 10);
    for (double& v : m.values) v = static_cast<float>(v);
    const MapLookup l(m);
    std::mt19937_64 rng(11);
    auto range = [](const PoseAxis& a) {
      return std::uniform_real_distribution<double>(a.start_deg - 2 * a.step_deg, a.last_deg() + 2 * a.step_deg);
    };
    auto ar = range(grid.ar), pe = range(grid.pe), se = range(grid.se);
    std::uniform_real_distribution<double> act(-0.05, 0.55);
    for (int n = 0; n < 100000; ++n) {
      const double q[4] = {ar(rng), pe(rng), se(rng), act(rng)};
      const MapSample want = m.sample(q[0], q[1], q[2], q[3]), got = l.sample(q[0], q[1], q[2], q[3]);
      ASSERT_EQ(got.value, want.value) << q[0] << " " << q[1] << " " << q[2] << " " << q[3];
      ASSERT_EQ(got.gradient, want.gradient) << q[0] << " " << q[1] << " " << q[2] << " " << q[3];
      ASSERT_EQ(got.d_activation, want.d_activation) << q[0] << " " << q[1] << " " << q[2] << " " << q[3];
      ASSERT_EQ(got.clamped, want.clamped);
    }
  }
}

TEST(MapLookup, TableCostsAboutTheDoubleMapOnTheStandardActiveGrid) {
  // 99 level slabs × 24 × 23 × 18 bricks × 64 B (PE's 45 nodes pad to 46); the double map is 7,776,000 × 8 B.
  const MapLookup active(random_map(PoseGrid::standard(), default_activation_levels(), 6));
  EXPECT_EQ(active.table_bytes(), std::size_t{99} * 24 * 23 * 18 * 64);
  EXPECT_LT(active.table_bytes(), std::size_t{7776000} * 8 * 102 / 100);
  const MapLookup passive(random_map(PoseGrid::standard(), {}, 7));
  EXPECT_EQ(passive.table_bytes(), std::size_t{24} * 23 * 18 * 32);   // about half of the 622,080 B map
}

TEST(MapLookup, BatchedLookupEqualsSingleLookups) {
  const ScalarMap m = random_map(PoseGrid::standard(), default_activation_levels(), 8);
  const MapLookup l(m);
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> ar(-100, 108), pe(-30, 166), se(-10, 150), act(-0.05, 0.55);
  for (std::size_t count : {0u, 1u, 15u, 16u, 17u, 100u}) {
    std::vector<MapQuery> q(count);
    for (MapQuery& x : q) x = {ar(rng), pe(rng), se(rng), act(rng)};
    std::vector<MapSample> out(count);
    l.sample_many(q, out);
    for (std::size_t n = 0; n < count; ++n) {
      const MapSample one = l.sample(q[n].ar_deg, q[n].pe_deg, q[n].se_deg, q[n].activation);
      ASSERT_EQ(out[n].value, one.value) << n;
      ASSERT_EQ(out[n].gradient, one.gradient) << n;
      ASSERT_EQ(out[n].d_activation, one.d_activation) << n;
      ASSERT_EQ(out[n].clamped, one.clamped) << n;
    }
  }
  std::vector<MapQuery> q(3);
  std::vector<MapSample> out(2);
  EXPECT_THROW(l.sample_many(q, out), MapError);
}

// The overlapped layout stores the same floats in more bricks and reads each corner from the brick of its cell:
// every sample, single or batched, equals the compact layout's, on active, passive and one-level maps.
TEST(MapLookup, OverlappedLayoutGivesTheCompactLayoutsSamples) {
  const ScalarMap maps[] = {random_map(PoseGrid::standard(), default_activation_levels(), 14), random_map(kOdd, kUneven, 15),
                            random_map(kOdd, {}, 16), random_map(kOdd, {0.2}, 17)};
  for (const ScalarMap& m : maps) {
    const MapLookup compact(m), overlapped(m, MapLookup::Layout::overlapped);
    EXPECT_EQ(overlapped.layout(), MapLookup::Layout::overlapped);
    std::mt19937_64 rng(18);
    auto range = [](const PoseAxis& a) {
      return std::uniform_real_distribution<double>(a.start_deg - 2 * a.step_deg, a.last_deg() + 2 * a.step_deg);
    };
    auto ar = range(m.grid.ar), pe = range(m.grid.pe), se = range(m.grid.se);
    std::uniform_real_distribution<double> act(-0.05, 0.55);
    std::vector<MapQuery> q(50000);
    for (MapQuery& x : q) x = {ar(rng), pe(rng), se(rng), act(rng)};
    for (int i = 0; i < m.grid.ar.count; ++i)   // every node and face along AR and PE
      for (int j = 0; j < m.grid.pe.count; ++j) q.push_back({m.grid.ar.node(i), m.grid.pe.node(j), se(rng), act(rng)});
    std::vector<MapSample> a(q.size()), b(q.size());
    compact.sample_many(q, a);
    overlapped.sample_many(q, b);
    for (std::size_t n = 0; n < q.size(); ++n) {
      const MapSample one = overlapped.sample(q[n].ar_deg, q[n].pe_deg, q[n].se_deg, q[n].activation);
      for (const MapSample* got : {static_cast<const MapSample*>(&b[n]), &one}) {
        ASSERT_EQ(got->value, a[n].value) << n;
        ASSERT_EQ(got->gradient, a[n].gradient) << n;
        ASSERT_EQ(got->d_activation, a[n].d_activation) << n;
        ASSERT_EQ(got->clamped, a[n].clamped) << n;
      }
    }
  }
  // One brick per AR × PE cell (47 × 44), SE still paired (18), 99 level slabs.
  EXPECT_EQ(MapLookup(maps[0], MapLookup::Layout::overlapped).table_bytes(), std::size_t{99} * 47 * 44 * 18 * 64);
}

TEST(MapLookup, AMovedLookupAnswersAsBefore) {
  const ScalarMap m = random_map(kOdd, kUneven, 12);
  MapLookup first(m);
  const MapSample before = first.sample(3.3, 1.7, 31.0, 0.07);
  const MapLookup moved(std::move(first));
  MapLookup assigned(random_map(kOdd, {}, 13));
  assigned = MapLookup(m);
  for (const MapLookup* l : {&moved, static_cast<const MapLookup*>(&assigned)}) {
    const MapSample after = l->sample(3.3, 1.7, 31.0, 0.07);
    EXPECT_EQ(after.value, before.value);
    EXPECT_EQ(after.gradient, before.gradient);
    EXPECT_EQ(after.d_activation, before.d_activation);
  }
}

TEST(MapLookup, BadQueriesAreMapErrorsAsInScalarMap) {
  const ScalarMap m = random_map(kOdd, kUneven, 10);
  const MapLookup l(m);
  try {
    l.sample(0, 1, 30);
    FAIL() << "an active map without an activation must throw";
  } catch (const MapError& e) {
    EXPECT_THAT(e.what(), HasSubstr("give an activation"));
    EXPECT_EQ(e.field(), "activation");
  }
  for (int axis = 0; axis < 3; ++axis) {
    double x[3] = {0, 1, 30};
    x[axis] = kNaN;
    try {
      l.sample(x[0], x[1], x[2], 0.1);
      FAIL() << "a NaN angle must throw (axis " << axis << ")";
    } catch (const MapError& e) {
      EXPECT_THAT(e.what(), HasSubstr("NaN"));
      EXPECT_EQ(e.field(), "pose");
    }
  }
  std::vector<MapQuery> q{{0, 1, 30, 0.1}, {0, kNaN, 30, 0.1}};
  std::vector<MapSample> out(2);
  EXPECT_THROW(l.sample_many(q, out), MapError);
  EXPECT_EQ(out[0].value, l.sample(0, 1, 30, 0.1).value);   // written before the bad query
}

TEST(MapLookup, BadMapsAreRefusedNamingTheValue) {
  ScalarMap unset(kOdd, {}, info());   // values start as NaN
  EXPECT_THROW(MapLookup{unset}, MapError);
  ScalarMap huge = random_map(kOdd, {}, 11);
  huge.values[7] = 1e39;
  try {
    MapLookup l(huge);
    FAIL() << "a value beyond float32 must throw";
  } catch (const MapError& e) {
    EXPECT_THAT(e.what(), HasSubstr("value 7"));
    EXPECT_THAT(e.what(), HasSubstr("float32"));
  }
  ScalarMap short_values = random_map(kOdd, {}, 12);
  short_values.values.pop_back();
  EXPECT_THROW(MapLookup{short_values}, MapError);
}

}  // namespace
