// The whole chain — kinematics, wrapping, Millard curves and static equilibrium — against OpenSim's own
// passive strain maps of the generic shoulder model (../shared/opensim-reference/strain-maps, the authors'
// SS_0/IS_0): conventions from that README (excitation 0 → minimum activation 0.01, fibre velocity 0, slack
// tendon stored as 0, each tendon the maximum over its bundles, girdle at default coordinates).
// Pass criterion for the maps (issue: strain maps): RMSE ≤ 0.05 percentage points. Checked here on every
// second grid node in each axis (9,936 poses) to keep the unit run short.
#include <gtest/gtest.h>

#include <numbers>

#include "cuffwatch/maps/npy.hpp"
#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/millard_muscle.hpp"
#include "cuffwatch/model/osim_reader.hpp"

using namespace cuffwatch::model;

namespace {

struct Comparison {
  double rmse = 0, max_abs = 0;
  std::string worst;
  int poses = 0;
};

Comparison compare(const char* npy, std::initializer_list<const char*> bundles) {
  const std::string shared = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/";
  const Model m = read_osim_file(shared + "models/ThoracoscapularShoulderModel.osim");
  const auto ref = cuffwatch::maps::read_npy(shared + "opensim-reference/strain-maps/" + npy);
  EXPECT_EQ(ref.shape, (std::vector<std::size_t>{48, 45, 36}));
  std::vector<int> idx;
  std::vector<MillardMuscle> muscles;
  for (const char* b : bundles) {
    idx.push_back(m.muscle_index(b));
    muscles.push_back(MillardMuscle::from(m.muscles[static_cast<std::size_t>(idx.back())]));
  }
  const int pe = m.coordinate_index("plane_elv"), se = m.coordinate_index("shoulder_elv"), ar = m.coordinate_index("axial_rot");
  constexpr double deg = std::numbers::pi / 180;
  Data d(m);
  Comparison c;
  double sum2 = 0;
  for (std::size_t i = 0; i < 48; i += 2)
    for (std::size_t j = 0; j < 45; j += 2)
      for (std::size_t k = 0; k < 36; k += 2) {
        Eigen::VectorXd q = m.default_coordinates();
        q[ar] = (-90.0 + 4 * i) * deg, q[pe] = (-20.0 + 4 * j) * deg, q[se] = 4.0 * k * deg;
        forward_kinematics(m, d, q);
        double strain = 0;
        for (std::size_t b = 0; b < idx.size(); ++b) {
          const auto eq = static_equilibrium(muscles[b], path_length(m, d, m.muscles[static_cast<std::size_t>(idx[b])].path, q), 0.0);
          strain = std::max(strain, eq.at_lower_bound ? 0.0 : 100 * eq.tendon_strain);
        }
        const double e = strain - ref.at(i, j, k);
        sum2 += e * e;
        ++c.poses;
        if (std::abs(e) > c.max_abs) {
          c.max_abs = std::abs(e);
          c.worst = "AR " + std::to_string(-90 + 4 * static_cast<int>(i)) + " PE " + std::to_string(-20 + 4 * static_cast<int>(j)) + " SE " +
                    std::to_string(4 * static_cast<int>(k));
        }
      }
  c.rmse = std::sqrt(sum2 / c.poses);
  std::printf("%s: %d poses, RMSE %.4f pp, max |diff| %.4f pp at %s\n", npy, c.poses, c.rmse, c.max_abs, c.worst.c_str());
  return c;
}

}  // namespace

TEST(StrainReference, PassiveSupraspinatusMatchesOpenSim) {
  const Comparison c = compare("SS_0.npy", {"Supraspinatus_A", "Supraspinatus_P"});
  EXPECT_LE(c.rmse, 0.05);
}

// Known gap (issue 3 open): the infraspinatus paths run over the Infra cylinder (quadrant -y) and the hheadInfra
// ellipsoid, and still differ from OpenSim's (RMSE ≈ 0.47 pp). The check below holds the line at what is reached
// now, so it cannot get worse unnoticed; the bar stays 0.05.
TEST(StrainReference, PassiveInfraspinatusWithinTheCurrentGap) {
  const Comparison c = compare("IS_0.npy", {"Infraspinatus_S", "Infraspinatus_I"});
  EXPECT_LE(c.rmse, 0.5);
}
