// Model and motion files that cannot be used give a ModelError that says where ("FILE:LINE: <Element name=...>")
// and why — never a crash, never another exception; and gait1018 loads with what its file declares.
// The documents are small strings built here (or gait1018 read from ../shared, which is never written to).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <numbers>
#include <regex>
#include <sstream>
#include <string>
#include <typeinfo>
#include <vector>

#include "cuffwatch/model/motion.hpp"
#include "cuffwatch/model/osim_reader.hpp"

using namespace cuffwatch::model;

namespace {

const std::string kGait1018 = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/opensim-reference/gait1018/";

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  EXPECT_TRUE(in) << "cannot read " << path;
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// 1-based line of the first occurrence of `needle` (0 when absent, which fails the caller's expectations).
int line_of(const std::string& text, const std::string& needle) {
  const auto at = text.find(needle);
  if (at == std::string::npos) {
    ADD_FAILURE() << "the test document lacks '" << needle << "'";
    return 0;
  }
  return 1 + static_cast<int>(std::count(text.begin(), text.begin() + static_cast<std::ptrdiff_t>(at), '\n'));
}

// `text` with the one occurrence of `from` replaced by `to`.
std::string replaced(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  if (at == std::string::npos || text.find(from, at + 1) != std::string::npos) {
    ADD_FAILURE() << "'" << from << "' does not occur exactly once in the test document";
    return text;
  }
  return text.replace(at, from.size(), to);
}

// A small, valid OpenSim 3.x model: ground, thigh on a PinJoint, shank on a CustomJoint whose translation
// follows a SimmSpline, and one muscle with two path points.
const std::string kMini3 = R"(<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="30000">
  <Model name="mini">
    <BodySet>
      <objects>
        <Body name="ground">
          <mass>0</mass>
          <Joint />
        </Body>
        <Body name="thigh">
          <mass>8</mass>
          <mass_center>0 -0.2 0</mass_center>
          <Joint>
            <PinJoint name="hip">
              <parent_body>ground</parent_body>
              <location_in_parent>0 1 0</location_in_parent>
              <orientation_in_parent>0 0 0</orientation_in_parent>
              <location>0 0 0</location>
              <orientation>0 0 0</orientation>
              <CoordinateSet>
                <objects>
                  <Coordinate name="hip_flexion">
                    <motion_type>rotational</motion_type>
                    <default_value>0</default_value>
                    <range>-2 2</range>
                  </Coordinate>
                </objects>
              </CoordinateSet>
            </PinJoint>
          </Joint>
        </Body>
        <Body name="shank">
          <mass>3</mass>
          <Joint>
            <CustomJoint name="knee">
              <parent_body>thigh</parent_body>
              <location_in_parent>0 -0.4 0</location_in_parent>
              <CoordinateSet>
                <objects>
                  <Coordinate name="knee_angle">
                    <default_value>-0.5</default_value>
                    <range>-2.0943951 0.17453293</range>
                  </Coordinate>
                </objects>
              </CoordinateSet>
              <SpatialTransform>
                <TransformAxis name="rotation1">
                  <coordinates>knee_angle</coordinates>
                  <axis>0 0 1</axis>
                  <function>
                    <LinearFunction>
                      <coefficients>1 0</coefficients>
                    </LinearFunction>
                  </function>
                </TransformAxis>
                <TransformAxis name="translation1">
                  <coordinates>knee_angle</coordinates>
                  <axis>1 0 0</axis>
                  <function>
                    <SimmSpline>
                      <x>-2 -1 0 1</x>
                      <y>0.01 0.02 0 -0.01</y>
                    </SimmSpline>
                  </function>
                </TransformAxis>
              </SpatialTransform>
            </CustomJoint>
          </Joint>
        </Body>
      </objects>
    </BodySet>
    <ForceSet>
      <objects>
        <Thelen2003Muscle name="vasti">
          <GeometryPath>
            <PathPointSet>
              <objects>
                <PathPoint name="vasti-P1">
                  <location>0.03 -0.2 0</location>
                  <body>thigh</body>
                </PathPoint>
                <PathPoint name="vasti-P2">
                  <location>0.05 0.02 0</location>
                  <body>shank</body>
                </PathPoint>
              </objects>
            </PathPointSet>
          </GeometryPath>
          <max_isometric_force>5000</max_isometric_force>
        </Thelen2003Muscle>
      </objects>
    </ForceSet>
  </Model>
</OpenSimDocument>
)";

