// Maps over the pose grid: the lookup returns the stored value at every node, reproduces a function linear in each
// axis (and its gradient) between nodes, clamps and flags outside the grid; the map file round-trips bit for bit
// and every kind of damage is a MapError naming the file and the fault; .npy round-trips exactly, including the
// authors' SS_0.npy; the cache key is stable and changes with every part of a build. Files go to a temp dir.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <signal.h>
#include <sodium.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cuffwatch/maps/map_file.hpp"
#include "cuffwatch/maps/npy.hpp"
#include "cuffwatch/maps/scalar_map.hpp"

using namespace cuffwatch::maps;
using cuffwatch::common::PoseAxis;
using cuffwatch::common::PoseGrid;
using ::testing::HasSubstr;

namespace {

const std::string kShared = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/";

std::string temp_dir() {
  const auto dir = std::filesystem::path(testing::TempDir()) / ("cw_scalar_map_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir.string() + "/";
}

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}
void write_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << bytes;
}

MapInfo strain_info(const std::string& element = "Supraspinatus_A") {
  return {"tendon_strain", "percent", element, "element", std::string(64, 'a'), {{"equilibrium", "compliant"}}};
}

template <class F>
ScalarMap make_map(const PoseGrid& grid, std::vector<double> levels, F f) {
  ScalarMap m(grid, std::move(levels), strain_info());
  for (int i = 0; i < grid.ar.count; ++i)
    for (int j = 0; j < grid.pe.count; ++j)
      for (int k = 0; k < grid.se.count; ++k) {
        if (!m.is_active()) {
          m.set(i, j, k, f(grid.ar.node(i), grid.pe.node(j), grid.se.node(k), 0.0));
        } else {
          for (int l = 0; l < static_cast<int>(m.activation_levels.size()); ++l)
            m.set(i, j, k, l, f(grid.ar.node(i), grid.pe.node(j), grid.se.node(k), m.activation_levels[l]));
        }
      }
  return m;
}

ScalarMap random_map(const PoseGrid& grid, std::vector<double> levels, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-3, 12);
  return make_map(grid, std::move(levels), [&](double, double, double, double) { return u(rng); });
}

double linear(double ar, double pe, double se, double a) { return 3.0 + 0.5 * ar - 0.25 * pe + 0.125 * se + 7.0 * a; }

const PoseGrid kSmall(PoseAxis{-10, 5, 4}, PoseAxis{0, 2.5, 3}, PoseAxis{20, 10, 5});

bool bit_equal(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

// ---- lookup ------------------------------------------------------------------------------------------------------

TEST(ScalarMapLookup, ExactAtEveryNode) {
  const ScalarMap m = random_map(PoseGrid::standard(), {}, 1);
  for (int i = 0; i < 48; ++i)
    for (int j = 0; j < 45; ++j)
      for (int k = 0; k < 36; ++k) {
        const MapSample s = m.sample(-90 + 4 * i, -20 + 4 * j, 4 * k);
        ASSERT_EQ(s.value, m.at(i, j, k)) << i << " " << j << " " << k;
        ASSERT_FALSE(s.clamped);
      }
  const ScalarMap active = random_map(kSmall, {0.0, 0.1, 0.25, 0.5}, 2);
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 5; ++k)
        for (int l = 0; l < 4; ++l)
          ASSERT_EQ(active.sample(kSmall.ar.node(i), kSmall.pe.node(j), kSmall.se.node(k), active.activation_levels[l]).value,
                    active.at(i, j, k, l));
}

TEST(ScalarMapLookup, LinearFunctionReproducedBetweenNodesWithItsGradient) {
  const ScalarMap m = make_map(PoseGrid::standard(), {}, linear);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> ar(-90, 98), pe(-20, 156), se(0, 140);
  for (int n = 0; n < 2000; ++n) {
    const double a = ar(rng), p = pe(rng), s = se(rng);
    const MapSample x = m.sample(a, p, s);
    ASSERT_NEAR(x.value, linear(a, p, s, 0), 1e-12);
    ASSERT_NEAR(x.gradient[0], 0.5, 1e-12);
    ASSERT_NEAR(x.gradient[1], -0.25, 1e-12);
    ASSERT_NEAR(x.gradient[2], 0.125, 1e-12);
    ASSERT_EQ(x.d_activation, 0.0);
    ASSERT_FALSE(x.clamped);
  }
}

