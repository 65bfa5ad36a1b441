// The product's own model files: a converted model computes bit-identically to the .osim it came from (body
// poses, muscle lengths, moment arms), the files shipped under data/models/ are a fresh conversion of
// ../shared/models with the right licence and attribution, and a damaged file gives a ModelError naming the
// file and the JSON location — never a crash. Inputs from ../shared are read only; files are written to a temp dir.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/model_file.hpp"
#include "cuffwatch/model/motion.hpp"

using namespace cuffwatch::model;
using ::testing::HasSubstr;

namespace {

const std::string kShared = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/";
const std::string kData = std::string(CUFFWATCH_SOURCE_DIR) + "/data/models/";

// The shipped files, their sources and what their licences ask them to say (../shared/models/README.md).
struct Shipped {
  const char* file;
  const char* source;
  const char* licence;
  std::vector<const char*> names;   // must appear in the attribution
};
const std::vector<Shipped> kShipped = {
    {"thoracoscapular_generic.cwmodel.json", "models/ThoracoscapularShoulderModel.osim", "Apache-2.0",
     {"Seth", "Dong", "Matias", "Delp", "van der Helm", "Klein-Breteler", "opensim-org/opensim-core"}},
    {"right_arm_scaled_muscles.cwmodel.json", "models/right_arm_GH_full_scaled_preservingMass_muscles.osim", "CC BY 4.0",
     {"Belli", "Prendergast", "Seth", "Peternel", "TU Delft", "itbellix/baton-robotic-rehab"}},
    {"right_arm_scaled_skeleton.cwmodel.json", "models/right_arm_GH_full_scaled_preservingMass.osim", "CC BY 4.0",
     {"Belli", "Prendergast", "Seth", "Peternel", "TU Delft", "itbellix/baton-robotic-rehab"}},
};

std::string temp_dir() {
  const auto dir = std::filesystem::path(testing::TempDir()) / ("cw_model_file_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir.string() + "/";
}

void write_text(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  ASSERT_TRUE(out) << "cannot write " << path;
}

// Converts `osim` to a product file in the temp dir and reads it back through read_model_file.
Model via_model_file(const std::string& osim, const std::string& name) {
  const ModelFile converted = convert_osim_file(osim, "test licence", "test attribution");
  const std::string path = temp_dir() + name + ".cwmodel.json";
  write_model_file(path, converted.model, *converted.header);
  return read_model_file(path);
}

// Poses: the defaults, then `n` poses with every coordinate drawn inside its range (fixed seed).
std::vector<Eigen::VectorXd> pose_sweep(const Model& m, int n) {
  std::vector<Eigen::VectorXd> poses{m.default_coordinates()};
  std::mt19937 rng(20260101);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int k = 0; k < n; ++k) {
    Eigen::VectorXd q = m.default_coordinates();
    for (std::size_t c = 0; c < m.coordinates.size(); ++c)
      q[static_cast<Eigen::Index>(c)] = m.coordinates[c].range_min + u(rng) * (m.coordinates[c].range_max - m.coordinates[c].range_min);
    poses.push_back(q);
  }
  return poses;
}

// Counts values that differ in any bit between the two models at every pose: body poses, path lengths, dl/dq.
struct Comparison {
  long compared = 0, different = 0;
  std::string first_difference;
};
Comparison compare_bitwise(const Model& a, const Model& b, const std::vector<Eigen::VectorXd>& poses) {
  Comparison r;
  Data da(a), db(b);
  const auto nc = static_cast<Eigen::Index>(a.coordinates.size());
  Eigen::VectorXd dla(nc), dlb(nc);
  auto check = [&](double x, double y, const std::string& what) {
    ++r.compared;
    if (std::bit_cast<std::uint64_t>(x) != std::bit_cast<std::uint64_t>(y)) {
      if (r.different++ == 0) r.first_difference = what + ": " + std::to_string(x) + " vs " + std::to_string(y);
    }
  };
  for (std::size_t p = 0; p < poses.size(); ++p) {
    forward_kinematics(a, da, poses[p]);
    forward_kinematics(b, db, poses[p]);
    for (std::size_t i = 0; i < a.bodies.size(); ++i)
      for (int k = 0; k < 16; ++k)
        check(da.body_pose[i].matrix().data()[k], db.body_pose[i].matrix().data()[k], "pose " + std::to_string(p) + " body " + a.bodies[i].name);
    for (std::size_t i = 0; i < a.muscles.size(); ++i) {
      const double la = path_length_derivative(a, da, a.muscles[i].path, poses[p], dla);
      const double lb = path_length_derivative(b, db, b.muscles[i].path, poses[p], dlb);
      check(la, lb, "pose " + std::to_string(p) + " length of " + a.muscles[i].name);
      for (Eigen::Index c = 0; c < nc; ++c) check(dla[c], dlb[c], "pose " + std::to_string(p) + " dl/dq of " + a.muscles[i].name);
    }
  }
  return r;
}

struct RoundTripCase {
  const char* name;
  const char* osim;   // under ../shared
  int poses;
};

class ModelFileRoundTrip : public testing::TestWithParam<RoundTripCase> {};

}  // namespace