// The same model in the 4.x layout (JointSet, sockets, offset frames).
const std::string kMini4 = R"(<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000">
  <Model name="mini4">
    <Ground name="ground" />
    <BodySet>
      <objects>
        <Body name="thigh">
          <mass>8</mass>
        </Body>
        <Body name="shank">
          <mass>3</mass>
        </Body>
      </objects>
    </BodySet>
    <JointSet>
      <objects>
        <PinJoint name="hip">
          <socket_parent_frame>ground_offset</socket_parent_frame>
          <socket_child_frame>thigh_offset</socket_child_frame>
          <coordinates>
            <Coordinate name="hip_flexion">
              <range>-2 2</range>
            </Coordinate>
          </coordinates>
          <frames>
            <PhysicalOffsetFrame name="ground_offset">
              <socket_parent>/ground</socket_parent>
              <translation>0 1 0</translation>
            </PhysicalOffsetFrame>
            <PhysicalOffsetFrame name="thigh_offset">
              <socket_parent>/bodyset/thigh</socket_parent>
            </PhysicalOffsetFrame>
          </frames>
        </PinJoint>
        <WeldJoint name="knee">
          <socket_parent_frame>/bodyset/thigh</socket_parent_frame>
          <socket_child_frame>/bodyset/shank</socket_child_frame>
        </WeldJoint>
      </objects>
    </JointSet>
    <ForceSet>
      <objects>
        <Thelen2003Muscle name="vasti">
          <GeometryPath>
            <PathPointSet>
              <objects>
                <PathPoint name="vasti-P1">
                  <location>0.03 -0.2 0</location>
                  <socket_parent_frame>/bodyset/thigh</socket_parent_frame>
                </PathPoint>
                <PathPoint name="vasti-P2">
                  <location>0.05 0.02 0</location>
                  <socket_parent_frame>/bodyset/shank</socket_parent_frame>
                </PathPoint>
              </objects>
            </PathPointSet>
          </GeometryPath>
        </Thelen2003Muscle>
      </objects>
    </ForceSet>
  </Model>
</OpenSimDocument>
)";

// The ModelError message reading `xml` gives; a test failure when it reads or throws anything else.
std::string model_error(const std::string& xml, const std::string& source = "test.osim") {
  try {
    read_osim_string(xml, source);
  } catch (const ModelError& e) {
    EXPECT_EQ(e.code(), "invalid_model");
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "threw something other than ModelError: " << typeid(e).name() << ": " << e.what();
    return "";
  }
  ADD_FAILURE() << "the document was accepted";
  return "";
}

std::string motion_error(const std::string& text, const std::string& source) {
  try {
    read_motion_string(text, source);
  } catch (const ModelError& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "threw something other than ModelError: " << e.what();
    return "";
  }
  ADD_FAILURE() << "the motion was accepted";
  return "";
}

#define EXPECT_CONTAINS(haystack, needle) \
  EXPECT_NE(std::string(haystack).find(needle), std::string::npos) << "message: " << (haystack) << "\nlacks: " << (needle)

std::string at(int line) { return "test.osim:" + std::to_string(line) + ": "; }

}  // namespace

// ---- the test documents themselves are valid -------------------------------------------------

TEST(ModelReader, MiniModelsLoad) {
  const Model m3 = read_osim_string(kMini3, "test.osim");
  EXPECT_EQ(m3.version, 30000);
  ASSERT_EQ(m3.bodies.size(), 3u);
  EXPECT_EQ(m3.bodies[0].name, "ground");
  EXPECT_EQ(m3.joints.size(), 2u);
  ASSERT_EQ(m3.coordinates.size(), 2u);
  EXPECT_EQ(m3.coordinates[1].name, "knee_angle");
  EXPECT_DOUBLE_EQ(m3.coordinates[1].range_min, -2.0943951);
  EXPECT_DOUBLE_EQ(m3.coordinates[1].range_max, 0.17453293);
  EXPECT_EQ(m3.coordinates[1].motion_type, MotionType::rotational);
  ASSERT_EQ(m3.muscles.size(), 1u);
  EXPECT_EQ(m3.muscles[0].path.points.size(), 2u);
  EXPECT_DOUBLE_EQ(m3.muscles[0].properties.at("max_isometric_force"), 5000.0);
  EXPECT_EQ(m3.source_file, "test.osim");

  const Model m4 = read_osim_string(kMini4, "test4.osim");
  EXPECT_EQ(m4.version, 40000);
  EXPECT_EQ(m4.bodies.size(), 3u);
  EXPECT_EQ(m4.joints.size(), 2u);
  EXPECT_EQ(m4.coordinates.size(), 1u);
  EXPECT_EQ(m4.muscles.size(), 1u);
}

// ---- not XML, not OpenSim --------------------------------------------------------------------

TEST(ModelReader, TruncatedXmlNamesTheLineAndSaysNotWellFormed) {
  const std::string full = slurp(kGait1018 + "walk_gait1018_subject01.osim");
  ASSERT_GT(full.size(), 1000u);
  const std::string half = full.substr(0, full.size() / 2);
  const std::string msg = model_error(half);
  EXPECT_CONTAINS(msg, "well-formed");
  std::smatch m;
  ASSERT_TRUE(std::regex_search(msg, m, std::regex("^test\\.osim:([0-9]+): "))) << msg;
  const int line = std::stoi(m[1]);
  const int lines = 1 + static_cast<int>(std::count(half.begin(), half.end(), '\n'));
  EXPECT_GE(line, 1) << msg;
  EXPECT_LE(line, lines) << msg;

  // A mismatched closing tag: the line is the one with the bad tag.
  const std::string bad = replaced(kMini3, "</PathPoint>\n                <PathPoint name=\"vasti-P2\">",
                                   "</PathPiont>\n                <PathPoint name=\"vasti-P2\">");
  const std::string msg2 = model_error(bad);
  EXPECT_CONTAINS(msg2, at(line_of(bad, "</PathPiont>")));
  EXPECT_CONTAINS(msg2, "well-formed");
}