TEST(ScalarMapLookup, ActivationIsInterpolatedLinearly) {
  const ScalarMap m = make_map(kSmall, default_activation_levels(), linear);
  ASSERT_EQ(m.activation_levels.size(), 100u);
  EXPECT_EQ(m.activation_levels[1], 0.005);
  EXPECT_EQ(m.activation_levels[99], 0.495);
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> ar(-10, 5), pe(0, 5), se(20, 60), act(0, 0.495);
  for (int n = 0; n < 500; ++n) {
    const double a = ar(rng), p = pe(rng), s = se(rng), u = act(rng);
    const MapSample x = m.sample(a, p, s, u);
    ASSERT_NEAR(x.value, linear(a, p, s, u), 1e-12);
    ASSERT_NEAR(x.d_activation, 7.0, 1e-9);
    ASSERT_NEAR(x.gradient[0], 0.5, 1e-12);
    ASSERT_FALSE(x.clamped);
  }
  // Uneven levels: half-way between 0.1 and 0.25 is the mean of the two levels' values.
  const ScalarMap uneven = random_map(kSmall, {0.0, 0.1, 0.25, 0.5}, 5);
  const MapSample mid = uneven.sample(-5, 2.5, 30, 0.175);
  EXPECT_NEAR(mid.value, 0.5 * (uneven.at(1, 1, 1, 1) + uneven.at(1, 1, 1, 2)), 1e-12);
  EXPECT_NEAR(mid.d_activation, (uneven.at(1, 1, 1, 2) - uneven.at(1, 1, 1, 1)) / 0.15, 1e-9);
}

TEST(ScalarMapLookup, GradientMatchesCentralDifferencesOnANonlinearMap) {
  const auto f = [](double ar, double pe, double se, double a) {
    return std::sin(ar / 30) * std::cos(pe / 40) + 0.001 * se * se + std::exp(-a) * pe / 50;
  };
  for (const bool active : {false, true}) {
    const ScalarMap m = make_map(PoseGrid::standard(), active ? std::vector<double>{0, 0.1, 0.2} : std::vector<double>{}, f);
    std::mt19937_64 rng(6);
    std::uniform_int_distribution<int> i(0, 46), j(0, 43), k(0, 34);
    std::uniform_real_distribution<double> frac(0.1, 0.9), act(0.01, 0.19);
    const double h = 1e-3;
    for (int n = 0; n < 500; ++n) {
      // inside a cell, away from its faces, so the difference quotient stays within one trilinear piece
      const double a = -90 + 4 * (i(rng) + frac(rng)), p = -20 + 4 * (j(rng) + frac(rng)), s = 4 * (k(rng) + frac(rng));
      const double u = active ? act(rng) : std::nan("");
      const MapSample x = m.sample(a, p, s, u);
      ASSERT_NEAR(x.gradient[0], (m.sample(a + h, p, s, u).value - m.sample(a - h, p, s, u).value) / (2 * h), 1e-8);
      ASSERT_NEAR(x.gradient[1], (m.sample(a, p + h, s, u).value - m.sample(a, p - h, s, u).value) / (2 * h), 1e-8);
      ASSERT_NEAR(x.gradient[2], (m.sample(a, p, s + h, u).value - m.sample(a, p, s - h, u).value) / (2 * h), 1e-8);
      if (active && std::abs(u - 0.1) > 2e-6) {
        ASSERT_NEAR(x.d_activation, (m.sample(a, p, s, u + 1e-6).value - m.sample(a, p, s, u - 1e-6).value) / 2e-6, 1e-6);
      }
    }
  }
}

