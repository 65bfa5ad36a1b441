// The fit file (docs/maps.md, "The fit file"): a map's Gaussian fit stored without the map, naming the map it is
// of (grid, levels, info, the map file's checksum). Bit-exact round trip, the fit block laid out as a map file's
// fit section, a small fraction of the map's bytes, damage refused with a message naming the file.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>

#include "cuffwatch/maps/gaussian_fit.hpp"
#include "cuffwatch/maps/map_file.hpp"

using namespace cuffwatch;
using namespace cuffwatch::maps;

namespace {

std::string temp_dir() {
  const auto dir = std::filesystem::path(testing::TempDir()) / ("cw_map_fit_file_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir.string() + "/";
}

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

std::string hex(const std::string& bytes) {
  static const char* digits = "0123456789abcdef";
  std::string out;
  for (unsigned char c : bytes) out += digits[c >> 4], out += digits[c & 15];
  return out;
}
// A map file's own checksum (its last 32 bytes), as a set's manifest lists it.
std::string checksum_of(const std::string& file_bytes) { return hex(file_bytes.substr(file_bytes.size() - 32)); }

ScalarMap map_on(const common::PoseGrid& grid, std::vector<double> levels) {
  ScalarMap m(grid, std::move(levels), {"tendon_strain", "percent", "Supraspinatus_A", "element", std::string(64, 'c'), {{"k", "v"}}});
  for (std::size_t n = 0; n < m.values.size(); ++n) m.values[n] = 0.5 + std::sin(0.001 * static_cast<double>(n));
  return m;
}

// A fit of every slice of `m` with numbers that are not round (so a lost bit would show), as the fitter would
// leave them: widths > 0, iterations whole, converged 0 or 1.
MapFit synthetic_fit(const ScalarMap& m, int K) {
  MapFit f;
  f.K = K;
  f.ar = m.grid.ar;
  f.ar_count = m.grid.ar.count;
  f.activation_levels = m.activation_levels;
  f.level_count = static_cast<int>(m.level_count());
  f.slices.resize(static_cast<std::size_t>(f.ar_count) * f.level_count);
  for (std::size_t n = 0; n < f.slices.size(); ++n) {
    SliceFit& s = f.slices[n];
    const double t = static_cast<double>(n) + 0.1;
    for (int k = 0; k < K; ++k)
      s.g.push_back({std::sin(t + k), 0.5 + 0.3 * std::cos(t * 1.7 + k), 0.4 + 0.2 * std::sin(t * 0.3), 0.1 + 0.05 * std::exp(-t / 1e3), 0.2 / 3});
    s.offset = std::cos(t) / 7, s.rmse_pp = 0.01 * (1 + std::sin(t)), s.max_abs_pp = 0.05 / 3 + 1e-3 * t;
    s.iterations = static_cast<int>(n % 40), s.converged = n % 5 != 0;
  }
  f.validate("synthetic fit");
  return f;
}

std::uint64_t header_length(const std::string& bytes) {
  std::uint64_t h = 0;
  std::memcpy(&h, bytes.data() + 12, 8);
  return h;
}

template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const MapError& e) {
    return e.what();
  }
  return "no error";
}

}  // namespace

TEST(MapFitFile, RoundTripIsBitExactAndNamesTheMap) {
  const std::string dir = temp_dir();
  const common::PoseGrid grid({-30, 10, 4}, {-20, 4, 45}, {0, 4, 36});
  for (const auto& levels : {std::vector<double>{}, std::vector<double>{0.0, 0.1, 0.25}}) {
    const ScalarMap m = map_on(grid, levels);
    const MapFit fit = synthetic_fit(m, 3);
    const std::string map_file = encode_map(m);
    const std::string with_fit = encode_map(m, &fit);
    const std::string path = dir + (levels.empty() ? "passive" : "active") + kMapFitFileExtension;
    write_map_fit_file(path, m, fit, checksum_of(map_file));
    const std::string bytes = read_bytes(path);
    EXPECT_EQ(bytes, encode_map_fit(m, fit, checksum_of(map_file)));

    const MapFitFileContents back = read_map_fit_file(path);
    EXPECT_TRUE(back.fit == fit) << "every parameter, error, count and option bit for bit";
    for (std::size_t n = 0; n < fit.slices.size(); ++n)
      for (int k = 0; k < 3; ++k)
        EXPECT_EQ(std::memcmp(&back.fit.slices[n].g[k], &fit.slices[n].g[k], sizeof(GaussianComponent)), 0) << n;
    EXPECT_EQ(back.map.info, m.info);
    EXPECT_EQ(back.map.grid, m.grid);
    EXPECT_EQ(back.map.activation_levels, m.activation_levels);
    EXPECT_TRUE(back.map.values.empty()) << "the map's values are not in the fit file";
    EXPECT_EQ(back.map_checksum, checksum_of(map_file));
    // Re-encoding what was read gives the same bytes (the map's identity alone is enough to write it).
    EXPECT_EQ(encode_map_fit(back.map, back.fit, back.map_checksum), bytes);

    // The fit's block is the map file's fit section byte for byte, and nothing else follows the header.
    const std::size_t F = fit.slices.size() * (5 * 3 + 5);
    const std::uint64_t H = header_length(bytes);
    EXPECT_EQ(bytes.size(), 20 + H + 8 * F + 32);
    EXPECT_EQ(bytes.substr(20 + H, 8 * F), with_fit.substr(with_fit.size() - 32 - 8 * F, 8 * F));
    EXPECT_EQ((20 + H) % 8, 0u);
    EXPECT_LT(bytes.size(), with_fit.size() - map_file.size() + 4096) << "the fit and a small header";
  }
}

