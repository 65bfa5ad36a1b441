// A scalar field over the pose grid (optionally × activation levels), whatever it measures — tendon strain,
// discomfort — with its provenance, and the fast trilinear lookup with gradient every controller steers by.
#pragma once

#include <cstddef>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/common/pose_grid.hpp"

namespace cuffwatch::maps {

// A map (or its file) that is inconsistent or damaged; the message names the map or file and what is wrong.
class MapError : public common::Error {
 public:
  explicit MapError(const std::string& message, std::string field = {})
      : common::Error(common::ErrorKind::invalid_input, "invalid_map", message, std::move(field)) {}
};

// What a map measures and where it came from; stored in every map file and part of the cache key.
struct MapInfo {
  std::string quantity;      // e.g. "tendon_strain", "discomfort"
  std::string units;         // e.g. "percent"
  std::string element;       // e.g. "Supraspinatus_A", a tendon ("supraspinatus") or "cuff"
  std::string aggregate;     // "element" (one element), "max" or "sum" over elements
  std::string model_sha256;  // of the model file it was built from: 64 lower-case hex digits, or empty (no model)
  std::map<std::string, std::string> build_parameters;
  bool operator==(const MapInfo&) const = default;
};

struct MapSample {
  double value = 0;
  Eigen::Vector3d gradient = Eigen::Vector3d::Zero();   // d value / d(ar, pe, se), per degree
  double d_activation = 0;                              // d value / d activation (0 on a passive map)
  bool clamped = false;                                 // the query lay outside the grid (or the activation levels)
};

// DESIGN.md §3's default activation levels 0, 0.005, …, 0.495 (100 levels; level i is the double nearest i/200).
std::vector<double> default_activation_levels();

class ScalarMap {
 public:
  common::PoseGrid grid;
  std::vector<double> activation_levels;   // empty = passive (a 3-D map); else strictly increasing, finite
  MapInfo info;
  std::vector<double> values;              // C order [AR][PE][SE] (then [activation level])

  ScalarMap() = default;
  // Values start as NaN (so an unset node is caught by validate()); throws MapError on a bad grid or levels.
  ScalarMap(common::PoseGrid grid, std::vector<double> activation_levels, MapInfo info);

  bool is_active() const { return !activation_levels.empty(); }
  std::size_t level_count() const { return activation_levels.empty() ? 1 : activation_levels.size(); }
  std::size_t expected_size() const { return grid.size() * level_count(); }

  // Checked accessors (MapError when an index is out of range or the 3-index form is used on an active map).
  std::size_t index(int i_ar, int j_pe, int k_se) const;
  std::size_t index(int i_ar, int j_pe, int k_se, int l_activation) const;
  double at(int i_ar, int j_pe, int k_se) const { return values[index(i_ar, j_pe, k_se)]; }
  double at(int i_ar, int j_pe, int k_se, int l_activation) const { return values[index(i_ar, j_pe, k_se, l_activation)]; }
  void set(int i_ar, int j_pe, int k_se, double value) { values[index(i_ar, j_pe, k_se)] = value; }
  void set(int i_ar, int j_pe, int k_se, int l_activation, double value) {
    values[index(i_ar, j_pe, k_se, l_activation)] = value;
  }

  // The whole map is consistent: grid, levels, info (aggregate one of element/max/sum, non-empty names, hash
  // format), value count, and (if require_finite) every value finite. Throws MapError naming `where` and the fault.
  void validate(const std::string& where = "map", bool require_finite = true) const;

  // Trilinear in (AR, PE, SE), linear in activation; the gradient is that interpolant's (one-sided at a node:
  // the cell above, or the last cell at the upper end). Outside the grid or the levels: clamped to the boundary,
  // `clamped` set, that axis's derivative 0. A passive map ignores `activation`; an active map needs one.
  // Allocation-free; throws MapError on a NaN angle, a missing activation, or values of the wrong size.
  MapSample sample(double ar_deg, double pe_deg, double se_deg,
                   double activation = std::numeric_limits<double>::quiet_NaN()) const;
};

}  // namespace cuffwatch::maps
