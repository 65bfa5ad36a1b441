// A muscle's path at a pose, as OpenSim's GeometryPath builds it: active points, then every PathWrap
// applied over its range, iterated when several wraps interact.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <new>
#include <type_traits>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/common/error.hpp"
#include "cuffwatch/model/wrapping.hpp"

namespace cuffwatch::model {

namespace {

void remove_wrap_nodes(std::vector<PathNode>& nodes, int wrap) {
  std::erase_if(nodes, [&](const PathNode& n) { return n.wrap == wrap; });
}

int node_of_point(const std::vector<PathNode>& nodes, int point) {
  for (std::size_t i = 0; i < nodes.size(); ++i)
    if (nodes[i].point == point) return static_cast<int>(i);
  return -1;
}

int parent_body(const Model& model, int body) {
  return model.joints[static_cast<std::size_t>(model.bodies[static_cast<std::size_t>(body)].parent_joint)].parent_body;
}

int body_depth(const Model& model, int body) {
  int depth = 0;
  for (; body != 0; body = parent_body(model, body)) ++depth;
  return depth;
}

// The deepest body that every body of the path (its points', inactive ones included, and its wrap objects') lies
// on or below. The coordinates of the joints above it move the whole path as one rigid body, which changes neither
// its length nor where it wraps: their columns of dl/dq are zero (the full chain rule gave rounding, ≤ 1e-14), so
// the point Jacobians need not walk those joints. A property of the path alone, the same at every pose.
int path_common_ancestor(const Model& model, const GeometryPath& path) {
  int ancestor = -1, ancestor_depth = 0;
  auto meet = [&](int body) {
    if (ancestor < 0) {
      ancestor = body, ancestor_depth = body_depth(model, body);
      return;
    }
    int depth = body_depth(model, body);
    for (; depth > ancestor_depth; --depth) body = parent_body(model, body);
    for (; ancestor_depth > depth; --ancestor_depth) ancestor = parent_body(model, ancestor);
    while (body != ancestor) body = parent_body(model, body), ancestor = parent_body(model, ancestor), --ancestor_depth;
  };
  int previous = -1;   // neighbouring points mostly share a body
  for (const PathPoint& p : path.points)
    if (p.body != previous) meet(previous = p.body);
  for (const PathWrap& w : path.wraps) meet(model.wrap_objects[static_cast<std::size_t>(w.wrap_object)].body);
  return ancestor < 0 ? 0 : ancestor;
}

}  // namespace

// (The columns, model.hpp: a few steps up the tree per body. Data holds those of the model's muscles.)
PathColumns path_columns(const Model& model, const GeometryPath& path) {
  PathColumns pc;
  pc.stop_body = path_common_ancestor(model, path);
  auto walk = [&](int body) {
    for (int b = body; b != pc.stop_body; b = parent_body(model, b))
      for (int c : model.joints[static_cast<std::size_t>(model.bodies[static_cast<std::size_t>(b)].parent_joint)].coordinates) pc.add(c);
  };
  int previous = -1;
  for (const PathPoint& p : path.points) {
    if (p.body != previous) walk(previous = p.body);
    if (p.kind != PathPointKind::moving) continue;
    for (std::size_t k = 0; k < 3; ++k)
      if (p.moving_location[k] && p.moving_coordinate[k] >= 0) pc.add(p.moving_coordinate[k]);
  }
  for (const PathWrap& w : path.wraps) walk(model.wrap_objects[static_cast<std::size_t>(w.wrap_object)].body);
  return pc;
}

namespace {

// The path's columns: those Data found when it was made, when `path` is muscle i's own path of the model Data was
// made from (told by its address); otherwise found now into `scratch`.
const PathColumns& columns_of(const Model& model, const Data& data, const GeometryPath& path, PathColumns& scratch) {
  const std::size_t n = model.muscles.size();
  if (n > 0 && data.columns_muscles == model.muscles.data() && data.muscle_path_columns.size() == n) {
    const auto offset = reinterpret_cast<std::uintptr_t>(&path) - reinterpret_cast<std::uintptr_t>(&model.muscles.front().path);
    const std::size_t i = offset / sizeof(Muscle);
    if (offset % sizeof(Muscle) == 0 && i < n && &model.muscles[i].path == &path) return data.muscle_path_columns[i];
  }
  scratch = path_columns(model, path);
  return scratch;
}

// Calls f(c) for each column of `pc` (all nq of them when it could not list them).
template <typename F>
void for_each_column(const PathColumns& pc, Eigen::Index nq, F&& f) {
  if (pc.count < 0) {
    for (Eigen::Index c = 0; c < nq; ++c) f(c);
    return;
  }
  for (int k = 0; k < pc.count; ++k) f(static_cast<Eigen::Index>(pc.index[static_cast<std::size_t>(k)]));
}

}  // namespace

double path_nodes_length(const std::vector<PathNode>& nodes) {
  double length = 0.0;
  for (std::size_t k = 0; k + 1 < nodes.size(); ++k) {
    const PathNode &a = nodes[k], &b = nodes[k + 1];
    length += a.wrap_object >= 0 && a.wrap_object == b.wrap_object ? b.wrap_length : (b.ground - a.ground).norm();
  }
  return length;
}

namespace {

using Jacobian = Eigen::Matrix<double, 3, Eigen::Dynamic>;

// Derivative mode: the wrap chosen for a segment is evaluated once more with dual numbers, and the chain rule
// carries d/dq from the segment's end nodes through the wrap to the tangent points and the surface length. A
// tangent point moves with its wrap body and with the wrap's inputs: J_t = J_fixed(t) + R·dt/dq, where the inputs
// (x1, x2: the end nodes in the wrap frame) move by dx/dq = Rᵀ(J_node − J_fixed(node)). Two ways, by the duals' width:
// - N = 6 (WrapDual): seeded on the six inputs themselves; the chain rule is taken after the wrap, column by column
//   (differentiate_wrap). For paths with more columns than a narrow dual holds, or unlisted ones.
// - N = kNarrowDual: seeded with dx/dq of the path's columns (PathColumns; the lanes past them zero), so the wrap's
//   dual arithmetic is N wide and its derivatives are d/dq already. The rotator cuff's paths have the three
//   glenohumeral columns, the scapula's muscles four; most other shoulder paths have 7 or 9, and in every wrapped
//   segment of theirs each column moves an end relative to the wrap: those stay six wide.
// Four lanes: as fast as three on the cuff, and the scapula's paths take them too.
constexpr int kNarrowDual = 4;
template <int N>
using Dual = WrapDualN<N>;

// The columns' dx/dq of one end node, into `seed` (lane k: column k of `columns`; the lanes past them zero).
// `fixed`: d/dq of the node's ground point held in the wrap body (without it: the wrap body does not move).
// (`lanes`: the node Jacobians hold column k of `columns` in their column k, build_path's lanes.)
template <int N>
void seed_columns(const Jacobian& node, const Jacobian& fixed, const Mat3& Rt, const PathColumns& columns,
                  Eigen::Matrix<double, 3, N>& seed) {
  seed.setZero();
  for (int k = 0; k < columns.count; ++k) {
    const auto c = static_cast<Eigen::Index>(columns.index[static_cast<std::size_t>(k)]);
    seed.col(k) = Rt.lazyProduct(Vec3(node.col(c) - fixed.col(c)));
  }
}
template <int N>
void seed_columns(const Jacobian& node, const Mat3& Rt, const PathColumns& columns, bool lanes, Eigen::Matrix<double, 3, N>& seed) {
  seed.setZero();
  for (int k = 0; k < columns.count; ++k)
    seed.col(k) = Rt.lazyProduct(node.col(lanes ? k : static_cast<Eigen::Index>(columns.index[static_cast<std::size_t>(k)])));
}

// The coordinate maps of the columns whose joints lie between a wrap body and columns.stop_body (lane k: column
// k's map, null where its joint is not on that chain): found once per wrap, for all its candidates' ends. Needs
// coordinate_motion_ready (so no coordinate is shared between joints: each lane meets one map at most).
template <int N>
using ColumnMaps = std::array<const Eigen::Matrix<double, 3, 4>*, static_cast<std::size_t>(N)>;
template <int N>
ColumnMaps<N> body_column_maps(const Model& model, const Data& d, int body, const PathColumns& columns) {
  ColumnMaps<N> maps{};
  for (int b = body; b != columns.stop_body && b != 0;) {
    const Joint& j = model.joints[static_cast<std::size_t>(model.bodies[static_cast<std::size_t>(b)].parent_joint)];
    for (int c : j.coordinates) {
      int k = 0;
      while (k < columns.count && columns.index[static_cast<std::size_t>(k)] != c) ++k;
      if (k < columns.count) maps[static_cast<std::size_t>(k)] = &d.coordinate_motion[static_cast<std::size_t>(c)];
    }
    b = j.parent_body;
  }
  return maps;
}

// One lane of a point's Jacobian held in a body, from the lane's map (null: its joint is not on the body's chain),
// as body_point_jacobians finds it (the same sums: a map's product added to the zero it starts from).
inline Vec3 fixed_lane(const Eigen::Matrix<double, 3, 4>* m, const Vec3& point) {
  Vec3 fixed = Vec3::Zero();
  if (m)
    for (int r = 0; r < 3; ++r) fixed[r] += (*m)(r, 0) * point[0] + (*m)(r, 1) * point[1] + (*m)(r, 2) * point[2] + (*m)(r, 3);
  return fixed;
}

// seed_columns with J_fixed of `point` held in the wrap body found lane by lane from its maps, without a 3 × nq
// Jacobian to zero and fill for the few columns read.
template <int N>
void seed_moving_columns(const ColumnMaps<N>& maps, const Vec3& point, const Jacobian& node, const Mat3& Rt,
                         const PathColumns& columns, bool lanes, Eigen::Matrix<double, 3, N>& seed) {
  seed.setZero();
  for (int k = 0; k < columns.count; ++k) {
    const Vec3 fixed = fixed_lane(maps[static_cast<std::size_t>(k)], point);
    seed.col(k) = Rt.lazyProduct(Vec3(node.col(lanes ? k : static_cast<Eigen::Index>(columns.index[static_cast<std::size_t>(k)])) - fixed));
  }
}

// The wrap of one segment (ends n1, n2; x1, x2 in the wrap frame), with dual numbers seeded as above. `maps`: the
// wrap body's (body_column_maps) when coordinate_motion_ready for it, else null (the same for every candidate of a
// wrap: the caller finds them once).
template <int N>
BasicWrapResult<Dual<N>> wrap_segment_with_derivatives(const Model& model, Data& d, const WrapObject& wo, const PathWrap& pw,
                                                       const PathNode& n1, const PathNode& n2, const Vec3& x1, const Vec3& x2,
                                                       const Transform& ground_wrap, const Eigen::VectorXd& q,
                                                       const PathColumns& columns, const ColumnMaps<N>* maps, bool lanes,
                                                       bool single_wrap) {
  WrapVec3<Dual<N>> p1, p2;
  if constexpr (N == 6) {
    for (int i = 0; i < 3; ++i) {
      p1[i] = Dual<N>(x1[i], 6, i);
      p2[i] = Dual<N>(x2[i], 6, 3 + i);
    }
  } else {
    // The end nodes' motion with the wrap body (one walk for both), then relative to it in the wrap frame. A wrap
    // on the paths' common ancestor does not move with their columns (body_point_jacobian's zero): no walk.
    const Jacobian& node1 = d.node_jacobians[static_cast<std::size_t>(n1.slot)];
    const Jacobian& node2 = d.node_jacobians[static_cast<std::size_t>(n2.slot)];
    const Mat3 Rt = ground_wrap.linear().transpose();
    Eigen::Matrix<double, 3, N> s1, s2;
    if (wo.body == columns.stop_body) {
      seed_columns<N>(node1, Rt, columns, lanes, s1);
      seed_columns<N>(node2, Rt, columns, lanes, s2);
    } else if (maps) {
      seed_moving_columns<N>(*maps, n1.ground, node1, Rt, columns, lanes, s1);
      seed_moving_columns<N>(*maps, n2.ground, node2, Rt, columns, lanes, s2);
    } else {   // (never with lanes: they need the maps)
      Jacobian& fixed1 = d.point_jacobian_a;
      Jacobian& fixed2 = d.point_jacobian_b;
      const std::array<Vec3, 2> fixed_points{n1.ground, n2.ground};
      const std::array<Jacobian*, 2> fixed_out{&fixed1, &fixed2};
      body_point_jacobians(model, d, wo.body, fixed_points.data(), 2, q, fixed_out.data(), columns.stop_body);
      seed_columns<N>(node1, fixed1, Rt, columns, s1);
      seed_columns<N>(node2, fixed2, Rt, columns, s2);
    }
    for (int i = 0; i < 3; ++i) {
      p1[i] = Dual<N>(x1[i], s1.row(i).transpose());
      p2[i] = Dual<N>(x2[i], s2.row(i).transpose());
    }
  }
  return wrap_segment<Dual<N>>(wo, pw, p1, p2, single_wrap);
}

template <int N>
WrapResult values_of(const BasicWrapResult<Dual<N>>& w) {
  WrapResult v;
  v.code = w.code, v.valid = w.valid, v.discrete = w.discrete;
  v.length = w.length.value();
  for (int i = 0; i < 3; ++i) v.r1[i] = w.r1[i].value(), v.r2[i] = w.r2[i].value();
  return v;
}

// The chain rule through one wrap: a tangent point t moves with its wrap body and with the wrap's inputs, J_t =
// J_fixed(t) + R·∂r/∂x·Rᵀ·(J_end − J_fixed(end)) for the two end nodes (x the ends in the wrap frame, R the wrap
// frame in ground), and the surface length by ∂L/∂x·Rᵀ·(…). Column by column in the wrap frame: a path has only a
// few columns (PathColumns), for which that is cheaper than forming the ground-frame blocks R·∂r/∂x·Rᵀ first.
// Columns where neither end moves relative to the wrap body add nothing.
// With narrow duals the wrap's derivatives are d/dq of the columns already: J_t = J_fixed(t) + R·dr/dq.
// `columns_only`: the Jacobians and the arc gradient zeroed in the path's columns alone (body_point_jacobians' `read`).
// `body_ready`: coordinate_motion_ready for the wrap body (build_path's `maps_ready`). `lanes` (narrow duals): the
// Jacobians and the arc gradient lane by lane (build_path's lanes), J_fixed(t) from `maps` (the wrap body's, null
// on the stop body).
template <int N>
void differentiate_wrap(const Model& model, Data& d, const WrapObject& wo, const BasicWrapResult<Dual<N>>& wr,
                        const Transform& ground_wrap, const PathNode& n1, const PathNode& n2, const Eigen::VectorXd& q, PathNode& t1,
                        PathNode& t2, int wrap_index, const PathColumns& columns, bool columns_only, bool body_ready,
                        const ColumnMaps<N>* maps, bool lanes) {
  const PathColumns* read = columns_only ? &columns : nullptr;
  const auto fixed_jacobians = [&](const Vec3* points, int count, Jacobian* const* out) {
    if (body_ready)
      body_point_jacobians_by_maps(model, d, wo.body, points, count, out, columns.stop_body, read);
    else
      body_point_jacobians(model, d, wo.body, points, count, q, out, columns.stop_body, read);
  };
  const Mat3 R = ground_wrap.linear();
  Jacobian& j1 = d.node_jacobians[static_cast<std::size_t>(t1.slot)];
  Jacobian& j2 = d.node_jacobians[static_cast<std::size_t>(t2.slot)];
  Eigen::RowVectorXd& arc = d.arc_gradients[static_cast<std::size_t>(wrap_index)];
  if constexpr (N != 6) {
    if (lanes) {   // (every lane written: nothing to zero first)
      for (int k = 0; k < columns.count; ++k) {
        const auto* m = maps ? (*maps)[static_cast<std::size_t>(k)] : nullptr;
        const Vec3 dr1(wr.r1[0].derivatives()[k], wr.r1[1].derivatives()[k], wr.r1[2].derivatives()[k]);
        const Vec3 dr2(wr.r2[0].derivatives()[k], wr.r2[1].derivatives()[k], wr.r2[2].derivatives()[k]);
        j1.col(k) = fixed_lane(m, t1.ground);
        j2.col(k) = fixed_lane(m, t2.ground);
        j1.col(k) += R.lazyProduct(dr1);
        j2.col(k) += R.lazyProduct(dr2);
        arc[k] = wr.length.derivatives()[k];
      }
      return;
    }
  }
  if (columns_only && columns.count >= 0)
    for (int k = 0; k < columns.count; ++k) arc[columns.index[static_cast<std::size_t>(k)]] = 0.0;
  else
    arc.setZero();
  if constexpr (N != 6) {
    const std::array<Vec3, 2> fixed_points{t1.ground, t2.ground};
    const std::array<Jacobian*, 2> fixed_out{&j1, &j2};
    fixed_jacobians(fixed_points.data(), 2, fixed_out.data());
    for (int k = 0; k < columns.count; ++k) {
      const auto c = static_cast<Eigen::Index>(columns.index[static_cast<std::size_t>(k)]);
      const Vec3 dr1(wr.r1[0].derivatives()[k], wr.r1[1].derivatives()[k], wr.r1[2].derivatives()[k]);
      const Vec3 dr2(wr.r2[0].derivatives()[k], wr.r2[1].derivatives()[k], wr.r2[2].derivatives()[k]);
      j1.col(c) += R.lazyProduct(dr1);
      j2.col(c) += R.lazyProduct(dr2);
      arc[c] = wr.length.derivatives()[k];
    }
  } else {
    const Mat3 Rt = R.transpose();
    const auto nq = static_cast<Eigen::Index>(q.size());
    Eigen::Matrix<double, 3, 6> dr1, dr2;
    for (int i = 0; i < 3; ++i) dr1.row(i) = wr.r1[i].derivatives().transpose(), dr2.row(i) = wr.r2[i].derivatives().transpose();
    const Eigen::Matrix<double, 6, 1> dlen = wr.length.derivatives();
    // Column by column with fixed-size temporaries, so that nothing here touches the heap (live ticks call this).
    Jacobian& rel1 = d.point_jacobian_a;
    Jacobian& rel2 = d.point_jacobian_b;
    const Jacobian& node1 = d.node_jacobians[static_cast<std::size_t>(n1.slot)];
    const Jacobian& node2 = d.node_jacobians[static_cast<std::size_t>(n2.slot)];
    // The four points' motion with the wrap body (end nodes held in it, then the tangent points), in one walk.
    const std::array<Vec3, 4> fixed_points{n1.ground, n2.ground, t1.ground, t2.ground};
    const std::array<Jacobian*, 4> fixed_out{&rel1, &rel2, &j1, &j2};
    fixed_jacobians(fixed_points.data(), 4, fixed_out.data());
    for_each_column(columns, nq, [&](Eigen::Index c) {
      const Vec3 in1 = node1.col(c) - rel1.col(c), in2 = node2.col(c) - rel2.col(c);   // d(segment ends)/dq_c, relative
      if (in1.isZero(0.0) && in2.isZero(0.0)) return;
      Eigen::Matrix<double, 6, 1> x;   // the same, in the wrap frame: d(x1, x2)/dq_c
      x.head<3>() = Rt.lazyProduct(in1);
      x.tail<3>() = Rt.lazyProduct(in2);
      // (Coefficient-wise products: small enough to inline, where Eigen's general product would be a call.)
      j1.col(c) += R.lazyProduct(Vec3(dr1.lazyProduct(x)));
      j2.col(c) += R.lazyProduct(Vec3(dr2.lazyProduct(x)));
      arc[c] = dlen.dot(x);
    });
  }
}

// Room for one result made in place by a call (`make`): no default result first (49 doubles zeroed) and no copy
// of one (a wrap's candidates are several, its passes a few). Holds a trivially destructible result.
template <typename T>
class ResultSlot {
  static_assert(std::is_trivially_destructible_v<T>);
  alignas(T) unsigned char bytes_[sizeof(T)];

