#include "cuffwatch/model/model.hpp"

#include <algorithm>

namespace cuffwatch::model {

namespace {
template <class T>
int index_by_name(const std::vector<T>& items, const std::string& name) {
  for (std::size_t i = 0; i < items.size(); ++i)
    if (items[i].name == name) return static_cast<int>(i);
  return -1;
}
}  // namespace

int Model::body_index(const std::string& wanted) const { return index_by_name(bodies, wanted); }
int Model::coordinate_index(const std::string& wanted) const { return index_by_name(coordinates, wanted); }
int Model::muscle_index(const std::string& wanted) const { return index_by_name(muscles, wanted); }
int Model::wrap_object_index(const std::string& wanted) const { return index_by_name(wrap_objects, wanted); }

Eigen::VectorXd Model::default_coordinates() const {
  Eigen::VectorXd q(static_cast<Eigen::Index>(coordinates.size()));
  for (std::size_t i = 0; i < coordinates.size(); ++i) q[static_cast<Eigen::Index>(i)] = coordinates[i].default_value;
  return q;
}

void Data::size_path_workspaces(const Model& m) {
  std::size_t slots = 0, wraps = 0;
  for (const auto& mu : m.muscles) {
    slots = std::max(slots, mu.path.points.size() + 2 * mu.path.wraps.size());
    wraps = std::max(wraps, mu.path.wraps.size());
  }
  const auto nq = static_cast<Eigen::Index>(m.coordinates.size());
  node_jacobians.assign(slots, Eigen::Matrix<double, 3, Eigen::Dynamic>::Zero(3, nq));
  arc_gradients.assign(wraps, Eigen::RowVectorXd::Zero(nq));
  path_nodes.reserve(slots);
  coordinate_motion.assign(m.coordinates.size(), Eigen::Matrix<double, 3, 4>::Zero());
  coordinate_motion_q = Eigen::VectorXd::Constant(nq, std::numeric_limits<double>::quiet_NaN());
  coordinate_motion_filled.assign(m.joints.size(), 0);
  muscle_path_columns.clear();
  muscle_path_columns.reserve(m.muscles.size());
  for (const auto& mu : m.muscles) muscle_path_columns.push_back(path_columns(m, mu.path));
  columns_muscles = m.muscles.data();
}

}  // namespace cuffwatch::model
