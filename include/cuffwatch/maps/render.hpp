// Pictures and browser blocks of one map slice: a PNG heatmap (colour-blind-safe colormap, degree axes, title,
// legend with units, safety zones outlined) and the little-endian float32 block with its JSON header.
#pragma once

#include <optional>
#include <string>

#include "cuffwatch/maps/map_slice.hpp"
#include "cuffwatch/maps/scalar_map.hpp"
#include "cuffwatch/maps/zones.hpp"

namespace cuffwatch::maps {

// Both are perceptually uniform and readable with the common colour-vision deficiencies (OpenCV's tables).
enum class Colormap { viridis, cividis };

struct RenderOptions {
  int cell_px = 8;                    // pixels per grid cell (square); 2 … 64
  Colormap colormap = Colormap::viridis;
  // A fixed colour scale, so slices (ARs, activations, patients) compare; unset: the slice's own min … max.
  std::optional<double> scale_min, scale_max;
  bool show_zones = true;             // unsafe ellipses and the damped band's boundary (compute_zones)
  ZoneThresholds thresholds;          // 2 % / 1.5 % by default
  // Zones to outline instead of compute_zones(slice, thresholds) — e.g. a patient's cuff zones, which come from
  // per-tendon thresholds (strain::patient_zones). Their slice must have this slice's axes. Not owned.
  const ZoneSet* zones = nullptr;
  std::string title;                  // ASCII (OpenCV's Hershey fonts); e.g. "supraspinatus  AR -2 deg  passive"
  std::string units = "percent";      // shown on the legend ("percent" as "%")
};

// The PNG bytes: PE on x, SE on y (up), one cell_px square per node centred on it, ticks every 20° (or every
// few nodes on other grids), the legend bar on the right. Throws common::Error (invalid_input) for a bad slice
// (validate_slice), bad options (cell_px, a scale that is not finite with min < max), or bad thresholds.
std::string render_slice_png(const MapSlice& slice, const RenderOptions& options = {});

// The browser form: `header` is a JSON object (format "cuffwatch-slice-f32", version 1, dtype "<f4",
// layout "[PE][SE]", the axes, units, min/max, byte count, plus `fields` merged in — element, ar_deg,
// activation), `data` the values as little-endian float32 in [PE][SE] C order.
struct SliceF32 {
  std::string header;
  std::string data;
};
struct SliceLabels {
  std::string element;
  std::string units = "percent";
  double ar_deg = 0;
  std::optional<double> activation;   // unset: a passive map
};
SliceF32 slice_f32(const MapSlice& slice, const SliceLabels& labels);

// The PE × SE slice of `map` at AR index i_ar (and activation level index l on an active map; ignored on a
// passive one). Throws MapError when an index is out of range.
MapSlice slice_of(const ScalarMap& map, int i_ar, int l_activation = 0);

}  // namespace cuffwatch::maps