TEST(ModelReader, EmptyOrNonXmlInputIsAnError) {
  for (const std::string text : {"", "   \n", "hello, world", "\x01\x02\x03", "<", "<?xml version=\"1.0\"?>"}) {
    const std::string msg = model_error(text);
    EXPECT_EQ(msg.rfind("test.osim:", 0), 0u) << msg;
  }
}

TEST(ModelReader, NotAnOpenSimDocument) {
  const std::string msg = model_error("<?xml version=\"1.0\"?>\n<Model name=\"x\">\n</Model>\n");
  EXPECT_CONTAINS(msg, "test.osim");
  EXPECT_CONTAINS(msg, "not an OpenSim document");
  const std::string msg2 = model_error("<OpenSimDocument Version=\"30000\">\n  <Nothing />\n</OpenSimDocument>\n");
  EXPECT_CONTAINS(msg2, "test.osim:1: <OpenSimDocument>");
  EXPECT_CONTAINS(msg2, "<Model>");
}

// ---- references to things that do not exist ---------------------------------------------------

TEST(ModelReader, PathPointOnUnknownBodyNamesThePointAndItsLine) {
  const std::string xml = replaced(kMini3, "<body>shank</body>", "<body>shin</body>");
  const std::string msg = model_error(xml);
  EXPECT_CONTAINS(msg, at(line_of(xml, "<PathPoint name=\"vasti-P2\">")) + "<PathPoint name=\"vasti-P2\">");
  EXPECT_CONTAINS(msg, "'shin'");

  // The same in 4.x, through the socket.
  const std::string xml4 = replaced(kMini4, "<socket_parent_frame>/bodyset/shank</socket_parent_frame>\n                </PathPoint>",
                                    "<socket_parent_frame>/bodyset/shin</socket_parent_frame>\n                </PathPoint>");
  const std::string msg4 = model_error(xml4);
  EXPECT_CONTAINS(msg4, at(line_of(xml4, "<PathPoint name=\"vasti-P2\">")) + "<PathPoint name=\"vasti-P2\">");
  EXPECT_CONTAINS(msg4, "/bodyset/shin");
}

TEST(ModelReader, JointWithUnknownParentBodyNamesTheLine) {
  const std::string xml = replaced(kMini3, "<parent_body>thigh</parent_body>", "<parent_body>femur</parent_body>");
  const std::string msg = model_error(xml);
  EXPECT_CONTAINS(msg, at(line_of(xml, "<parent_body>femur</parent_body>")) + "<parent_body>");
  EXPECT_CONTAINS(msg, "'femur'");

  const std::string xml4 = replaced(kMini4, "<socket_parent_frame>/bodyset/thigh</socket_parent_frame>\n          <socket_child_frame>",
                                    "<socket_parent_frame>/bodyset/femur</socket_parent_frame>\n          <socket_child_frame>");
  const std::string msg4 = model_error(xml4);
  EXPECT_CONTAINS(msg4, at(line_of(xml4, "/bodyset/femur")));
  EXPECT_CONTAINS(msg4, "/bodyset/femur");
}

TEST(ModelReader, ConditionalPointOnUnknownCoordinateNamesThePoint) {
  const std::string xml = replaced(kMini3,
                                   "<PathPoint name=\"vasti-P2\">\n                  <location>0.05 0.02 0</location>\n"
                                   "                  <body>shank</body>\n                </PathPoint>",
                                   "<ConditionalPathPoint name=\"vasti-P2\">\n                  <location>0.05 0.02 0</location>\n"
                                   "                  <body>shank</body>\n                  <range>-1 0</range>\n"
                                   "                  <coordinate>ankle_angle</coordinate>\n                </ConditionalPathPoint>");
  const std::string msg = model_error(xml);
  EXPECT_CONTAINS(msg, at(line_of(xml, "<ConditionalPathPoint")) + "<ConditionalPathPoint name=\"vasti-P2\">");
  EXPECT_CONTAINS(msg, "ankle_angle");
}

TEST(ModelReader, TransformAxisNamingAnotherJointsCoordinate) {
  const std::string xml = replaced(kMini3, "<coordinates>knee_angle</coordinates>\n                  <axis>1 0 0</axis>",
                                   "<coordinates>hip_flexion</coordinates>\n                  <axis>1 0 0</axis>");
  const std::string msg = model_error(xml);
  EXPECT_CONTAINS(msg, at(line_of(xml, "<coordinates>hip_flexion</coordinates>")) + "<coordinates>");
  EXPECT_CONTAINS(msg, "hip_flexion");
}

