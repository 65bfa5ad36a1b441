#include "cuffwatch/rmr/rmr_model.hpp"

#include <cmath>

#include "cuffwatch/model/kinematics.hpp"

namespace cuffwatch::rmr {

namespace {

int find_marker(const model::Model& m, const std::string& name) {
  for (std::size_t i = 0; i < m.markers.size(); ++i)
    if (m.markers[i].name == name) return static_cast<int>(i);
  throw RmrError("RMR: model '" + m.name + "' has no marker '" + name + "' (the glenohumeral cone needs it)");
}

// Whether joint `ancestor` lies on the chain from ground to `body` (its child is `body` or inboard of it).
bool on_chain_to(const model::Model& m, int ancestor, int body) {
  for (int b = body; b > 0;) {
    const int j = m.bodies[static_cast<std::size_t>(b)].parent_joint;
    if (j < 0) return false;
    if (j == ancestor) return true;
    b = m.joints[static_cast<std::size_t>(j)].parent_body;
  }
  return false;
}

}  // namespace

RmrModel::RmrModel(const model::Model& m, const RmrModelOptions& o) : model_(&m) {
  for (std::size_t j = 0; j < m.joints.size(); ++j)
    if (m.joints[j].name == o.joint) joint_ = static_cast<int>(j);
  if (joint_ < 0) throw RmrError("RMR: model '" + m.name + "' has no joint '" + o.joint + "'");
  const model::Joint& gh = m.joints[static_cast<std::size_t>(joint_)];

  outboard_.assign(m.bodies.size(), 0);
  for (std::size_t b = 1; b < m.bodies.size(); ++b) outboard_[b] = on_chain_to(m, joint_, static_cast<int>(b)) ? 1 : 0;

  bool constraints = false;
  for (const auto& c : m.constraints) constraints = constraints || c.enforced;
  for (std::size_t c = 0; c < m.coordinates.size(); ++c) {
    const model::Coordinate& co = m.coordinates[c];
    if (co.locked) continue;
    if (constraints && co.joint != joint_)
      throw RmrError("RMR: model '" + m.name + "' enforces kinematic constraints and its coordinate '" + co.name +
                     "' (outside joint '" + o.joint + "') is free; constraints are modelled only between locked bodies");
    free_.push_back(static_cast<int>(c));
  }
  if (free_.empty()) throw RmrError("RMR: model '" + m.name + "' has no free coordinate");

  for (const model::Muscle& mu : m.muscles) {
    try {
      muscles_.push_back(model::MillardMuscle::from(mu));
    } catch (const common::Error& e) {
      throw RmrError(std::string("RMR: ") + e.what());
    }
    columns_.push_back(mu.name);
  }

  for (int c : free_) {
    Reserve r;
    r.coordinate = c;
    for (std::size_t a = 0; a < m.actuators.size(); ++a) {
      const model::CoordinateActuator& act = m.actuators[a];
      if (act.coordinate != c || !act.applies_force) continue;
      r.name = act.name, r.optimal_force = act.optimal_force, r.min_control = act.min_control, r.max_control = act.max_control;
      r.actuator = static_cast<int>(a);
      break;
    }
    if (r.actuator < 0) r.name = m.coordinates[static_cast<std::size_t>(c)].name + "_reserve", r.optimal_force = o.default_reserve_optimal_force;
    if (!(r.optimal_force > 0) || !std::isfinite(r.optimal_force))
      throw RmrError("RMR: reserve '" + r.name + "' needs a positive, finite optimal force");
    if (!(r.min_control <= 0 && r.max_control >= 0))
      throw RmrError("RMR: reserve '" + r.name + "' must allow a control of 0 (its min_control/max_control exclude it)");
    reserves_.push_back(r);
    columns_.push_back(r.name);
  }

  for (int c : free_) {
    const int j = m.coordinates[static_cast<std::size_t>(c)].joint;
    const model::Joint& cj = m.joints[static_cast<std::size_t>(j)];
    if (j == joint_ || on_chain_to(m, j, gh.parent_body)) reaction_body_.push_back(gh.child_body);
    else if (outboard_[static_cast<std::size_t>(cj.child_body)]) reaction_body_.push_back(cj.child_body);
    else reaction_body_.push_back(-1);
  }

  gc_ = find_marker(m, o.glenoid_center_marker);
  hh_ = find_marker(m, o.humeral_head_marker);
  ge_ = find_marker(m, o.glenoid_edge_marker);
  q_default_ = m.default_coordinates();
  model::Data d(m);
  model::forward_kinematics(m, d, q_default_);
  auto at = [&](int k) {
    const model::Marker& mk = m.markers[static_cast<std::size_t>(k)];
    return model::Vec3(d.body_pose[static_cast<std::size_t>(mk.body)] * mk.location);
  };
  const model::Vec3 gc = at(gc_), hh = at(hh_), ge = at(ge_);
  const model::Vec3 to_center = gc - hh, to_edge = ge - hh;
  head_to_glenoid_ = to_center.norm();
  glenoid_radius_ = (gc - ge).norm();
  if (!(head_to_glenoid_ > 1e-6) || !(to_edge.norm() > 1e-6))
    throw RmrError("RMR: the humeral-head marker coincides with a glenoid marker in model '" + m.name + "'");
  // atan2 of |u × v| and u·v: accurate at any angle (acos loses digits near 0).
  theta_max_ = std::atan2(to_center.cross(to_edge).norm(), to_center.dot(to_edge));
  if (!(theta_max_ > 0 && theta_max_ < M_PI / 2))
    throw RmrError("RMR: the glenoid markers of model '" + m.name + "' give a cone half-angle outside (0°, 90°)");
}

}  // namespace cuffwatch::rmr
