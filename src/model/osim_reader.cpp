#include "cuffwatch/model/osim_reader.hpp"

#include <pugixml.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <functional>
#include <set>
#include <sstream>
#include <string_view>

namespace cuffwatch::model {
namespace {

class Reader {
 public:
  Reader(const std::string& xml, std::string source) : xml_(xml), source_(std::move(source)) {}

  Model read();

 private:
  // ---- error reporting ----------------------------------------------------------------------
  int line_of(const pugi::xml_node& n) const {
    const auto offset = static_cast<std::size_t>(std::max<std::ptrdiff_t>(0, n.offset_debug()));
    return 1 + static_cast<int>(std::count(xml_.begin(), xml_.begin() + static_cast<std::ptrdiff_t>(std::min(offset, xml_.size())), '\n'));
  }
  std::string where(const pugi::xml_node& n) const {
    std::string w = source_ + ":" + std::to_string(line_of(n)) + ": <" + n.name();
    if (auto a = n.attribute("name")) w += std::string(" name=\"") + a.value() + "\"";
    return w + ">";
  }
  [[noreturn]] void fail(const pugi::xml_node& n, const std::string& why) const { throw ModelError(where(n) + ": " + why); }

  // ---- property parsing ---------------------------------------------------------------------
  std::vector<double> numbers(const pugi::xml_node& parent, const char* name, std::size_t expect = 0, bool required = true) const {
    auto n = parent.child(name);
    if (!n) {
      if (required) fail(parent, std::string("missing <") + name + ">");
      return {};
    }
    std::istringstream in(n.text().get());
    std::vector<double> out;
    std::string tok;
    while (in >> tok) {
      char* end = nullptr;
      const double v = std::strtod(tok.c_str(), &end);
      if (*end != '\0' || !std::isfinite(v)) fail(n, "'" + tok + "' is not a finite number");
      out.push_back(v);
    }
    if (expect && out.size() != expect) fail(n, "expected " + std::to_string(expect) + " numbers, found " + std::to_string(out.size()));
    return out;
  }
  double number(const pugi::xml_node& parent, const char* name, double fallback) const {
    if (!parent.child(name)) return fallback;
    return numbers(parent, name, 1)[0];
  }
  Vec3 vec3(const pugi::xml_node& parent, const char* name, Vec3 fallback = Vec3::Zero()) const {
    if (!parent.child(name)) return fallback;
    const auto v = numbers(parent, name, 3);
    return {v[0], v[1], v[2]};
  }
  static std::string text(const pugi::xml_node& parent, const char* name) {
    std::string s = parent.child(name).text().get();
    const auto b = s.find_first_not_of(" \t\r\n");
    if (b == std::string::npos) return {};
    return s.substr(b, s.find_last_not_of(" \t\r\n") - b + 1);
  }
  bool boolean(const pugi::xml_node& parent, const char* name, bool fallback) const {
    const std::string t = text(parent, name);
    if (t.empty()) return fallback;
    if (t == "true" || t == "1") return true;
    if (t == "false" || t == "0") return false;
    fail(parent.child(name), "'" + t + "' is not true or false");
  }
  // Body-fixed X-Y-Z rotation sequence, as OpenSim's orientation properties are defined: Rx(a0)·Ry(a1)·Rz(a2),
  // written out in plain products. The file is built without floating-point contraction (CMakeLists.txt), so the
  // matrix has the same bits whatever instruction set the build targets: the model files converted from it
  // (data/models) are then the same conversion on every build.
  static Mat3 xyz_body_fixed(const Vec3& a) {
    const double c0 = std::cos(a[0]), s0 = std::sin(a[0]), c1 = std::cos(a[1]), s1 = std::sin(a[1]), c2 = std::cos(a[2]), s2 = std::sin(a[2]);
    Mat3 r;
    r << c1 * c2, -(c1 * s2), s1,                                           //
        s0 * s1 * c2 + c0 * s2, c0 * c2 - s0 * s1 * s2, -(s0 * c1),          //
        s0 * s2 - c0 * s1 * c2, c0 * s1 * s2 + s0 * c2, c0 * c1;
    return r;
  }
  static Transform make_transform(const Vec3& translation, const Vec3& orientation) {
    Transform x = Transform::Identity();
    x.linear() = xyz_body_fixed(orientation);
    x.translation() = translation;
    return x;
  }

