// A lookup-oriented float32 copy of a ScalarMap, built once per map next to it (the map stays the storage of
// record): the same interpolant as ScalarMap::sample, laid out so one random 4-D lookup touches few cache lines.
#pragma once

#include <cstddef>
#include <cstdlib>
#include <limits>
#include <memory>
#include <span>
#include <vector>

#include "cuffwatch/common/pose_grid.hpp"
#include "cuffwatch/maps/scalar_map.hpp"

namespace cuffwatch::maps {

// One query of MapLookup::sample_many (an MPC horizon's poses, say); activation NaN on a passive map is fine.
struct MapQuery {
  double ar_deg = 0, pe_deg = 0, se_deg = 0;
  double activation = std::numeric_limits<double>::quiet_NaN();
};

// Layout (docs/maps.md, "Fast lookup"): bricks of 2 × 2 × 2 nodes (AR, PE, SE) holding two adjacent activation
// levels l and l + 1 — 16 floats, one 64-byte cache line, inside it [AR][PE][SE][level] so a corner's two levels
// are adjacent and interpolate as one pair — ordered [l][AR/2][PE/2][SE/2]. Level l + 1 is stored
// twice (once as the upper level of slab l, once as the lower of slab l + 1) so that a lookup never straddles two
// levels: one lookup reads 1 line when its cell lies inside a brick and at most 8, 3.4 on average, all in the same
// level slab (SE neighbours 64 B apart, PE neighbours about 1.2 KB). A passive (or one-level) map has one slab of
// 8-float bricks. Cost: (L − 1) slabs × 2 floats per node (+ padding of odd axes) ≈ (L − 1)/L of the double map's
// bytes on an active map (63.0 MB for the standard grid × 100 levels), half of them on a passive one.
//
// Precision: each value is rounded once to float32 (relative error ≤ 2^-24 ≈ 6e-8), the interpolation itself is
// ScalarMap::sample's, in double. So with M = the largest |value| among the cell's 16 corners,
//   |value − ScalarMap's| ≤ 2^-24 · M,   |gradient_axis − ScalarMap's| ≤ 2^-23 · M / step_deg,
//   |d_activation − ScalarMap's| ≤ 2^-23 · M / (level spacing),
// and `clamped` and the axes with derivative 0 are exactly ScalarMap's. For strain in % (M ≲ 20 %) that is ≤ 1.2e-6 %.
class MapLookup {
 public:
  static constexpr double value_relative_error = 0x1p-24;

  // Copies and re-lays out `map`; throws MapError if the map does not validate (every value finite) or holds a
  // value beyond float32's range. O(map size), allocates once; a big table asks the kernel for huge pages.
  // compact: the layout above, about the double map's bytes. overlapped: the bricks also overlap along AR and PE
  // (one brick per AR × PE cell, a node stored in up to four), so a cell straddles bricks only along SE: 1.5 lines
  // per random lookup instead of 3.4, at 3.7× the bytes (236 MB for the standard grid × 100 levels; docs/maps.md).
  // The very same samples either way.
  enum class Layout { compact, overlapped };
  explicit MapLookup(const ScalarMap& map, Layout layout = Layout::compact);
  MapLookup(MapLookup&&) noexcept = default;
  MapLookup& operator=(MapLookup&&) noexcept = default;
  MapLookup(const MapLookup&) = delete;   // tens of MB: copy the ScalarMap and build again, deliberately
  MapLookup& operator=(const MapLookup&) = delete;

  // Exactly ScalarMap::sample's contract (clamping, flags, errors on a NaN angle or a missing activation), within
  // the precision above. Allocation-free; safe to call from many threads at once.
  MapSample sample(double ar_deg, double pe_deg, double se_deg,
                   double activation = std::numeric_limits<double>::quiet_NaN()) const;
  // out[n] = sample(queries[n]); prefetches the cells of a block of queries before interpolating them, so the
  // memory latency of independent queries overlaps. Throws MapError if the sizes differ or on the first bad
  // query (the outputs before it are written). Allocation-free.
  void sample_many(std::span<const MapQuery> queries, std::span<MapSample> out) const;

  const common::PoseGrid& grid() const { return grid_; }
  const std::vector<double>& activation_levels() const { return levels_; }
  bool is_active() const { return !levels_.empty(); }
  Layout layout() const { return layout_; }
  // Bytes of the lookup table (the copy's whole cost beyond a few hundred bytes of axes and levels).
  std::size_t table_bytes() const { return table_floats_ * sizeof(float); }

 private:
  struct Place;   // where one query lands in the table: its corners' offsets, the fractions, the level slab
  struct FreeTable {
    void operator()(float* p) const { std::free(p); }
  };
  // One pose axis as a lookup walks it. u = (x − start) / step is ScalarMap's division; when 1/step is exact (a
  // power-of-two step, as the standard grid's 4°) (x − start) · inv is the very same double, at a quarter of the
  // latency. cell[2c], cell[2c + 1]: the offsets in floats, inside a level slab, of the nodes c and c + 1 as cell c
  // reads them (their brick's, plus their place in the brick).
  struct Axis {
    double start = 0, step = 1, inv = 1, top = 1;   // top = count − 1, as a double
    bool exact_inv = false;
    int last_cell = 0;                              // count − 2
    const std::size_t* cell = nullptr;              // 2 (count − 1) entries in cell_offsets_ (a moved vector
                                                    // keeps its buffer, so a moved lookup's pointers stay valid)
  };

  // TwoLevels: the map is active with ≥ 2 levels (planes_ == 2), so the level search and the paired interpolation
  // are the only path: one straight sequence of instructions for the common lookup.
  template <bool TwoLevels>
  Place locate(double ar_deg, double pe_deg, double se_deg, double activation) const;
  template <bool TwoLevels>
  MapSample interpolate(const Place& p) const;
  template <bool TwoLevels>
  void sample_blocks(std::span<const MapQuery> queries, std::span<MapSample> out) const;

  Layout layout_;
  common::PoseGrid grid_;
  std::vector<double> levels_;
  std::string element_;                   // for error messages
  double level_guess_scale_ = 0;          // (L − 1) / (last − first level): first guess of a level search
  Axis axes_[3];                          // AR, PE, SE
  std::vector<std::size_t> cell_offsets_; // the three axes' cell offsets, one after the other
  std::vector<double> inv_spacing_;       // 1 / (level l+1 − level l)
  int planes_ = 1;                        // levels per brick: 2 on an active map with ≥ 2 levels, else 1
  std::size_t brick_floats_ = 8;          // 8 · planes_
  std::size_t s_bse_ = 0, s_bpe_ = 0, s_bar_ = 0, s_slab_ = 0;   // strides in floats
  std::size_t table_floats_ = 0;
  std::unique_ptr<float[], FreeTable> table_;
};

}  // namespace cuffwatch::maps