TEST(ModelReader, LineNumbersCountCrLfCommentsAndEntitiesRight) {
  // A Windows-saved file, with a multi-line comment, entities and CDATA before the faulty element.
  std::string xml = replaced(kMini3, "<body>shank</body>", "<body>shin</body>");
  xml = replaced(xml, "<ForceSet>", "<!-- forces:\n  &amp; more\n-->\n    <credits>A &amp; B &lt;C&gt; <![CDATA[x\ny]]></credits>\n    <ForceSet>");
  std::string crlf;
  for (char c : xml) {
    if (c == '\n') crlf += '\r';
    crlf += c;
  }
  const std::string msg = model_error(crlf);
  EXPECT_CONTAINS(msg, at(line_of(crlf, "<PathPoint name=\"vasti-P2\">")) + "<PathPoint name=\"vasti-P2\">");
}

// ---- unsupported components -------------------------------------------------------------------

TEST(ModelReader, UnknownFunctionTypeInTransformAxis) {
  const std::string step =
      "<StepFunction>\n                      <transition_start_time>0</transition_start_time>\n"
      "                      <transition_end_time>1</transition_end_time>\n                    </StepFunction>";
  const std::string spline = "<SimmSpline>\n                      <x>-2 -1 0 1</x>\n                      <y>0.01 0.02 0 -0.01</y>\n"
                             "                    </SimmSpline>";
  const std::string xml = replaced(kMini3, spline, step);
  const std::string msg = model_error(xml);
  EXPECT_CONTAINS(msg, at(line_of(xml, "<StepFunction>")) + "<StepFunction>");
  EXPECT_CONTAINS(msg, "unsupported function type");
}

TEST(ModelReader, UnknownFunctionTypeWrittenInlineInTransformAxis) {
  // The reader also accepts a function element directly inside <TransformAxis> (no <function> wrapper);
  // an unknown one there must not silently become "moves one-to-one with the coordinate".
  const std::string wrapped = "<function>\n                    <SimmSpline>\n                      <x>-2 -1 0 1</x>\n"
                              "                      <y>0.01 0.02 0 -0.01</y>\n                    </SimmSpline>\n"
                              "                  </function>";
  const std::string xml = replaced(kMini3, wrapped,
                                   "<StepFunction>\n                    <transition_start_time>0</transition_start_time>\n"
                                   "                  </StepFunction>");
  const std::string msg = model_error(xml);
  EXPECT_CONTAINS(msg, "StepFunction");
  EXPECT_CONTAINS(msg, at(line_of(xml, "<StepFunction>")));
}

TEST(ModelReader, UnsupportedJointType) {
  std::string xml = replaced(kMini3, "<PinJoint name=\"hip\">", "<BallJoint name=\"hip\">");
  xml = replaced(xml, "</PinJoint>", "</BallJoint>");
  const std::string msg = model_error(xml);
  EXPECT_CONTAINS(msg, at(line_of(xml, "<BallJoint name=\"hip\">")) + "<BallJoint name=\"hip\">");
  EXPECT_CONTAINS(msg, "unsupported joint type");

  std::string xml4 = replaced(kMini4, "<WeldJoint name=\"knee\">", "<EllipsoidJoint name=\"knee\">");
  xml4 = replaced(xml4, "</WeldJoint>", "</EllipsoidJoint>");
  const std::string msg4 = model_error(xml4);
  EXPECT_CONTAINS(msg4, at(line_of(xml4, "<EllipsoidJoint")) + "<EllipsoidJoint name=\"knee\">");
}

// ---- bad numbers ------------------------------------------------------------------------------

TEST(ModelReader, NonNumbersInPropertiesAreNamed) {
  struct Case {
    std::string from, to, element, token;
  };
  const std::vector<Case> cases = {
      {"<location>0.05 0.02 0</location>", "<location>0.05 NaN 0</location>", "<location>", "NaN"},
      {"<location>0.05 0.02 0</location>", "<location>0.05 abc 0</location>", "<location>", "abc"},
      {"<location>0.05 0.02 0</location>", "<location>0.05 0.02 inf</location>", "<location>", "inf"},
      {"<location_in_parent>0 1 0</location_in_parent>", "<location_in_parent>0 1x 0</location_in_parent>", "<location_in_parent>", "1x"},
      {"<range>-2 2</range>", "<range>-2 two</range>", "<range>", "two"},
      {"<default_value>-0.5</default_value>", "<default_value>nan</default_value>", "<default_value>", "nan"},
      {"<mass>3</mass>", "<mass>3kg</mass>", "<mass>", "3kg"},
      {"<coefficients>1 0</coefficients>", "<coefficients>1 abc</coefficients>", "<coefficients>", "abc"},
      {"<y>0.01 0.02 0 -0.01</y>", "<y>0.01 0.02 nan -0.01</y>", "<y>", "nan"},
  };
  for (const auto& c : cases) {
    const std::string xml = replaced(kMini3, c.from, c.to);
    const std::string msg = model_error(xml);
    EXPECT_CONTAINS(msg, at(line_of(xml, c.to)) + c.element);
    EXPECT_CONTAINS(msg, "'" + c.token + "'");
  }
}

