#include "cuffwatch/common/pose_grid.hpp"

#include <cmath>
#include <limits>

#include "cuffwatch/common/error.hpp"

namespace cuffwatch::common {

Eigen::Vector3d to_theta_rad(const GridPose& pose) {
  return {deg_to_rad(pose.pe_deg), deg_to_rad(pose.se_deg), deg_to_rad(pose.ar_deg)};
}

GridPose from_theta_rad(const Eigen::Vector3d& theta_rad) {
  return {rad_to_deg(theta_rad[2]), rad_to_deg(theta_rad[0]), rad_to_deg(theta_rad[1])};
}

namespace {

void validate_axis(const PoseAxis& a, const std::string& name) {
  const std::string field = "grid." + name;
  if (!std::isfinite(a.start_deg))
    throw invalid_field(field, "pose grid axis " + name + ": start_deg must be finite");
  if (!std::isfinite(a.step_deg) || !(a.step_deg > 0))
    throw invalid_field(field, "pose grid axis " + name + ": step_deg must be a finite number > 0 (got " +
                                   std::to_string(a.step_deg) + ")");
  if (a.count < 2)
    throw invalid_field(field, "pose grid axis " + name + ": count must be at least 2 (got " + std::to_string(a.count) + ")");
  if (!std::isfinite(a.last_deg()))
    throw invalid_field(field, "pose grid axis " + name + ": the last node is not finite");
}

}  // namespace

PoseGrid::PoseGrid(PoseAxis ar_axis, PoseAxis pe_axis, PoseAxis se_axis) : ar(ar_axis), pe(pe_axis), se(se_axis) {
  validate();
}

void PoseGrid::validate() const {
  validate_axis(ar, "ar");
  validate_axis(pe, "pe");
  validate_axis(se, "se");
  // Indices are ints throughout; keep the node count (and a 4-D map's count per level) well inside that range.
  const double nodes = static_cast<double>(ar.count) * pe.count * se.count;
  if (nodes > static_cast<double>(std::numeric_limits<int>::max()))
    throw invalid_field("grid", "pose grid has " + std::to_string(nodes) + " nodes, more than this build supports");
}

std::size_t PoseGrid::index(int i_ar, int j_pe, int k_se) const {
  if (i_ar < 0 || i_ar >= ar.count || j_pe < 0 || j_pe >= pe.count || k_se < 0 || k_se >= se.count)
    throw Error(ErrorKind::invalid_input, "out_of_range",
                "grid index (" + std::to_string(i_ar) + ", " + std::to_string(j_pe) + ", " + std::to_string(k_se) +
                    ") outside the pose grid (" + std::to_string(ar.count) + " x " + std::to_string(pe.count) + " x " +
                    std::to_string(se.count) + ")");
  return (static_cast<std::size_t>(i_ar) * pe.count + j_pe) * se.count + k_se;
}

GridPose PoseGrid::pose(int i_ar, int j_pe, int k_se) const {
  (void)index(i_ar, j_pe, k_se);   // the range check
  return {ar.node(i_ar), pe.node(j_pe), se.node(k_se)};
}

int nearest_index(const PoseAxis& axis, double deg, bool* clamped) {
  if (std::isnan(deg)) throw invalid_field("pose", "pose angle is NaN");
  if (deg <= axis.start_deg) {
    if (deg < axis.start_deg) *clamped = true;
    return 0;
  }
  if (deg >= axis.last_deg()) {
    if (deg > axis.last_deg()) *clamped = true;
    return axis.count - 1;
  }
  // ceil(t − ½): t = 17.5 → 17 (the lower node on a tie), 17.6 → 18, 17.4 → 17.
  const int i = static_cast<int>(std::ceil((deg - axis.start_deg) / axis.step_deg - 0.5));
  return i < 0 ? 0 : (i >= axis.count ? axis.count - 1 : i);
}

GridNode PoseGrid::nearest_node(double ar_deg, double pe_deg, double se_deg) const {
  GridNode n;
  n.i_ar = nearest_index(ar, ar_deg, &n.clamped);
  n.j_pe = nearest_index(pe, pe_deg, &n.clamped);
  n.k_se = nearest_index(se, se_deg, &n.clamped);
  return n;
}

}  // namespace cuffwatch::common
