// The fit of a whole map stored with it (issue 5, "the fit error per slice stored with it"): fitting every AR
// slice and level (threaded, deterministic, with progress and cancel), the fit section of the map file (bit-exact
// round trip, checksummed, damaged sections refused), evaluation at any pose (blend between AR slices and levels),
// and on the generic model's passive cuff map the K = 3 figures reported in docs/maps.md.
#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>
#include <sodium.h>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/maps/gaussian_fit.hpp"
#include "cuffwatch/maps/map_file.hpp"
#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/strain/map_builder.hpp"

using namespace cuffwatch;
using namespace cuffwatch::maps;

namespace {

std::string temp_dir() {
  const auto dir = std::filesystem::path(testing::TempDir()) / ("cw_map_fit_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir.string() + "/";
}

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

// Two bumps whose amplitudes and centres drift with AR and level, plus a ripple the form cannot represent (so the
// fits are not exact and the errors are real numbers to store and recompute).
double field(double ar, double pe, double se, double level) {
  const double x = pe / 160, y = se / 144;
  const double a1 = 3.0 + 0.02 * ar + 4.0 * level, a2 = 1.5 - 0.01 * ar;
  const double c1 = 0.25 + 0.001 * ar;
  return 0.4 + a1 * std::exp(-0.5 * (std::pow((x - c1) / 0.2, 2) + std::pow((y - 0.62) / 0.15, 2))) +
         a2 * std::exp(-0.5 * (std::pow((x - 0.75) / 0.1, 2) + std::pow((y - 0.21) / 0.25, 2))) +
         0.05 * std::sin(0.2 * pe) * std::cos(0.15 * se);
}

ScalarMap small_map(std::vector<double> levels) {
  const common::PoseGrid grid({-30, 10, 4}, {-20, 4, 45}, {0, 4, 36});
  ScalarMap m(grid, levels, {"tendon_strain", "percent", "cuff", "max", "", {}});
  const std::size_t L = m.level_count();
  for (int i = 0; i < grid.ar.count; ++i)
    for (int j = 0; j < grid.pe.count; ++j)
      for (int k = 0; k < grid.se.count; ++k)
        for (std::size_t l = 0; l < L; ++l)
          m.values[grid.index(i, j, k) * L + l] = field(grid.ar.node(i), grid.pe.node(j), grid.se.node(k), levels.empty() ? 0 : levels[l]);
  return m;
}

MapFit fit_of(const ScalarMap& m, int K, unsigned threads = 2) {
  MapFitOptions o;
  o.threads = threads;
  return run_map_fit(m, K, o).fit;
}

// RMSE and max |error| of one slice recomputed from the stored parameters against the map's nodes.
std::pair<double, double> recomputed_error(const ScalarMap& m, const MapFit& f, int i, int l) {
  double sum2 = 0, worst = 0;
  const std::size_t L = m.level_count();
  for (int j = 0; j < m.grid.pe.count; ++j)
    for (int k = 0; k < m.grid.se.count; ++k) {
      const double e = f.at(i, l).value(m.grid.pe.node(j), m.grid.se.node(k)) - m.values[m.grid.index(i, j, k) * L + l];
      sum2 += e * e;
      worst = std::max(worst, std::abs(e));
    }
  return {std::sqrt(sum2 / (m.grid.pe.count * m.grid.se.count)), worst};
}

TEST(MapFit, FitEverySliceThenWriteAndReadBackBitExact) {
  const std::string dir = temp_dir();
  for (const auto& levels : {std::vector<double>{}, std::vector<double>{0.0, 0.1, 0.25}}) {
    const ScalarMap m = small_map(levels);
    const MapFit fit = fit_of(m, 2);
    ASSERT_EQ(fit.slices.size(), static_cast<std::size_t>(4 * m.level_count()));
    EXPECT_EQ(fit.K, 2);
    EXPECT_EQ(fit.ar, m.grid.ar);
    EXPECT_EQ(fit.activation_levels, m.activation_levels);
    EXPECT_EQ(fit.pe_scale_deg, 160.0);
    EXPECT_EQ(fit.se_scale_deg, 144.0);
    const std::string path = dir + (levels.empty() ? "passive" : "active") + ".cwmap";
    write_map_file(path, m, &fit);
    const MapFileContents back = read_map_file_with_fit(path);
    ASSERT_TRUE(back.fit.has_value());
    EXPECT_EQ(back.map.values, m.values);
    EXPECT_EQ(back.map.info, m.info);
    // Every parameter, error, iteration count and option bit for bit (operator== compares doubles exactly).
    EXPECT_TRUE(*back.fit == fit);
    for (std::size_t n = 0; n < fit.slices.size(); ++n)
      for (int k = 0; k < 2; ++k)
        EXPECT_EQ(std::memcmp(&back.fit->slices[n].g[k], &fit.slices[n].g[k], sizeof(GaussianComponent)), 0) << n;
    // Re-encoding gives the same bytes; the map-only reader still reads the file.
    EXPECT_EQ(encode_map(back.map, &*back.fit), read_bytes(path));
    EXPECT_EQ(read_map_file(path).values, m.values);
    // Without a fit: the old format's bytes exactly, and no fit comes back.
    const std::string plain = encode_map(m);
    EXPECT_EQ(plain.find("\"fit\""), std::string::npos);
    EXPECT_FALSE(decode_map_file(plain, "plain").fit.has_value());
    EXPECT_LT(plain.size(), read_bytes(path).size());
  }
}

TEST(MapFit, StoredErrorsEqualThoseRecomputedFromTheStoredParameters) {
  const ScalarMap m = small_map({0.0, 0.2});
  const std::string path = temp_dir() + "errors.cwmap";
  const MapFit fitted = fit_of(m, 2);
  write_map_file(path, m, &fitted);
  const MapFileContents back = read_map_file_with_fit(path);
  const MapFit& f = *back.fit;
  double worst_rmse = 0;
  for (int i = 0; i < 4; ++i)
    for (int l = 0; l < 2; ++l) {
      const auto [rmse, max_abs] = recomputed_error(back.map, f, i, l);
      EXPECT_EQ(f.at(i, l).rmse_pp, rmse) << i << " " << l;
      EXPECT_EQ(f.at(i, l).max_abs_pp, max_abs) << i << " " << l;
      EXPECT_GT(rmse, 1e-3);   // the ripple is not representable: a real error, not a trivially exact fit
      EXPECT_LT(rmse, 0.1);    // but the bumps are fitted
      worst_rmse = std::max(worst_rmse, rmse);
    }
  EXPECT_DOUBLE_EQ(f.max_rmse_pp(), worst_rmse);
}

TEST(MapFit, ThreadCountDoesNotChangeTheFitAndWarmPassesNeverMakeItWorse) {
  const ScalarMap m = small_map({0.0, 0.2});
  MapFitOptions o;
  o.threads = 1;
  const MapFitRun one = run_map_fit(m, 3, o);
  o.threads = 2;
  const MapFitRun two = run_map_fit(m, 3, o);
  EXPECT_EQ(one.threads, 1u);
  EXPECT_EQ(two.threads, 2u);
  EXPECT_TRUE(one.fit == two.fit);
  EXPECT_EQ(one.passes, two.passes);
  o.max_warm_passes = 0;   // the greedy fits alone
  const MapFitRun greedy = run_map_fit(m, 3, o);
  EXPECT_EQ(greedy.passes, 0);
  for (std::size_t n = 0; n < greedy.fit.slices.size(); ++n)
    EXPECT_LE(two.fit.slices[n].rmse_pp, greedy.fit.slices[n].rmse_pp) << n;
  std::printf("small map K = 3: %d warm passes, %zu warm solves; max RMSE %.4f (greedy only %.4f) pp\n", two.passes, two.solves,
              two.fit.max_rmse_pp(), greedy.fit.max_rmse_pp());
}

TEST(MapFit, ProgressReportsEverySliceAndCancelStopsWithNoFit) {
  const ScalarMap m = small_map({0.0, 0.2});
  MapFitOptions o;
  o.threads = 2;
  std::size_t calls = 0, last_done = 0, last_total = 0;
  o.progress = [&](const MapFitProgress& p) {
    if (p.pass == 0) ++calls, last_done = std::max(last_done, p.done), last_total = p.total;
    EXPECT_LE(p.done, p.total);
    EXPECT_GE(p.seconds, 0);
  };
  const MapFitRun r = run_map_fit(m, 1, o);
  EXPECT_EQ(calls, 8u);
  EXPECT_EQ(last_done, 8u);
  EXPECT_EQ(last_total, 8u);
  EXPECT_FALSE(r.cancelled);

  std::atomic<bool> cancel{false};
  o.cancel = &cancel;
  o.progress = [&](const MapFitProgress& p) {
    if (p.done >= 2) cancel.store(true);
  };
  const MapFitRun c = run_map_fit(m, 1, o);
  EXPECT_TRUE(c.cancelled);
  EXPECT_TRUE(c.fit.slices.empty());
}

TEST(MapFit, EvaluationBlendsNeighbouringSlicesAndIsExactOnNodes) {
  const ScalarMap m = small_map({0.0, 0.1, 0.25});
  const MapFit f = fit_of(m, 2);
  const double pe = 37.0, se = 81.0;
  // On an AR node and a level: that slice's own closed form, bit for bit.
  for (int i = 0; i < 4; ++i)
    for (int l = 0; l < 3; ++l) {
      Eigen::Vector2d g;
      Eigen::Matrix2d h;
      const double v = f.at(i, l).evaluate(pe, se, &g, &h);
      const FitSample s = f.evaluate(m.grid.ar.node(i), pe, se, m.activation_levels[l]);
      EXPECT_EQ(s.value, v) << i << " " << l;
      EXPECT_EQ(s.gradient[1], g[0]);
      EXPECT_EQ(s.gradient[2], g[1]);
      EXPECT_EQ(s.hessian, h);
      EXPECT_FALSE(s.clamped);
    }
  // A quarter of the way from AR −20 to −10 and 40 % from level 0.1 to 0.25: the bilinear blend of four fits.
  const double ar = -17.5, act = 0.16;
  const double ta = 0.25, tl = 0.4;
  const auto v = [&](int i, int l) { return f.at(i, l).value(pe, se); };
  const double want = (1 - ta) * ((1 - tl) * v(1, 1) + tl * v(1, 2)) + ta * ((1 - tl) * v(2, 1) + tl * v(2, 2));
  const FitSample s = f.evaluate(ar, pe, se, act);
  EXPECT_NEAR(s.value, want, 1e-12);
  EXPECT_NEAR(s.gradient[0], ((1 - tl) * (v(2, 1) - v(1, 1)) + tl * (v(2, 2) - v(1, 2))) / 10.0, 1e-12);
  EXPECT_NEAR(s.d_activation, ((1 - ta) * (v(1, 2) - v(1, 1)) + ta * (v(2, 2) - v(2, 1))) / 0.15, 1e-10);
  // Smooth in PE/SE at that AR and activation: gradient and Hessian are the blend's, checked by central differences.
  const double h = 1e-3;
  const auto at = [&](double p, double e) { return f.evaluate(ar, p, e, act); };
  EXPECT_NEAR(s.gradient[1], (at(pe + h, se).value - at(pe - h, se).value) / (2 * h), 1e-9);
  EXPECT_NEAR(s.gradient[2], (at(pe, se + h).value - at(pe, se - h).value) / (2 * h), 1e-9);
  EXPECT_NEAR(s.hessian(0, 0), (at(pe + h, se).gradient[1] - at(pe - h, se).gradient[1]) / (2 * h), 1e-10);
  EXPECT_NEAR(s.hessian(0, 1), (at(pe, se + h).gradient[1] - at(pe, se - h).gradient[1]) / (2 * h), 1e-10);
  EXPECT_NEAR(s.hessian(1, 1), (at(pe, se + h).gradient[2] - at(pe, se - h).gradient[2]) / (2 * h), 1e-10);
  // The AR derivative of the blend agrees with a difference inside the interval (it is linear there).
  EXPECT_NEAR(s.gradient[0], (f.evaluate(ar + h, pe, se, act).value - f.evaluate(ar - h, pe, se, act).value) / (2 * h), 1e-9);
  // Beyond the ends: the end slice, flagged, no derivative along the clamped axis.
  const FitSample lo = f.evaluate(-45, pe, se, 0.3);
  EXPECT_TRUE(lo.clamped);
  EXPECT_EQ(lo.value, f.at(0, 2).value(pe, se));
  EXPECT_EQ(lo.gradient[0], 0.0);
  EXPECT_EQ(lo.d_activation, 0.0);
  EXPECT_EQ(f.evaluate(5, pe, se, 0.0).value, f.at(3, 0).value(pe, se));
  // NaN and a missing activation are errors; a passive fit ignores the activation.
  EXPECT_THROW((void)f.evaluate(0, std::nan(""), se, 0.1), MapError);
  EXPECT_THROW((void)f.evaluate(0, pe, se), MapError);
  const MapFit passive = fit_of(small_map({}), 1);
  EXPECT_EQ(passive.evaluate(-20, pe, se).value, passive.evaluate(-20, pe, se, 0.3).value);
}

// A damaged or foreign fit section is refused with a message naming the file; the checksum covers the fit block.
TEST(MapFit, DamagedFitSectionsAreClearErrors) {
  const ScalarMap m = small_map({});
  const MapFit f = fit_of(m, 1);
  const std::string good = encode_map(m, &f);
  std::uint64_t header_len = 0;
  std::memcpy(&header_len, good.data() + 12, 8);
  const std::string header = good.substr(20, header_len);
  const std::string data = good.substr(20 + header_len, good.size() - 20 - header_len - 32);
  const auto reseal = [&](const std::string& h, const std::string& d) {
    std::string hh = h;
    while ((20 + hh.size()) % 8) hh.push_back(' ');
    std::string out = good.substr(0, 12);
    const std::uint64_t n = hh.size();
    out.append(reinterpret_cast<const char*>(&n), 8);
    out += hh + d;
    unsigned char sum[32];
    crypto_generichash(sum, 32, reinterpret_cast<const unsigned char*>(out.data()), out.size(), nullptr, 0);
    return out.append(reinterpret_cast<const char*>(sum), 32);
  };
  const auto edited = [&](auto edit) {
    nlohmann::json h = nlohmann::json::parse(header);
    edit(h);
    return reseal(h.dump(), data);
  };
  std::string flipped_fit = good;
  flipped_fit[good.size() - 32 - 8 * 3] ^= 0x01;   // a bit of the last slice's rmse
  std::string bad_width = data;
  const double minus = -0.1;
  std::memcpy(bad_width.data() + 8 * m.values.size() + 8 * 3, &minus, 8);   // slice 0's sx
  std::string bad_flag = data;
  const double two = 2.0;
  std::memcpy(bad_flag.data() + data.size() - 8, &two, 8);   // the last slice's converged

  const std::vector<std::pair<std::string, std::string>> cases = {
      {flipped_fit, "checksum mismatch"},
      {reseal(header, data.substr(0, data.size() - 8)), "the header says 6480 + 40 of the fit"},
      {edited([](auto& h) { h["fit"]["K"] = 2; }), "'fit.value_count' must be 60"},
      {edited([](auto& h) { h["fit"]["K"] = 0; }), "'fit.K' must be between 1 and 1000"},
      {edited([](auto& h) { h["fit"]["format"] = "other"; }), "'fit.format' must be"},
      {edited([](auto& h) { h["fit"]["slice_count"] = 5; }), "'fit.slice_count' must be 4"},
      {edited([](auto& h) { h["fit"]["normalisation"]["pe_scale_deg"] = 180.0; }), "normalisation"},
      {edited([](auto& h) { h["fit"]["options"].erase("sigma_min"); }), "'fit.options.sigma_min' is missing"},
      {edited([](auto& h) { h["fit"]["options"]["sigma_min"] = 0.0; }), "sigma_min"},
      {edited([](auto& h) { h["fit"] = 3; }), "'fit' must be an object"},
      {reseal(header, bad_width), "has a width <= 0"},
      {reseal(header, bad_flag), "converged 0 or 1"},
  };
  for (std::size_t n = 0; n < cases.size(); ++n) {
    try {
      (void)decode_map_file(cases[n].first, "fit.cwmap");
      ADD_FAILURE() << "case " << n << " read without error";
    } catch (const MapError& e) {
      EXPECT_NE(std::string(e.what()).find("fit.cwmap"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(cases[n].second), std::string::npos) << "case " << n << ": " << e.what();
    }
  }
  // A fit of another map is refused when writing.
  const ScalarMap active = small_map({0.0, 0.2});
  EXPECT_THROW((void)encode_map(active, &f), MapError);
  MapFit other_axis = f;
  other_axis.ar.start_deg += 1;
  EXPECT_THROW((void)encode_map(m, &other_axis), MapError);
  // Bad run options.
  MapFitOptions o;
  o.max_warm_passes = -1;
  EXPECT_THROW((void)run_map_fit(m, 1, o), common::Error);
  EXPECT_THROW((void)run_map_fit(m, 0, MapFitOptions{}), common::Error);
}

// The passive `cuff` map of the generic model over the whole standard grid (2.4 s to build, ≈ 3 s to fit on 2
// threads): the K = 3 fit's error per AR slice, stored with the map and read back.
TEST(MapFitCuffMap, KEquals3FiguresStoredWithTheMap) {
  const std::string shared = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/";
  const model::Model model = model::read_osim_file(shared + "models/ThoracoscapularShoulderModel.osim");
  strain::MapBuildOptions bo;
  bo.threads = 2;
  const strain::MapBuildResult built = strain::build_strain_maps(model, bo);
  const ScalarMap& cuff = built.map("cuff");
  MapFitOptions o;
  o.threads = 2;
  const MapFitRun run = run_map_fit(cuff, 3, o);
  const MapFit& f = run.fit;
  std::printf("cuff K = 3: max RMSE %.4f pp, mean %.4f pp; %d warm passes, %zu warm solves, %.1f s on %u threads\n",
              f.max_rmse_pp(), f.mean_rmse_pp(), run.passes, run.solves, run.seconds, run.threads);
  // docs/maps.md ("Gaussian fit"): K = 3 max 0.257 pp, mean 0.177 pp per AR slice, the fit's own figures (the
  // authors' fit of their map: max 0.562, mean 0.369; spec seed-002a §3.2.1). Tolerance ±0.005 pp: the figures are
  // given to 3 decimals and the fit of each slice is the best of several local optima, which the warm passes may
  // improve a little.
  EXPECT_NEAR(f.max_rmse_pp(), 0.257, 0.005);
  EXPECT_NEAR(f.mean_rmse_pp(), 0.177, 0.005);
  EXPECT_LE(f.max_rmse_pp(), 0.562);
  const std::string path = temp_dir() + "cuff.cwmap";
  write_map_file(path, cuff, &f);
  const MapFileContents back = read_map_file_with_fit(path);
  ASSERT_TRUE(back.fit.has_value());
  EXPECT_TRUE(*back.fit == f);
  for (int i = 0; i < cuff.grid.ar.count; ++i) {
    const auto [rmse, max_abs] = recomputed_error(back.map, *back.fit, i, 0);
    EXPECT_EQ(back.fit->at(i).rmse_pp, rmse) << i;
    EXPECT_EQ(back.fit->at(i).max_abs_pp, max_abs) << i;
  }
}

}  // namespace
