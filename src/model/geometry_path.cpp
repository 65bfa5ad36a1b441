// A muscle's path at a pose, as OpenSim's GeometryPath builds it: active points, then every PathWrap
// applied over its range, iterated when several wraps interact.
#include <cmath>
#include <limits>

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

}  // namespace

double path_nodes_length(const std::vector<PathNode>& nodes) {
  double length = 0.0;
  for (std::size_t k = 0; k + 1 < nodes.size(); ++k) {
    const PathNode &a = nodes[k], &b = nodes[k + 1];
    length += a.wrap_object >= 0 && a.wrap_object == b.wrap_object ? b.wrap_length : (b.ground - a.ground).norm();
  }
  return length;
}

void compute_path(const Model& model, const Data& data, const GeometryPath& path, const Eigen::VectorXd& q,
                  std::vector<PathNode>& nodes) {
  nodes.clear();
  for (std::size_t i = 0; i < path.points.size(); ++i) {
    const PathPoint& p = path.points[i];
    if (!path_point_active(p, q)) continue;
    PathNode n;
    n.body = p.body;
    n.local = path_point_location(p, q);
    n.ground = data.body_pose[p.body] * n.local;
    n.point = static_cast<int>(i);
    nodes.push_back(n);
  }
  const int wraps = static_cast<int>(path.wraps.size());
  if (wraps == 0) return;

  std::vector<int> order(static_cast<std::size_t>(wraps));
  for (int i = 0; i < wraps; ++i) order[static_cast<std::size_t>(i)] = i;
  std::vector<WrapCode> result(static_cast<std::size_t>(wraps), WrapCode::no_wrap);
  const int passes = wraps < 2 ? 1 : 8;
  double last = std::numeric_limits<double>::infinity();
  const int points = static_cast<int>(path.points.size());

  for (int pass = 0; pass < passes; ++pass) {
    for (int i = 0; i < wraps; ++i) {
      const int wi = order[static_cast<std::size_t>(i)];
      const PathWrap& pw = path.wraps[static_cast<std::size_t>(wi)];
      const WrapObject& wo = model.wrap_objects[static_cast<std::size_t>(pw.wrap_object)];
      result[static_cast<std::size_t>(i)] = WrapCode::no_wrap;
      remove_wrap_nodes(nodes, wi);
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
      if (start < 0 || end < 0) return;   // no active point in the range: OpenSim stops applying wraps here
      const Transform ground_wrap = data.body_pose[static_cast<std::size_t>(wo.body)] * wo.pose;
      const Transform wrap_ground = ground_wrap.inverse();
      WrapResult best;
      int best_after = -1;
      double least_increase = std::numeric_limits<double>::infinity();
      for (int a = start; a < end; ++a) {
        const PathNode &n1 = nodes[static_cast<std::size_t>(a)], &n2 = nodes[static_cast<std::size_t>(a + 1)];
        if (n1.wrap_object >= 0 && n1.wrap_object == n2.wrap_object) continue;
        const WrapResult wr = wrap_segment(wo, pw, wrap_ground * n1.ground, wrap_ground * n2.ground, wraps == 1);
        result[static_cast<std::size_t>(i)] = wr.code;
        if (wr.code == WrapCode::mandatory && wr.valid) {
          best = wr, best_after = a;
          break;
        }
        if (wr.code == WrapCode::wrapped && wr.valid) {
          const double increase = (n1.ground - ground_wrap * wr.r1).norm() + wr.length + (ground_wrap * wr.r2 - n2.ground).norm() -
                                  (n1.ground - n2.ground).norm();
          if (increase < least_increase) best = wr, best_after = a, least_increase = increase;
        }
      }
      if (best_after < 0) continue;
      PathNode t1, t2;
      t1.body = t2.body = wo.body;
      t1.local = wo.pose * best.r1;
      t2.local = wo.pose * best.r2;
      t1.ground = ground_wrap * best.r1;
      t2.ground = ground_wrap * best.r2;
      t1.wrap = t2.wrap = wi;
      t1.wrap_object = t2.wrap_object = pw.wrap_object;
      t2.wrap_length = best.length;
      nodes.insert(nodes.begin() + best_after + 1, {t1, t2});
    }
    const double length = path_nodes_length(nodes);
    if (std::abs(length - last) < 0.0005) break;
    last = length;
    // OpenSim's first-pass rule: if the first wrap missed and the second started inside its object, swap them.
    if (pass == 0 && wraps > 1 && result[0] == WrapCode::no_wrap && result[1] == WrapCode::inside_radius) {
      std::swap(order[0], order[1]);
      remove_wrap_nodes(nodes, 0);
    }
  }
}

WrapResult wrap_segment(const WrapObject& object, const PathWrap& wrap, const Vec3& p1, const Vec3& p2, bool single_wrap) {
  switch (object.shape) {
    case WrapShape::sphere: return wrap_sphere(object, p1, p2);
    case WrapShape::cylinder: return wrap_cylinder(object, p1, p2, single_wrap);
    case WrapShape::ellipsoid: return wrap_ellipsoid(object, wrap, p1, p2);
    case WrapShape::torus: break;
  }
  throw common::Error(common::ErrorKind::invalid_input, "unsupported", "WrapTorus (" + object.name + ") is not supported");
}

}  // namespace cuffwatch::model
