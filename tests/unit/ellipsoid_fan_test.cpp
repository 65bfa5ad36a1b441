// The hybrid ellipsoid method's fan (issue: model core 1/2, items 3 and 6) against a direct evaluation. The
// library solves the fan's 298 closest points in vector lanes, eight warm-started runs side by side, with a short
// way for the common step and a long way for the runs' ends and for samples on a coordinate plane (closest_point's
// special case); its Jacobian comes in closed form from the implicit function theorem. Here each sample is solved
// on its own, in long double, by bisection on G(t) = Σ(aᵢqᵢ/(t + aᵢ²))² − 1 (strictly decreasing on (−min a², ∞),
// so its root there is the closest point's parameter), and the derivatives are central differences of that.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "cuffwatch/model/wrapping.hpp"

using namespace cuffwatch::model;

namespace {

using Long3 = Eigen::Matrix<long double, 3, 1>;

// The closest point's parameter t for q (no coordinate zero), by bisection to the last bit of a long double.
long double closest_parameter(const Long3& a, const Long3& q) {
  auto G = [&](long double t) {
    long double g = -1;
    for (int i = 0; i < 3; ++i) g += (a[i] * q[i] / (t + a[i] * a[i])) * (a[i] * q[i] / (t + a[i] * a[i]));
    return g;
  };
  const long double pole = -std::min({a[0] * a[0], a[1] * a[1], a[2] * a[2]});
  long double lo = pole, hi = 1;
  while (G(hi) > 0) hi *= 2;
  for (int i = 0; i < 200 && lo < hi; ++i) {
    const long double mid = lo + (hi - lo) / 2;
    if (mid <= lo || mid >= hi) break;
    (G(mid) > 0 ? lo : hi) = mid;
  }
  return lo + (hi - lo) / 2;
}

// Σ unit(c_k − q_k) over the fan's samples q_k = r1 + (k/300)·d, k = 1 … 298, each solved directly. A coordinate
// of q exactly zero drops out of G (the closest point keeps it zero: closest_point's planar case, where that is
// the closest point).
Long3 direct_fan_sum(const Vec3& s, const Vec3& r1, const Vec3& d) {
  const Long3 a = s.cast<long double>();
  Long3 sum = Long3::Zero();
  for (int k = 1; k <= 298; ++k) {
    const long double tau = static_cast<long double>(static_cast<double>(k) / 300);   // (the library's τ, a double)
    const Long3 q = r1.cast<long double>() + tau * d.cast<long double>();
    const long double t = closest_parameter(a, q);
    Long3 c;
    for (int i = 0; i < 3; ++i) c[i] = a[i] * a[i] * q[i] / (t + a[i] * a[i]);
    sum += (c - q) / (c - q).norm();
  }
  return sum;
}

Vec3 to_double(const Long3& v) { return v.cast<double>(); }

// A chord of the ellipsoid (both ends on its surface, as wrap_ellipsoid's fan gets them), from two directions.
void chord(const Vec3& s, const Vec3& from, const Vec3& to, Vec3& r1, Vec3& d) {
  auto on_surface = [&](const Vec3& u) { return Vec3(u / u.cwiseQuotient(s).norm()); };
  r1 = on_surface(from);
  d = on_surface(to) - r1;
}

// Random semi-axes from `axis`, scaled to sum to 3 (the wrap's own units), and a random direction from `component`
// (the draws in the order the tests always made them).
Vec3 random_semi_axes(std::mt19937_64& rng, std::uniform_real_distribution<double>& axis) {
  Vec3 s(axis(rng), axis(rng), axis(rng));
  return s * (3 / s.sum());
}
Vec3 random_direction(std::mt19937_64& rng, std::uniform_real_distribution<double>& component) {
  return Vec3(component(rng), component(rng), component(rng));
}

}  // namespace

// Random ellipsoids in the wrap's own units (semi-axes summing to 3) and random chords: the library's fan sum is
// the direct one to rounding (298 unit vectors, each to ~1e-15).
TEST(EllipsoidFan, SumEqualsTheDirectEvaluationOfEverySample) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> axis(0.6, 1.4), direction(-1, 1);
  double worst = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const Vec3 s = random_semi_axes(rng, axis);
    Vec3 r1, d;
    const Vec3 from = random_direction(rng, direction);
    chord(s, from, random_direction(rng, direction), r1, d);
    const Vec3 ours = ellipsoid_fan_sum<double>(s, r1, d);
    const Vec3 direct = to_double(direct_fan_sum(s, r1, d));
    worst = std::max(worst, (ours - direct).norm());
    ASSERT_LT((ours - direct).norm(), 1e-11) << "trial " << trial;
  }
  EXPECT_GT(worst, 0.0);   // (a direct evaluation in another precision: equal to rounding, not bit for bit)
}

