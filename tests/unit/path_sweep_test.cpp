// Sweeps of the three glenohumeral coordinates on both shoulder models (issue: model core 1/2, item 3).
// 1. A length changes by at most 1 mm between neighbouring poses 0.5° apart, except where the path's discrete
//    state changes between them: a wrap engages or releases, or OpenSim's multi-wrap iteration (stop when the
//    length changes by < 0.5 mm) makes a different number of passes. Both are OpenSim's semantics; those poses
//    are counted and printed, and every other step is asserted.
// 2. Moment arms of every muscle — straight, sphere, cylinder and ellipsoid paths — equal central differences of
//    length (h = 1e-7 rad) within 1e-6 m/rad, except where a discrete choice changes inside the stencil (the
//    above, or an ellipsoid's polyline point count or tangent-solver step count), counted and printed.
#include <gtest/gtest.h>

#include <numbers>
#include <vector>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/osim_reader.hpp"

using namespace cuffwatch::model;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
const std::string kModels = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/";

// The discrete state of a path at q: which wraps are in it, the passes of the multi-wrap iteration, and each
// wrap's internal discrete choices.
struct PathState {
  unsigned wraps = 0;
  int passes = 0;
  std::vector<int> choices;
  bool same_wraps_and_passes(const PathState& o) const { return wraps == o.wraps && passes == o.passes; }
  bool operator==(const PathState&) const = default;
};

PathState path_state(const Model& m, Data& d, const GeometryPath& path, const Eigen::VectorXd& q, double& length) {
  PathState s;
  s.passes = compute_path(m, d, path, q, d.path_nodes);
  for (const auto& n : d.path_nodes)
    if (n.wrap >= 0) {
      s.wraps |= 1u << n.wrap;
      if (n.wrap_length != 0) s.choices.push_back(n.wrap_discrete);
    }
  length = path_nodes_length(d.path_nodes);
  return s;
}

void sweep(const std::string& file) {
  const Model m = read_osim_file(kModels + file);
  Data d(m);
  const int pe = m.coordinate_index("plane_elv"), se = m.coordinate_index("shoulder_elv"), ar = m.coordinate_index("axial_rot");
  Eigen::VectorXd q = m.default_coordinates();
  int steps = 0, engage = 0, passes_changed = 0, over = 0;
  double largest = 0, largest_at_passes = 0;
  for (double p = -20; p <= 140; p += 40)
    for (double a = -60; a <= 60; a += 60)
      for (double s = 0; s < 140; s += 1.0)
        for (int axis : {se, pe, ar}) {
          q[pe] = p * kDeg, q[se] = s * kDeg, q[ar] = a * kDeg;
          Eigen::VectorXd q2 = q, mid = q;
          q2[axis] += 0.5 * kDeg;
          mid[axis] += 0.25 * kDeg;
          for (const auto& mu : m.muscles) {
            double l1, l2, lm;
            forward_kinematics(m, d, q);
            const PathState s1 = path_state(m, d, mu.path, q, l1);
            forward_kinematics(m, d, q2);
            const PathState s2 = path_state(m, d, mu.path, q2, l2);
            // The state half-way too: an event can happen and undo itself between the two poses.
            forward_kinematics(m, d, mid);
            const PathState sm = path_state(m, d, mu.path, mid, lm);
            ASSERT_TRUE(std::isfinite(l1) && std::isfinite(l2)) << mu.name;
            ++steps;
            const double jump = std::abs(l2 - l1);
            // A step over 1 mm with the same state at both ends and half-way: look for the event at 0.005°.
            bool wraps_change = s1.wraps != s2.wraps || sm.wraps != s1.wraps;
            bool passes_change = s1.passes != s2.passes || sm.passes != s1.passes;
            for (int f = 1; jump > 1e-3 && !wraps_change && !passes_change && f < 100; ++f) {
              Eigen::VectorXd qf = q;
              qf[axis] += 0.005 * f * kDeg;
              double lf;
              forward_kinematics(m, d, qf);
              const PathState sf = path_state(m, d, mu.path, qf, lf);
              wraps_change = sf.wraps != s1.wraps;
              passes_change = sf.passes != s1.passes;
            }
            if (wraps_change) {
              ++engage;
            } else if (passes_change) {
              ++passes_changed;
              largest_at_passes = std::max(largest_at_passes, jump);
            } else {
              largest = std::max(largest, jump);
              if (jump > 1e-3) {
                ++over;
                ADD_FAILURE() << file << " " << mu.name << ": " << jump * 1e3 << " mm between PE " << p << " SE " << s << " AR " << a;
              }
            }
          }
        }
  std::printf("%s: %d neighbour steps; largest change %.3f mm; listed: %d across a wrap engage/release, %d where the "
              "multi-wrap iteration makes a different number of passes (largest change there %.3f mm)\n",
              file.c_str(), steps, largest * 1e3, engage, passes_changed, largest_at_passes * 1e3);
  EXPECT_EQ(over, 0);
  EXPECT_LT(engage + passes_changed, steps / 50) << "the listed poses must stay the exception";
}

}  // namespace

