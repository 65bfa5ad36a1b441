// OpenSim's own standard for muscle path geometry: every muscle length of gait1018 at every frame of
// walk_gait1018_state_reference.mot equals std_testGeometryPathWrapping_walk_gait1018_muscle_lengths.sto
// within 1e-6 m — the tolerance of OpenSim's testGeometryPathWrapping (see ../shared/opensim-reference/README.md).
#include <gtest/gtest.h>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/motion.hpp"
#include "cuffwatch/model/osim_reader.hpp"

using namespace cuffwatch::model;

namespace {
const std::string kRef = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/opensim-reference/gait1018/";
}

TEST(Gait1018, MuscleLengthsMatchOpenSimWithin1um) {
  const Model model = read_osim_file(kRef + "walk_gait1018_subject01.osim");
  ASSERT_EQ(model.muscles.size(), 18u);
  const MotionTable motion = read_motion_file(kRef + "walk_gait1018_state_reference.mot");
  std::vector<std::string> missing;
  const Eigen::MatrixXd q = coordinates_from_motion(model, motion, &missing);
  EXPECT_TRUE(missing.empty()) << "coordinates missing from the motion: " << missing.size();
  const MotionTable standard = read_motion_file(kRef + "std_testGeometryPathWrapping_walk_gait1018_muscle_lengths.sto");
  ASSERT_EQ(standard.time.size(), motion.time.size());

  Data data(model);
  double worst = 0.0;
  std::string worst_where;
  int compared = 0;
  for (std::size_t c = 0; c < standard.columns.size(); ++c) {
    const std::string label = standard.columns[c];
    ASSERT_EQ(label.rfind("/forceset/", 0), 0u) << label;
    const std::string name = label.substr(10, label.find('|') - 10);
    const int m = model.muscle_index(name);
    ASSERT_GE(m, 0) << name;
    for (Eigen::Index f = 0; f < q.rows(); ++f) {
      const Eigen::VectorXd qf = q.row(f).transpose();
      forward_kinematics(model, data, qf);
      const double ours = path_length(model, data, model.muscles[m].path, qf);
      const double err = std::abs(ours - standard.values(f, static_cast<Eigen::Index>(c)));
      if (err > worst) worst = err, worst_where = name + " at t=" + std::to_string(motion.time[f]);
      ++compared;
    }
  }
  EXPECT_EQ(compared, 18 * 151);
  EXPECT_LT(worst, 1e-6) << "largest difference " << worst << " m, " << worst_where;
  RecordProperty("max_abs_error_m", std::to_string(worst));
  std::printf("gait1018: %d lengths, largest difference from OpenSim %.3g m (%s)\n", compared, worst, worst_where.c_str());
}