TEST(ModelReader, CoordinateRangeWithMaximumBelowMinimumIsRefused) {
  // OpenSim 3.x refuses it ("Maximum coordinate range less than minimum."); here moving path points are
  // clamped to the range, which needs min <= max.
  const std::string xml = replaced(kMini3, "<range>-2.0943951 0.17453293</range>", "<range>0.17453293 -2.0943951</range>");
  const std::string msg = model_error(xml);
  EXPECT_CONTAINS(msg, at(line_of(xml, "<range>0.17453293 -2.0943951</range>")) + "<range>");
}

TEST(ModelReader, WrongCountOfNumbersIsNamed) {
  const std::string xml = replaced(kMini3, "<location>0.05 0.02 0</location>", "<location>0.05 0.02</location>");
  const std::string msg = model_error(xml);
  EXPECT_CONTAINS(msg, at(line_of(xml, "<location>0.05 0.02</location>")) + "<location>");
  EXPECT_CONTAINS(msg, "expected 3 numbers");
}

TEST(ModelReader, NonFiniteMuscleProperty) {
  const std::string xml = replaced(kMini3, "<max_isometric_force>5000</max_isometric_force>",
                                   "<max_isometric_force>nan</max_isometric_force>");
  const std::string msg = model_error(xml);
  EXPECT_CONTAINS(msg, at(line_of(xml, "<max_isometric_force>")) + "<max_isometric_force>");
}

TEST(ModelReader, SimmSplineWithUnsortedX) {
  const std::string xml = replaced(kMini3, "<x>-2 -1 0 1</x>", "<x>-2 0 -1 1</x>");
  const std::string msg = model_error(xml);
  EXPECT_CONTAINS(msg, at(line_of(xml, "<SimmSpline>")) + "<SimmSpline>");
  EXPECT_CONTAINS(msg, "increase");

  const std::string short_y = replaced(kMini3, "<y>0.01 0.02 0 -0.01</y>", "<y>0.01 0.02 0</y>");
  const std::string msg2 = model_error(short_y);
  EXPECT_CONTAINS(msg2, at(line_of(short_y, "<SimmSpline>")) + "<SimmSpline>");
}

TEST(ModelReader, PathWithOnePointIsRefused) {
  const std::string xml = replaced(kMini3,
                                   "<PathPoint name=\"vasti-P2\">\n                  <location>0.05 0.02 0</location>\n"
                                   "                  <body>shank</body>\n                </PathPoint>\n",
                                   "");
  const std::string msg = model_error(xml);
  EXPECT_CONTAINS(msg, at(line_of(xml, "<GeometryPath>")) + "<GeometryPath>");
  EXPECT_CONTAINS(msg, "vasti");
}

// ---- gait1018 loads with what its file declares -------------------------------------------------

TEST(ModelReaderGait1018, HasTheFilesMuscles) {
  const Model m = read_osim_file(kGait1018 + "walk_gait1018_subject01.osim");
  ASSERT_EQ(m.muscles.size(), 18u);
  for (const char* name : {"hamstrings_r", "bifemsh_r", "glut_max_r", "iliopsoas_r", "rect_fem_r", "vasti_r", "gastroc_r"})
    EXPECT_GE(m.muscle_index(name), 0) << name;
  EXPECT_EQ(m.muscles[m.muscle_index("hamstrings_r")].type_name, "Millard2012EquilibriumMuscle");
}

TEST(ModelReaderGait1018, HasTheFilesBodies) {
  const Model m = read_osim_file(kGait1018 + "walk_gait1018_subject01.osim");
  // Its BodySet lists 13 bodies, ground among them.
  const std::vector<std::string> names = {"ground", "pelvis", "femur_r", "tibia_r", "talus_r", "calcn_r", "toes_r",
                                          "femur_l", "tibia_l", "talus_l", "calcn_l", "toes_l", "torso"};
  ASSERT_EQ(m.bodies.size(), names.size());
  EXPECT_EQ(m.bodies[0].name, "ground");
  for (const auto& n : names) EXPECT_GE(m.body_index(n), 0) << n;
  EXPECT_EQ(m.joints.size(), 12u);
  EXPECT_NEAR(m.bodies[m.body_index("pelvis")].mass, 11.3751712907406, 1e-12);
  EXPECT_NEAR(m.bodies[m.body_index("femur_r")].mass_center.y(), -0.195031, 1e-12);
}