 public:
  template <typename F>
  const T& make(F&& f) {
    return *::new (static_cast<void*>(bytes_)) T(f());   // (a prvalue: constructed in place)
  }
  const T& operator*() const { return *std::launder(reinterpret_cast<const T*>(bytes_)); }
};

// A wrap's frame in ground (and ground in it) at the pose — Data's (Data::wrap_frame) or its own — and its body's
// coordinate maps when derivatives take them.
template <int N>
struct WrapFrame {
  const Transform* ground_wrap = nullptr;
  const Transform* wrap_ground = nullptr;
  Transform own_ground_wrap, own_wrap_ground;
  bool maps_ready = false;   // `maps` taken (derivatives with narrow duals, a wrap body below the columns' stop body)
  ColumnMaps<N> maps;
};

// N: the dual width of derivative mode (above); no duals without `derivatives`. `columns_only`: the Jacobians
// are path_length_derivative's, read in the path's columns alone (body_point_jacobian's `read`). `maps_ready`:
// coordinate_motion_ready for every body of the path (build_path_with_jacobians checks that once).
// `lanes` (narrow duals, columns_only, maps_ready, no moving point): the Jacobians are kept lane by lane — column k
// of `columns` in column k of Data::node_jacobians and arc_gradients — found from each body's maps (body_column_maps)
// with fixed-size lanes and no zeroing, for path_length_derivative alone (the same numbers in other places).
template <int N>
int build_path(const Model& model, const Data& data, const GeometryPath& path, const Eigen::VectorXd& q,
               std::vector<PathNode>& nodes, Data* derivatives, const PathColumns* columns, bool columns_only, bool maps_ready,
               bool lanes) {
  nodes.clear();
  const int stop_body = columns ? columns->stop_body : 0;
  int lanes_body = -1;   // (lanes: the body of body_maps; neighbouring points mostly share one)
  ColumnMaps<N> body_maps{};
  for (std::size_t i = 0; i < path.points.size(); ++i) {
    const PathPoint& p = path.points[i];
    if (!path_point_active(p, q)) continue;
    PathNode n;
    n.body = p.body;
    n.local = path_point_location(p, q);
    n.ground = data.body_pose[p.body] * n.local;
    n.point = static_cast<int>(i);
    if (derivatives) {
      n.slot = static_cast<int>(i);
      Jacobian& j = derivatives->node_jacobians[i];
      if (lanes) {
        if (p.body != lanes_body) lanes_body = p.body, body_maps = body_column_maps<N>(model, *derivatives, p.body, *columns);
        for (int k = 0; k < columns->count; ++k) j.col(k) = fixed_lane(body_maps[static_cast<std::size_t>(k)], n.ground);
        nodes.push_back(n);
        continue;   // (no moving point: lanes are not taken for a path with one)
      }
      if (maps_ready) {
        Jacobian* const out[1] = {&j};
        body_point_jacobians_by_maps(model, data, p.body, &n.ground, 1, out, stop_body, columns_only ? columns : nullptr);
      } else {
        body_point_jacobian(model, data, p.body, n.ground, q, j, stop_body, columns_only ? columns : nullptr);
      }
      add_moving_point_jacobian(data, p, q, j);
    }
    nodes.push_back(n);
  }
  const int wraps = static_cast<int>(path.wraps.size());
  if (wraps == 0) return 0;

  // The order is the list order, except that OpenSim's first-pass rule may swap the first two; and that rule needs
  // only the first two wraps' last results. So no per-call arrays (live strain calls this every tick).
  bool swapped = false;
  std::array<WrapCode, 2> result{WrapCode::no_wrap, WrapCode::no_wrap};
  const int passes = wraps < 2 ? 1 : 8;
  double last = std::numeric_limits<double>::infinity();
  const int points = static_cast<int>(path.points.size());
  // A wrap is a pure function of the nodes it sees, and those change only when another wrap's tangent points do.
  // So a wrap whose neighbours have not changed since it was last solved keeps its nodes (and, with derivatives,
  // its Jacobians and arc gradient, which only it writes): the same numbers, without its second solve. This is
  // what a path with one active wrap among several spends its confirming pass on (an ellipsoid's fan each time).
  // Stamps: when each wrap's nodes last changed, and when each was last solved (kept for the first 16 wraps).
  constexpr int kStamped = 16;
  std::array<int, kStamped> changed_at{}, solved_at{};
  solved_at.fill(-1);
  int clock = 0;
  // (The wraps' frames, WrapFrame, kept for the first kFramed wraps.)
  constexpr int kFramed = 4;
  std::array<WrapFrame<N>, kFramed> frames;
  std::array<bool, kFramed> framed{};
  const auto unchanged_since_solved = [&](int wi) {
    if (wi >= kStamped || solved_at[static_cast<std::size_t>(wi)] < 0) return false;
    for (int j = 0; j < wraps; ++j)
      if (j != wi && (j >= kStamped || changed_at[static_cast<std::size_t>(j)] > solved_at[static_cast<std::size_t>(wi)])) return false;
    return true;
  };

  for (int pass = 0; pass < passes; ++pass) {
    for (int i = 0; i < wraps; ++i) {
      const int wi = swapped && i < 2 ? 1 - i : i;
      const PathWrap& pw = path.wraps[static_cast<std::size_t>(wi)];
      const WrapObject& wo = model.wrap_objects[static_cast<std::size_t>(pw.wrap_object)];
      if (pass > 0 && unchanged_since_solved(wi)) continue;   // (the first-pass rule reads codes from pass 0 only)
      if (i < 2) result[static_cast<std::size_t>(i)] = WrapCode::no_wrap;
      const std::size_t before = nodes.size();
      remove_wrap_nodes(nodes, wi);
      const bool had_nodes = nodes.size() != before;
      ++clock;
      if (wi < kStamped) {
        solved_at[static_cast<std::size_t>(wi)] = clock;
        if (had_nodes) changed_at[static_cast<std::size_t>(wi)] = clock;   // a wrap that stays off changes nothing
      }
      if (!wo.active) continue;
      // The range names path points (1-based, inactive ones included); -1 means the whole path.
      const int first = pw.range_begin < 1 ? 0 : pw.range_begin - 1;
      const int last_point = pw.range_end < 1 ? points - 1 : pw.range_end - 1;
      int start = -1, end = -1;
      for (int p = first; p <= last_point && p < points; ++p) {
        const int n = node_of_point(nodes, p);
        if (n < 0) continue;
        if (start < 0) start = n;
        end = n;
      }
      if (start < 0 || end < 0) return pass + 1;   // no active point in the range: OpenSim stops applying wraps here
      // The wrap's frame and its body's coordinate maps for its candidates' dual seeds: none of this changes while
      // the path is built, so a wrap solved again in a later pass finds them where its first solve left them.
      WrapFrame<N> unkept;
      WrapFrame<N>& frame = wi < kFramed ? frames[static_cast<std::size_t>(wi)] : unkept;
      if (wi >= kFramed || !framed[static_cast<std::size_t>(wi)]) {
        const auto w = static_cast<std::size_t>(pw.wrap_object);
        // (With the maps current, Data's frames of the wrap objects are this pose's: paths share their objects.)
        if (maps_ready && w < derivatives->wrap_frame_filled.size()) {
          if (!derivatives->wrap_frame_filled[w]) {
            derivatives->wrap_frame[w] = data.body_pose[static_cast<std::size_t>(wo.body)] * wo.pose;
            derivatives->wrap_frame_inverse[w] = derivatives->wrap_frame[w].inverse();
            derivatives->wrap_frame_filled[w] = 1;
          }
          frame.ground_wrap = &derivatives->wrap_frame[w], frame.wrap_ground = &derivatives->wrap_frame_inverse[w];
        } else {
          frame.own_ground_wrap = data.body_pose[static_cast<std::size_t>(wo.body)] * wo.pose;
          frame.own_wrap_ground = frame.own_ground_wrap.inverse();
          frame.ground_wrap = &frame.own_ground_wrap, frame.wrap_ground = &frame.own_wrap_ground;
        }
        frame.maps_ready = maps_ready && N != 6 && wo.body != columns->stop_body;
        if (frame.maps_ready) frame.maps = body_column_maps<N>(model, *derivatives, wo.body, *columns);
        if (wi < kFramed) framed[static_cast<std::size_t>(wi)] = true;
      }
      const Transform& ground_wrap = *frame.ground_wrap;
      const Transform& wrap_ground = *frame.wrap_ground;
      const ColumnMaps<N>* maps = frame.maps_ready ? &frame.maps : nullptr;
      WrapResult best;
      // The dual results: the candidate's and the best so far, made in place in two slots taken in turn.
      std::array<ResultSlot<BasicWrapResult<Dual<N>>>, 2> dual_results;
      int next_slot = 0, best_slot = 0;
      Vec3 best_x1, best_x2;
      int best_after = -1;
      double least_increase = std::numeric_limits<double>::infinity();
      // In derivative mode an ellipsoid or cylinder candidate is evaluated once, with dual numbers (their values are
      // the same numbers; most are taken, and the ellipsoid's fan makes a second evaluation dear). Sphere
      // candidates mostly miss: they run in plain numbers, and only the one chosen once more with duals.
      const bool dual_candidates = derivatives && wo.shape != WrapShape::sphere;
      for (int a = start; a < end; ++a) {
        const PathNode &n1 = nodes[static_cast<std::size_t>(a)], &n2 = nodes[static_cast<std::size_t>(a + 1)];
        if (n1.wrap_object >= 0 && n1.wrap_object == n2.wrap_object) continue;
        const Vec3 x1 = wrap_ground * n1.ground, x2 = wrap_ground * n2.ground;
        const WrapResult wr =
            dual_candidates ? values_of<N>(dual_results[static_cast<std::size_t>(next_slot)].make([&] {
              return wrap_segment_with_derivatives<N>(model, *derivatives, wo, pw, n1, n2, x1, x2, ground_wrap, q, *columns, maps, lanes,
                                                      wraps == 1);
            }))
                            : wrap_segment<double>(wo, pw, x1, x2, wraps == 1);
        if (i < 2) result[static_cast<std::size_t>(i)] = wr.code;
        if (wr.code == WrapCode::mandatory && wr.valid) {
          best = wr, best_after = a, best_x1 = x1, best_x2 = x2, best_slot = next_slot;
          break;
        }
        if (wr.code == WrapCode::wrapped && wr.valid) {
          const double increase = (n1.ground - ground_wrap * wr.r1).norm() + wr.length + (ground_wrap * wr.r2 - n2.ground).norm() -
                                  (n1.ground - n2.ground).norm();
          if (increase < least_increase) {
            best = wr, best_after = a, least_increase = increase, best_x1 = x1, best_x2 = x2, best_slot = next_slot;
            next_slot = 1 - next_slot;   // (the next candidate must not overwrite it)
          }
        }
      }
      if (best_after < 0) continue;
      if (derivatives && !dual_candidates)
        dual_results[static_cast<std::size_t>(best_slot)].make([&] {
          return wrap_segment_with_derivatives<N>(model, *derivatives, wo, pw, nodes[static_cast<std::size_t>(best_after)],
                                                  nodes[static_cast<std::size_t>(best_after + 1)], best_x1, best_x2, ground_wrap, q,
                                                  *columns, maps, lanes, wraps == 1);
        });
      PathNode t1, t2;
      t1.body = t2.body = wo.body;
      t1.local = wo.pose * best.r1;
      t2.local = wo.pose * best.r2;
      t1.ground = ground_wrap * best.r1;
      t2.ground = ground_wrap * best.r2;
      t1.wrap = t2.wrap = wi;
      t1.wrap_object = t2.wrap_object = pw.wrap_object;
      t2.wrap_length = best.length;
      t2.wrap_discrete = best.discrete;
      if (derivatives) {
        t1.slot = points + 2 * wi, t2.slot = points + 2 * wi + 1;
        differentiate_wrap<N>(model, *derivatives, wo, *dual_results[static_cast<std::size_t>(best_slot)], ground_wrap, nodes[static_cast<std::size_t>(best_after)],
                              nodes[static_cast<std::size_t>(best_after + 1)], q, t1, t2, wi, *columns,
                              columns_only, maps_ready, maps, lanes);
      }
      nodes.insert(nodes.begin() + best_after + 1, {t1, t2});
      if (wi < kStamped) changed_at[static_cast<std::size_t>(wi)] = clock;
    }
    if (pass + 1 == passes) break;   // (the last pass returns `passes` whatever its length, and no swap follows it)
    const double length = path_nodes_length(nodes);
    if (std::abs(length - last) < 0.0005) return pass + 1;
    last = length;
    // OpenSim's first-pass rule: if the first wrap missed and the second started inside its object, swap them.
    if (pass == 0 && wraps > 1 && result[0] == WrapCode::no_wrap && result[1] == WrapCode::inside_radius) {
      swapped = true;
      const std::size_t before = nodes.size();
      remove_wrap_nodes(nodes, 0);
      if (nodes.size() != before) changed_at[0] = ++clock;
    }
  }
  return passes;
}

}  // namespace

int compute_path(const Model& model, const Data& data, const GeometryPath& path, const Eigen::VectorXd& q,
                 std::vector<PathNode>& nodes) {
  return build_path<6>(model, data, path, q, nodes, nullptr, nullptr, false, false, false);
}

namespace {
// `lanes` (optional, with columns_only): whether the Jacobians were kept lane by lane (build_path).
int build_path_with_jacobians(const Model& model, Data& data, const GeometryPath& path, const Eigen::VectorXd& q,
                              const PathColumns& columns, bool columns_only, bool* lanes = nullptr) {
  // The maps are now q's for every joint between the path's bodies and columns.stop_body (its columns' joints),
  // unless they cannot be used at all: one answer for every point Jacobian of the path.
  const bool maps_ready = update_coordinate_motion(model, data, q, columns);
  // (A path whose columns are listed and few takes the narrow duals.)
  if (columns.count >= 1 && columns.count <= kNarrowDual) {
    const bool by_lanes = lanes && columns_only && maps_ready &&
                          std::none_of(path.points.begin(), path.points.end(), [](const PathPoint& p) { return p.kind == PathPointKind::moving; });
    if (lanes) *lanes = by_lanes;
    return build_path<kNarrowDual>(model, data, path, q, data.path_nodes, &data, &columns, columns_only, maps_ready, by_lanes);
  }
  if (lanes) *lanes = false;
  return build_path<6>(model, data, path, q, data.path_nodes, &data, &columns, columns_only, maps_ready, false);
}
}  // namespace

int compute_path_with_jacobians(const Model& model, Data& data, const GeometryPath& path, const Eigen::VectorXd& q) {
  PathColumns scratch;
  return build_path_with_jacobians(model, data, path, q, columns_of(model, data, path, scratch), false);
}

namespace {
// The path's length, summed as path_nodes_length sums it (the same numbers in the same order, so that each straight
// segment's norm is taken once), and its dl/dq by the caller: add_arc(arc gradient) for a stretch over a surface,
// add_segment(J_a, J_b, u) for a straight one from a to b (u its direction; none when it has no length).
template <typename AddArc, typename AddSegment>
double sum_path_derivative(const Data& data, const std::vector<PathNode>& nodes, AddArc&& add_arc, AddSegment&& add_segment) {
  double length = 0.0;
  for (std::size_t k = 0; k + 1 < nodes.size(); ++k) {
    const PathNode &a = nodes[k], &b = nodes[k + 1];
    if (a.wrap_object >= 0 && a.wrap_object == b.wrap_object) {   // over the surface
      length += b.wrap_length;
      add_arc(data.arc_gradients[static_cast<std::size_t>(b.wrap)]);
      continue;
    }
    const Vec3 seg = b.ground - a.ground;
    const double len = seg.norm();
    length += len;
    if (len < 1e-15) continue;
    add_segment(data.node_jacobians[static_cast<std::size_t>(a.slot)], data.node_jacobians[static_cast<std::size_t>(b.slot)], Vec3(seg / len));
  }
  return length;
}
}  // namespace

double path_length_derivative(const Model& model, Data& data, const GeometryPath& path, const Eigen::VectorXd& q,
                              Eigen::Ref<Eigen::VectorXd> dl_dq) {
  PathColumns scratch;
  const PathColumns& columns = columns_of(model, data, path, scratch);
  // (data.node_jacobians and arc_gradients as its workspace: only the path's columns are read, so only those are
  // zeroed — or, for a narrow path, only its lanes written; compute_path_with_jacobians gives them whole.)
  bool lanes = false;
  build_path_with_jacobians(model, data, path, q, columns, true, &lanes);
  const auto& nodes = data.path_nodes;
  const auto nq = static_cast<Eigen::Index>(q.size());
  dl_dq.setZero();
  if (lanes) {   // The same sums lane by lane (each column's in the same order), then into their columns.
    std::array<double, kNarrowDual> dl{};
    const double length = sum_path_derivative(
        data, nodes, [&](const Eigen::RowVectorXd& arc) {
          for (int l = 0; l < columns.count; ++l) dl[static_cast<std::size_t>(l)] += arc[l];
        },
        [&](const Jacobian& ja, const Jacobian& jb, const Vec3& u) {
          for (int l = 0; l < columns.count; ++l) {
            dl[static_cast<std::size_t>(l)] += jb.col(l).dot(u);
            dl[static_cast<std::size_t>(l)] -= ja.col(l).dot(u);
          }
        });
    for (int l = 0; l < columns.count; ++l) dl_dq[columns.index[static_cast<std::size_t>(l)]] = dl[static_cast<std::size_t>(l)];
    return length;
  }
  return sum_path_derivative(
      data, nodes, [&](const Eigen::RowVectorXd& arc) { for_each_column(columns, nq, [&](Eigen::Index c) { dl_dq[c] += arc[c]; }); },
      [&](const Jacobian& ja, const Jacobian& jb, const Vec3& u) {
        for_each_column(columns, nq, [&](Eigen::Index c) {
          dl_dq[c] += jb.col(c).dot(u);
          dl_dq[c] -= ja.col(c).dot(u);
        });
      });
}

template <typename S>
BasicWrapResult<S> wrap_segment(const WrapObject& object, const PathWrap& wrap, const WrapVec3<S>& p1, const WrapVec3<S>& p2,
                                bool single_wrap) {
  switch (object.shape) {
    case WrapShape::sphere: return wrap_sphere<S>(object, p1, p2);
    case WrapShape::cylinder: return wrap_cylinder<S>(object, p1, p2, single_wrap);
    case WrapShape::ellipsoid: return wrap_ellipsoid<S>(object, wrap, p1, p2);
    case WrapShape::torus: break;
  }
  throw common::Error(common::ErrorKind::invalid_input, "unsupported", "WrapTorus (" + object.name + ") is not supported");
}

template BasicWrapResult<double> wrap_segment(const WrapObject&, const PathWrap&, const WrapVec3<double>&, const WrapVec3<double>&, bool);
template BasicWrapResult<WrapDual> wrap_segment(const WrapObject&, const PathWrap&, const WrapVec3<WrapDual>&, const WrapVec3<WrapDual>&,
                                                bool);
template BasicWrapResult<WrapDualN<4>> wrap_segment(const WrapObject&, const PathWrap&, const WrapVec3<WrapDualN<4>>&,
                                                    const WrapVec3<WrapDualN<4>>&, bool);

}  // namespace cuffwatch::model