// (a) A converted model is the same model: every body pose, muscle length and moment arm at a sweep of poses
// equals the .osim-loaded model's to the bit, and the structure (derived back-references included) matches.
TEST_P(ModelFileRoundTrip, ComputesBitIdenticallyToTheOsim) {
  const auto& c = GetParam();
  const Model osim = read_model_file(kShared + c.osim);
  const Model converted = via_model_file(kShared + c.osim, c.name);
  ASSERT_EQ(converted.bodies.size(), osim.bodies.size());
  ASSERT_EQ(converted.joints.size(), osim.joints.size());
  ASSERT_EQ(converted.coordinates.size(), osim.coordinates.size());
  ASSERT_EQ(converted.muscles.size(), osim.muscles.size());
  EXPECT_EQ(converted.name, osim.name);
  EXPECT_EQ(converted.version, osim.version);
  EXPECT_EQ(converted.wrap_objects.size(), osim.wrap_objects.size());
  EXPECT_EQ(converted.actuators.size(), osim.actuators.size());
  EXPECT_EQ(converted.markers.size(), osim.markers.size());
  EXPECT_EQ(converted.constraints.size(), osim.constraints.size());
  for (std::size_t b = 0; b < osim.bodies.size(); ++b) EXPECT_EQ(converted.bodies[b].parent_joint, osim.bodies[b].parent_joint) << b;
  for (std::size_t i = 0; i < osim.coordinates.size(); ++i) {
    EXPECT_EQ(converted.coordinates[i].joint, osim.coordinates[i].joint) << i;
    EXPECT_EQ(converted.coordinates[i].motion_type, osim.coordinates[i].motion_type) << i;
  }
  for (std::size_t i = 0; i < osim.muscles.size(); ++i) EXPECT_EQ(converted.muscles[i].properties, osim.muscles[i].properties) << i;
  for (std::size_t i = 0; i < osim.actuators.size(); ++i) {
    EXPECT_EQ(converted.actuators[i].min_control, osim.actuators[i].min_control);   // -Inf/Inf survive
    EXPECT_EQ(converted.actuators[i].max_control, osim.actuators[i].max_control);
  }
  // Everything the file holds: writing the read-back model gives the same text again.
  const ModelFileHeader h{"x.osim", std::string(64, '0'), "L", "A", kModelFileConverter};
  EXPECT_TRUE(write_model_json(converted, h) == write_model_json(osim, h)) << "the read-back model writes different text";

  const Comparison r = compare_bitwise(osim, converted, pose_sweep(osim, c.poses));
  EXPECT_EQ(r.different, 0) << "first difference: " << r.first_difference;
  const long per_pose = static_cast<long>(osim.bodies.size() * 16 + osim.muscles.size() * (1 + osim.coordinates.size()));
  EXPECT_EQ(r.compared, per_pose * (c.poses + 1));
  std::printf("%s: %ld values at %d poses bit-identical after conversion\n", c.name, r.compared - r.different, c.poses + 1);
}

INSTANTIATE_TEST_SUITE_P(
    Models, ModelFileRoundTrip,
    testing::Values(RoundTripCase{"generic", "models/ThoracoscapularShoulderModel.osim", 60},
                    RoundTripCase{"scaled_muscles", "models/right_arm_GH_full_scaled_preservingMass_muscles.osim", 60},
                    RoundTripCase{"scaled_skeleton", "models/right_arm_GH_full_scaled_preservingMass.osim", 100},
                    RoundTripCase{"arm26", "opensim-reference/arm26/arm26.osim", 100},
                    RoundTripCase{"gait1018", "opensim-reference/gait1018/walk_gait1018_subject01.osim", 100}),
    [](const testing::TestParamInfo<RoundTripCase>& i) { return std::string(i.param.name); });

