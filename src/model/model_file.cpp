#include "cuffwatch/model/model_file.hpp"

#include <sodium.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <nlohmann/json.hpp>
#include <string_view>
#include <tuple>

namespace cuffwatch::model {
namespace {

// Insertion-ordered, so the header comes first and every object reads in the order of the Model's fields.
using Json = nlohmann::ordered_json;

constexpr int kMaxFunctionDepth = 16;   // as the .osim reader: deeper nesting is refused

// ---- names of enumerations, one table each way ----------------------------------------------------------
template <class E>
struct Names {
  std::vector<std::pair<E, const char*>> items;
  const char* name(E e) const {
    for (const auto& [v, n] : items)
      if (v == e) return n;
    return "?";
  }
  std::optional<E> value(const std::string& s) const {
    for (const auto& [v, n] : items)
      if (s == n) return v;
    return std::nullopt;
  }
  std::string list() const {
    std::string out;
    for (const auto& [v, n] : items) out += (out.empty() ? "" : ", ") + std::string(n);
    return out;
  }
};
const Names<JointType> kJointTypes{{{JointType::weld, "weld"},
                                    {JointType::pin, "pin"},
                                    {JointType::custom, "custom"},
                                    {JointType::scapulothoracic, "scapulothoracic"},
                                    {JointType::free_of_kinematics, "free_of_kinematics"}}};
const Names<MotionType> kMotionTypes{{{MotionType::rotational, "rotational"},
                                      {MotionType::translational, "translational"},
                                      {MotionType::coupled, "coupled"}}};
const Names<PathPointKind> kPointKinds{{{PathPointKind::fixed, "fixed"},
                                        {PathPointKind::conditional, "conditional"},
                                        {PathPointKind::moving, "moving"}}};
const Names<WrapShape> kShapes{{{WrapShape::sphere, "sphere"},
                                {WrapShape::cylinder, "cylinder"},
                                {WrapShape::ellipsoid, "ellipsoid"},
                                {WrapShape::torus, "torus"}}};

// ======================================= writing ========================================================

Json vec3_json(const Vec3& v) { return Json::array({v.x(), v.y(), v.z()}); }
Json numbers_json(const std::vector<double>& v) {
  Json a = Json::array();
  for (double x : v) a.push_back(x);
  return a;
}
Json transform_json(const Transform& x) {
  Json r = Json::array();
  for (int i = 0; i < 3; ++i) r.push_back(Json::array({x.linear()(i, 0), x.linear()(i, 1), x.linear()(i, 2)}));
  return Json{{"translation", vec3_json(x.translation())}, {"rotation", r}};
}

Json function_json(const Function::Description& d) {
  Json j{{"type", d.type}};
  if (d.type == "Constant") j["value"] = d.coefficients.at(0);
  else if (d.type == "LinearFunction" || d.type == "PolynomialFunction") j["coefficients"] = numbers_json(d.coefficients);
  else if (d.type == "MultiplierFunction") j["scale"] = d.scale, j["function"] = function_json(*d.inner);
  else j["x"] = numbers_json(d.x), j["y"] = numbers_json(d.y);
  return j;
}

Json axis_json(const TransformAxis& a) {
  return Json{{"axis", vec3_json(a.axis)}, {"coordinate", a.coordinate}, {"function", function_json(a.function.describe())}};
}

Json joint_json(const Joint& j) {
  Json o{{"name", j.name}, {"type", kJointTypes.name(j.type)}, {"type_name", j.type_name}, {"parent_body", j.parent_body},
         {"child_body", j.child_body}, {"parent_offset", transform_json(j.parent_offset)},
         {"child_offset", transform_json(j.child_offset)}, {"coordinates", j.coordinates}};
  if (j.type == JointType::custom) {
    for (const auto& a : j.rotations) o["rotations"].push_back(axis_json(a));
    for (const auto& a : j.translations) o["translations"].push_back(axis_json(a));
  }
  if (j.type == JointType::scapulothoracic) {
    o["ellipsoid_radii"] = vec3_json(j.ellipsoid_radii);
    o["winging_origin"] = vec3_json(j.winging_origin);
    o["winging_axis"] = vec3_json(j.winging_axis);
  }
  return o;
}

Json point_json(const PathPoint& p) {
  Json o{{"name", p.name}, {"kind", kPointKinds.name(p.kind)}, {"body", p.body}, {"location", vec3_json(p.location)}};
  if (p.kind == PathPointKind::conditional) {
    o["coordinate"] = p.coordinate;
    o["range"] = Json::array({p.range_min, p.range_max});
  }
  if (p.kind == PathPointKind::moving) {
    Json axes = Json::array();
    for (int k = 0; k < 3; ++k) {
      if (!p.moving_location[k]) {
        axes.push_back(nullptr);
        continue;
      }
      axes.push_back(Json{{"coordinate", p.moving_coordinate[k]},
                          {"range", Json::array({p.moving_range_min[k], p.moving_range_max[k]})},
                          {"function", function_json(p.moving_location[k]->describe())}});
    }
    o["moving"] = axes;
  }
  return o;
}

Json wrap_object_json(const WrapObject& w) {
  Json o{{"name", w.name}, {"shape", kShapes.name(w.shape)}, {"body", w.body}, {"pose", transform_json(w.pose)}};
  switch (w.shape) {
    case WrapShape::sphere: o["radius"] = w.radius; break;
    case WrapShape::cylinder: o["radius"] = w.radius, o["length"] = w.length; break;
    case WrapShape::ellipsoid: o["dimensions"] = vec3_json(w.dimensions); break;
    case WrapShape::torus: o["radius"] = w.radius, o["outer_radius"] = w.outer_radius; break;
  }
  o["quadrant"] = w.quadrant_axis < 0 ? std::string("all") : std::string(w.quadrant_sign < 0 ? "-" : "+") + char('x' + w.quadrant_axis);
  o["active"] = w.active;
  return o;
}

Json muscle_json(const Muscle& m) {
  Json props = Json::object();
  for (const auto& [k, v] : m.properties) props[k] = v;
  Json points = Json::array(), wraps = Json::array();
  for (const auto& p : m.path.points) points.push_back(point_json(p));
  for (const auto& w : m.path.wraps)
    wraps.push_back(Json{{"wrap_object", w.wrap_object}, {"method", w.method}, {"range", Json::array({w.range_begin, w.range_end})}});
  return Json{{"name", m.name}, {"type_name", m.type_name}, {"properties", props}, {"path", Json{{"points", points}, {"wraps", wraps}}}};
}

// Control bounds may be unbounded; JSON has no infinity, so those are the strings OpenSim writes ("-Inf", "Inf").
Json bound_json(double v) {
  if (std::isinf(v)) return v > 0 ? "Inf" : "-Inf";
  return v;
}

Json model_json(const Model& m) {
  Json o{{"name", m.name}, {"opensim_version", m.version}, {"gravity", vec3_json(m.gravity)}};
  Json& bodies = o["bodies"] = Json::array();
  for (const auto& b : m.bodies) {
    const Mat3& i = b.inertia;
    if (i != i.transpose()) throw ModelError("body '" + b.name + "': the inertia is not symmetric (the file stores six moments)");
    bodies.push_back(Json{{"name", b.name}, {"mass", b.mass}, {"mass_center", vec3_json(b.mass_center)},
                          {"inertia", Json::array({i(0, 0), i(1, 1), i(2, 2), i(0, 1), i(0, 2), i(1, 2)})}});
  }
  Json& joints = o["joints"] = Json::array();
  for (const auto& j : m.joints) joints.push_back(joint_json(j));
  Json& coords = o["coordinates"] = Json::array();
  for (const auto& c : m.coordinates)
    coords.push_back(Json{{"name", c.name}, {"motion_type", kMotionTypes.name(c.motion_type)}, {"default_value", c.default_value},
                          {"range", Json::array({c.range_min, c.range_max})}, {"clamped", c.clamped}, {"locked", c.locked}});
  Json& wraps = o["wrap_objects"] = Json::array();
  for (const auto& w : m.wrap_objects) wraps.push_back(wrap_object_json(w));
  Json& muscles = o["muscles"] = Json::array();
  for (const auto& mu : m.muscles) muscles.push_back(muscle_json(mu));
  Json& actuators = o["actuators"] = Json::array();
  for (const auto& a : m.actuators)
    actuators.push_back(Json{{"name", a.name}, {"coordinate", a.coordinate}, {"optimal_force", a.optimal_force},
                             {"control_range", Json::array({bound_json(a.min_control), bound_json(a.max_control)})},
                             {"applies_force", a.applies_force}});
  Json& markers = o["markers"] = Json::array();
  for (const auto& mk : m.markers) markers.push_back(Json{{"name", mk.name}, {"body", mk.body}, {"location", vec3_json(mk.location)}});
  Json& constraints = o["constraints"] = Json::array();
  for (const auto& c : m.constraints) constraints.push_back(Json{{"name", c.name}, {"type_name", c.type_name}, {"enforced", c.enforced}});
  o["warnings"] = m.warnings;
  return o;
}

std::string escape_pointer(std::string_view key) {
  std::string out;
  for (char c : key) out += c == '~' ? "~0" : c == '/' ? "~1" : std::string(1, c);
  return out;
}

// nlohmann would write a NaN or an infinity as null, which reads back as something else: refuse instead.
void check_finite(const Json& j, const std::string& at) {
  if (j.is_number_float() && !std::isfinite(j.get<double>())) throw ModelError("cannot write a non-finite number at " + at);
  if (j.is_array())
    for (std::size_t i = 0; i < j.size(); ++i) check_finite(j[i], at + "/" + std::to_string(i));
  if (j.is_object())
    for (const auto& [k, v] : j.items()) check_finite(v, at + "/" + escape_pointer(k));
}

bool is_scalar(const Json& j) { return !j.is_array() && !j.is_object(); }

// Pretty-printing as nlohmann's dump(2) does, except that an array of scalars stays on one line (a vector, a
// spline's points): the files stay readable without one line per number.
void dump(const Json& j, int indent, std::string& out) {
  const std::string pad(static_cast<std::size_t>(indent + 2), ' ');
  if (j.is_object() && !j.empty()) {
    out += "{\n";
    std::size_t n = 0;
    for (const auto& [k, v] : j.items()) {
      out += pad + Json(k).dump() + ": ";
      dump(v, indent + 2, out);
      out += ++n < j.size() ? ",\n" : "\n";
    }
    out += std::string(static_cast<std::size_t>(indent), ' ') + "}";
  } else if (j.is_array() && !j.empty() && !std::all_of(j.begin(), j.end(), is_scalar)) {
    out += "[\n";
    for (std::size_t i = 0; i < j.size(); ++i) {
      out += pad;
      dump(j[i], indent + 2, out);
      out += i + 1 < j.size() ? ",\n" : "\n";
    }
    out += std::string(static_cast<std::size_t>(indent), ' ') + "]";
  } else if (j.is_array()) {
    out += "[";
    for (std::size_t i = 0; i < j.size(); ++i) out += (i ? ", " : "") + j[i].dump();
    out += "]";
  } else {
    out += j.dump();   // numbers: shortest text that reads back to the same double; strings escaped
  }
}

// ======================================= reading ========================================================

// Builds the document as nlohmann's parse does, but keeps the byte offset of an error: a number too large for a
// double (1e999) would otherwise be reported without its place.
class DomBuilder : public nlohmann::json_sax<Json> {
 public:
  explicit DomBuilder(Json& root) : root_(root) {}
  bool null() override { return add(nullptr); }
  bool boolean(bool v) override { return add(v); }
  bool number_integer(number_integer_t v) override { return add(v); }
  bool number_unsigned(number_unsigned_t v) override { return add(v); }
  bool number_float(number_float_t v, const string_t&) override { return add(v); }
  bool string(string_t& v) override { return add(std::move(v)); }
  bool binary(binary_t& v) override { return add(Json::binary(std::move(v))); }
  bool start_object(std::size_t) override { return open(Json::object()); }
  bool key(string_t& k) override {
    key_ = std::move(k);
    return true;
  }
  bool end_object() override { return close(); }
  bool start_array(std::size_t) override { return open(Json::array()); }
  bool end_array() override { return close(); }
  bool parse_error(std::size_t position, const std::string&, const Json::exception& e) override {
    error_position = position;
    error = e.what();
    return false;
  }
  std::size_t error_position = 0;   // bytes read when the error was found
  std::string error;