TEST(ModelReaderGait1018, CoordinateNamesAndRangesMatchTheFile) {
  const Model m = read_osim_file(kGait1018 + "walk_gait1018_subject01.osim");
  ASSERT_EQ(m.coordinates.size(), 10u);
  struct Expected {
    const char* name;
    double lo, hi;
    MotionType type;
  };
  for (const Expected& e : {Expected{"knee_angle_r", -2.0943951, 0.17453293, MotionType::rotational},
                            Expected{"knee_angle_l", -2.0943951, 0.17453293, MotionType::rotational},
                            Expected{"pelvis_tilt", -1.57079633, 1.57079633, MotionType::rotational},
                            Expected{"pelvis_tx", -5, 5, MotionType::translational},
                            Expected{"pelvis_ty", -1, 2, MotionType::translational},
                            Expected{"hip_flexion_r", -2.0943951, 2.0943951, MotionType::rotational},
                            Expected{"ankle_angle_r", -1.57079633, 1.57079633, MotionType::rotational},
                            Expected{"ankle_angle_l", -1.04719755, 1.04719755, MotionType::rotational},
                            Expected{"lumbar_extension", -1.57079633, 1.57079633, MotionType::rotational}}) {
    const int i = m.coordinate_index(e.name);
    ASSERT_GE(i, 0) << e.name;
    EXPECT_DOUBLE_EQ(m.coordinates[i].range_min, e.lo) << e.name;
    EXPECT_DOUBLE_EQ(m.coordinates[i].range_max, e.hi) << e.name;
    EXPECT_EQ(m.coordinates[i].motion_type, e.type) << e.name;
  }
}

TEST(ModelReaderGait1018, FileCopiedToATempDirLoadsAndItsDamagedCopyFails) {
  const std::string text = slurp(kGait1018 + "walk_gait1018_subject01.osim");
  const std::string dir = testing::TempDir();
  const std::string path = dir + "/cw_reader_test_gait1018.osim";
  // The second point of hamstrings_r is on tibia_r: name a body that does not exist instead.
  const auto point = text.find("<PathPoint name=\"bifemlh_r-P2\">");
  ASSERT_NE(point, std::string::npos);
  const auto body = text.find("<body>tibia_r</body>", point);
  ASSERT_NE(body, std::string::npos);
  std::string damaged = text;
  damaged.replace(body, std::string("<body>tibia_r</body>").size(), "<body>tibia_x</body>");
  {
    std::ofstream out(path, std::ios::binary);
    out << damaged;
  }
  try {
    read_osim_file(path);
    ADD_FAILURE() << "the damaged copy was accepted";
  } catch (const ModelError& e) {
    const std::string msg = e.what();
    EXPECT_CONTAINS(msg, path + ":" + std::to_string(line_of(damaged, "<PathPoint name=\"bifemlh_r-P2\">")) +
                             ": <PathPoint name=\"bifemlh_r-P2\">");
    EXPECT_CONTAINS(msg, "tibia_x");
  }
  std::remove(path.c_str());
  EXPECT_THROW(read_osim_file(dir + "/cw_reader_test_does_not_exist.osim"), ModelError);
}

// ---- motion files -----------------------------------------------------------------------------

namespace {
const std::string kMotionV1 =
    "Coordinates\n"
    "version=1\n"
    "nRows=2\n"
    "nColumns=3\n"
    "inDegrees=yes\n"
    "\n"
    "Units are S.I. units (second, meters, Newtons, ...)\n"
    "Angles are in degrees.\n"
    "\n"
    "endheader\n"
    "time\thip_flexion\tknee_angle\n"
    "      0.00000000\t     10.00000000\t    -20.00000000\n"
    "      0.01000000\t     11.00000000\t    -21.00000000\n";

const std::string kMotionV3 =
    "DataType=double\n"
    "version=3\n"
    "OpenSimVersion=4.4.1-2023-07-13-a6f1af567\n"
    "endheader\n"
    "time\t/jointset/hip/hip_flexion/value\t/jointset/knee/knee_angle/value\n"
    "0\t0.1\t-0.2\n"
    "0.5\t0.3\t-0.4\n"
    "1\t0.5\t-0.6\n";

const std::string kMotionSimm =
    "walk\n"
    "nRows=2\n"
    "nColumns=3\n"
    "endheader\n"
    "time hip_flexion knee_angle\n"
    "0 10 20\n"
    "0.5 30 40\n";

constexpr double kDeg = std::numbers::pi / 180.0;
}  // namespace