TEST(ScalarMapLookup, OutsideTheGridClampsToTheBoundaryAndFlags) {
  const ScalarMap m = random_map(PoseGrid::standard(), {}, 7);
  // AR beyond 98°: the value on the AR = 98° face, no AR derivative, the others those of the face.
  const MapSample face = m.sample(98, 61, 33);
  const MapSample out = m.sample(120, 61, 33);
  EXPECT_FALSE(face.clamped);
  EXPECT_TRUE(out.clamped);
  EXPECT_EQ(out.value, face.value);
  EXPECT_EQ(out.gradient[0], 0.0);
  EXPECT_NE(face.gradient[0], 0.0);
  EXPECT_EQ(out.gradient[1], face.gradient[1]);
  EXPECT_EQ(out.gradient[2], face.gradient[2]);
  // Below every axis at once: the corner node, all derivatives 0.
  const MapSample corner = m.sample(-100, -30, -1);
  EXPECT_TRUE(corner.clamped);
  EXPECT_EQ(corner.value, m.at(0, 0, 0));
  EXPECT_EQ(corner.gradient, Eigen::Vector3d::Zero());
  EXPECT_EQ(m.sample(0, 200, 10).value, m.sample(0, 156, 10).value);
  EXPECT_TRUE(m.sample(0, 100, std::numeric_limits<double>::infinity()).clamped);
  EXPECT_EQ(m.sample(0, 100, std::numeric_limits<double>::infinity()).value, m.sample(0, 100, 140).value);
  // Activation outside the levels: clamped to the first/last level, no activation derivative.
  const ScalarMap active = make_map(kSmall, {0.0, 0.1, 0.25, 0.5}, linear);
  const MapSample high = active.sample(-5, 2, 30, 0.9);
  EXPECT_TRUE(high.clamped);
  EXPECT_NEAR(high.value, linear(-5, 2, 30, 0.5), 1e-12);
  EXPECT_EQ(high.d_activation, 0.0);
  const MapSample low = active.sample(-5, 2, 30, -0.1);
  EXPECT_TRUE(low.clamped);
  EXPECT_NEAR(low.value, linear(-5, 2, 30, 0.0), 1e-12);
  EXPECT_FALSE(active.sample(-5, 2, 30, 0.5).clamped);
}

TEST(ScalarMapLookup, BadQueriesAreErrorsNotGarbage) {
  const ScalarMap passive = random_map(kSmall, {}, 8);
  EXPECT_THROW((void)passive.sample(std::nan(""), 0, 30), MapError);
  EXPECT_EQ(passive.sample(-5, 2, 30, 0.3).value, passive.sample(-5, 2, 30).value);   // documented: ignored
  const ScalarMap active = random_map(kSmall, {0.0, 0.5}, 9);
  try {
    (void)active.sample(-5, 2, 30);
    ADD_FAILURE() << "an active map sampled without an activation";
  } catch (const MapError& e) {
    EXPECT_THAT(e.what(), HasSubstr("give an activation"));
  }
  ScalarMap broken = passive;
  broken.values.pop_back();
  EXPECT_THROW((void)broken.sample(-5, 2, 30), MapError);
}

TEST(ScalarMap, AccessorsAndValidation) {
  ScalarMap m(kSmall, {}, strain_info());
  EXPECT_EQ(m.values.size(), kSmall.size());
  EXPECT_TRUE(std::isnan(m.at(1, 2, 3)));   // unset nodes are NaN, not a plausible 0
  m.set(1, 2, 3, 4.5);
  EXPECT_EQ(m.at(1, 2, 3), 4.5);
  EXPECT_EQ(m.values[kSmall.index(1, 2, 3)], 4.5);
  EXPECT_THROW((void)m.at(4, 0, 0), MapError);
  EXPECT_THROW(m.set(0, 0, 0, 1, 2.0), MapError);   // a passive map has level 0 only
  try {
    m.validate("SS map");
    ADD_FAILURE() << "NaN values accepted";
  } catch (const MapError& e) {
    EXPECT_THAT(e.what(), HasSubstr("SS map: value 0 is not finite"));
  }
  ScalarMap active(kSmall, {0.0, 0.5}, strain_info());
  active.set(1, 2, 3, 1, 8.0);
  EXPECT_EQ(active.values[kSmall.index(1, 2, 3) * 2 + 1], 8.0);   // [AR][PE][SE] then activation
  EXPECT_THROW((void)active.at(1, 2, 3), MapError);
  MapInfo bad = strain_info();
  bad.aggregate = "mean";
  EXPECT_THROW(ScalarMap(kSmall, {}, bad), MapError);
  bad = strain_info();
  bad.model_sha256 = "ABC";
  EXPECT_THROW(ScalarMap(kSmall, {}, bad), MapError);
  EXPECT_THROW(ScalarMap(kSmall, {0.1, 0.1}, strain_info()), MapError);
  EXPECT_THROW(ScalarMap(kSmall, {0.1, std::nan("")}, strain_info()), MapError);
}

// ---- the map file ------------------------------------------------------------------------------------------------