 private:
  // Where a new value goes: the root, the end of the open array, or the open object's current key.
  Json* place(Json v) {
    if (stack_.empty()) return &(root_ = std::move(v));
    Json& parent = *stack_.back();
    if (parent.is_array()) {
      parent.push_back(std::move(v));
      return &parent.back();
    }
    return &(parent[key_] = std::move(v));
  }
  bool add(Json v) {
    place(std::move(v));
    return true;
  }
  bool open(Json v) {
    stack_.push_back(place(std::move(v)));
    return true;
  }
  bool close() {
    stack_.pop_back();
    return true;
  }

  Json& root_;
  std::vector<Json*> stack_;   // the open arrays and objects, innermost last (only the innermost is modified)
  std::string key_;
};

// A value in the document and its JSON pointer, for error messages.
struct Node {
  const Json& j;
  std::string at;
};

class Reader {
 public:
  Reader(const Json& doc, std::string source) : doc_(doc), source_(std::move(source)) {}
  ModelFile read();

 private:
  [[noreturn]] void fail(const Node& n, const std::string& why) const {
    throw ModelError(source_ + ": at " + (n.at.empty() ? "/" : n.at) + ": " + why);
  }
  static const char* type_of(const Json& j) {
    return j.is_null() ? "null" : j.is_boolean() ? "a boolean" : j.is_number() ? "a number" : j.is_string() ? "a string"
           : j.is_array() ? "an array" : "an object";
  }
  void expect(const Node& n, bool ok, const char* what) const {
    if (!ok) fail(n, std::string("expected ") + what + ", found " + type_of(n.j));
  }

