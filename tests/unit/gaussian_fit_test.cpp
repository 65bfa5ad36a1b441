// The sum-of-Gaussians fit of map slices: it recovers a known sum exactly, its closed-form gradient and Hessian
// agree with central differences, and on the generic model's passive `cuff` map its K = 3 error is compared with
// the authors' own fit of the same form (max 0.562 / mean 0.369 pp, BATON repository, spec seed-002a §3.2.1).
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <string>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/maps/gaussian_fit.hpp"
#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/strain/map_builder.hpp"

using namespace cuffwatch;
using namespace cuffwatch::maps;

namespace {

// Two well-separated bumps of different widths on a 0.4 pp floor, on the standard PE × SE axes.
SliceFit two_known_gaussians() {
  SliceFit t;
  t.g = {{3.0, 40.0 / 160, 90.0 / 144, 0.20, 0.15}, {1.5, 120.0 / 160, 30.0 / 144, 0.10, 0.25}};
  t.offset = 0.4;
  return t;
}

MapSlice sampled(const SliceFit& f) {
  MapSlice s = make_slice(SliceAxes{});
  for (int i = 0; i < s.pe_count; ++i)
    for (int j = 0; j < s.se_count; ++j) s.values[static_cast<std::size_t>(i) * s.se_count + j] = f.value(s.pe_deg(i), s.se_deg(j));
  return s;
}

TEST(GaussianFit, RecoversTwoKnownGaussiansExactly) {
  const SliceFit truth = two_known_gaussians();
  SliceFit fit = fit_slice(sampled(truth), 2);
  ASSERT_EQ(fit.g.size(), 2u);
  std::sort(fit.g.begin(), fit.g.end(), [](const auto& a, const auto& b) { return a.x0 < b.x0; });
  std::printf("two known Gaussians: RMSE %.3g pp, max |err| %.3g pp, %d iterations\n", fit.rmse_pp, fit.max_abs_pp, fit.iterations);
  EXPECT_LT(fit.rmse_pp, 1e-9);
  EXPECT_LT(fit.max_abs_pp, 1e-8);
  EXPECT_NEAR(fit.offset, truth.offset, 1e-8);
  for (int k = 0; k < 2; ++k) {
    EXPECT_NEAR(fit.g[k].A, truth.g[k].A, 1e-7) << k;
    EXPECT_NEAR(fit.g[k].x0, truth.g[k].x0, 1e-8) << k;
    EXPECT_NEAR(fit.g[k].y0, truth.g[k].y0, 1e-8) << k;
    EXPECT_NEAR(std::abs(fit.g[k].sx), truth.g[k].sx, 1e-8) << k;
    EXPECT_NEAR(std::abs(fit.g[k].sy), truth.g[k].sy, 1e-8) << k;
  }
}

TEST(GaussianFit, GradientAndHessianMatchCentralDifferences) {
  SliceFit f = two_known_gaussians();
  f.g.push_back({-0.8, 0.3, 0.4, 0.12, 0.3});   // a signed dip too
  const double h = 1e-3;   // degrees
  for (double pe : {-20.0, 10.0, 37.5, 64.0, 118.0, 150.0})
    for (double se : {0.0, 25.0, 61.0, 92.0, 136.0}) {
      Eigen::Vector2d g;
      Eigen::Matrix2d H;
      const double v = f.evaluate(pe, se, &g, &H);
      EXPECT_DOUBLE_EQ(v, f.value(pe, se));
      EXPECT_EQ(g, f.gradient(pe, se));
      EXPECT_EQ(H, f.hessian(pe, se));
      const Eigen::Vector2d fd((f.value(pe + h, se) - f.value(pe - h, se)) / (2 * h),
                               (f.value(pe, se + h) - f.value(pe, se - h)) / (2 * h));
      EXPECT_NEAR(g[0], fd[0], 1e-9) << pe << " " << se;
      EXPECT_NEAR(g[1], fd[1], 1e-9) << pe << " " << se;
      Eigen::Matrix2d fdH;
      fdH.col(0) = (f.gradient(pe + h, se) - f.gradient(pe - h, se)) / (2 * h);
      fdH.col(1) = (f.gradient(pe, se + h) - f.gradient(pe, se - h)) / (2 * h);
      EXPECT_LT((H - fdH).cwiseAbs().maxCoeff(), 1e-10) << pe << " " << se;
      EXPECT_DOUBLE_EQ(H(0, 1), H(1, 0));
    }
}

TEST(GaussianFit, BadInputIsRefusedClearly) {
  const MapSlice s = sampled(two_known_gaussians());
  for (int K : {0, -1}) {
    try {
      fit_slice(s, K);
      FAIL() << "K = " << K << " accepted";
    } catch (const common::Error& e) {
      EXPECT_EQ(e.field(), "K");
      EXPECT_NE(std::string(e.what()).find("K must be >= 1"), std::string::npos) << e.what();
    }
  }
  MapSlice bad = s;
  bad.values[5 * bad.se_count + 7] = std::numeric_limits<double>::quiet_NaN();
  try {
    fit_slice(bad, 2);
    FAIL() << "NaN accepted";
  } catch (const common::Error& e) {
    EXPECT_EQ(e.kind(), common::ErrorKind::invalid_input);
    std::printf("NaN refused: %s\n", e.what());
  }
  MapSlice wrong_size = s;
  wrong_size.values.pop_back();
  EXPECT_THROW(fit_slice(wrong_size, 2), common::Error);
  GaussianFitOptions o;
  o.sigma_min = 0;
  EXPECT_THROW(fit_slice(s, 2, o), common::Error);
}

// An active map: one fit per AR slice and activation level, each the slice's own (the amplitude grows with AR
// and level here, so a fit put at the wrong index would miss by ≥ 0.5 pp).
TEST(GaussianFit, ActiveMapGetsOneFitPerArAndLevel) {
  const common::PoseGrid grid({-90, 4, 3}, {-20, 4, 45}, {0, 4, 36});
  ScalarMap m(grid, {0.0, 0.25}, {"tendon_strain", "percent", "Supraspinatus_A", "element", "", {}});
  auto truth = [](int i, int l) {
    SliceFit t = two_known_gaussians();
    t.g[0].A += 0.5 * i + 1.0 * l;
    return t;
  };
  for (int i = 0; i < grid.ar.count; ++i)
    for (int l = 0; l < 2; ++l)
      for (int j = 0; j < grid.pe.count; ++j)
        for (int k = 0; k < grid.se.count; ++k) m.set(i, j, k, l, truth(i, l).value(grid.pe.node(j), grid.se.node(k)));
  const MapFit fit = fit_map(m, 2);
  ASSERT_EQ(fit.ar_count, 3);
  ASSERT_EQ(fit.level_count, 2);
  ASSERT_EQ(fit.slices.size(), 6u);
  for (int i = 0; i < 3; ++i)
    for (int l = 0; l < 2; ++l) {
      EXPECT_LT(fit.at(i, l).rmse_pp, 1e-9) << i << " " << l;
      EXPECT_NEAR(fit.at(i, l).value(40, 92), truth(i, l).value(40, 92), 1e-8) << i << " " << l;
    }
  EXPECT_LT(fit.max_rmse_pp(), 1e-9);
  EXPECT_THROW(fit_map(m, 0), common::Error);
}

// The passive `cuff` map (max over all 8 elements) of the generic model over the whole standard grid.
class GaussianFitCuffMap : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const std::string shared = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/";
    const model::Model m = model::read_osim_file(shared + "models/ThoracoscapularShoulderModel.osim");
    strain::MapBuildOptions o;
    o.threads = 2;
    built = std::make_unique<strain::MapBuildResult>(strain::build_strain_maps(m, o));
    std::printf("passive cuff map: %zu poses in %.2f s on %u threads\n", built->poses_done, built->seconds, built->threads);
  }
  static void TearDownTestSuite() { built.reset(); }
  static std::unique_ptr<strain::MapBuildResult> built;
};
std::unique_ptr<strain::MapBuildResult> GaussianFitCuffMap::built;

