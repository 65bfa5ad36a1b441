// The pose grid every map over shoulder poses is defined on (strain and discomfort alike), and the angle
// conventions at its edges: degrees for people and files, radians inside the core (DESIGN.md §3).
#pragma once

#include <cstddef>
#include <numbers>
#include <string>

#include <Eigen/Core>

namespace cuffwatch::common {

constexpr double deg_to_rad(double deg) { return deg * (std::numbers::pi / 180.0); }
constexpr double rad_to_deg(double rad) { return rad * (180.0 / std::numbers::pi); }

// A pose as the grid and the people see it: degrees, named (no order to get wrong).
struct GridPose {
  double ar_deg = 0, pe_deg = 0, se_deg = 0;
  bool operator==(const GridPose&) const = default;
};

// The core's θ = [PE, SE, AR] in radians (the GlenoHumeral coordinates plane_elv, shoulder_elv, axial_rot).
Eigen::Vector3d to_theta_rad(const GridPose& pose);
GridPose from_theta_rad(const Eigen::Vector3d& theta_rad);

// Nodes start_deg + step_deg · i for i = 0 … count−1 (np.arange(start, stop, step) with stop excluded).
struct PoseAxis {
  double start_deg = 0, step_deg = 1;
  int count = 2;

  double node(int i) const { return start_deg + step_deg * i; }
  double last_deg() const { return node(count - 1); }
  bool operator==(const PoseAxis&) const = default;
};

// A node of the grid found for a pose; `clamped` when the pose lay outside the grid on some axis.
struct GridNode {
  int i_ar = 0, j_pe = 0, k_se = 0;
  bool clamped = false;
  bool operator==(const GridNode&) const = default;
};

// Axes are public so that maps and their files can carry them; validate() (called by the constructor and by every
// reader) is what guards a grid built by hand.
class PoseGrid {
 public:
  PoseAxis ar{-90, 4, 48}, pe{-20, 4, 45}, se{0, 4, 36};

  PoseGrid() = default;   // the standard grid
  // Throws common::Error (invalid_input, field "grid.ar" / "grid.pe" / "grid.se") on a bad axis.
  PoseGrid(PoseAxis ar_axis, PoseAxis pe_axis, PoseAxis se_axis);
  // DESIGN.md §3 / the authors' np.arange grids: AR −90…98 (48), PE −20…156 (45), SE 0…140 (36), steps of 4°.
  static PoseGrid standard() { return PoseGrid(); }

  // Steps finite and > 0, starts finite, counts ≥ 2 (a cell needs two nodes), size within int range.
  void validate() const;

  std::size_t size() const { return static_cast<std::size_t>(ar.count) * pe.count * se.count; }
  // C order [AR][PE][SE]; throws common::Error when an index is outside the grid.
  std::size_t index(int i_ar, int j_pe, int k_se) const;
  GridPose pose(int i_ar, int j_pe, int k_se) const;
  // Per axis, the node closest to the angle; a tie (exactly half-way) goes to the LOWER node, as numpy's
  // argmin(|nodes − x|) does; an angle beyond either end snaps to that end and sets `clamped`.
  // Throws common::Error on a NaN angle.
  GridNode nearest_node(double ar_deg, double pe_deg, double se_deg) const;

  bool operator==(const PoseGrid&) const = default;
};

// The index along one axis nearest to `deg` (rule of PoseGrid::nearest_node); sets *clamped when outside.
int nearest_index(const PoseAxis& axis, double deg, bool* clamped);

}  // namespace cuffwatch::common