TEST(MapFile, RoundTripIsBitExact) {
  const std::string dir = temp_dir();
  ScalarMap m = random_map(PoseGrid::standard(), {}, 10);
  m.values[0] = -0.0, m.values[1] = 5e-324, m.values[2] = 0.1, m.values[3] = -1e308;
  m.info.build_parameters = {{"excitation", "0"}, {"girdle", "model defaults"}, {"quote\"and\\", "ünïcode"}};
  write_map_file(dir + "ss.cwmap", m);
  const ScalarMap back = read_map_file(dir + "ss.cwmap");
  EXPECT_EQ(back.grid, m.grid);
  EXPECT_EQ(back.info, m.info);
  EXPECT_TRUE(back.activation_levels.empty());
  EXPECT_TRUE(bit_equal(back.values, m.values));
  EXPECT_EQ(encode_map(back), read_bytes(dir + "ss.cwmap"));
  // The file is what docs/maps.md says: magic, version 1, then values at a multiple of 8, then 32 checksum bytes.
  const std::string bytes = read_bytes(dir + "ss.cwmap");
  EXPECT_EQ(bytes.substr(0, 8), std::string("\x89" "CWMAP\r\n", 8));
  EXPECT_EQ(bytes[8], 1);
  std::uint64_t header_len = 0;
  std::memcpy(&header_len, bytes.data() + 12, 8);
  EXPECT_EQ((20 + header_len) % 8, 0u);
  EXPECT_EQ(bytes.size(), 20 + header_len + 8 * m.values.size() + 32);

  const ScalarMap active = random_map(kSmall, default_activation_levels(), 11);
  write_map_file(dir + "active.cwmap", active);
  const ScalarMap back_active = read_map_file(dir + "active.cwmap");
  EXPECT_TRUE(bit_equal(back_active.activation_levels, active.activation_levels));
  EXPECT_TRUE(bit_equal(back_active.values, active.values));
  EXPECT_EQ(back_active.grid, kSmall);
}

TEST(MapFile, WriteIsAtomicAndRefusesABadMap) {
  const std::string dir = temp_dir() + "atomic/";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const ScalarMap first = random_map(kSmall, {}, 12), second = random_map(kSmall, {}, 13);
  write_map_file(dir + "m.cwmap", first);
  write_map_file(dir + "m.cwmap", second);   // replaces
  EXPECT_TRUE(bit_equal(read_map_file(dir + "m.cwmap").values, second.values));
  ScalarMap bad = first;
  bad.values[5] = std::nan("");
  try {
    write_map_file(dir + "m.cwmap", bad);
    ADD_FAILURE() << "a NaN value was written";
  } catch (const MapError& e) {
    EXPECT_THAT(e.what(), HasSubstr(dir + "m.cwmap: not written"));
    EXPECT_THAT(e.what(), HasSubstr("value 5 is not finite"));
  }
  EXPECT_TRUE(bit_equal(read_map_file(dir + "m.cwmap").values, second.values));   // the old file is intact
  int entries = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    ++entries;
    EXPECT_EQ(e.path().filename(), "m.cwmap");
  }
  EXPECT_EQ(entries, 1);   // no temp file left behind
  EXPECT_THROW(write_map_file(dir + "no/such/dir/m.cwmap", first), MapError);
}

// A writer killed at any moment (SIGKILL, so no cleanup runs) leaves the old map or the new one, never a mix.
TEST(MapFile, AKilledWriterNeverLeavesAHalfFile) {
  const std::string dir = temp_dir() + "kill/";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const std::string path = dir + "m.cwmap";
  const ScalarMap a = random_map(PoseGrid::standard(), {}, 20), b = random_map(PoseGrid::standard(), {}, 21);
  write_map_file(path, a);
  int half_written = 0;   // rounds whose kill landed mid-write (a stray temp file): shows the test bites
  for (int round = 0; round < 8; ++round) {
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      try {
        for (int n = 0;; ++n) write_map_file(path, n % 2 ? a : b);
      } catch (...) {
      }
      ::_exit(2);
    }
    ::usleep(static_cast<useconds_t>(2000 + 1700 * round));
    ::kill(pid, SIGKILL);
    int status = 0;
    ::waitpid(pid, &status, 0);
    EXPECT_TRUE(WIFSIGNALED(status)) << "the writer stopped by itself (status " << status << ")";
    const ScalarMap back = read_map_file(path);
    EXPECT_TRUE(bit_equal(back.values, a.values) || bit_equal(back.values, b.values)) << "round " << round;
    for (const auto& e : std::filesystem::directory_iterator(dir))
      if (e.path() != path) ++half_written, std::filesystem::remove(e.path());
  }
  std::cout << "kills that interrupted a write: " << half_written << " of 8\n";
}