  // An object with exactly these keys allowed (each required unless the caller checks `has` first).
  void object(const Node& n, std::initializer_list<std::string_view> allowed) const {
    expect(n, n.j.is_object(), "an object");
    for (const auto& [k, v] : n.j.items())
      if (std::find(allowed.begin(), allowed.end(), k) == allowed.end()) fail(n, "unknown key '" + k + "'");
  }
  static bool has(const Node& n, const char* key) { return n.j.contains(key); }
  Node key(const Node& n, const char* k) const {
    auto it = n.j.find(k);
    if (it == n.j.end()) fail(n, std::string("missing key '") + k + "'");
    return {*it, n.at + "/" + escape_pointer(k)};
  }
  std::size_t array(const Node& n, std::size_t expect_size = 0) const {
    expect(n, n.j.is_array(), "an array");
    if (expect_size && n.j.size() != expect_size)
      fail(n, "expected " + std::to_string(expect_size) + " entries, found " + std::to_string(n.j.size()));
    return n.j.size();
  }
  static Node item(const Node& n, std::size_t i) { return {n.j[i], n.at + "/" + std::to_string(i)}; }

  double number(const Node& n) const {
    expect(n, n.j.is_number(), "a number");
    const double v = n.j.get<double>();
    if (!std::isfinite(v)) fail(n, "the number is not finite");
    return v;
  }
  // An index into one of the model's lists (`count` entries, `what` names them); `lowest` -1 allows "none".
  int index(const Node& n, std::size_t count, const char* what, int lowest = 0) const {
    expect(n, n.j.is_number_integer(), "an integer");
    const bool in_range = n.j.is_number_unsigned() ? n.j.get<std::uint64_t>() < count
                                                   : n.j.get<std::int64_t>() >= lowest && n.j.get<std::int64_t>() < static_cast<std::int64_t>(count);
    if (!in_range)
      fail(n, "index " + n.j.dump() + " is out of range (" + std::to_string(lowest) + ".." + std::to_string(static_cast<long long>(count) - 1) +
                  ": " + std::to_string(count) + " " + what + ")");
    return static_cast<int>(n.j.get<std::int64_t>());
  }
  std::string string(const Node& n) const {
    expect(n, n.j.is_string(), "a string");
    return n.j.get<std::string>();
  }
  bool boolean(const Node& n) const {
    expect(n, n.j.is_boolean(), "true or false");
    return n.j.get<bool>();
  }
  std::vector<double> numbers(const Node& n, std::size_t expect_size = 0) const {
    std::vector<double> v(array(n, expect_size));
    for (std::size_t i = 0; i < v.size(); ++i) v[i] = number(item(n, i));
    return v;
  }
  Vec3 vec3(const Node& n) const {
    const auto v = numbers(n, 3);
    return {v[0], v[1], v[2]};
  }
  // [min, max] with min <= max (kinematics clamps to such ranges).
  std::pair<double, double> range(const Node& n) const {
    const auto r = numbers(n, 2);
    if (r[0] > r[1]) fail(n, "the range's minimum is above its maximum");
    return {r[0], r[1]};
  }
  Vec3 unit_vector(const Node& n) const {
    const Vec3 v = vec3(n);
    if (std::abs(v.norm() - 1.0) > 1e-9) fail(n, "expected a unit vector");
    return v;
  }
  template <class E>
  E name_of(const Node& n, const Names<E>& names, const char* what) const {
    const auto v = names.value(string(n));
    if (!v) fail(n, std::string("unknown ") + what + " '" + n.j.get<std::string>() + "' (expected " + names.list() + ")");
    return *v;
  }