TEST(MotionReader, Version1WithInDegrees) {
  const MotionTable t = read_motion_string(kMotionV1, "walk.mot");
  EXPECT_TRUE(t.in_degrees);
  EXPECT_EQ(t.name, "Coordinates");
  ASSERT_EQ(t.columns, (std::vector<std::string>{"hip_flexion", "knee_angle"}));
  ASSERT_EQ(t.time.size(), 2u);
  EXPECT_DOUBLE_EQ(t.time[1], 0.01);
  ASSERT_EQ(t.values.rows(), 2);
  ASSERT_EQ(t.values.cols(), 2);
  EXPECT_DOUBLE_EQ(t.values(1, 1), -21.0);

  const Model model = read_osim_string(kMini3, "test.osim");
  std::vector<std::string> missing;
  const Eigen::MatrixXd q = coordinates_from_motion(model, t, &missing);
  EXPECT_TRUE(missing.empty());
  ASSERT_EQ(q.rows(), 2);
  ASSERT_EQ(q.cols(), 2);
  EXPECT_NEAR(q(0, model.coordinate_index("hip_flexion")), 10.0 * kDeg, 1e-15);
  EXPECT_NEAR(q(1, model.coordinate_index("knee_angle")), -21.0 * kDeg, 1e-15);

  // inDegrees=no in the same layout: no conversion.
  const MotionTable r = read_motion_string(replaced(kMotionV1, "inDegrees=yes", "inDegrees=no"), "walk.mot");
  EXPECT_FALSE(r.in_degrees);
  EXPECT_DOUBLE_EQ(coordinates_from_motion(model, r)(0, model.coordinate_index("hip_flexion")), 10.0);
}

TEST(MotionReader, Version3WithoutInDegreesIsRadians) {
  const MotionTable t = read_motion_string(kMotionV3, "states.sto");
  EXPECT_FALSE(t.in_degrees);
  ASSERT_EQ(t.time.size(), 3u);
  const Model model = read_osim_string(kMini3, "test.osim");
  std::vector<std::string> missing;
  const Eigen::MatrixXd q = coordinates_from_motion(model, t, &missing);
  EXPECT_TRUE(missing.empty());
  EXPECT_DOUBLE_EQ(q(2, model.coordinate_index("hip_flexion")), 0.5);    // matched by the state path
  EXPECT_DOUBLE_EQ(q(1, model.coordinate_index("knee_angle")), -0.4);
  // Even named .mot: a version line means OpenSim's rule, radians unless inDegrees says otherwise.
  EXPECT_FALSE(read_motion_string(kMotionV3, "states.mot").in_degrees);
}

TEST(MotionReader, LegacySimmMotIsDegrees) {
  const MotionTable t = read_motion_string(kMotionSimm, "walk.mot");
  EXPECT_TRUE(t.in_degrees);
  EXPECT_EQ(t.name, "walk");
  ASSERT_EQ(t.columns.size(), 2u);   // space-separated labels
  EXPECT_DOUBLE_EQ(t.values(1, 0), 30.0);
  const Model model = read_osim_string(kMini3, "test.osim");
  EXPECT_NEAR(coordinates_from_motion(model, t)(1, model.coordinate_index("knee_angle")), 40.0 * kDeg, 1e-15);
}

TEST(MotionReader, AnglesAreInRadiansProse) {
  const std::string text = replaced(kMotionSimm, "walk\n", "walk\nAngles are in radians.\n");
  const MotionTable t = read_motion_string(text, "walk.mot");
  EXPECT_FALSE(t.in_degrees);
  const Model model = read_osim_string(kMini3, "test.osim");
  EXPECT_DOUBLE_EQ(coordinates_from_motion(model, t)(1, model.coordinate_index("knee_angle")), 40.0);
}

TEST(MotionReader, CrLfLineEndings) {
  std::string crlf;
  for (char c : kMotionV1) {
    if (c == '\n') crlf += '\r';
    crlf += c;
  }
  const MotionTable t = read_motion_string(crlf, "walk.mot");
  EXPECT_TRUE(t.in_degrees);
  EXPECT_EQ(t.columns, (std::vector<std::string>{"hip_flexion", "knee_angle"}));
  ASSERT_EQ(t.time.size(), 2u);
  EXPECT_DOUBLE_EQ(t.values(1, 1), -21.0);
}

TEST(MotionReader, MissingColumnsAreReported) {
  const std::string text =
      "Coordinates\nversion=1\nnRows=1\nnColumns=2\ninDegrees=yes\nendheader\n"
      "time\thip_flexion\n"
      "0\t45\n";
  const MotionTable t = read_motion_string(text, "walk.mot");
  const Model model = read_osim_string(kMini3, "test.osim");
  std::vector<std::string> missing;
  const Eigen::MatrixXd q = coordinates_from_motion(model, t, &missing);
  EXPECT_EQ(missing, (std::vector<std::string>{"knee_angle"}));
  EXPECT_DOUBLE_EQ(q(0, model.coordinate_index("knee_angle")), -0.5);   // its default value, not converted
  EXPECT_NEAR(q(0, model.coordinate_index("hip_flexion")), std::numbers::pi / 4, 1e-15);
  // Without the out-parameter: the same values.
  EXPECT_EQ(coordinates_from_motion(model, t), q);
}

