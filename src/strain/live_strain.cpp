#include "cuffwatch/strain/live_strain.hpp"

#include <algorithm>
#include <cmath>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/osim_reader.hpp"

namespace cuffwatch::strain {

namespace {

// Element order is fixed (not the caller's) so that results and aggregates never depend on how they were asked.
std::vector<Element> in_vocabulary_order(std::span<const Element> elements) {
  std::vector<Element> out;
  for (Element e : all_elements)
    if (std::find(elements.begin(), elements.end(), e) != elements.end()) out.push_back(e);
  if (out.empty()) throw model::ModelError("live strain: no rotator-cuff element chosen");
  return out;
}

void require_gh_coordinates(const model::Model& m) {
  if (m.coordinate_index("plane_elv") < 0 || m.coordinate_index("shoulder_elv") < 0 || m.coordinate_index("axial_rot") < 0)
    throw model::ModelError("model '" + m.name + "' (" + m.source_file +
                            ") lacks a GlenoHumeral coordinate (plane_elv, shoulder_elv, axial_rot) that strain needs");
}

}  // namespace

void LiveStrain::check_model(const model::Model& m, std::span<const Element> elements) {
  for (int i : model_muscle_indices(m, in_vocabulary_order(elements))) (void)model::MillardMuscle::from(m.muscles[static_cast<std::size_t>(i)]);
  require_gh_coordinates(m);
}

LiveStrain::LiveStrain(const model::Model& m, std::span<const Element> elements) : model_(m) {
  elements_ = in_vocabulary_order(elements);
  muscle_index_ = model_muscle_indices(m, elements_);
  for (int i : muscle_index_) muscles_.push_back(model::MillardMuscle::from(m.muscles[static_cast<std::size_t>(i)]));
  require_gh_coordinates(m);
  for (const auto& mu : muscles_) starts_.emplace_back(mu);
  pe_ = m.coordinate_index("plane_elv"), se_ = m.coordinate_index("shoulder_elv"), ar_ = m.coordinate_index("axial_rot");
  // Only the glenohumeral coordinates move, and only the paths' bodies are read: per pose the kinematics redo the
  // joints between those (the humerus's), not the girdle's, which hold their default pose (an eighth of the tick).
  std::vector<int> bodies;
  for (int i : muscle_index_) {
    const auto& path = m.muscles[static_cast<std::size_t>(i)].path;
    for (const auto& p : path.points) bodies.push_back(p.body);
    for (const auto& w : path.wraps) bodies.push_back(m.wrap_objects.at(static_cast<std::size_t>(w.wrap_object)).body);
  }
  const int gh[] = {pe_, se_, ar_};
  pose_joints_ = model::joints_to_update(m, gh, bodies);
}

LiveStrain::Workspace::Workspace(const LiveStrain& s) : data(s.model_), q(s.model_.default_coordinates()) {
  model::forward_kinematics(s.model_, data, q);   // the girdle's poses, which set_pose leaves as they are
}

void LiveStrain::set_pose(Workspace& ws, const Eigen::Vector3d& theta_rad) const {
  ws.q[pe_] = theta_rad[0], ws.q[se_] = theta_rad[1], ws.q[ar_] = theta_rad[2];
  model::update_kinematics(model_, ws.data, ws.q, pose_joints_);
  for (std::size_t s = 0; s < elements_.size(); ++s)
    ws.path_length[s] = model::path_length(model_, ws.data, model_.muscles[static_cast<std::size_t>(muscle_index_[s])].path, ws.q);
}

double LiveStrain::slot_strain(const Workspace& ws, std::size_t slot, double activation, int* unconverged) const {
  const auto eq = model::static_equilibrium(muscles_[slot], starts_[slot], ws.path_length[slot], activation);
  if (!eq.converged && unconverged) ++*unconverged;
  // Slack: the fibre at its minimum length cannot shorten further, so the tendon carries no load (stored as 0).
  if (eq.at_lower_bound) return 0.0;
  return std::max(0.0, 100.0 * eq.tendon_strain);
}

void LiveStrain::evaluate(Workspace& ws, const Eigen::Vector3d& theta_rad, std::span<const double, element_count> activations,
                          StrainResult& out) const {
  set_pose(ws, theta_rad);
  out = StrainResult{};
  out.unconverged = 0;
  for (std::size_t s = 0; s < elements_.size(); ++s) {
    const std::size_t e = index_of(elements_[s]);
    const double v = slot_strain(ws, s, activations[e], &out.unconverged);
    out.element[e] = v;
    double& t = out.tendon[index_of(tendon_of(elements_[s]))];
    t = std::isnan(t) ? v : std::max(t, v);
    out.cuff = std::isnan(out.cuff) ? v : std::max(out.cuff, v);
  }
}

}  // namespace cuffwatch::strain