// Rebuilds a file with an edited header and a valid checksum, so each structural check is reached on its own.
std::string reseal(const std::string& header, const std::string& data) {
  std::string out("\x89" "CWMAP\r\n", 8);
  out += std::string("\x01\x00\x00\x00", 4);
  const std::uint64_t n = header.size();
  out.append(reinterpret_cast<const char*>(&n), 8);
  out += header;
  out += data;
  unsigned char sum[32];
  crypto_generichash(sum, 32, reinterpret_cast<const unsigned char*>(out.data()), out.size(), nullptr, 0);
  out.append(reinterpret_cast<const char*>(sum), 32);
  return out;
}

TEST(MapFile, DamagedFilesAreClearErrors) {
  const std::string dir = temp_dir();
  const ScalarMap m = random_map(kSmall, {}, 14);
  const std::string good = encode_map(m);
  std::uint64_t header_len = 0;
  std::memcpy(&header_len, good.data() + 12, 8);
  const std::string header = good.substr(20, header_len);
  const std::string data = good.substr(20 + header_len, good.size() - 20 - header_len - 32);
  const auto edited = [&](auto edit) {
    nlohmann::json h = nlohmann::json::parse(header);
    edit(h);
    return reseal(h.dump(), data);
  };
  std::string nan_data = data;
  const double nan = std::nan("");
  std::memcpy(nan_data.data() + 8 * 7, &nan, 8);
  std::string flipped = good;
  flipped[20 + header_len + 3] ^= 0x10;
  std::string bad_magic = good;
  bad_magic[1] = 'X';
  std::string version2 = good;
  version2[8] = 2;

  const std::vector<std::pair<std::string, std::string>> cases = {
      {good.substr(0, 10), "truncated"},
      {good.substr(0, good.size() - 100), "truncated or padded: the data is not a whole number of float64 values"},
      {good.substr(0, good.size() - 96), "checksum mismatch"},
      {good.substr(0, 20 + header_len / 2), "truncated"},
      {bad_magic, "not a cuffwatch map file (bad magic)"},
      {version2, "map file version 2 is not supported"},
      {flipped, "checksum mismatch"},
      {reseal("{\"grid\": [1, 2,", data), "header is not JSON"},
      {reseal("[]", data), "header: must be a JSON object"},
      {edited([](auto& h) { h["value_count"] = 61; }), "'value_count' is 61 but the grid and activation levels need 60"},
      {edited([](auto& h) { h["value_count"] = "NaN"; }), "'value_count' must be an integer (got \"NaN\")"},
      {edited([](auto& h) { h["value_count"] = nullptr; }), "'value_count' must be an integer (got null)"},
      {edited([](auto& h) { h["value_count"] = 59.5; }), "'value_count' must be an integer"},
      {edited([](auto& h) { h.erase("grid"); }), "'grid' is missing"},
      {edited([](auto& h) { h["grid"]["pe"]["step_deg"] = 0; }), "step_deg must be a finite number > 0"},
      {edited([](auto& h) { h["grid"]["se"]["count"] = 6; }), "'value_count' is 60 but the grid and activation levels need 72"},
      {edited([](auto& h) { h["shape"] = {4, 3, 6}; }), "'shape' is [4,3,6]"},
      {edited([](auto& h) { h["info"]["aggregate"] = "mean"; }), "info.aggregate must be"},
      {edited([](auto& h) { h["activation_levels"] = {0.0, 0.1}; }), "need 120"},
      {reseal(header, data.substr(8)), "the file holds 59 values, the header says 60"},
      {reseal(header, nan_data), "value 7 is not finite"},
  };
  for (std::size_t n = 0; n < cases.size(); ++n) {
    const std::string path = dir + "damaged" + std::to_string(n) + ".cwmap";
    write_bytes(path, cases[n].first);
    try {
      (void)read_map_file(path);
      ADD_FAILURE() << "case " << n << " read without error";
    } catch (const MapError& e) {
      EXPECT_THAT(e.what(), HasSubstr(path)) << "case " << n;
      EXPECT_THAT(e.what(), HasSubstr(cases[n].second)) << "case " << n;
    }
  }
  // Every truncation point is an error, never a crash.
  for (std::size_t cut = 0; cut < good.size(); cut += 7) EXPECT_THROW((void)decode_map(good.substr(0, cut), "cut"), MapError);
  EXPECT_THROW((void)read_map_file(dir + "missing.cwmap"), MapError);
  EXPECT_THROW((void)read_map_file(dir), MapError);
}