TEST_F(GaussianFitCuffMap, KEquals3AgainstTheAuthorsFitAndTheDefaultK) {
  const ScalarMap& cuff = built->map("cuff");
  auto t0 = std::chrono::steady_clock::now();
  const MapFit fit3 = fit_map(cuff, 3);
  const double seconds3 = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(fit3.slices.size(), static_cast<std::size_t>(cuff.grid.ar.count));
  std::printf("K = 3 fit of the passive cuff map, RMSE per AR slice (pp):\n");
  for (int i = 0; i < fit3.ar_count; ++i)
    std::printf("  AR %4.0f: RMSE %.3f  max|err| %.3f  (%d it%s)\n", cuff.grid.ar.node(i), fit3.at(i).rmse_pp,
                fit3.at(i).max_abs_pp, fit3.at(i).iterations, fit3.at(i).converged ? "" : ", not converged");
  // The authors' K = 3 fit of their passive all-tendon map: max 0.562, mean 0.369 pp RMSE per slice (spec
  // seed-002a §3.2.1, from interpolating_strainmaps.py). Ours must not be worse on the max.
  std::printf("K = 3: max RMSE %.3f pp (authors 0.562), mean %.3f pp (authors 0.369) -> mean %s; %.1f s\n",
              fit3.max_rmse_pp(), fit3.mean_rmse_pp(), fit3.mean_rmse_pp() < 0.369 ? "beats theirs" : "does NOT beat theirs",
              seconds3);
  EXPECT_LE(fit3.max_rmse_pp(), 0.562);
  for (const auto& s : fit3.slices) {
    EXPECT_TRUE(std::isfinite(s.rmse_pp));
    EXPECT_GE(s.max_abs_pp, s.rmse_pp);
  }

  // The default rule: the smallest K with a max RMSE <= 0.3 pp; it must exist for K <= 8.
  t0 = std::chrono::steady_clock::now();
  const KChoice choice = choose_k(cuff, 0.3, 8);
  const double seconds_k = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  for (std::size_t k = 0; k < choice.max_rmse_by_k.size(); ++k)
    std::printf("  K = %zu: max RMSE %.3f pp\n", k + 1, choice.max_rmse_by_k[k]);
  std::printf("default K (smallest with max RMSE <= 0.3 pp): %d (mean %.3f pp); choose_k took %.1f s\n", choice.K,
              choice.fit.mean_rmse_pp(), seconds_k);
  EXPECT_GE(choice.K, 1) << "no K <= 8 reaches a max RMSE of 0.3 pp";
  if (choice.K >= 1) {
    EXPECT_LE(choice.fit.max_rmse_pp(), 0.3);
  }
}

}  // namespace