// Samples exactly on a coordinate plane take closest_point's planar case: a chord through x = 0 at sample 100,
// one through y = 0 at sample 1 (the first step of the first run) and one through z = 0 at sample 39 (the first
// step of the second run). Where the closest point is the planar one — the planes of the two longer axes inside,
// any plane outside (the interior's medial set lies in the plane of the shortest axis, z here) — the sum equals
// the direct evaluation.
TEST(EllipsoidFan, SamplesOnACoordinatePlaneTakeThePlanarCase) {
  const Vec3 s(1.2, 1.0, 0.8);
  struct Case {
    int axis, sample;
    Vec3 d;
  };
  for (const Case& c : {Case{0, 100, Vec3(1.1, 0.3, -0.5)}, Case{1, 1, Vec3(0.2, 1.3, 0.4)}, Case{2, 39, Vec3(-0.6, 0.2, 1.0)}}) {
    // q at the sample: off the other planes, its coordinate on this one zero (outside the surface on z = 0).
    Vec3 q = c.axis == 2 ? Vec3(1.3, -0.25, 0.3) : Vec3(0.35, -0.25, 0.3);
    q[c.axis] = 0;
    const double tau = static_cast<double>(c.sample) / 300;
    Vec3 r1 = q - tau * c.d;
    r1[c.axis] = -tau * c.d[c.axis];   // so that r1 + τ·d rounds to (nearly) zero in that coordinate
    const Vec3 ours = ellipsoid_fan_sum<double>(s, r1, c.d);
    const Vec3 direct = to_double(direct_fan_sum(s, r1, c.d));
    EXPECT_LT((ours - direct).norm(), 1e-11) << "axis " << c.axis << " sample " << c.sample;
  }
}

// The Jacobian (the closed form through the implicit function theorem, summed in lanes) against central
// differences of the direct sum, on random chords: d(sum)/d(r1) and d(sum)/d(r1 + d).
TEST(EllipsoidFan, JacobianEqualsCentralDifferencesOfTheDirectSum) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> axis(0.7, 1.3), direction(-1, 1);
  for (int trial = 0; trial < 20; ++trial) {
    const Vec3 s = random_semi_axes(rng, axis);
    Vec3 r1, d;
    const Vec3 from = random_direction(rng, direction);
    chord(s, from, random_direction(rng, direction), r1, d);
    WrapVec3<WrapDual> sd, r1d, dd;
    for (int i = 0; i < 3; ++i) {
      sd[i] = WrapDual(s[i]);
      r1d[i] = WrapDual(r1[i], 6, i);   // d/d(r1)
      // d/d(r2) with r2 = r1 + d held: d moves with r2 and against r1.
      Eigen::Matrix<double, 6, 1> dd_seed = Eigen::Matrix<double, 6, 1>::Zero();
      dd_seed[3 + i] = 1, dd_seed[i] = -1;
      dd[i] = WrapDual(d[i], dd_seed);
    }
    const WrapVec3<WrapDual> ours = ellipsoid_fan_sum<WrapDual>(sd, r1d, dd);
    const double h = 1e-6;
    for (int j = 0; j < 6; ++j) {
      Vec3 r1p = r1, r1m = r1, dp = d, dm = d;
      if (j < 3) r1p[j] += h, r1m[j] -= h, dp[j] -= h, dm[j] += h;   // r1 moves, r2 stays
      else dp[j - 3] += h, dm[j - 3] -= h;                             // r2 moves
      const Vec3 fd = to_double((direct_fan_sum(s, r1p, dp) - direct_fan_sum(s, r1m, dm)) / (2 * h));
      for (int i = 0; i < 3; ++i)
        EXPECT_NEAR(ours[i].derivatives()[j], fd[i], 1e-6 * (1 + std::abs(fd[i]))) << "trial " << trial << " d/d" << j;
    }
  }
}

// The fan's loops have an eight-lane version for processors with AVX-512 and a four-lane one for the others, picked
// at load time; they must give the same numbers bit for bit (the same operations lane by lane, sums in the same
// pairs, no fused multiply-adds), so that a clinic's results do not depend on its processor. On a processor with
// AVX-512 this compares the two; elsewhere both calls take the four-lane version. Chords through ellipsoids of
// every shape, also with samples exactly on a coordinate plane (the loops' long way), values and derivatives.
TEST(EllipsoidFan, EveryVectorVersionGivesTheSameBits) {
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> axis(0.5, 1.5), direction(-1, 1);
  int compared = 0;
  for (int trial = 0; trial < 300; ++trial) {
    const Vec3 s = random_semi_axes(rng, axis);
    Vec3 from = random_direction(rng, direction), to = random_direction(rng, direction);
    if (trial % 3 == 1) from[trial % 2] = 0, to[trial % 2] = 0;   // the chord in a coordinate plane
    Vec3 r1, d;
    chord(s, from, to, r1, d);
    const Vec3 fast = ellipsoid_fan_sum<double>(s, r1, d), portable = ellipsoid_fan_sum<double>(s, r1, d, true);
    for (int i = 0; i < 3; ++i) EXPECT_EQ(fast[i], portable[i]) << "trial " << trial;
    WrapVec3<WrapDual> sd, r1d, dd;
    for (int i = 0; i < 3; ++i) sd[i] = WrapDual(s[i]), r1d[i] = WrapDual(r1[i], 6, i), dd[i] = WrapDual(d[i], 6, 3 + i);
    const WrapVec3<WrapDual> fast_d = ellipsoid_fan_sum<WrapDual>(sd, r1d, dd), portable_d = ellipsoid_fan_sum<WrapDual>(sd, r1d, dd, true);
    for (int i = 0; i < 3; ++i) {
      EXPECT_EQ(fast_d[i].value(), portable_d[i].value()) << "trial " << trial;
      for (int j = 0; j < 6; ++j) EXPECT_EQ(fast_d[i].derivatives()[j], portable_d[i].derivatives()[j]) << "trial " << trial << " d/d" << j;
    }
    ++compared;
  }
  EXPECT_EQ(compared, 300);
}
