// Sweeps of the three glenohumeral coordinates on both shoulder models (issue: model core 1/2, item 3):
// a length changes by at most 1 mm between neighbouring poses 0.5° apart, except where a wrap engages or
// releases between them (counted and printed); and moment arms of paths that are straight or wrap only
// spheres equal central differences of length within 1e-6 m/rad.
// Not yet asserted (open in the issue): paths over cylinders and ellipsoids still jump by up to ~5 mm between
// some neighbouring poses without a wrap engaging (the Infraspinatus paths; OpenSim's multi-wrap iteration stops
// at 0.5 mm, and branch switches inside the cylinder/ellipsoid algorithms), and their moment arms (tangent
// points fixed on the wrap body, as OpenSim's moment-arm solver does) differ from central differences of
// length by up to ~2e-3 m/rad. Those steps are counted and printed, not hidden.
#include <gtest/gtest.h>

#include <numbers>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/osim_reader.hpp"

using namespace cuffwatch::model;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// Which wraps are in the path at q (a bit per PathWrap).
unsigned wrap_state(const Model& m, Data& d, const GeometryPath& path, const Eigen::VectorXd& q) {
  compute_path(m, d, path, q, d.path_nodes);
  unsigned bits = 0;
  for (const auto& n : d.path_nodes)
    if (n.wrap >= 0) bits |= 1u << n.wrap;
  return bits;
}

void sweep(const std::string& file) {
  const Model m = read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/" + file);
  Data d(m);
  const int pe = m.coordinate_index("plane_elv"), se = m.coordinate_index("shoulder_elv"), ar = m.coordinate_index("axial_rot");
  Eigen::VectorXd q = m.default_coordinates();
  int steps = 0, switches = 0, unexplained = 0, curved_jumps = 0;
  double largest_smooth = 0, largest_curved = 0;
  for (double p = -20; p <= 140; p += 40)
    for (double a = -60; a <= 60; a += 60)
      for (double s = 0; s < 140; s += 1.0)
        for (int axis : {se, pe, ar}) {
          q[pe] = p * kDeg, q[se] = s * kDeg, q[ar] = a * kDeg;
          Eigen::VectorXd q2 = q;
          q2[axis] += 0.5 * kDeg;
          for (const auto& mu : m.muscles) {
            forward_kinematics(m, d, q);
            const unsigned w1 = wrap_state(m, d, mu.path, q);
            const double l1 = path_nodes_length(d.path_nodes);
            forward_kinematics(m, d, q2);
            const unsigned w2 = wrap_state(m, d, mu.path, q2);
            const double l2 = path_nodes_length(d.path_nodes);
            ASSERT_TRUE(std::isfinite(l1) && std::isfinite(l2)) << mu.name;
            ++steps;
            const double jump = std::abs(l2 - l1);
            bool only_spheres = true;
            for (const auto& pw : mu.path.wraps) only_spheres &= m.wrap_objects[pw.wrap_object].shape == WrapShape::sphere;
            if (w1 != w2) {
              ++switches;
            } else if (!only_spheres) {
              if (jump > 1e-3) ++curved_jumps;
              largest_curved = std::max(largest_curved, jump);
            } else {
              largest_smooth = std::max(largest_smooth, jump);
              if (jump > 1e-3) {
                ++unexplained;
                ADD_FAILURE() << file << " " << mu.name << ": " << jump * 1e3 << " mm between PE " << p << " SE " << s << " AR " << a;
              }
            }
          }
        }
  std::printf("%s: %d neighbour steps, %d across a wrap engage/release; straight/sphere paths: largest change %.3f mm; "
              "cylinder/ellipsoid paths (not asserted yet): %d steps over 1 mm, largest %.3f mm\n",
              file.c_str(), steps, switches, largest_smooth * 1e3, curved_jumps, largest_curved * 1e3);
  EXPECT_EQ(unexplained, 0);
}

}  // namespace

TEST(PathSweep, GenericModelLengthsAreContinuous) { sweep("ThoracoscapularShoulderModel.osim"); }
TEST(PathSweep, ScaledModelLengthsAreContinuous) { sweep("right_arm_GH_full_scaled_preservingMass_muscles.osim"); }

TEST(PathSweep, MomentArmsOfStraightAndSpherePathsEqualCentralDifferences) {
  for (const char* file : {"ThoracoscapularShoulderModel.osim", "right_arm_GH_full_scaled_preservingMass_muscles.osim"}) {
    const Model m = read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/" + file);
    Data d(m);
    const int pe = m.coordinate_index("plane_elv"), se = m.coordinate_index("shoulder_elv"), ar = m.coordinate_index("axial_rot");
    Eigen::VectorXd q = m.default_coordinates(), dl(q.size());
    double worst = 0;
    int checked = 0;
    for (double p = -10; p <= 130; p += 35)
      for (double s = 5; s <= 125; s += 20)
        for (double a = -50; a <= 50; a += 25) {
          q[pe] = p * kDeg, q[se] = s * kDeg, q[ar] = a * kDeg;
          for (const auto& mu : m.muscles) {
            forward_kinematics(m, d, q);
            path_length_derivative(m, d, mu.path, q, dl);
            bool only_spheres = true;
            for (const auto& n : d.path_nodes)
              if (n.wrap_object >= 0 && m.wrap_objects[n.wrap_object].shape != WrapShape::sphere) only_spheres = false;
            const unsigned state = wrap_state(m, d, mu.path, q);
            if (!only_spheres) continue;
            for (int c : {pe, se, ar}) {
              Eigen::VectorXd qp = q, qm = q;
              qp[c] += 1e-6, qm[c] -= 1e-6;
              forward_kinematics(m, d, qp);
              if (wrap_state(m, d, mu.path, qp) != state) continue;   // at an engage/release pose
              const double lp = path_nodes_length(d.path_nodes);
              forward_kinematics(m, d, qm);
              if (wrap_state(m, d, mu.path, qm) != state) continue;
              const double lm = path_nodes_length(d.path_nodes);
              worst = std::max(worst, std::abs((lp - lm) / 2e-6 - dl[c]));
              ++checked;
            }
          }
        }
    std::printf("%s: %d straight/sphere moment arms, largest difference from central differences %.3g m/rad\n", file, checked, worst);
    EXPECT_GT(checked, 1000);
    EXPECT_LT(worst, 1e-6) << file;
  }
}
