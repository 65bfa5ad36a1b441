// Musculoskeletal core hot paths: forward kinematics, and lengths + moment arms of muscles at one pose.
// Targets (issue: model core 1/2): all 22 muscles of the scaled shoulder model ≤ 20 µs; the 8 rotator-cuff
// elements of the generic model ≤ 10 µs. Run: build/bench/model_bench
#include <benchmark/benchmark.h>

#include <algorithm>
#include <map>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/model/wrapping.hpp"

#include "allocation_counter.hpp"

using namespace cuffwatch::model;

namespace {

const Model& gait1018() {
  static const Model m = read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/opensim-reference/gait1018/walk_gait1018_subject01.osim");
  return m;
}

void BM_Gait1018ForwardKinematics(benchmark::State& state) {
  const Model& m = gait1018();
  Data d(m);
  const Eigen::VectorXd q = m.default_coordinates().array() + 0.1;
  for (auto _ : state) {
    forward_kinematics(m, d, q);
    benchmark::DoNotOptimize(d.body_pose.data());
  }
}
BENCHMARK(BM_Gait1018ForwardKinematics)->Unit(benchmark::kMicrosecond);

// The timed loop every path benchmark shares: kinematics once, then each listed muscle's length (and, when
// asked, its moment arms) at pose q.
void time_paths(benchmark::State& state, const Model& m, const Eigen::VectorXd& q, const std::vector<int>& muscles, bool moment_arms) {
  Data d(m);
  Eigen::VectorXd dl(q.size());
  timed(state, [&] {
    forward_kinematics(m, d, q);
    double total = 0;
    for (int i : muscles) {
      const auto& path = m.muscles[static_cast<std::size_t>(i)].path;
      total += moment_arms ? path_length_derivative(m, d, path, q, dl) : path_length(m, d, path, q);
    }
    benchmark::DoNotOptimize(total);
  });
  state.counters["muscles"] = static_cast<double>(muscles.size());
}

std::vector<int> all_muscles(const Model& m) {
  std::vector<int> all(m.muscles.size());
  for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int>(i);
  return all;
}

void BM_Gait1018LengthsAndMomentArms(benchmark::State& state) {
  const Model& m = gait1018();
  time_paths(state, m, m.default_coordinates().array() + 0.1, all_muscles(m), true);
}
BENCHMARK(BM_Gait1018LengthsAndMomentArms)->Unit(benchmark::kMicrosecond);

const Model& shoulder(const char* file) {
  static std::map<std::string, Model> cache;
  auto it = cache.find(file);
  if (it == cache.end()) it = cache.emplace(file, read_osim_file(std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/" + file)).first;
  return it->second;
}

Eigen::VectorXd abducted(const Model& m) {
  Eigen::VectorXd q = m.default_coordinates();
  q[m.coordinate_index("plane_elv")] = 0.5;
  q[m.coordinate_index("shoulder_elv")] = 0.9;
  q[m.coordinate_index("axial_rot")] = 0.2;
  return q;
}

// The eight rotator-cuff elements, in the vocabulary of the strain maps.
std::vector<int> rotator_cuff(const Model& m) {
  std::vector<int> cuff;
  for (const char* n : {"Supraspinatus_A", "Supraspinatus_P", "Infraspinatus_S", "Infraspinatus_I", "TeresMinor", "Subscapularis_S",
                        "Subscapularis_M", "Subscapularis_I"})
    cuff.push_back(m.muscle_index(n));
  return cuff;
}

void BM_ScaledShoulder22LengthsAndMomentArms(benchmark::State& state) {
  const Model& m = shoulder("right_arm_GH_full_scaled_preservingMass_muscles.osim");
  time_paths(state, m, abducted(m), all_muscles(m), true);
}
BENCHMARK(BM_ScaledShoulder22LengthsAndMomentArms)->Unit(benchmark::kMicrosecond);

void BM_GenericRotatorCuff8LengthsAndMomentArms(benchmark::State& state) {
  const Model& m = shoulder("ThoracoscapularShoulderModel.osim");
  time_paths(state, m, abducted(m), rotator_cuff(m), true);
}
BENCHMARK(BM_GenericRotatorCuff8LengthsAndMomentArms)->Unit(benchmark::kMicrosecond);

void BM_GenericRotatorCuff8LengthsOnly(benchmark::State& state) {
  const Model& m = shoulder("ThoracoscapularShoulderModel.osim");
  time_paths(state, m, abducted(m), rotator_cuff(m), false);
}
BENCHMARK(BM_GenericRotatorCuff8LengthsOnly)->Unit(benchmark::kMicrosecond);

// One ellipsoid wrap alone: the generic model's Infraspinatus_S over `hheadInfra`, with the segment ends it sees in
// the last pass at the benchmark pose (its own path point and the Infra cylinder's tangent point, in the wrap frame).
// Arg 0: OpenSim's hybrid method as the model asks, whose fan solves 298 closest points; arg 1: the midpoint method on
// the same segment, which has no fan. Their difference is what one fan costs: the floor docs/performance.md names
// for the path benchmarks above (two fans among the 8 cuff elements at this pose, five among the 22 scaled muscles).
struct EllipsoidSegment {
  const WrapObject* object = nullptr;
  PathWrap wrap;
  Vec3 p1, p2;
};
EllipsoidSegment infraspinatus_ellipsoid_segment() {
  const Model& m = shoulder("ThoracoscapularShoulderModel.osim");
  Data d(m);
  const Eigen::VectorXd q = abducted(m);
  forward_kinematics(m, d, q);
  const GeometryPath& path = m.muscles[static_cast<std::size_t>(m.muscle_index("Infraspinatus_S"))].path;
  std::vector<PathNode> nodes;
  compute_path(m, d, path, q, nodes);
  for (std::size_t a = 0; a + 3 < nodes.size(); ++a) {
    const int wo = nodes[a + 1].wrap_object;
    if (wo < 0 || nodes[a + 2].wrap_object != wo || m.wrap_objects[static_cast<std::size_t>(wo)].shape != WrapShape::ellipsoid) continue;
    EllipsoidSegment seg;
    seg.object = &m.wrap_objects[static_cast<std::size_t>(wo)];
    seg.wrap = path.wraps[static_cast<std::size_t>(nodes[a + 1].wrap)];
    const Transform wrap_ground = (d.body_pose[static_cast<std::size_t>(seg.object->body)] * seg.object->pose).inverse();
    seg.p1 = wrap_ground * nodes[a].ground;
    seg.p2 = wrap_ground * nodes[a + 3].ground;
    return seg;
  }
  throw std::runtime_error("Infraspinatus_S does not wrap an ellipsoid at the benchmark pose");
}

template <typename S>
void BM_InfraspinatusEllipsoidWrap(benchmark::State& state) {
  EllipsoidSegment seg = infraspinatus_ellipsoid_segment();
  if (state.range(0) == 1) seg.wrap.method = "midpoint";
  WrapVec3<S> p1, p2;
  for (int i = 0; i < 3; ++i) {
    if constexpr (std::is_same_v<S, double>) {
      p1[i] = seg.p1[i], p2[i] = seg.p2[i];
    } else {
      p1[i] = S(seg.p1[i], 6, i), p2[i] = S(seg.p2[i], 6, 3 + i);   // seeded on the six inputs, as the paths seed them
    }
  }
  for (auto _ : state) {
    const BasicWrapResult<S> r = wrap_ellipsoid<S>(*seg.object, seg.wrap, p1, p2);
    benchmark::DoNotOptimize(r.length);
  }
  state.SetLabel(state.range(0) == 0 ? "hybrid (fan)" : "midpoint (no fan)");
}
BENCHMARK(BM_InfraspinatusEllipsoidWrap<double>)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_InfraspinatusEllipsoidWrap<WrapDual>)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
