// One 2-D slice of a map over the pose grid (PE × SE at one AR): the input zones are computed on and the
// unit synthetic maps come in. Kept independent of the 3-D map type so zones work on any source.
#pragma once

#include <string>
#include <vector>

namespace cuffwatch::maps {

// Regular axes of a slice; nodes at start + i·step, i < count (the authors' np.arange grids).
struct SliceAxes {
  double pe_start_deg = -20.0;
  double pe_step_deg = 4.0;
  int pe_count = 45;
  double se_start_deg = 0.0;
  double se_step_deg = 4.0;
  int se_count = 36;
};

struct MapSlice {
  double pe_start_deg = 0.0, pe_step_deg = 1.0;
  int pe_count = 0;
  double se_start_deg = 0.0, se_step_deg = 1.0;
  int se_count = 0;
  std::vector<double> values;  // [PE][SE], C order as the grid

  double pe_deg(int i) const { return pe_start_deg + i * pe_step_deg; }
  double se_deg(int j) const { return se_start_deg + j * se_step_deg; }
  double at(int i_pe, int j_se) const { return values[static_cast<std::size_t>(i_pe) * se_count + j_se]; }
};

// An all-zero slice on the given axes (throws like validate_slice when the axes are unusable).
MapSlice make_slice(const SliceAxes& axes);
SliceAxes axes_of(const MapSlice& slice);

// Throws common::Error (invalid_input) naming `what` and the faulty field: counts < 1, steps not positive
// and finite, values of the wrong size, or a non-finite value (with its PE/SE).
void validate_slice(const MapSlice& slice, const std::string& what = "slice");

// Bilinear value at an off-node pose; poses beyond the last node are clamped to the edge.
double value_at(const MapSlice& slice, double pe_deg, double se_deg);

}  // namespace cuffwatch::maps