// ---- .npy --------------------------------------------------------------------------------------------------------

TEST(MapNpy, RoundTripIsExact) {
  const std::string dir = temp_dir();
  const ScalarMap m = random_map(PoseGrid::standard(), {}, 15);
  export_npy(m, dir + "m.npy");
  const NpyArray raw = read_npy(dir + "m.npy");
  EXPECT_EQ(raw.shape, (std::vector<std::size_t>{48, 45, 36}));
  const ScalarMap back = import_npy(dir + "m.npy", PoseGrid::standard(), {}, m.info);
  EXPECT_TRUE(bit_equal(back.values, m.values));
  EXPECT_EQ(back.info, m.info);

  const ScalarMap active = random_map(kSmall, {0.0, 0.25, 0.5}, 16);
  export_npy(active, dir + "a.npy");
  EXPECT_EQ(read_npy(dir + "a.npy").shape, (std::vector<std::size_t>{4, 3, 5, 3}));
  EXPECT_TRUE(bit_equal(import_npy(dir + "a.npy", kSmall, {0.0, 0.25, 0.5}, active.info).values, active.values));
}

TEST(MapNpy, TheAuthorsSupraspinatusMapRoundTripsByteForByte) {
  // ../shared/opensim-reference/strain-maps/SS_0.npy: float64, (48, 45, 36), C order, [AR][PE][SE].
  const std::string source = kShared + "opensim-reference/strain-maps/SS_0.npy";
  MapInfo info{"tendon_strain", "percent", "supraspinatus", "max", "", {{"source", "Belli et al., SS_0.npy"}}};
  const ScalarMap m = import_npy(source, PoseGrid::standard(), {}, info);
  const NpyArray raw = read_npy(source);
  EXPECT_EQ(m.at(22, 17, 25), raw.at(22, 17, 25));
  EXPECT_EQ(m.sample(-2, 48, 100).value, raw.at(22, 17, 25));
  const std::string dir = temp_dir();
  export_npy(m, dir + "SS_0.npy");
  const std::string original = read_bytes(source), copy = read_bytes(dir + "SS_0.npy");
  const std::size_t data_bytes = 48 * 45 * 36 * 8;
  ASSERT_GE(original.size(), data_bytes);
  ASSERT_GE(copy.size(), data_bytes);
  EXPECT_EQ(copy.substr(copy.size() - data_bytes), original.substr(original.size() - data_bytes));
  // And through the map file too.
  write_map_file(dir + "SS_0.cwmap", m);
  EXPECT_TRUE(bit_equal(read_map_file(dir + "SS_0.cwmap").values, raw.values));
}

TEST(MapNpy, ImportChecksTheShapeAndTheFile) {
  const std::string dir = temp_dir();
  const std::string source = kShared + "opensim-reference/strain-maps/SS_0.npy";
  try {
    (void)import_npy(source, kSmall, {}, strain_info());
    ADD_FAILURE() << "shape mismatch accepted";
  } catch (const MapError& e) {
    EXPECT_THAT(e.what(), HasSubstr(source + ": shape [48, 45, 36] does not match the grid and activation levels [4, 3, 5]"));
  }
  EXPECT_THROW((void)import_npy(source, PoseGrid::standard(), {0.0, 0.5}, strain_info()), MapError);
  const std::string ss = read_bytes(source);
  write_bytes(dir + "cut.npy", ss.substr(0, ss.size() - 8));
  try {
    (void)import_npy(dir + "cut.npy", PoseGrid::standard(), {}, strain_info());
    ADD_FAILURE() << "a truncated .npy imported";
  } catch (const MapError& e) {
    EXPECT_THAT(e.what(), HasSubstr(dir + "cut.npy: truncated data"));
  }
  write_bytes(dir + "half.npy", ss.substr(0, ss.size() / 2));
  try {
    (void)import_npy(dir + "half.npy", PoseGrid::standard(), {}, strain_info());
    ADD_FAILURE() << "half a .npy imported";
  } catch (const MapError& e) {
    EXPECT_THAT(e.what(), HasSubstr(dir + "half.npy: 311104 bytes cannot hold the 77760 float64 values"));
  }
  std::string wrong_type = ss;
  wrong_type.replace(wrong_type.find("<f8"), 3, "<f4");
  write_bytes(dir + "f4.npy", wrong_type);
  EXPECT_THROW((void)import_npy(dir + "f4.npy", PoseGrid::standard(), {}, strain_info()), MapError);
  // A header claiming a huge shape over a few bytes of data is refused before anything is allocated.
  std::string huge = ss.substr(0, 200);
  huge.replace(huge.find("(48, 45, 36)"), 12, "(99999999999)");
  write_bytes(dir + "huge.npy", huge);
  try {
    (void)cuffwatch::maps::read_npy(dir + "huge.npy");
    ADD_FAILURE() << "a shape larger than the file was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("truncated data (the shape needs 99999999999 values, the file holds 9)"));
  }
  write_bytes(dir + "text.npy", "not a numpy file at all");
  try {
    (void)import_npy(dir + "text.npy", PoseGrid::standard(), {}, strain_info());
    ADD_FAILURE() << "a text file imported";
  } catch (const MapError& e) {
    EXPECT_THAT(e.what(), HasSubstr(dir + "text.npy"));
  }
}

