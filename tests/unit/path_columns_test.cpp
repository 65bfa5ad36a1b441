// A muscle's moment arms do not depend on where its path is held: Data keeps each model muscle's dl/dq columns
// (model.hpp, PathColumns) from when it was made, and any other path — a copy of a muscle's, or a model's path
// given with a Data made from another copy of the model — has them found at the call. Same numbers either way.
#include <gtest/gtest.h>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/osim_reader.hpp"

using namespace cuffwatch::model;

TEST(MomentArmsAnyPath, SameForTheModelsPathsCopiesAndAnotherModelsData) {
  const Model model = read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/ThoracoscapularShoulderModel.osim");
  const Model twin = model;   // same muscles, another muscle array
  Data data(model), twin_data(twin);
  Eigen::VectorXd q = model.default_coordinates();
  q[model.coordinate_index("plane_elv")] = 0.5;
  q[model.coordinate_index("shoulder_elv")] = 0.9;
  q[model.coordinate_index("axial_rot")] = 0.2;
  forward_kinematics(model, data, q);
  forward_kinematics(twin, twin_data, q);
  const auto nq = static_cast<Eigen::Index>(q.size());
  Eigen::VectorXd own(nq), copied(nq), crossed(nq);
  int moving_columns = 0;
  for (const Muscle& mu : model.muscles) {
    const GeometryPath copy = mu.path;
    const double l_own = path_length_derivative(model, data, mu.path, q, own);
    const double l_copy = path_length_derivative(model, data, copy, q, copied);
    // twin's Data with model's path: not one of twin's muscles, so its columns are found at the call.
    const double l_crossed = path_length_derivative(twin, twin_data, mu.path, q, crossed);
    EXPECT_EQ(l_own, l_copy) << mu.name;
    EXPECT_EQ(l_own, l_crossed) << mu.name;
    for (Eigen::Index c = 0; c < nq; ++c) {
      EXPECT_EQ(own[c], copied[c]) << mu.name << " column " << c;
      EXPECT_EQ(own[c], crossed[c]) << mu.name << " column " << c;
      moving_columns += own[c] != 0.0;
    }
  }
  EXPECT_GT(moving_columns, static_cast<int>(model.muscles.size()));   // the comparison saw moment arms, not zeros
}