  Transform transform(const Node& n) const;
  Function function(const Node& n, int depth = 0) const;
  Function::Description description(const Node& n, int depth) const;
  ModelFileHeader header(const Node& n) const;
  void bodies(const Node& n);
  void joints(const Node& n);
  void coordinates(const Node& n);
  TransformAxis axis(const Node& n, const Joint& joint) const;
  void wrap_objects(const Node& n);
  GeometryPath path(const Node& n) const;
  void muscles(const Node& n);
  void actuators(const Node& n);
  void markers(const Node& n);
  void constraints(const Node& n);
  void connect();

  const Json& doc_;
  std::string source_;
  Model m_;
  std::vector<Node> joint_nodes_;   // for errors found when the joints are connected
};

Transform Reader::transform(const Node& n) const {
  object(n, {"translation", "rotation"});
  Transform x = Transform::Identity();
  x.translation() = vec3(key(n, "translation"));
  const Node r = key(n, "rotation");
  array(r, 3);
  for (int i = 0; i < 3; ++i) x.linear().row(i) = vec3(item(r, static_cast<std::size_t>(i))).transpose();
  // Kinematics inverts these as rigid transforms: a matrix that is not a rotation would give wrong poses quietly.
  const Mat3& rot = x.linear();
  if ((rot.transpose() * rot - Mat3::Identity()).cwiseAbs().maxCoeff() > 1e-9 || rot.determinant() < 0)
    fail(r, "not a rotation matrix (rows must be orthonormal, determinant +1)");
  return x;
}

Function::Description Reader::description(const Node& n, int depth) const {
  if (depth > kMaxFunctionDepth) fail(n, "functions nested more than " + std::to_string(kMaxFunctionDepth) + " deep");
  expect(n, n.j.is_object(), "an object");
  Function::Description d;
  d.type = string(key(n, "type"));
  if (d.type == "Constant") {
    object(n, {"type", "value"});
    d.coefficients = {number(key(n, "value"))};
  } else if (d.type == "LinearFunction" || d.type == "PolynomialFunction") {
    object(n, {"type", "coefficients"});
    d.coefficients = numbers(key(n, "coefficients"), d.type == "LinearFunction" ? 2 : 0);
  } else if (d.type == "SimmSpline" || d.type == "NaturalCubicSpline" || d.type == "PiecewiseLinearFunction") {
    object(n, {"type", "x", "y"});
    d.x = numbers(key(n, "x"));
    d.y = numbers(key(n, "y"));
  } else if (d.type == "MultiplierFunction") {
    object(n, {"type", "scale", "function"});
    d.scale = number(key(n, "scale"));
    d.inner = std::make_shared<const Function::Description>(description(key(n, "function"), depth + 1));
  } else {
    fail(key(n, "type"), "unknown function type '" + d.type +
                             "' (expected Constant, LinearFunction, SimmSpline, NaturalCubicSpline, PolynomialFunction, "
                             "PiecewiseLinearFunction or MultiplierFunction)");
  }
  return d;
}

Function Reader::function(const Node& n, int depth) const {
  const auto d = description(n, depth);
  try {
    return Function::from_description(d);
  } catch (const std::invalid_argument& e) {
    fail(n, e.what());   // e.g. a spline whose x do not increase
  }
}

ModelFileHeader Reader::header(const Node& n) const {
  object(n, {"source_file", "source_sha256", "licence", "attribution", "converter"});
  ModelFileHeader h;
  h.source_file = string(key(n, "source_file"));
  h.source_sha256 = string(key(n, "source_sha256"));
  if (h.source_sha256.size() != 64 || h.source_sha256.find_first_not_of("0123456789abcdef") != std::string::npos)
    fail(key(n, "source_sha256"), "expected 64 lower-case hex digits");
  h.licence = string(key(n, "licence"));
  if (h.licence.empty()) fail(key(n, "licence"), "the licence must not be empty");
  h.attribution = string(key(n, "attribution"));
  if (h.attribution.empty()) fail(key(n, "attribution"), "the attribution must not be empty");
  h.converter = string(key(n, "converter"));
  return h;
}

void Reader::bodies(const Node& n) {
  if (array(n) == 0) fail(n, "a model has at least the ground body");
  for (std::size_t i = 0; i < n.j.size(); ++i) {
    const Node b = item(n, i);
    object(b, {"name", "mass", "mass_center", "inertia"});
    Body body;
    body.name = string(key(b, "name"));
    body.mass = number(key(b, "mass"));
    if (body.mass < 0) fail(key(b, "mass"), "mass must not be negative");
    body.mass_center = vec3(key(b, "mass_center"));
    const auto v = numbers(key(b, "inertia"), 6);   // xx yy zz xy xz yz, as OpenSim writes them
    body.inertia << v[0], v[3], v[4], v[3], v[1], v[5], v[4], v[5], v[2];
    m_.bodies.push_back(std::move(body));
  }
}

void Reader::coordinates(const Node& n) {
  array(n);
  for (std::size_t i = 0; i < n.j.size(); ++i) {
    const Node c = item(n, i);
    object(c, {"name", "motion_type", "default_value", "range", "clamped", "locked"});
    Coordinate co;
    co.name = string(key(c, "name"));
    co.motion_type = name_of(key(c, "motion_type"), kMotionTypes, "motion type");
    co.default_value = number(key(c, "default_value"));
    std::tie(co.range_min, co.range_max) = range(key(c, "range"));
    co.clamped = boolean(key(c, "clamped"));
    co.locked = boolean(key(c, "locked"));
    m_.coordinates.push_back(std::move(co));
  }
}

TransformAxis Reader::axis(const Node& n, const Joint& joint) const {
  object(n, {"axis", "coordinate", "function"});
  TransformAxis a;
  a.axis = unit_vector(key(n, "axis"));
  const Node c = key(n, "coordinate");
  a.coordinate = index(c, m_.coordinates.size(), "coordinates", -1);
  if (a.coordinate >= 0 && std::find(joint.coordinates.begin(), joint.coordinates.end(), a.coordinate) == joint.coordinates.end())
    fail(c, "coordinate " + std::to_string(a.coordinate) + " is not one of this joint's coordinates");
  a.function = function(key(n, "function"));
  return a;
}

void Reader::joints(const Node& n) {
  array(n);
  for (std::size_t i = 0; i < n.j.size(); ++i) {
    const Node jn = item(n, i);
    expect(jn, jn.j.is_object(), "an object");
    Joint j;
    j.type = name_of(key(jn, "type"), kJointTypes, "joint type");
    if (j.type == JointType::custom)
      object(jn, {"name", "type", "type_name", "parent_body", "child_body", "parent_offset", "child_offset", "coordinates", "rotations", "translations"});
    else if (j.type == JointType::scapulothoracic)
      object(jn, {"name", "type", "type_name", "parent_body", "child_body", "parent_offset", "child_offset", "coordinates", "ellipsoid_radii",
                  "winging_origin", "winging_axis"});
    else
      object(jn, {"name", "type", "type_name", "parent_body", "child_body", "parent_offset", "child_offset", "coordinates"});
    j.name = string(key(jn, "name"));
    j.type_name = string(key(jn, "type_name"));
    j.parent_body = index(key(jn, "parent_body"), m_.bodies.size(), "bodies");
    j.child_body = index(key(jn, "child_body"), m_.bodies.size(), "bodies");
    if (j.child_body == 0) fail(key(jn, "child_body"), "the child body is ground");
    j.parent_offset = transform(key(jn, "parent_offset"));
    j.child_offset = transform(key(jn, "child_offset"));
    const Node cs = key(jn, "coordinates");
    for (std::size_t k = 0; k < array(cs); ++k) {
      const Node c = item(cs, k);
      const int ci = index(c, m_.coordinates.size(), "coordinates");
      auto& owner = m_.coordinates[static_cast<std::size_t>(ci)].joint;
      if (owner >= 0) fail(c, "coordinate " + std::to_string(ci) + " already belongs to joint " + std::to_string(owner));
      owner = static_cast<int>(i);
      j.coordinates.push_back(ci);
    }
    if (j.type == JointType::pin && j.coordinates.size() != 1) fail(cs, "a pin joint has exactly one coordinate");
    if (j.type == JointType::scapulothoracic && j.coordinates.size() != 4)
      fail(cs, "a scapulothoracic joint has four coordinates (abduction, elevation, upward rotation, winging)");
    if (j.type == JointType::custom) {
      for (const char* set : {"rotations", "translations"}) {
        const Node axes = key(jn, set);
        array(axes, 3);
        auto& out = std::string_view(set) == "rotations" ? j.rotations : j.translations;
        for (std::size_t k = 0; k < 3; ++k) out[k] = axis(item(axes, k), j);
      }
    }
    if (j.type == JointType::scapulothoracic) {
      j.ellipsoid_radii = vec3(key(jn, "ellipsoid_radii"));
      if ((j.ellipsoid_radii.array() <= 0).any()) fail(key(jn, "ellipsoid_radii"), "radii must be positive");
      j.winging_origin = vec3(key(jn, "winging_origin"));
      j.winging_axis = unit_vector(key(jn, "winging_axis"));
    }
    m_.joints.push_back(std::move(j));
    joint_nodes_.push_back(jn);
  }
}

// The back-references (each body's parent joint, each coordinate's joint) follow from the joints; the tree they
// make is checked here, since forward kinematics places the joints in order in one pass and the moment-arm chain
// rule walks from a body up to ground.
void Reader::connect() {
  for (std::size_t i = 0; i < m_.joints.size(); ++i) {
    auto& child = m_.bodies[static_cast<std::size_t>(m_.joints[i].child_body)];
    if (child.parent_joint >= 0)
      fail(key(joint_nodes_[i], "child_body"), "body '" + child.name + "' already has a parent joint (" + std::to_string(child.parent_joint) + ")");
    child.parent_joint = static_cast<int>(i);
  }
  for (std::size_t i = 0; i < m_.joints.size(); ++i) {
    const int parent = m_.joints[i].parent_body;
    const int placed_by = m_.bodies[static_cast<std::size_t>(parent)].parent_joint;
    if (parent != 0 && (placed_by < 0 || placed_by >= static_cast<int>(i)))
      fail(key(joint_nodes_[i], "parent_body"), "body " + std::to_string(parent) + " must be the child of an earlier joint (joints list parents before children)");
  }
  const Node bodies{doc_["model"]["bodies"], "/model/bodies"};
  for (std::size_t b = 1; b < m_.bodies.size(); ++b)
    if (m_.bodies[b].parent_joint < 0) fail(item(bodies, b), "body '" + m_.bodies[b].name + "' is the child of no joint");
  const Node coords{doc_["model"]["coordinates"], "/model/coordinates"};
  for (std::size_t c = 0; c < m_.coordinates.size(); ++c)
    if (m_.coordinates[c].joint < 0) fail(item(coords, c), "coordinate '" + m_.coordinates[c].name + "' belongs to no joint");
}

void Reader::wrap_objects(const Node& n) {
  array(n);
  for (std::size_t i = 0; i < n.j.size(); ++i) {
    const Node w = item(n, i);
    expect(w, w.j.is_object(), "an object");
    WrapObject o;
    o.shape = name_of(key(w, "shape"), kShapes, "wrap shape");
    switch (o.shape) {
      case WrapShape::sphere: object(w, {"name", "shape", "body", "pose", "radius", "quadrant", "active"}); break;
      case WrapShape::cylinder: object(w, {"name", "shape", "body", "pose", "radius", "length", "quadrant", "active"}); break;
      case WrapShape::ellipsoid: object(w, {"name", "shape", "body", "pose", "dimensions", "quadrant", "active"}); break;
      case WrapShape::torus: object(w, {"name", "shape", "body", "pose", "radius", "outer_radius", "quadrant", "active"}); break;
    }
    o.name = string(key(w, "name"));
    o.body = index(key(w, "body"), m_.bodies.size(), "bodies");
    o.pose = transform(key(w, "pose"));
    if (o.shape == WrapShape::ellipsoid) {
      o.dimensions = vec3(key(w, "dimensions"));
      if ((o.dimensions.array() <= 0).any()) fail(key(w, "dimensions"), "semi-axes must be positive");
    } else {
      o.radius = number(key(w, "radius"));
      if (o.radius <= 0) fail(key(w, "radius"), "the radius must be positive");
    }
    if (o.shape == WrapShape::cylinder) o.length = number(key(w, "length"));
    if (o.shape == WrapShape::torus) o.outer_radius = number(key(w, "outer_radius"));
    const Node qn = key(w, "quadrant");
    const std::string q = string(qn);
    if (q != "all") {
      if (q.size() != 2 || (q[0] != '+' && q[0] != '-') || q[1] < 'x' || q[1] > 'z') fail(qn, "quadrant must be all, +x, -x, +y, -y, +z or -z");
      o.quadrant_sign = q[0] == '-' ? -1 : 1;
      o.quadrant_axis = q[1] - 'x';
    }
    o.active = boolean(key(w, "active"));
    m_.wrap_objects.push_back(std::move(o));
  }
}

GeometryPath Reader::path(const Node& n) const {
  object(n, {"points", "wraps"});
  GeometryPath path;
  const Node points = key(n, "points");
  if (array(points) < 2) fail(points, "a path needs at least two points");
  for (std::size_t i = 0; i < points.j.size(); ++i) {
    const Node p = item(points, i);
    expect(p, p.j.is_object(), "an object");
    PathPoint pt;
    pt.kind = name_of(key(p, "kind"), kPointKinds, "path point kind");
    switch (pt.kind) {
      case PathPointKind::fixed: object(p, {"name", "kind", "body", "location"}); break;
      case PathPointKind::conditional: object(p, {"name", "kind", "body", "location", "coordinate", "range"}); break;
      case PathPointKind::moving: object(p, {"name", "kind", "body", "location", "moving"}); break;
    }
    pt.name = string(key(p, "name"));
    pt.body = index(key(p, "body"), m_.bodies.size(), "bodies");
    pt.location = vec3(key(p, "location"));
    if (pt.kind == PathPointKind::conditional) {
      pt.coordinate = index(key(p, "coordinate"), m_.coordinates.size(), "coordinates");
      std::tie(pt.range_min, pt.range_max) = range(key(p, "range"));
    }
    if (pt.kind == PathPointKind::moving) {
      const Node axes = key(p, "moving");
      array(axes, 3);
      for (std::size_t k = 0; k < 3; ++k) {
        const Node a = item(axes, k);
        if (a.j.is_null()) continue;   // this component is the fixed location's
        object(a, {"coordinate", "range", "function"});
        pt.moving_coordinate[k] = index(key(a, "coordinate"), m_.coordinates.size(), "coordinates");
        std::tie(pt.moving_range_min[k], pt.moving_range_max[k]) = range(key(a, "range"));
        pt.moving_location[k] = function(key(a, "function"));
      }
    }
    path.points.push_back(std::move(pt));
  }
  const Node wraps = key(n, "wraps");
  for (std::size_t i = 0; i < array(wraps); ++i) {
    const Node w = item(wraps, i);
    object(w, {"wrap_object", "method", "range"});
    PathWrap pw;
    pw.wrap_object = index(key(w, "wrap_object"), m_.wrap_objects.size(), "wrap objects");
    pw.method = string(key(w, "method"));
    if (pw.method != "hybrid" && pw.method != "midpoint" && pw.method != "axial") fail(key(w, "method"), "method must be hybrid, midpoint or axial");
    // Path points 1-based (inactive ones counted), -1 (or 0) for the whole path, as OpenSim's PathWrap range.
    const Node r = key(w, "range");
    array(r, 2);
    int* ends[2] = {&pw.range_begin, &pw.range_end};
    for (std::size_t k = 0; k < 2; ++k) {
      const Node e = item(r, k);
      expect(e, e.j.is_number_integer(), "an integer");
      const auto count = path.points.size();
      const bool ok = e.j.is_number_unsigned() ? e.j.get<std::uint64_t>() <= count
                                               : e.j.get<std::int64_t>() >= -1 && e.j.get<std::int64_t>() <= static_cast<std::int64_t>(count);
      if (!ok)
        fail(e, e.j.dump() + " names no path point (1.." + std::to_string(path.points.size()) + ", or -1 for the whole path)");
      *ends[k] = static_cast<int>(e.j.get<std::int64_t>());
    }
    path.wraps.push_back(std::move(pw));
  }
  return path;
}

void Reader::muscles(const Node& n) {
  array(n);
  for (std::size_t i = 0; i < n.j.size(); ++i) {
    const Node mn = item(n, i);
    object(mn, {"name", "type_name", "properties", "path"});
    Muscle mu;
    mu.name = string(key(mn, "name"));
    mu.type_name = string(key(mn, "type_name"));
    const Node props = key(mn, "properties");
    expect(props, props.j.is_object(), "an object");
    for (const auto& [k, v] : props.j.items()) mu.properties[k] = number(Node{v, props.at + "/" + escape_pointer(k)});
    mu.path = path(key(mn, "path"));
    m_.muscles.push_back(std::move(mu));
  }
}

void Reader::actuators(const Node& n) {
  array(n);
  for (std::size_t i = 0; i < n.j.size(); ++i) {
    const Node an = item(n, i);
    object(an, {"name", "coordinate", "optimal_force", "control_range", "applies_force"});
    CoordinateActuator a;
    a.name = string(key(an, "name"));
    a.coordinate = index(key(an, "coordinate"), m_.coordinates.size(), "coordinates");
    a.optimal_force = number(key(an, "optimal_force"));
    const Node r = key(an, "control_range");
    array(r, 2);
    auto bound = [&](const Node& b) {
      if (b.j.is_string() && b.j == "Inf") return std::numeric_limits<double>::infinity();
      if (b.j.is_string() && b.j == "-Inf") return -std::numeric_limits<double>::infinity();
      if (b.j.is_string()) fail(b, "expected a number, \"Inf\" or \"-Inf\"");
      return number(b);
    };
    a.min_control = bound(item(r, 0));
    a.max_control = bound(item(r, 1));
    if (a.min_control > a.max_control) fail(r, "the minimum control exceeds the maximum");
    a.applies_force = boolean(key(an, "applies_force"));
    m_.actuators.push_back(std::move(a));
  }
}

void Reader::markers(const Node& n) {
  array(n);
  for (std::size_t i = 0; i < n.j.size(); ++i) {
    const Node mk = item(n, i);
    object(mk, {"name", "body", "location"});
    m_.markers.push_back(Marker{string(key(mk, "name")), index(key(mk, "body"), m_.bodies.size(), "bodies"), vec3(key(mk, "location"))});
  }
}

void Reader::constraints(const Node& n) {
  array(n);
  for (std::size_t i = 0; i < n.j.size(); ++i) {
    const Node c = item(n, i);
    object(c, {"name", "type_name", "enforced"});
    m_.constraints.push_back({string(key(c, "name")), string(key(c, "type_name")), boolean(key(c, "enforced"))});
  }
}

ModelFile Reader::read() {
  const Node root{doc_, ""};
  expect(root, doc_.is_object(), "an object");
  const std::string format = string(key(root, "format"));
  if (format != kModelFileFormat) fail(key(root, "format"), "not a cuffwatch model file (format '" + format + "', expected '" + kModelFileFormat + "')");
  const Node version = key(root, "format_version");
  expect(version, version.j.is_number_integer(), "an integer");
  if (version.j != kModelFileFormatVersion)
    fail(version, "unknown format_version " + version.j.dump() + " (this build reads " + std::to_string(kModelFileFormatVersion) + ")");
  object(root, {"format", "format_version", "header", "model"});
  ModelFile out;
  out.header = header(key(root, "header"));

  const Node m = key(root, "model");
  object(m, {"name", "opensim_version", "gravity", "bodies", "joints", "coordinates", "wrap_objects", "muscles", "actuators", "markers",
             "constraints", "warnings"});
  m_.name = string(key(m, "name"));
  m_.source_file = source_;
  const Node v = key(m, "opensim_version");
  m_.version = index(v, static_cast<std::size_t>(std::numeric_limits<int>::max()), "OpenSim document versions");
  m_.gravity = vec3(key(m, "gravity"));
  bodies(key(m, "bodies"));
  coordinates(key(m, "coordinates"));
  joints(key(m, "joints"));
  connect();
  wrap_objects(key(m, "wrap_objects"));
  muscles(key(m, "muscles"));
  actuators(key(m, "actuators"));
  markers(key(m, "markers"));
  constraints(key(m, "constraints"));
  const Node w = key(m, "warnings");
  for (std::size_t i = 0; i < array(w); ++i) m_.warnings.push_back(string(item(w, i)));
  out.model = std::move(m_);
  return out;
}

bool ends_with(const std::string& s, std::string_view tail) {
  return s.size() >= tail.size() && std::equal(tail.rbegin(), tail.rend(), s.rbegin(), [](char a, char b) {
           return std::tolower(static_cast<unsigned char>(a)) == b;
         });
}

}  // namespace

std::string write_model_json(const Model& model, const ModelFileHeader& header) {
  Json doc{{"format", kModelFileFormat},
           {"format_version", kModelFileFormatVersion},
           {"header", Json{{"source_file", header.source_file},
                           {"source_sha256", header.source_sha256},
                           {"licence", header.licence},
                           {"attribution", header.attribution},
                           {"converter", header.converter}}},
           {"model", model_json(model)}};
  check_finite(doc, "");
  std::string out;
  try {
    dump(doc, 0, out);
  } catch (const nlohmann::json::exception& e) {
    throw ModelError("model '" + model.name + "' cannot be written: " + e.what());   // a string that is not UTF-8
  }
  return out + "\n";
}

void write_model_file(const std::string& path, const Model& model, const ModelFileHeader& header) {
  const std::string text = write_model_json(model, header);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  out.close();
  if (!out) throw ModelError(path + ": cannot write the file");
}

std::string sha256_hex(const std::string& bytes) {
  if (sodium_init() < 0) throw ModelError("libsodium could not be initialised");
  unsigned char digest[crypto_hash_sha256_BYTES];
  crypto_hash_sha256(digest, reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size());
  static constexpr char kHex[] = "0123456789abcdef";
  std::string hex;
  for (unsigned char c : digest) hex += kHex[c >> 4], hex += kHex[c & 15];
  return hex;
}

ModelFile convert_osim_file(const std::string& osim_path, const std::string& licence, const std::string& attribution) {
  if (licence.empty()) throw ModelError(osim_path + ": a licence is required to convert (e.g. \"CC BY 4.0\")");
  if (attribution.empty()) throw ModelError(osim_path + ": an attribution is required to convert (authors, origin)");
  const std::string text = read_text_file(osim_path);
  ModelFile out;
  out.model = read_osim_string(text, osim_path);
  out.header = ModelFileHeader{std::filesystem::path(osim_path).filename().string(), sha256_hex(text), licence, attribution,
                               kModelFileConverter};
  return out;
}

ModelFile read_model_json(const std::string& text, const std::string& source_name) {
  Json doc;
  DomBuilder builder(doc);
  if (!Json::sax_parse(text, &builder)) {
    // nlohmann's message: "[json.exception.parse_error.101] parse error at line 3, column 7: syntax error ...";
    // the place is given here for every kind of error, so keep only the reason.
    std::string why = builder.error;
    if (const auto p = why.find("] "); why.rfind("[json.exception", 0) == 0 && p != std::string::npos) why = why.substr(p + 2);
    if (why.rfind("parse error", 0) == 0)
      if (const auto p = why.find(": "); p != std::string::npos) why = why.substr(p + 2);
    const std::size_t end = std::min(builder.error_position, text.size());
    const auto line = 1 + std::count(text.begin(), text.begin() + static_cast<std::ptrdiff_t>(end), '\n');
    const auto line_start = end == 0 ? std::string::npos : text.rfind('\n', end - 1);
    const std::size_t column = line_start == std::string::npos ? end : end - line_start - 1;
    throw ModelError(source_name + ": not valid JSON at line " + std::to_string(line) + ", column " + std::to_string(std::max<std::size_t>(column, 1)) +
                     ": " + why);
  }
  return Reader(doc, source_name).read();
}

ModelFile load_model_string(const std::string& text, const std::string& source_name) {
  std::size_t i = text.rfind("\xEF\xBB\xBF", 0) == 0 ? 3 : 0;   // a UTF-8 byte-order mark
  while (i < text.size() && std::isspace(static_cast<unsigned char>(text[i]))) ++i;
  const char first = i < text.size() ? text[i] : '\0';
  const bool xml = first == '<' || (first != '{' && (ends_with(source_name, ".osim") || ends_with(source_name, ".xml")));
  if (xml) return ModelFile{read_osim_string(text, source_name), std::nullopt};
  return read_model_json(text, source_name);
}

ModelFile load_model_file(const std::string& path) { return load_model_string(read_text_file(path), path); }

Model read_model_file(const std::string& path) { return load_model_file(path).model; }

}  // namespace cuffwatch::model