  Function function(const pugi::xml_node& holder) const;
  Function function_element(const pugi::xml_node& f, int depth = 0) const;

  // ---- model parts ---------------------------------------------------------------------------
  void read_bodies(const pugi::xml_node& model);
  void read_coordinate_actuator(const pugi::xml_node& f);
  double control_bound(const pugi::xml_node& parent, const char* name, double fallback) const;
  void read_joint(const pugi::xml_node& joint, int parent_body, int child_body, const Transform& parent_offset,
                  const Transform& child_offset);
  void read_joints_v3(const pugi::xml_node& model);
  void read_joints_v4(const pugi::xml_node& model);
  void read_forces(const pugi::xml_node& model);
  void read_markers(const pugi::xml_node& model);
  void read_wrap_objects(const pugi::xml_node& set, int body);
  void read_constraints(const pugi::xml_node& model);
  GeometryPath read_path(const pugi::xml_node& path, const std::string& owner);
  int body_for(const pugi::xml_node& point) const;
  int coordinate_named(const pugi::xml_node& at, const std::string& name_or_path) const;
  int frame_body(const pugi::xml_node& at, const std::string& path, Transform& offset) const;
  void order_joints();

  const std::string& xml_;
  std::string source_;
  Model m_;
  pugi::xml_node model_node_;
  // 4.x: offset frames declared inside joints ("/jointset/j/frame"), body + offset
  std::map<std::string, std::pair<int, Transform>> frames_;
  std::map<std::string, pugi::xml_node> joint_nodes_;
};

const std::set<std::string> kFunctionNames = {"Constant", "LinearFunction", "SimmSpline", "NaturalCubicSpline",
                                              "PolynomialFunction", "PiecewiseLinearFunction", "MultiplierFunction"};

Function Reader::function_element(const pugi::xml_node& f, int depth) const {
  const std::string type = f.name();
  if (depth > 16) fail(f, "functions nested more than 16 deep");
  try {
    if (type == "Constant") return Function::constant(number(f, "value", 0.0));
    if (type == "LinearFunction") {
      const auto c = numbers(f, "coefficients", 2);
      return Function::linear(c[0], c[1]);
    }
    if (type == "SimmSpline") return Function::simm_spline(numbers(f, "x"), numbers(f, "y"));
    if (type == "NaturalCubicSpline") return Function::natural_cubic_spline(numbers(f, "x"), numbers(f, "y"));
    if (type == "PiecewiseLinearFunction") return Function::piecewise_linear(numbers(f, "x"), numbers(f, "y"));
    if (type == "PolynomialFunction") return Function::polynomial(numbers(f, "coefficients"));
    if (type == "MultiplierFunction") {
      auto inner = f.child("function");
      pugi::xml_node target;
      if (inner) {
        for (auto c : inner.children())
          if (c.type() == pugi::node_element) target = c;
      } else {
        for (auto c : f.children())
          if (c.type() == pugi::node_element && kFunctionNames.contains(c.name())) target = c;
      }
      if (!target) fail(f, "has no inner function");
      return Function::multiplier(number(f, "scale", 1.0), function_element(target, depth + 1));
    }
  } catch (const std::invalid_argument& e) {
    fail(f, e.what());
  }
  fail(f, "unsupported function type (supported: Constant, LinearFunction, SimmSpline, NaturalCubicSpline, "
          "PolynomialFunction, PiecewiseLinearFunction, MultiplierFunction)");
}

// A property holding one function element (e.g. <function><SimmSpline/></function>, or <x_location>...).
Function Reader::function(const pugi::xml_node& holder) const {
  for (auto c : holder.children())
    if (c.type() == pugi::node_element) return function_element(c);
  fail(holder, "is empty: expected a function");
}

void Reader::read_bodies(const pugi::xml_node& model) {
  m_.bodies.push_back(Body{"ground"});
  for (auto b : model.child("BodySet").child("objects").children("Body")) {
    const std::string name = b.attribute("name").value();
    if (name.empty()) fail(b, "a body needs a name");
    if (name == "ground") continue;  // 3.x lists ground as a body
    if (m_.body_index(name) >= 0) fail(b, "duplicate body name");
    Body body;
    body.name = name;
    body.mass = number(b, "mass", 0.0);
    if (body.mass < 0) fail(b.child("mass"), "mass must not be negative");
    body.mass_center = vec3(b, "mass_center");
    if (b.child("inertia")) {
      const auto v = numbers(b, "inertia", 6);  // xx yy zz xy xz yz
      body.inertia << v[0], v[3], v[4], v[3], v[1], v[5], v[4], v[5], v[2];
    } else {
      const double xx = number(b, "inertia_xx", 0), yy = number(b, "inertia_yy", 0), zz = number(b, "inertia_zz", 0);
      const double xy = number(b, "inertia_xy", 0), xz = number(b, "inertia_xz", 0), yz = number(b, "inertia_yz", 0);
      body.inertia << xx, xy, xz, xy, yy, yz, xz, yz, zz;
    }
    m_.bodies.push_back(std::move(body));
  }
}

void Reader::read_joint(const pugi::xml_node& j, int parent_body, int child_body, const Transform& parent_offset,
                        const Transform& child_offset) {
  Joint joint;
  joint.name = j.attribute("name").value();
  joint.type_name = j.name();
  joint.parent_body = parent_body;
  joint.child_body = child_body;
  joint.parent_offset = parent_offset;
  joint.child_offset = child_offset;
  const int joint_index = static_cast<int>(m_.joints.size());
  if (boolean(j, "reverse", false)) fail(j.child("reverse"), "reversed joints are not supported");

  // Coordinates: 3.x <CoordinateSet><objects>, 4.x <coordinates>.
  pugi::xml_node coords = j.child("CoordinateSet").child("objects");
  if (!coords) coords = j.child("coordinates");
  for (auto c : coords.children("Coordinate")) {
    Coordinate co;
    co.name = c.attribute("name").value();
    if (co.name.empty()) fail(c, "a coordinate needs a name");
    if (m_.coordinate_index(co.name) >= 0) fail(c, "duplicate coordinate name");
    const std::string motion = text(c, "motion_type");
    co.motion_type = motion == "translational" ? MotionType::translational : motion == "coupled" ? MotionType::coupled : MotionType::rotational;
    co.default_value = number(c, "default_value", 0.0);
    if (c.child("range")) {
      const auto r = numbers(c, "range", 2);
      if (r[0] > r[1]) fail(c.child("range"), "the range's minimum is above its maximum");
      co.range_min = r[0], co.range_max = r[1];
    }
    co.clamped = boolean(c, "clamped", false);
    co.locked = boolean(c, "locked", false);
    co.joint = joint_index;
    joint.coordinates.push_back(static_cast<int>(m_.coordinates.size()));
    m_.coordinates.push_back(std::move(co));
  }

  const std::string type = joint.type_name;
  if (type == "WeldJoint") {
    joint.type = JointType::weld;
  } else if (type == "PinJoint") {
    joint.type = JointType::pin;
    if (joint.coordinates.size() != 1) fail(j, "a PinJoint has exactly one coordinate");
  } else if (type == "CustomJoint") {
    joint.type = JointType::custom;
    auto st = j.child("SpatialTransform");
    if (!st) fail(j, "missing <SpatialTransform>");
    std::map<std::string, pugi::xml_node> axes;
    for (auto a : st.children("TransformAxis")) axes[a.attribute("name").value()] = a;
    auto read_axis = [&](const std::string& name, TransformAxis& out) {
      auto a = axes[name];
      if (!a) return;  // absent axis: no motion along it
      Vec3 axis = vec3(a, "axis", Vec3::UnitX());
      if (axis.norm() < 1e-12) fail(a.child("axis"), "the axis has zero length");
      out.axis = axis.normalized();
      const std::string cname = text(a, "coordinates");
      if (cname.find_first_of(" \t") != std::string::npos) fail(a.child("coordinates"), "axes driven by several coordinates are not supported");
      if (!cname.empty()) {
        out.coordinate = -1;
        for (int ci : joint.coordinates)
          if (m_.coordinates[ci].name == cname) out.coordinate = ci;
        if (out.coordinate < 0) fail(a.child("coordinates"), "names no coordinate of this joint: '" + cname + "'");
      }
      // A driven axis without a function moves one-to-one with its coordinate; an undriven one not at all.
      if (a.child("function")) out.function = function(a.child("function"));
      else {
        // 3.x files may write the function element directly inside the axis.
        pugi::xml_node inline_fn;
        for (auto c : a.children()) {
          if (c.type() != pugi::node_element) continue;
          const std::string tag = c.name();
          if (tag == "coordinates" || tag == "axis") continue;
          if (!kFunctionNames.contains(tag)) function_element(c);   // fails, naming the unsupported type
          inline_fn = c;
        }
        if (inline_fn) out.function = function_element(inline_fn);
        else out.function = out.coordinate >= 0 ? Function::linear(1.0, 0.0) : Function::constant(0.0);
      }
    };
    for (int i = 0; i < 3; ++i) read_axis("rotation" + std::to_string(i + 1), joint.rotations[i]);
    for (int i = 0; i < 3; ++i) read_axis("translation" + std::to_string(i + 1), joint.translations[i]);
  } else if (type == "ScapulothoracicJoint") {
    joint.type = JointType::scapulothoracic;
    if (joint.coordinates.size() != 4) fail(j, "a ScapulothoracicJoint has four coordinates (abduction, elevation, upward rotation, winging)");
    joint.ellipsoid_radii = vec3(j, "thoracic_ellipsoid_radii_x_y_z", Vec3::Ones());
    if ((joint.ellipsoid_radii.array() <= 0).any()) fail(j.child("thoracic_ellipsoid_radii_x_y_z"), "radii must be positive");
    const auto origin = j.child("scapula_winging_axis_origin") ? numbers(j, "scapula_winging_axis_origin", 2) : std::vector<double>{0, 0};
    joint.winging_origin = Vec3(origin[0], origin[1], 0.0);
    const double d = number(j, "scapula_winging_axis_direction", 0.0);
    joint.winging_axis = Vec3(-std::sin(d), std::cos(d), 0.0);
    for (int c : joint.coordinates) m_.coordinates[c].motion_type = MotionType::rotational;
  } else {
    fail(j, "unsupported joint type (supported: WeldJoint, PinJoint, CustomJoint, ScapulothoracicJoint)");
  }
  // As OpenSim 4 does, the motion type follows from the joint, not from the file: a pin rotates; a CustomJoint
  // coordinate that drives a rotation axis one-to-one is rotational (even if it also drives translations
  // through splines, as a knee does), else one that drives a translation axis one-to-one is translational,
  // else coupled. It decides which motion-file columns are converted from degrees.
  if (joint.type == JointType::pin) m_.coordinates[joint.coordinates[0]].motion_type = MotionType::rotational;
  if (joint.type == JointType::custom) {
    auto drives_one_to_one = [](const std::array<TransformAxis, 3>& axes, int ci) {
      return std::any_of(axes.begin(), axes.end(), [&](const TransformAxis& a) { return a.coordinate == ci && a.function.is_identity(); });
    };
    for (int ci : joint.coordinates)
      m_.coordinates[ci].motion_type = drives_one_to_one(joint.rotations, ci)      ? MotionType::rotational
                                       : drives_one_to_one(joint.translations, ci) ? MotionType::translational
                                                                                   : MotionType::coupled;
  }
  m_.bodies[child_body].parent_joint = joint_index;
  m_.joints.push_back(std::move(joint));
}

void Reader::read_joints_v3(const pugi::xml_node& model) {
  for (auto b : model.child("BodySet").child("objects").children("Body")) {
    const std::string name = b.attribute("name").value();
    if (name == "ground") continue;
    pugi::xml_node joint;
    for (auto c : b.child("Joint").children())
      if (c.type() == pugi::node_element) joint = c;
    if (!joint) fail(b, "has no <Joint> connecting it to its parent");
    const std::string parent = text(joint, "parent_body");
    const int parent_index = m_.body_index(parent);
    if (parent_index < 0) fail(joint.child("parent_body"), "names no body: '" + parent + "'");
    read_joint(joint, parent_index, m_.body_index(name),
               make_transform(vec3(joint, "location_in_parent"), vec3(joint, "orientation_in_parent")),
               make_transform(vec3(joint, "location"), vec3(joint, "orientation")));
  }
}

// "/bodyset/humerus", "/ground", "humerus", "../humerus_offset", "/jointset/j/frame" → body index and offset.
int Reader::frame_body(const pugi::xml_node& at, const std::string& path, Transform& offset) const {
  offset = Transform::Identity();
  if (auto it = frames_.find(path); it != frames_.end()) {
    offset = it->second.second;
    return it->second.first;
  }
  std::string name = path;
  const auto slash = name.find_last_of('/');
  if (slash != std::string::npos) name = name.substr(slash + 1);
  if (name == "ground") return 0;
  const int b = m_.body_index(name);
  if (b < 0) fail(at, "names no body or frame: '" + path + "'");
  return b;
}

void Reader::read_joints_v4(const pugi::xml_node& model) {
  for (auto j : model.child("JointSet").child("objects").children()) {
    if (j.type() != pugi::node_element) continue;
    const std::string jname = j.attribute("name").value();
    // Offset frames owned by the joint.
    std::map<std::string, std::pair<int, Transform>> local;
    for (auto f : j.child("frames").children("PhysicalOffsetFrame")) {
      const std::string fname = f.attribute("name").value();
      const std::string parent = text(f, "socket_parent");
      if (parent.empty()) fail(f, "missing <socket_parent>");
      Transform base;
      const int body = frame_body(f.child("socket_parent"), parent, base);
      local[fname] = {body, base * make_transform(vec3(f, "translation"), vec3(f, "orientation"))};
    }
    auto resolve = [&](const char* socket) {
      const std::string p = text(j, socket);
      if (p.empty()) fail(j, std::string("missing <") + socket + ">");
      std::string last = p.substr(p.find_last_of('/') == std::string::npos ? 0 : p.find_last_of('/') + 1);
      if (auto it = local.find(last); it != local.end() && (p.rfind("../", 0) == 0 || p.find('/') == std::string::npos || p.find(jname) != std::string::npos))
        return it->second;
      Transform off;
      const int b = frame_body(j.child(socket), p, off);
      return std::pair<int, Transform>{b, off};
    };
    const auto [pb, poff] = resolve("socket_parent_frame");
    const auto [cb, coff] = resolve("socket_child_frame");
    if (cb == 0) fail(j, "the child frame is ground");
    if (m_.bodies[cb].parent_joint >= 0) fail(j, "body '" + m_.bodies[cb].name + "' already has a parent joint (closed loops are not supported)");
    read_joint(j, pb, cb, poff, coff);
  }
  for (std::size_t b = 1; b < m_.bodies.size(); ++b)
    if (m_.bodies[b].parent_joint < 0) throw ModelError(source_ + ": body '" + m_.bodies[b].name + "' is not connected by any joint");
}

int Reader::body_for(const pugi::xml_node& point) const {
  std::string name = text(point, "body");
  if (name.empty()) name = text(point, "socket_parent_frame");
  if (name.empty()) fail(point, "names no body (<body> or <socket_parent_frame>)");
  Transform off;
  const int b = frame_body(point, name, off);
  if (!off.isApprox(Transform::Identity())) fail(point, "path points on offset frames are not supported yet");
  return b;
}

int Reader::coordinate_named(const pugi::xml_node& at, const std::string& name_or_path) const {
  std::string name = name_or_path.substr(name_or_path.find_last_of('/') == std::string::npos ? 0 : name_or_path.find_last_of('/') + 1);
  const int c = m_.coordinate_index(name);
  if (c < 0) fail(at, "names no coordinate: '" + name_or_path + "'");
  return c;
}

GeometryPath Reader::read_path(const pugi::xml_node& gp, const std::string& owner) {
  GeometryPath path;
  for (auto p : gp.child("PathPointSet").child("objects").children()) {
    if (p.type() != pugi::node_element) continue;
    PathPoint pt;
    pt.name = p.attribute("name").value();
    const std::string type = p.name();
    pt.body = body_for(p);
    pt.location = vec3(p, "location");
    if (type == "PathPoint") {
      pt.kind = PathPointKind::fixed;
    } else if (type == "ConditionalPathPoint") {
      pt.kind = PathPointKind::conditional;
      std::string c = text(p, "coordinate");
      if (c.empty()) c = text(p, "socket_coordinate");
      if (c.empty()) fail(p, "names no coordinate");
      pt.coordinate = coordinate_named(p, c);
      const auto r = numbers(p, "range", 2);
      pt.range_min = r[0], pt.range_max = r[1];
    } else if (type == "MovingPathPoint") {
      pt.kind = PathPointKind::moving;
      const char* axes[3] = {"x", "y", "z"};
      for (int k = 0; k < 3; ++k) {
        const std::string loc = std::string(axes[k]) + "_location";
        auto fn = p.child(loc.c_str());
        if (!fn) continue;
        pt.moving_location[k] = function(fn);
        std::string c = text(p, (std::string(axes[k]) + "_coordinate").c_str());
        if (c.empty()) c = text(p, ("socket_" + std::string(axes[k]) + "_coordinate").c_str());
        if (c.empty()) fail(fn, "names no coordinate for " + loc);
        pt.moving_coordinate[k] = coordinate_named(p, c);
        pt.moving_range_min[k] = m_.coordinates[pt.moving_coordinate[k]].range_min;
        pt.moving_range_max[k] = m_.coordinates[pt.moving_coordinate[k]].range_max;
      }
    } else {
      fail(p, "unsupported path point type");
    }
    path.points.push_back(std::move(pt));
  }
  if (path.points.size() < 2) fail(gp, "the path of '" + owner + "' needs at least two points");
  for (auto w : gp.child("PathWrapSet").child("objects").children("PathWrap")) {
    PathWrap pw;
    const std::string object = text(w, "wrap_object");
    pw.wrap_object = m_.wrap_object_index(object);
    if (pw.wrap_object < 0) fail(w, "names no wrap object: '" + object + "' (muscle '" + owner + "')");
    pw.method = text(w, "method");
    if (pw.method.empty()) pw.method = "hybrid";
    if (pw.method != "hybrid" && pw.method != "midpoint" && pw.method != "axial")
      fail(w.child("method"), "method must be hybrid, midpoint or axial");
    if (w.child("range")) {
      const auto r = numbers(w, "range", 2);
      const double limit = static_cast<double>(path.points.size());
      for (double v : r)
        if (v != std::floor(v) || v < -1 || v > limit)
          fail(w.child("range"), "the range must name path points 1.." + std::to_string(path.points.size()) + " (or -1 for all)");
      pw.range_begin = static_cast<int>(r[0]), pw.range_end = static_cast<int>(r[1]);
    }
    path.wraps.push_back(pw);
  }
  return path;
}

void Reader::read_forces(const pugi::xml_node& model) {
  for (auto f : model.child("ForceSet").child("objects").children()) {
    if (f.type() != pugi::node_element) continue;
    if (std::string_view(f.name()) == "CoordinateActuator") {
      read_coordinate_actuator(f);
      continue;
    }
    auto gp = f.child("GeometryPath");
    if (!gp) continue;  // other forces without a path (springs, bushings) are not modelled
    Muscle mu;
    mu.name = f.attribute("name").value();
    mu.type_name = f.name();
    if (m_.muscle_index(mu.name) >= 0) fail(f, "duplicate muscle name");
    // Muscle curves' own properties (e.g. ActiveForceLengthCurve.minimum_value) are kept as "Curve.property".
    for (const char* curve : {"ActiveForceLengthCurve", "FiberForceLengthCurve", "TendonForceLengthCurve", "ForceVelocityCurve"})
      for (auto p : f.child(curve).children()) {
        if (p.type() != pugi::node_element) continue;
        const std::string t = text(f.child(curve), p.name());
        char* end = nullptr;
        const double v = std::strtod(t.c_str(), &end);
        if (t.empty() || *end != '\0') continue;
        if (!std::isfinite(v)) fail(p, "is not a finite number");
        mu.properties[std::string(curve) + "." + p.name()] = v;
      }
    for (auto c : f.children()) {
      if (c.type() != pugi::node_element || c.first_child().type() != pugi::node_pcdata) continue;
      char* end = nullptr;
      const std::string t = text(f, c.name());
      const double v = std::strtod(t.c_str(), &end);
      if (!t.empty() && *end == '\0') {
        if (!std::isfinite(v)) fail(c, "is not a finite number");
        mu.properties[c.name()] = v;
      } else if (t == "true" || t == "false") {
        mu.properties[c.name()] = t == "true" ? 1.0 : 0.0;   // flags such as ignore_tendon_compliance
      }
    }
    mu.path = read_path(gp, mu.name);
    m_.muscles.push_back(std::move(mu));
  }
}

// min_control/max_control may be written as -Inf/Inf (no bound), which the finite-number reader refuses.
double Reader::control_bound(const pugi::xml_node& parent, const char* name, double fallback) const {
  const std::string t = text(parent, name);
  if (t.empty()) return fallback;
  if (t == "Inf" || t == "inf" || t == "+Inf") return std::numeric_limits<double>::infinity();
  if (t == "-Inf" || t == "-inf") return -std::numeric_limits<double>::infinity();
  return number(parent, name, fallback);
}

void Reader::read_coordinate_actuator(const pugi::xml_node& f) {
  CoordinateActuator a;
  a.name = f.attribute("name").value();
  const std::string coordinate = text(f, "coordinate");
  a.coordinate = m_.coordinate_index(coordinate);
  if (a.coordinate < 0) fail(f.child("coordinate") ? f.child("coordinate") : f, "names no coordinate of the model: '" + coordinate + "'");
  a.optimal_force = number(f, "optimal_force", 1.0);
  a.min_control = control_bound(f, "min_control", a.min_control);
  a.max_control = control_bound(f, "max_control", a.max_control);
  if (a.min_control > a.max_control) fail(f, "min_control exceeds max_control");
  a.applies_force = boolean(f, "appliesForce", true);
  if (f.child("isDisabled")) a.applies_force = !boolean(f, "isDisabled", false);
  m_.actuators.push_back(std::move(a));
}

void Reader::read_wrap_objects(const pugi::xml_node& set, int body) {
  for (auto w : set.child("objects").children()) {
    if (w.type() != pugi::node_element) continue;
    WrapObject o;
    o.name = w.attribute("name").value();
    o.body = body;
    if (o.name.empty()) fail(w, "a wrap object needs a name");
    if (m_.wrap_object_index(o.name) >= 0) fail(w, "duplicate wrap object name");
    const std::string type = w.name();
    if (type == "WrapSphere") {
      o.shape = WrapShape::sphere;
      o.radius = number(w, "radius", 0.0);
    } else if (type == "WrapCylinder") {
      o.shape = WrapShape::cylinder;
      o.radius = number(w, "radius", 0.0);
      o.length = number(w, "length", 1.0);
    } else if (type == "WrapEllipsoid") {
      o.shape = WrapShape::ellipsoid;
      o.dimensions = vec3(w, "dimensions", Vec3::Zero());
      if ((o.dimensions.array() <= 0).any()) fail(w.child("dimensions"), "semi-axes must be positive");
    } else if (type == "WrapTorus") {
      o.shape = WrapShape::torus;
      o.radius = number(w, "inner_radius", 0.0);
      o.outer_radius = number(w, "outer_radius", 0.0);
    } else {
      fail(w, "unsupported wrap object type");
    }
    if (o.shape != WrapShape::ellipsoid && o.radius <= 0) fail(w, "the radius must be positive");
    o.pose = make_transform(vec3(w, "translation"), vec3(w, "xyz_body_rotation"));
    o.active = boolean(w, "active", true);
    const std::string q = text(w, "quadrant");
    if (q.empty() || q == "all") {
      o.quadrant_axis = -1;
    } else {
      o.quadrant_sign = q[0] == '-' ? -1 : 1;
      const char axis = q.back();
      if ((axis != 'x' && axis != 'y' && axis != 'z') || q.size() > 2 || (q.size() == 2 && q[0] != '-' && q[0] != '+'))
        fail(w.child("quadrant"), "quadrant must be all, x, -x, y, -y, z or -z");
      o.quadrant_axis = axis - 'x';
    }
    m_.wrap_objects.push_back(std::move(o));
  }
}

void Reader::read_constraints(const pugi::xml_node& model) {
  for (auto c : model.child("ConstraintSet").child("objects").children()) {
    if (c.type() != pugi::node_element) continue;
    const std::string type = c.name();
    if (type != "PointConstraint" && type != "CoordinateCouplerConstraint" && type != "WeldConstraint")
      fail(c, "unsupported constraint type");
    bool enforced = boolean(c, "isEnforced", true);
    if (c.child("isDisabled")) enforced = !boolean(c, "isDisabled", false);
    m_.constraints.push_back({c.attribute("name").value(), type, enforced});
  }
}

void Reader::read_markers(const pugi::xml_node& model) {
  for (auto mk : model.child("MarkerSet").child("objects").children("Marker")) {
    Marker marker;
    marker.name = mk.attribute("name").value();
    marker.body = body_for(mk);
    marker.location = vec3(mk, "location");
    m_.markers.push_back(std::move(marker));
  }
}

// Parents before children, so forward kinematics is one pass.
void Reader::order_joints() {
  std::vector<Joint> ordered;
  std::vector<bool> placed(m_.bodies.size(), false), used(m_.joints.size(), false);
  placed[0] = true;
  for (bool progress = true; progress;) {
    progress = false;
    for (std::size_t i = 0; i < m_.joints.size(); ++i)
      if (!used[i] && placed[m_.joints[i].parent_body]) {
        used[i] = placed[m_.joints[i].child_body] = progress = true;
        ordered.push_back(m_.joints[i]);
      }
  }
  if (ordered.size() != m_.joints.size()) throw ModelError(source_ + ": the joints do not form a tree rooted at ground");
  m_.joints = std::move(ordered);
  for (std::size_t i = 0; i < m_.joints.size(); ++i) {
    m_.bodies[m_.joints[i].child_body].parent_joint = static_cast<int>(i);
    for (int c : m_.joints[i].coordinates) m_.coordinates[c].joint = static_cast<int>(i);
  }
}

Model Reader::read() {
  pugi::xml_document doc;
  const auto result = doc.load_buffer(xml_.data(), xml_.size(), pugi::parse_default | pugi::parse_ws_pcdata_single);
  if (!result) {
    const int line = 1 + static_cast<int>(std::count(xml_.begin(), xml_.begin() + std::min<std::ptrdiff_t>(result.offset, static_cast<std::ptrdiff_t>(xml_.size())), '\n'));
    throw ModelError(source_ + ":" + std::to_string(line) + ": not a well-formed XML document (" + result.description() + ")");
  }
  auto root = doc.child("OpenSimDocument");
  if (!root) throw ModelError(source_ + ": not an OpenSim document (no <OpenSimDocument>)");
  m_.version = root.attribute("Version").as_int(0);
  model_node_ = root.child("Model");
  if (!model_node_) fail(root, "contains no <Model>");
  m_.name = model_node_.attribute("name").value();
  m_.source_file = source_;
  m_.gravity = vec3(model_node_, "gravity", m_.gravity);
  read_bodies(model_node_);
  if (m_.version < 40000) read_joints_v3(model_node_);
  else read_joints_v4(model_node_);
  order_joints();
  // Wrap objects live in their bodies (and, in 4.x, in ground).
  read_wrap_objects(model_node_.child("Ground").child("WrapObjectSet"), 0);
  for (auto b : model_node_.child("BodySet").child("objects").children("Body")) {
    const int index = m_.body_index(b.attribute("name").value());
    read_wrap_objects(b.child("WrapObjectSet"), index < 0 ? 0 : index);
  }
  read_constraints(model_node_);
  read_forces(model_node_);
  read_markers(model_node_);
  return std::move(m_);
}

}  // namespace

Model read_osim_string(const std::string& xml, const std::string& source_name) { return Reader(xml, source_name).read(); }

std::string read_text_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ModelError(path + ": cannot read the file");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

Model read_osim_file(const std::string& path) { return read_osim_string(read_text_file(path), path); }

}  // namespace cuffwatch::model
