// The point Jacobians' coordinate maps (kinematics.hpp, update_coordinate_motion) are filled per joint as paths
// need them: a muscle's moment arms are the same whichever muscles were differentiated before it at the pose, and a
// point Jacobian of a body below joints no path has filled yet is the one the full maps give (to rounding).
#include <gtest/gtest.h>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/osim_reader.hpp"

using namespace cuffwatch::model;

namespace {
Eigen::VectorXd abducted(const Model& model) {
  Eigen::VectorXd q = model.default_coordinates();
  q[model.coordinate_index("plane_elv")] = 0.5;
  q[model.coordinate_index("shoulder_elv")] = 0.9;
  q[model.coordinate_index("axial_rot")] = 0.2;
  return q;
}
}  // namespace

TEST(CoordinateMotion, MomentArmsDoNotDependOnWhichPathsCameFirst) {
  const Model model = read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/ThoracoscapularShoulderModel.osim");
  const Eigen::VectorXd q = abducted(model);
  const auto nq = static_cast<Eigen::Index>(q.size());
  Data shared(model);
  forward_kinematics(model, shared, q);
  Eigen::VectorXd alone(nq), after_others(nq);
  int moving_columns = 0;
  for (std::size_t i = model.muscles.size(); i-- > 0;) {   // shared: every later muscle's joints filled already
    const GeometryPath& path = model.muscles[i].path;
    Data fresh(model);
    forward_kinematics(model, fresh, q);
    const double l_alone = path_length_derivative(model, fresh, path, q, alone);
    const double l_after = path_length_derivative(model, shared, path, q, after_others);
    EXPECT_EQ(l_alone, l_after) << model.muscles[i].name;
    for (Eigen::Index c = 0; c < nq; ++c) {
      EXPECT_EQ(alone[c], after_others[c]) << model.muscles[i].name << " column " << c;
      moving_columns += alone[c] != 0.0;
    }
  }
  EXPECT_GT(moving_columns, static_cast<int>(model.muscles.size()));
}

TEST(CoordinateMotion, PointJacobianBelowUnfilledJointsIsTheFullMapsOne) {
  const Model model = read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/ThoracoscapularShoulderModel.osim");
  const Eigen::VectorXd q = abducted(model);
  const auto nq = static_cast<Eigen::Index>(q.size());
  Data partial(model), full(model);
  forward_kinematics(model, partial, q);
  forward_kinematics(model, full, q);
  // A rotator cuff path fills the glenohumeral joint's maps alone; the hand's walk also crosses the forearm's and
  // the shoulder girdle's joints.
  Eigen::VectorXd dl(nq);
  path_length_derivative(model, partial, model.muscles[static_cast<std::size_t>(model.muscle_index("Infraspinatus_S"))].path, q, dl);
  update_coordinate_motion(model, full, q);
  const int hand = model.body_index("hand");
  ASSERT_GE(hand, 0);
  const Vec3 point = partial.body_pose[static_cast<std::size_t>(hand)] * Vec3(0.01, -0.05, 0.02);
  Eigen::Matrix<double, 3, Eigen::Dynamic> from_partial(3, nq), from_full(3, nq);
  body_point_jacobian(model, partial, hand, point, q, from_partial);
  body_point_jacobian(model, full, hand, point, q, from_full);
  EXPECT_GT(from_full.cwiseAbs().maxCoeff(), 0.1);
  EXPECT_LT((from_partial - from_full).cwiseAbs().maxCoeff(), 1e-12);
}