TEST(PathSweep, GenericModelLengthsAreContinuous) { sweep("ThoracoscapularShoulderModel.osim"); }
TEST(PathSweep, ScaledModelLengthsAreContinuous) { sweep("right_arm_GH_full_scaled_preservingMass_muscles.osim"); }

TEST(PathSweep, MomentArmsOfEveryPathEqualCentralDifferences) {
  for (const char* file : {"ThoracoscapularShoulderModel.osim", "right_arm_GH_full_scaled_preservingMass_muscles.osim"}) {
    const Model m = read_osim_file(kModels + file);
    Data d(m);
    const int pe = m.coordinate_index("plane_elv"), se = m.coordinate_index("shoulder_elv"), ar = m.coordinate_index("axial_rot");
    Eigen::VectorXd q = m.default_coordinates(), dl(q.size());
    // h = 1e-7: near some ellipsoid poses the length's third derivative reaches ~1e7 m/rad³, so h = 1e-6 leaves a
    // truncation error of ~2e-6 m/rad (it shrinks as h², the derivative being exact); at 1e-7 rounding stays < 1e-9.
    constexpr double h = 1e-7;
    double worst = 0;
    int checked = 0, checked_cylinder_or_ellipsoid = 0, skipped = 0;
    std::string worst_at;
    for (double p = -10; p <= 130; p += 35)
      for (double s = 5; s <= 125; s += 20)
        for (double a = -50; a <= 50; a += 25) {
          q[pe] = p * kDeg, q[se] = s * kDeg, q[ar] = a * kDeg;
          for (const auto& mu : m.muscles) {
            forward_kinematics(m, d, q);
            path_length_derivative(m, d, mu.path, q, dl);
            bool curved = false;
            for (const auto& n : d.path_nodes)
              curved |= n.wrap_object >= 0 && m.wrap_objects[static_cast<std::size_t>(n.wrap_object)].shape != WrapShape::sphere;
            double l0;
            const PathState state = path_state(m, d, mu.path, q, l0);
            for (int c : {pe, se, ar}) {
              Eigen::VectorXd qp = q, qm = q;
              qp[c] += h, qm[c] -= h;
              double lp, lm;
              forward_kinematics(m, d, qp);
              const PathState sp = path_state(m, d, mu.path, qp, lp);
              forward_kinematics(m, d, qm);
              const PathState sm = path_state(m, d, mu.path, qm, lm);
              if (!(sp == state) || !(sm == state)) {   // a discrete choice changes inside the stencil
                ++skipped;
                continue;
              }
              const double e = std::abs((lp - lm) / (2 * h) - dl[c]);
              if (e > worst) worst = e, worst_at = mu.name + " PE " + std::to_string(p) + " SE " + std::to_string(s) + " AR " + std::to_string(a);
              ++checked;
              checked_cylinder_or_ellipsoid += curved;
            }
          }
        }
    std::printf("%s: %d moment arms (%d over cylinders/ellipsoids), largest difference from central differences %.3g m/rad "
                "(%s); %d stencils skipped where a discrete choice changes inside\n",
                file, checked, checked_cylinder_or_ellipsoid, worst, worst_at.c_str(), skipped);
    EXPECT_GT(checked, 1000);
    EXPECT_GT(checked_cylinder_or_ellipsoid, 300);
    EXPECT_LT(skipped, checked / 10);
    EXPECT_LT(worst, 1e-6) << file << " at " << worst_at;
  }
}