// nlohmann-json writes the shortest text that reads back to the same double: checked on awkward values and
// on random bit patterns (muscle properties carry them through a whole file).
TEST(ModelFile, DoublesRoundTripBitExactly) {
  Model m = read_model_file(kShared + "opensim-reference/arm26/arm26.osim");
  std::vector<double> values = {0.0, -0.0, 0.1, 0.1 + 0.2, 1.0 / 3.0, std::numbers::pi, 1e-300, 5e-324, 2.2250738585072014e-308,
                                std::numeric_limits<double>::max(), -std::numeric_limits<double>::max(), 123456789012345678.0,
                                std::nextafter(1.0, 2.0), std::nextafter(1.0, 0.0)};
  std::mt19937_64 rng(7);
  while (values.size() < 2000) {
    const double v = std::bit_cast<double>(rng());
    if (std::isfinite(v)) values.push_back(v);
  }
  m.muscles[0].properties.clear();
  for (std::size_t i = 0; i < values.size(); ++i) m.muscles[0].properties["v" + std::to_string(1000000 + i)] = values[i];
  const std::string text = write_model_json(m, {"arm26.osim", std::string(64, 'a'), "L", "A", kModelFileConverter});
  const Model back = read_model_json(text, "values.cwmodel.json").model;
  int different = 0;
  for (std::size_t i = 0; i < values.size(); ++i)
    different += std::bit_cast<std::uint64_t>(back.muscles[0].properties.at("v" + std::to_string(1000000 + i))) != std::bit_cast<std::uint64_t>(values[i]);
  EXPECT_EQ(different, 0) << "of " << values.size() << " doubles";
}

// (b) The shipped files are what converting ../shared/models gives today (so stale data is caught), and each
// carries the licence and attribution its source asks for, in its header and in NOTICE.
TEST(ModelFile, ShippedFilesAreAFreshConversionWithTheirLicence) {
  const std::string notice = read_text_file(std::string(CUFFWATCH_SOURCE_DIR) + "/NOTICE");
  for (const auto& s : kShipped) {
    SCOPED_TRACE(s.file);
    const std::string shipped = read_text_file(kData + s.file);
    const ModelFile file = read_model_json(shipped, s.file);
    ASSERT_TRUE(file.header);
    const ModelFileHeader& h = *file.header;
    EXPECT_EQ(h.licence, s.licence);
    for (const char* name : s.names) EXPECT_THAT(h.attribution, HasSubstr(name));
    EXPECT_EQ(h.source_file, std::filesystem::path(s.source).filename().string());
    EXPECT_EQ(h.source_sha256, sha256_hex(read_text_file(kShared + s.source))) << "the source changed since the file was converted";
    EXPECT_EQ(h.converter, kModelFileConverter) << "written by another converter: convert again";
    const ModelFile fresh = convert_osim_file(kShared + s.source, h.licence, h.attribution);
    EXPECT_TRUE(write_model_json(fresh.model, *fresh.header) == shipped)
        << "data/models/" << s.file << " is stale: cuffwatch-model convert ../shared/" << s.source << " --out data/models/" << s.file;
    // NOTICE names the file with its licence.
    const auto at = notice.find(std::string("data/models/") + s.file);
    ASSERT_NE(at, std::string::npos) << "NOTICE does not list " << s.file;
    EXPECT_THAT(notice.substr(at, 600), HasSubstr(s.licence));
  }
}