// The standard grid (48 × 45 × 36) at the standard 100 activation levels and passive: the fit file against the map
// file with its fit (what a set's fit file was before).
TEST(MapFitFile, AStandardMapsFitFileIsAFiftiethOfTheMapOrLess) {
  const common::PoseGrid standard({-90, 4, 48}, {-20, 4, 45}, {0, 4, 36});
  for (const auto& levels : {std::vector<double>{}, default_activation_levels()}) {
    const ScalarMap m = map_on(standard, levels);
    const MapFit fit = synthetic_fit(m, 3);
    const std::string map_and_fit = encode_map(m, &fit);
    const std::string alone = encode_map_fit(m, fit, checksum_of(encode_map(m)));
    const std::size_t F = 48 * m.level_count() * 20;
    EXPECT_EQ(alone.size(), 20 + header_length(alone) + 8 * F + 32);
    EXPECT_LT(alone.size() * 50, map_and_fit.size()) << alone.size() << " vs " << map_and_fit.size();
    RecordProperty(levels.empty() ? "passive_bytes" : "active_bytes", std::to_string(alone.size()));
    RecordProperty(levels.empty() ? "passive_map_and_fit_bytes" : "active_map_and_fit_bytes", std::to_string(map_and_fit.size()));
  }
}

TEST(MapFitFile, DamageAndForeignFilesAreClearErrorsNamingTheFile) {
  const common::PoseGrid grid({-30, 10, 4}, {-20, 4, 45}, {0, 4, 36});
  const ScalarMap m = map_on(grid, {0.0, 0.2});
  const MapFit fit = synthetic_fit(m, 2);
  const std::string sum = checksum_of(encode_map(m));
  const std::string good = encode_map_fit(m, fit, sum);
  const auto read_as = [](const std::string& bytes) { return error_of([&] { (void)decode_map_fit(bytes, "TeresMinor.cwfit"); }); };
  const auto expect = [&](const std::string& bytes, const std::string& what) {
    const std::string e = read_as(bytes);
    EXPECT_NE(e.find("TeresMinor.cwfit"), std::string::npos) << e;
    EXPECT_NE(e.find(what), std::string::npos) << "want \"" << what << "\", got: " << e;
  };
  // A flipped bit anywhere: in the header, in the fit's numbers, in the checksum.
  for (const std::size_t at : {std::size_t{40}, 20 + header_length(good) + 17, good.size() - 3}) {
    std::string bad = good;
    bad[at] ^= 0x10;
    expect(bad, "checksum mismatch");
  }
  expect(good.substr(0, good.size() - 8), "checksum mismatch");
  expect(good.substr(0, 30), "truncated");
  std::string version = good;
  version[8] = 7;
  expect(version, "fit file version 7 is not supported");
  // A map file is not a fit file, nor the other way round.
  expect(encode_map(m, &fit), "not a cuffwatch fit file (bad magic)");
  const std::string as_map = error_of([&] { (void)decode_map_file(good, "m.cwmap"); });
  EXPECT_NE(as_map.find("m.cwmap: not a cuffwatch map file (bad magic)"), std::string::npos) << as_map;
  // Writing: the fit must be of the map, the map file's checksum 64 lower-case hex digits.
  MapFit other_axis = fit;
  other_axis.ar.start_deg += 1;
  EXPECT_NE(error_of([&] { (void)encode_map_fit(m, other_axis, sum); }).find("AR axis is not the map's"), std::string::npos);
  EXPECT_NE(error_of([&] { (void)encode_map_fit(map_on(grid, {}), fit, sum); }).find("activation levels"), std::string::npos);
  EXPECT_NE(error_of([&] { (void)encode_map_fit(m, fit, "ABC"); }).find("checksum must be 64 lower-case hex"), std::string::npos);
  const std::string dir = temp_dir();
  EXPECT_NE(error_of([&] { write_map_fit_file(dir + "no/such/dir/x.cwfit", m, fit, sum); }).find("x.cwfit"), std::string::npos);
}
