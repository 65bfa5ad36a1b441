// OpenSim's own standard for inverse dynamics: arm26 through arm26_InverseKinematics.mot with the settings of
// arm26_Setup_InverseDynamics.xml (AnalyzeTool, InverseDynamics analysis: time 0 .. 1 s, coordinates low-pass
// filtered at 6 Hz, use_model_force_set = false, i.e. gravity and the motion only) against
// std_arm26_InverseDynamics.sto. The bar: every generalised force within 1 % of its column's range.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "cuffwatch/model/motion_dynamics.hpp"
#include "cuffwatch/model/osim_reader.hpp"

using namespace cuffwatch::model;

namespace {

const std::string kRef = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/opensim-reference/arm26/";

struct ColumnError {
  double worst = 0.0, range = 0.0, at = 0.0;
};

// Largest |ours - OpenSim| per standard column, and that column's range (max - min).
std::vector<ColumnError> compare(const GeneralizedForceTable& ours, const MotionTable& standard) {
  std::vector<ColumnError> out;
  for (std::size_t c = 0; c < standard.columns.size(); ++c) {
    std::size_t ours_col = ours.columns.size();
    for (std::size_t k = 0; k < ours.columns.size(); ++k)
      if (ours.columns[k] == standard.columns[c]) ours_col = k;
    EXPECT_LT(ours_col, ours.columns.size()) << "no column " << standard.columns[c];
    if (ours_col == ours.columns.size()) return {};
    const auto col = standard.values.col(static_cast<Eigen::Index>(c));
    ColumnError e;
    e.range = col.maxCoeff() - col.minCoeff();
    for (Eigen::Index f = 0; f < col.size(); ++f) {
      const double d = std::abs(ours.values(f, static_cast<Eigen::Index>(ours_col)) - col(f));
      if (d > e.worst) e.worst = d, e.at = standard.time[static_cast<std::size_t>(f)];
    }
    out.push_back(e);
  }
  return out;
}

}  // namespace

TEST(Arm26InverseDynamics, GeneralizedForcesWithinOnePercentOfOpenSimsRange) {
  const Model model = read_osim_file(kRef + "arm26.osim");
  const MotionTable motion = read_motion_file(kRef + "arm26_InverseKinematics.mot");
  const MotionTable standard = read_motion_file(kRef + "std_arm26_InverseDynamics.sto");
  ASSERT_EQ(standard.columns, (std::vector<std::string>{"r_shoulder_elev_moment", "r_elbow_flex_moment"}));

  InverseDynamicsRun run;   // arm26_Setup_InverseDynamics.xml
  run.start_time = 0.0;
  run.end_time = 1.0;
  run.preprocessing.lowpass_cutoff_hz = 6.0;
  std::vector<std::string> missing;
  const GeneralizedForceTable ours = inverse_dynamics_over_motion(model, motion, run, &missing);
  EXPECT_TRUE(missing.empty());

  // Time alignment: OpenSim's frames are the padded, resampled grid -0.5 + k*0.00833333 (accumulated); the frame
  // at or before 0 is -2.0000000500175e-07. Same frames, same stamps (to the 20 digits the standard prints).
  ASSERT_EQ(ours.time.size(), standard.time.size());
  for (std::size_t f = 0; f < ours.time.size(); ++f) ASSERT_NEAR(ours.time[f], standard.time[f], 1e-15) << "frame " << f;

  const std::vector<ColumnError> errors = compare(ours, standard);
  ASSERT_EQ(errors.size(), 2u);
  for (std::size_t c = 0; c < errors.size(); ++c) {
    const double percent = 100.0 * errors[c].worst / errors[c].range;
    std::printf("arm26 inverse dynamics, %s: max |ours - OpenSim| %.4g N·m at t = %.4f s = %.3f %% of the range %.4g N·m\n",
                standard.columns[c].c_str(), errors[c].worst, errors[c].at, percent, errors[c].range);
    RecordProperty(standard.columns[c] + "_max_error_percent_of_range", std::to_string(percent));
    EXPECT_LE(percent, 1.0) << standard.columns[c];
  }
}

// OpenSim's other way of differentiating: the InverseDynamicsTool takes the coordinate spline's second derivative
// where the AnalyzeTool (which made the standard) differentiates the speeds' own spline. On this motion the two
// agree to a few 1e-6 N·m, so the tool's scheme meets the same bar.
TEST(Arm26InverseDynamics, InverseDynamicsToolSchemeMeetsTheSameBar) {
  const Model model = read_osim_file(kRef + "arm26.osim");
  const MotionTable motion = read_motion_file(kRef + "arm26_InverseKinematics.mot");
  const MotionTable standard = read_motion_file(kRef + "std_arm26_InverseDynamics.sto");
  InverseDynamicsRun run;
  run.start_time = 0.0;
  run.end_time = 1.0;
  run.preprocessing.lowpass_cutoff_hz = 6.0;
  run.preprocessing.derivatives = DerivativeScheme::inverse_dynamics_tool;
  const GeneralizedForceTable ours = inverse_dynamics_over_motion(model, motion, run);
  ASSERT_EQ(ours.time.size(), standard.time.size());
  const std::vector<ColumnError> errors = compare(ours, standard);
  ASSERT_EQ(errors.size(), 2u);
  for (std::size_t c = 0; c < errors.size(); ++c) {
    const double percent = 100.0 * errors[c].worst / errors[c].range;
    std::printf("  (InverseDynamicsTool scheme) %s: max difference %.3f %% of range at t = %.4f s\n", standard.columns[c].c_str(),
                percent, errors[c].at);
    EXPECT_LE(percent, 1.0) << standard.columns[c];
  }
}