// FIPS 180-2, appendix B.1: SHA-256("abc").
TEST(ModelFile, Sha256MatchesTheStandardsTestVector) {
  EXPECT_EQ(sha256_hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

// (c) OpenSim's standard still holds through the product format: gait1018's 18 muscle lengths at all 151 frames
// within 1e-6 m of std_testGeometryPathWrapping_walk_gait1018_muscle_lengths.sto (OpenSim's own tolerance in
// testGeometryPathWrapping; see ../shared/opensim-reference/README.md).
TEST(ModelFile, Gait1018LengthsFromTheConvertedFileMatchOpenSim) {
  const std::string ref = kShared + "opensim-reference/gait1018/";
  const Model model = via_model_file(ref + "walk_gait1018_subject01.osim", "gait1018_std");
  const MotionTable motion = read_motion_file(ref + "walk_gait1018_state_reference.mot");
  const Eigen::MatrixXd q = coordinates_from_motion(model, motion);
  const MotionTable standard = read_motion_file(ref + "std_testGeometryPathWrapping_walk_gait1018_muscle_lengths.sto");
  ASSERT_EQ(standard.time.size(), motion.time.size());
  Data data(model);
  double worst = 0.0;
  int compared = 0;
  for (std::size_t c = 0; c < standard.columns.size(); ++c) {
    const std::string& label = standard.columns[c];
    const int m = model.muscle_index(label.substr(10, label.find('|') - 10));   // "/forceset/NAME|length"
    ASSERT_GE(m, 0) << label;
    for (Eigen::Index f = 0; f < q.rows(); ++f) {
      const Eigen::VectorXd qf = q.row(f).transpose();
      forward_kinematics(model, data, qf);
      worst = std::max(worst, std::abs(path_length(model, data, model.muscles[m].path, qf) - standard.values(f, static_cast<Eigen::Index>(c))));
      ++compared;
    }
  }
  EXPECT_EQ(compared, 18 * 151);
  EXPECT_LT(worst, 1e-6) << "largest difference " << worst << " m";
}

// The content decides the format, not the extension: an .osim under a .json name and a product file under an
// .osim name both load as what they are.
TEST(ModelFile, FormatIsDecidedByContent) {
  const std::string arm26 = kShared + "opensim-reference/arm26/arm26.osim";
  const std::string dir = temp_dir();
  write_text(dir + "really_osim.cwmodel.json", read_text_file(arm26));
  const ModelFile a = load_model_file(dir + "really_osim.cwmodel.json");
  EXPECT_FALSE(a.header);
  EXPECT_EQ(a.model.muscles.size(), 6u);
  const ModelFile converted = convert_osim_file(arm26, "CC0", "nobody");
  write_text(dir + "really_json.osim", write_model_json(converted.model, *converted.header));
  const ModelFile b = load_model_file(dir + "really_json.osim");
  ASSERT_TRUE(b.header);
  EXPECT_EQ(b.header->licence, "CC0");
  EXPECT_EQ(b.model.muscles.size(), 6u);
  EXPECT_EQ(b.model.source_file, dir + "really_json.osim");
}

TEST(ModelFile, ConverterRefusesAMissingLicenceOrAttribution) {
  const std::string arm26 = kShared + "opensim-reference/arm26/arm26.osim";
  EXPECT_THROW(convert_osim_file(arm26, "", "someone"), ModelError);
  EXPECT_THROW(convert_osim_file(arm26, "CC BY 4.0", ""), ModelError);
}

TEST(ModelFile, WriterRefusesANaNNamingWhere) {
  Model m = read_model_file(kShared + "opensim-reference/arm26/arm26.osim");
  m.bodies[1].mass = std::numeric_limits<double>::quiet_NaN();
  try {
    write_model_json(m, {"arm26.osim", std::string(64, '0'), "L", "A", kModelFileConverter});
    FAIL() << "a NaN was written";
  } catch (const ModelError& e) {
    EXPECT_THAT(e.what(), HasSubstr("/model/bodies/1/mass"));
  }
}

// (d) Damaged product files: each gives a ModelError whose message names the file, the place (JSON pointer, or
// line and column when the text is not JSON) and what is wrong.
TEST(ModelFile, DamagedFilesGiveModelErrorsWithTheirLocation) {
  using Json = nlohmann::ordered_json;
  const ModelFile arm26 = convert_osim_file(kShared + "opensim-reference/arm26/arm26.osim", "CC0", "nobody");
  const std::string good = write_model_json(arm26.model, *arm26.header);
  const Json doc = Json::parse(good);
  std::size_t custom = 0;   // the first CustomJoint
  while (!doc["model"]["joints"][custom].contains("rotations")) ++custom;
  const std::string cj = "/model/joints/" + std::to_string(custom);
  std::size_t wrapped = 0;   // the first muscle with a wrap
  while (doc["model"]["muscles"][wrapped]["path"]["wraps"].empty()) ++wrapped;

  struct Damage {
    std::string name, text, where, why;
  };
  std::vector<Damage> cases;
  auto edit = [&](const std::string& name, auto change, const std::string& where, const std::string& why) {
    Json d = doc;
    change(d);
    cases.push_back({name, d.dump(1), where, why});
  };
  cases.push_back({"truncated", good.substr(0, good.rfind(",\n", good.size() / 2) + 1), "not valid JSON at line", "unexpected end of input"});
  cases.push_back({"not_json", "hello, model", "not valid JSON at line 1, column 1", "invalid literal"});
  cases.push_back({"empty", "", "not valid JSON at line 1, column 1", "unexpected end of input"});
  {
    // NaN is not JSON: the place is a line and column.
    std::string t = doc.dump(1);
    const std::string key = "\"mass\": ";
    const auto at = t.find(key, t.find(key) + 1) + key.size();   // the second body's mass
    const auto end = t.find_first_of(",\n", at);
    const auto line = 1 + std::count(t.begin(), t.begin() + static_cast<std::ptrdiff_t>(at), '\n');
    cases.push_back({"nan", t.substr(0, at) + "NaN" + t.substr(end), "line " + std::to_string(line), "invalid literal"});
    cases.push_back({"overflow", t.substr(0, at) + "1e999" + t.substr(end), "line " + std::to_string(line), "number overflow"});
  }
  edit("null_number", [](Json& d) { d["model"]["bodies"][1]["mass"] = nullptr; }, "at /model/bodies/1/mass", "expected a number, found null");
  edit("wrong_type", [](Json& d) { d["model"]["joints"][1]["parent_body"] = "ground"; }, "at /model/joints/1/parent_body", "expected an integer, found a string");
  edit("index_out_of_range", [&](Json& d) { d["model"]["muscles"][0]["path"]["points"][1]["body"] = 99; },
       "at /model/muscles/0/path/points/1/body", "index 99 is out of range");
  edit("negative_index", [&](Json& d) { d["model"]["markers"] = Json::array({Json{{"name", "m"}, {"body", -1}, {"location", {0, 0, 0}}}}); },
       "at /model/markers/0/body", "index -1 is out of range");
  edit("axis_coordinate_out_of_range", [&](Json& d) { d["model"]["joints"][custom]["rotations"][0]["coordinate"] = 40; },
       "at " + cj + "/rotations/0/coordinate", "out of range");
  edit("wrap_object_out_of_range", [&](Json& d) { d["model"]["muscles"][wrapped]["path"]["wraps"][0]["wrap_object"] = 17; },
       "at /model/muscles/" + std::to_string(wrapped) + "/path/wraps/0/wrap_object", "out of range");
  edit("unsorted_spline", [&](Json& d) { d["model"]["joints"][custom]["rotations"][1]["function"] = Json{{"type", "SimmSpline"}, {"x", {1, 0}}, {"y", {0, 1}}}; },
       "at " + cj + "/rotations/1/function", "x must increase strictly");
  edit("unknown_function", [&](Json& d) { d["model"]["joints"][custom]["rotations"][1]["function"] = Json{{"type", "StepFunction"}}; },
       "at " + cj + "/rotations/1/function/type", "unknown function type 'StepFunction'");
  edit("unknown_version", [](Json& d) { d["format_version"] = 2; }, "at /format_version", "unknown format_version 2");
  edit("other_format", [](Json& d) { d["format"] = "gltf"; }, "at /format", "not a cuffwatch model file");
  edit("missing_key", [](Json& d) { d["model"]["bodies"][1].erase("mass"); }, "at /model/bodies/1", "missing key 'mass'");
  edit("unknown_key", [](Json& d) { d["model"]["bodies"][1]["colour"] = "red"; }, "at /model/bodies/1", "unknown key 'colour'");
  edit("inverted_range", [](Json& d) { d["model"]["coordinates"][0]["range"] = {1.0, -1.0}; }, "at /model/coordinates/0/range", "minimum is above its maximum");
  edit("not_a_rotation", [](Json& d) { d["model"]["joints"][1]["parent_offset"]["rotation"][0] = {2.0, 0.0, 0.0}; },
       "at /model/joints/1/parent_offset/rotation", "not a rotation matrix");
  edit("joints_out_of_order", [](Json& d) { std::swap(d["model"]["joints"][0], d["model"]["joints"][d["model"]["joints"].size() - 1]); },
       "at /model/joints/0/parent_body", "earlier joint");
  edit("empty_licence", [](Json& d) { d["header"]["licence"] = ""; }, "at /header/licence", "must not be empty");
  edit("top_level_array", [](Json& d) { d = Json::array({1, 2}); }, "at /:", "expected an object, found an array");

  const std::string dir = temp_dir();
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const std::string path = dir + "damaged_" + c.name + ".cwmodel.json";
    write_text(path, c.text);
    try {
      read_model_file(path);
      ADD_FAILURE() << "loaded";
    } catch (const ModelError& e) {
      EXPECT_THAT(e.what(), HasSubstr(path + ": "));
      EXPECT_THAT(e.what(), HasSubstr(c.where));
      EXPECT_THAT(e.what(), HasSubstr(c.why));
    } catch (const std::exception& e) {
      ADD_FAILURE() << "not a ModelError: " << e.what();
    }
  }
  EXPECT_NO_THROW(read_model_json(good, "good.cwmodel.json"));   // the undamaged file loads
}