TEST(MotionReader, Gait1018ReferenceMotionDegreesOnlyForRotations) {
  const Model model = read_osim_file(kGait1018 + "walk_gait1018_subject01.osim");
  const MotionTable t = read_motion_file(kGait1018 + "walk_gait1018_state_reference.mot");
  EXPECT_TRUE(t.in_degrees);
  ASSERT_EQ(t.time.size(), 151u);
  ASSERT_EQ(t.columns.size(), 10u);
  std::vector<std::string> missing;
  const Eigen::MatrixXd q = coordinates_from_motion(model, t, &missing);
  EXPECT_TRUE(missing.empty());
  // First row of the file: pelvis_tilt 10.32995988 (deg), pelvis_tx 0.61213494 (m), knee_angle_r -5.12860733 (deg).
  EXPECT_NEAR(q(0, model.coordinate_index("pelvis_tilt")), 10.32995988 * kDeg, 1e-12);
  EXPECT_NEAR(q(0, model.coordinate_index("pelvis_tx")), 0.61213494, 1e-12);
  EXPECT_NEAR(q(0, model.coordinate_index("knee_angle_r")), -5.12860733 * kDeg, 1e-12);
}

TEST(MotionReader, RowWithTooFewValuesNamesItsLine) {
  const std::string text = replaced(kMotionV1, "      0.01000000\t     11.00000000\t    -21.00000000\n", "      0.01000000\t     11.00000000\n");
  const std::string msg = motion_error(text, "walk.mot");
  EXPECT_CONTAINS(msg, "walk.mot:" + std::to_string(line_of(text, "      0.01000000")) + ":");
  EXPECT_CONTAINS(msg, "2 values");
}

TEST(MotionReader, RowWithTooManyValuesNamesItsLine) {
  const std::string text = replaced(kMotionV3, "0.5\t0.3\t-0.4\n", "0.5\t0.3\t-0.4\t7\n");
  const std::string msg = motion_error(text, "states.sto");
  EXPECT_CONTAINS(msg, "states.sto:" + std::to_string(line_of(text, "0.5\t0.3")) + ":");
}

TEST(MotionReader, DeclaredRowCountMismatch) {
  const std::string msg = motion_error(replaced(kMotionV1, "nRows=2", "nRows=3"), "walk.mot");
  EXPECT_CONTAINS(msg, "walk.mot:");
  EXPECT_CONTAINS(msg, "3 rows");
  const std::string msg2 = motion_error(replaced(kMotionSimm, "nRows=2", "nRows=1"), "walk.mot");
  EXPECT_CONTAINS(msg2, "1 rows");
}

TEST(MotionReader, DeclaredColumnCountMismatch) {
  const std::string text = replaced(kMotionV1, "nColumns=3", "nColumns=4");
  const std::string msg = motion_error(text, "walk.mot");
  EXPECT_CONTAINS(msg, "walk.mot:" + std::to_string(line_of(text, "time\t")) + ":");
}

TEST(MotionReader, TimeMustBeTheFirstColumn) {
  const std::string text = replaced(kMotionV1, "time\thip_flexion\tknee_angle", "hip_flexion\ttime\tknee_angle");
  const std::string msg = motion_error(text, "walk.mot");
  EXPECT_CONTAINS(msg, "walk.mot:" + std::to_string(line_of(text, "hip_flexion\ttime")) + ":");
  EXPECT_CONTAINS(msg, "'time'");
}

TEST(MotionReader, NonNumberNamesTheLineAndToken) {
  const std::string text = replaced(kMotionV3, "0.5\t0.3\t-0.4\n", "0.5\t0.3x\t-0.4\n");
  const std::string msg = motion_error(text, "states.sto");
  EXPECT_CONTAINS(msg, "states.sto:" + std::to_string(line_of(text, "0.3x")) + ":");
  EXPECT_CONTAINS(msg, "'0.3x'");
  const std::string nan_text = replaced(kMotionV3, "0.5\t0.3\t-0.4\n", "0.5\tnan\t-0.4\n");
  EXPECT_CONTAINS(motion_error(nan_text, "states.sto"), "states.sto:" + std::to_string(line_of(nan_text, "nan")) + ":");
}

TEST(MotionReader, NoHeaderOrEmptyIsAnError) {
  EXPECT_CONTAINS(motion_error("", "empty.mot"), "empty.mot:");
  EXPECT_CONTAINS(motion_error("time\ta\n0\t1\n", "noheader.sto"), "endheader");
  EXPECT_CONTAINS(motion_error("version=1\nendheader\n", "nolabels.sto"), "'time'");
  EXPECT_THROW(read_motion_file(testing::TempDir() + "/cw_reader_test_no_such.mot"), ModelError);
}

// Found by fuzzing: tens of thousands of nested MultiplierFunctions overflowed the stack. Now refused.
TEST(ModelReader, DeeplyNestedFunctionsAreRefused) {
  std::string nested;
  for (int i = 0; i < 40; ++i) nested += "<MultiplierFunction><scale>1</scale><function>";
  nested += "<Constant><value>0</value></Constant>";
  for (int i = 0; i < 40; ++i) nested += "</function></MultiplierFunction>";
  const std::string xml = replaced(kMini3, "<LinearFunction>", nested + "<LinearFunction>");
  ASSERT_NE(xml, kMini3);
  const std::string msg = model_error(xml);
  EXPECT_NE(msg.find("nested"), std::string::npos) << msg;
}
