// Safety zones of one map slice: threshold → mask → connected regions (OpenCV contours) → one ellipse per
// region containing every unsafe cell, the damped band around them and a distance-to-zone field (ZoneSet).
#pragma once

#include <optional>
#include <cstdint>
#include <vector>

#include "cuffwatch/maps/map_slice.hpp"
#include "cuffwatch/maps/zone_ellipse.hpp"

namespace cuffwatch::maps {

// Per patient and tendon, in the map's unit (strain %). unsafe: the RA-L barrier (2 %); damped: where the
// shared-control seed adds over-critical damping (its strain_threshold, 1.5 %). damped must be below unsafe.
struct ZoneThresholds {
  double unsafe = 2.0;
  double damped = 1.5;
};

// Throws common::Error (invalid_input, field "thresholds.unsafe"/"thresholds.damped") unless both are
// finite and damped < unsafe.
void validate_thresholds(const ZoneThresholds& t);

// One connected region of cells above `unsafe` and its ellipse, with how well the ellipse fits it.
struct Zone {
  ZoneEllipse ellipse;
  int unsafe_cells = 0;     // cells of this region (value > unsafe, 8-connected)
  int covered_cells = 0;    // grid cells strictly inside the ellipse
  int region_cells_inside = 0;  // of this region's cells, inside the ellipse: unsafe_cells by construction
  double peak = 0.0;        // the region's largest value
  double peak_pe_deg = 0.0, peak_se_deg = 0.0;
  double recall() const { return unsafe_cells ? double(region_cells_inside) / unsafe_cells : 1.0; }
  double precision = 0.0;   // covered cells above `unsafe` (any region) / covered cells
  double iou = 0.0;         // |region ∩ ellipse| / |region ∪ ellipse|, over grid cells
};

enum class ZoneClass { safe, damped, unsafe };

struct ZoneSet {
  ZoneThresholds thresholds;
  MapSlice slice;                     // the values the zones were computed from (axes included)
  std::vector<Zone> zones;            // one per connected region, largest region first
  std::vector<std::uint8_t> unsafe_mask;  // [PE][SE]: value > unsafe
  std::vector<std::uint8_t> zone_mask;    // [PE][SE]: strictly inside some zone ellipse (⊇ unsafe_mask)
  std::vector<std::uint8_t> damped_band;  // [PE][SE]: value > damped and outside every zone ellipse
  // [PE][SE]: Euclidean distance in degrees from the cell to the nearest zone_mask cell (cv::distanceTransform,
  // exact on the grid); 0 inside, +inf everywhere when there is no zone.
  std::vector<double> distance_deg;

  std::size_t cell(int i_pe, int j_se) const { return static_cast<std::size_t>(i_pe) * slice.se_count + j_se; }

  // unsafe: strictly inside a zone ellipse; damped: otherwise, if the bilinear value exceeds `damped`;
  // safe otherwise. The same rule as the seed's (ellipse first, then the threshold outside it).
  ZoneClass classify(double pe_deg, double se_deg) const;

  // The nearest contour point over all zones (smallest signed distance; inside one zone that zone's exit
  // point). Empty when there is no zone.
  struct Nearest {
    int zone = -1;
    ContourPoint point;
  };
  std::optional<Nearest> nearest_contour_point(double pe_deg, double se_deg) const;
};

// The zones of one slice. Rule for each region's ellipse: shape (centre, axes ratio, angle) from
// cv::fitEllipse on the region's outer contour, or from the cells' covariance when that fit is degenerate
// or covers more; then scaled uniformly about its centre to the smallest size that holds every unsafe cell
// centre of the region strictly inside (relative margin 1e-6), axes floored at half a grid step, so recall
// is 100 % by construction. The distance field needs square cells (pe_step == se_step): else an error.
// Throws common::Error for a bad slice or bad thresholds.
ZoneSet compute_zones(const MapSlice& slice, const ZoneThresholds& thresholds = {});

}  // namespace cuffwatch::maps
