// Moment arms are exact derivatives of path length (r = -dl/dq, OpenSim's sign): checked against central
// finite differences of length (the bound: within 1e-6 m/rad) over the gait1018 motion, for every
// muscle and coordinate, away from conditional-point switches.
#include <gtest/gtest.h>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/motion.hpp"
#include "cuffwatch/model/osim_reader.hpp"

using namespace cuffwatch::model;

TEST(MomentArms, EqualCentralDifferencesOfLengthOnGait1018) {
  const std::string ref = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/opensim-reference/gait1018/";
  const Model model = read_osim_file(ref + "walk_gait1018_subject01.osim");
  const Eigen::MatrixXd q = coordinates_from_motion(model, read_motion_file(ref + "walk_gait1018_state_reference.mot"));
  Data data(model);
  const double h = 1e-6;
  double worst = 0;
  int compared = 0, skipped = 0;
  Eigen::VectorXd dl(model.coordinates.size());
  for (Eigen::Index f = 0; f < q.rows(); f += 5) {
    const Eigen::VectorXd q0 = q.row(f).transpose();
    for (const auto& mu : model.muscles) {
      forward_kinematics(model, data, q0);
      path_length_derivative(model, data, mu.path, q0, dl);
      for (Eigen::Index c = 0; c < q0.size(); ++c) {
        Eigen::VectorXd qp = q0, qm = q0;
        qp[c] += h, qm[c] -= h;
        // A conditional point switching inside the stencil makes the length kinked there: not a derivative check.
        bool switches = false;
        for (const auto& p : mu.path.points) switches |= path_point_active(p, qp) != path_point_active(p, qm);
        if (switches) {
          ++skipped;
          continue;
        }
        forward_kinematics(model, data, qp);
        const double lp = path_length(model, data, mu.path, qp);
        forward_kinematics(model, data, qm);
        const double lm = path_length(model, data, mu.path, qm);
        worst = std::max(worst, std::abs((lp - lm) / (2 * h) - dl[c]));
        ++compared;
      }
    }
  }
  EXPECT_GT(compared, 5000);
  EXPECT_LT(worst, 1e-6) << "largest |dl/dq - central difference| " << worst << " m/rad";
  std::printf("gait1018 moment arms: %d checks, largest difference from central differences %.3g m/rad (%d skipped at switches)\n",
              compared, worst, skipped);
}
