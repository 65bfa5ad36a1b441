// Static equilibria started from a muscle's table of roots (EquilibriumStarts: what live strain and the strain maps
// solve with) against OpenSim's cold start: the same root and flags for every element of the generic rotator cuff,
// from below slack to beyond the shoulder grid's longest paths and over the whole activation range; fewer Newton
// iterations; and a solve without a table, or outside it, is the cold start's bit for bit.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "cuffwatch/model/millard_muscle.hpp"
#include "cuffwatch/model/osim_reader.hpp"

using namespace cuffwatch::model;

namespace {

const Model& generic_model() {
  static const Model m = read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/ThoracoscapularShoulderModel.osim");
  return m;
}

MillardMuscle cuff_muscle(const char* name) {
  const Model& m = generic_model();
  return MillardMuscle::from(m.muscles[static_cast<std::size_t>(m.muscle_index(name))]);
}

void expect_bitwise_equal(const MuscleEquilibrium& a, const MuscleEquilibrium& b) {
  EXPECT_EQ(a.fiber_length, b.fiber_length);
  EXPECT_EQ(a.tendon_strain, b.tendon_strain);
  EXPECT_EQ(a.tendon_force, b.tendon_force);
  EXPECT_EQ(a.residual, b.residual);
  EXPECT_EQ(a.at_lower_bound, b.at_lower_bound);
  EXPECT_EQ(a.converged, b.converged);
  EXPECT_EQ(a.iterations, b.iterations);
}

}  // namespace

TEST(MillardEquilibriumStarts, SameRootAndFlagsAsTheColdStartAcrossTheCuff) {
  int table_iterations = 0, cold_iterations = 0, solves = 0, slack = 0;
  double worst_pp = 0;
  for (const char* name : {"Supraspinatus_A", "Supraspinatus_P", "Infraspinatus_S", "Infraspinatus_I", "TeresMinor",
                           "Subscapularis_S", "Subscapularis_M", "Subscapularis_I"}) {
    const MillardMuscle m = cuff_muscle(name);
    const EquilibriumStarts starts(m);
    // Path lengths from below slack (0.3 optimal fibre lengths past the slack length: the fibre at its minimum) to
    // l_TS + 2.6·l_opt (past the table's end, and past the standard grid's longest path of every element).
    const double lo = m.tendon_slack_length + 0.3 * m.optimal_fiber_length, hi = m.tendon_slack_length + 2.6 * m.optimal_fiber_length;
    for (double a : {0.0, 0.01, 0.03, 0.1, 0.25, 0.5, 0.8, 1.0})
      for (int i = 0; i <= 1500; ++i) {
        const double l_mt = lo + (hi - lo) * i / 1500.0;
        const MuscleEquilibrium cold = static_equilibrium(m, l_mt, a), table = static_equilibrium(m, starts, l_mt, a);
        ASSERT_EQ(table.at_lower_bound, cold.at_lower_bound) << name << " l_mt " << l_mt << " a " << a;
        ASSERT_EQ(table.converged, cold.converged) << name << " l_mt " << l_mt << " a " << a;
        // Strain as the maps store it (percent, slack and negative as 0).
        auto pp = [](const MuscleEquilibrium& e) { return e.at_lower_bound ? 0.0 : std::max(0.0, 100 * e.tendon_strain); };
        worst_pp = std::max(worst_pp, std::abs(pp(table) - pp(cold)));
        EXPECT_NEAR(table.fiber_length, cold.fiber_length, 1e-12 * cold.fiber_length) << name << " l_mt " << l_mt << " a " << a;
        table_iterations += table.iterations, cold_iterations += cold.iterations, ++solves, slack += cold.at_lower_bound;
      }
  }
  EXPECT_LE(worst_pp, 1e-11);
  EXPECT_GT(slack, 0);                              // the sweep reaches the slack-tendon branch
  EXPECT_LT(table_iterations, cold_iterations / 2);  // the point of the table
  std::printf("%d solves (%d slack): strain within %.2g pp of the cold start; Newton iterations %.2f per solve (cold %.2f)\n", solves,
              slack, worst_pp, static_cast<double>(table_iterations) / solves, static_cast<double>(cold_iterations) / solves);
}

TEST(MillardEquilibriumStarts, WithoutATableOrOutsideItTheSolveIsTheColdStarts) {
  const MillardMuscle m = cuff_muscle("Supraspinatus_A");
  const EquilibriumStarts none, starts(m);
  for (double l_mt : {0.9 * m.tendon_slack_length + 0.4 * m.optimal_fiber_length, m.tendon_slack_length + m.optimal_fiber_length,
                      m.tendon_slack_length + 3.0 * m.optimal_fiber_length})
    expect_bitwise_equal(static_equilibrium(m, none, l_mt, 0.2), static_equilibrium(m, l_mt, 0.2));
  // Below slack and past the table's end (l_TS + 2.5·l_opt) the table has no start.
  EXPECT_TRUE(std::isnan(starts.start(m.tendon_slack_length + 0.3 * m.optimal_fiber_length, 0.2)));
  EXPECT_TRUE(std::isnan(starts.start(m.tendon_slack_length + 2.6 * m.optimal_fiber_length, 0.2)));
  EXPECT_FALSE(std::isnan(starts.start(m.tendon_slack_length + m.optimal_fiber_length, 0.2)));
  for (double l_mt : {m.tendon_slack_length + 0.3 * m.optimal_fiber_length, m.tendon_slack_length + 2.6 * m.optimal_fiber_length})
    expect_bitwise_equal(static_equilibrium(m, starts, l_mt, 0.2), static_equilibrium(m, l_mt, 0.2));
}