// ---- the cache key -----------------------------------------------------------------------------------------------

TEST(MapCacheKey, StableAndDifferentWhenAnyPartChanges) {
  const MapInfo info = strain_info();
  const PoseGrid grid = PoseGrid::standard();
  const std::vector<double> levels = default_activation_levels();
  const std::string key = map_cache_key(info, grid, levels);
  EXPECT_EQ(key.size(), 64u);
  EXPECT_EQ(key.find_first_not_of("0123456789abcdef"), std::string::npos);
  // Equal inputs built separately: the same key (and the same file name).
  MapInfo copy;
  copy.build_parameters["equilibrium"] = "compliant";
  copy.model_sha256 = std::string(64, 'a'), copy.aggregate = "element", copy.element = "Supraspinatus_A";
  copy.units = "percent", copy.quantity = "tendon_strain";
  EXPECT_EQ(map_cache_key(copy, PoseGrid(PoseAxis{-90, 4, 48}, PoseAxis{-20, 4, 45}, PoseAxis{-0.0, 4, 36}), levels), key);
  EXPECT_EQ(map_cache_file_name(key), key + ".cwmap");
  const ScalarMap m(grid, {}, info);
  EXPECT_EQ(map_cache_key(m), map_cache_key(info, grid, {}));

  std::vector<std::string> keys = {key};
  const auto with_info = [&](auto edit) {
    MapInfo i = info;
    edit(i);
    keys.push_back(map_cache_key(i, grid, levels));
  };
  with_info([](MapInfo& i) { i.quantity = "discomfort"; });
  with_info([](MapInfo& i) { i.units = "fraction"; });
  with_info([](MapInfo& i) { i.element = "Supraspinatus_P"; });
  with_info([](MapInfo& i) { i.aggregate = "max"; });
  with_info([](MapInfo& i) { i.model_sha256 = std::string(64, 'b'); });
  with_info([](MapInfo& i) { i.build_parameters["equilibrium"] = "rigid"; });
  with_info([](MapInfo& i) { i.build_parameters["excitation"] = "0"; });
  with_info([](MapInfo& i) { i.build_parameters = {{"equilibriu", "mcompliant"}}; });   // no field can shift into another
  with_info([](MapInfo& i) { i.build_parameters.clear(); });
  for (int axis = 0; axis < 3; ++axis)
    for (int part = 0; part < 3; ++part) {
      PoseGrid g = grid;
      PoseAxis& a = axis == 0 ? g.ar : axis == 1 ? g.pe : g.se;
      (part == 0 ? a.start_deg : part == 1 ? a.step_deg : a.start_deg) += part == 2 ? 0 : 1;
      if (part == 2) a.count -= 1;
      keys.push_back(map_cache_key(info, g, levels));
    }
  std::vector<double> other_levels = levels;
  other_levels.back() = 0.5;
  keys.push_back(map_cache_key(info, grid, other_levels));
  other_levels.pop_back();
  keys.push_back(map_cache_key(info, grid, other_levels));
  keys.push_back(map_cache_key(info, grid, {}));
  std::sort(keys.begin(), keys.end());
  EXPECT_EQ(std::adjacent_find(keys.begin(), keys.end()), keys.end()) << "two different builds share a key";
  EXPECT_EQ(keys.size(), 1u + 9u + 9u + 3u);
}

}  // namespace
