#include "cuffwatch/maps/map_lookup.hpp"

#include <emmintrin.h>   // SSE2, part of baseline x86-64
#include <sys/mman.h>

#include <algorithm>
#include <cmath>
#include <new>
#include <string>

namespace cuffwatch::maps {

namespace {

// Where x lies along one axis — the same rule, and the same floating-point operations, as ScalarMap::sample's
// (src/maps/scalar_map.cpp), so the cell, the fraction t and `clamped` agree bit for bit with the map's own lookup.
struct AxisPlace {
  int i;
  double t, d;
};

// Out of line, so that the lookup's hot path stays small enough to inline.
[[noreturn, gnu::noinline, gnu::cold]] void throw_nan_angle() { throw MapError("map lookup: a pose angle is NaN", "pose"); }

[[noreturn, gnu::noinline, gnu::cold]] void throw_no_activation(const std::string& element, std::size_t levels) {
  throw MapError("map lookup: map " + element + " is active (" + std::to_string(levels) + " levels): give an activation",
                 "activation");
}

// The same rule as ScalarMap::sample's place() and the same double u, so the cell, the fraction t and `clamped`
// agree bit for bit; 1/step and the cell offsets are precomputed at build (MapLookup::Axis). Branches, not
// selects: the interior one is always predicted, and a select chain lengthens every lookup's path to its address.
template <class Axis>
[[gnu::always_inline]] inline AxisPlace place(const Axis& a, double x, bool& clamped) {
  const double dx = x - a.start;
  const double u = a.exact_inv ? dx * a.inv : dx / a.step;
  if (u > 0 && u < a.top) [[likely]] {
    const int i = static_cast<int>(u);
    return {i, u - i, a.inv};
  }
  if (std::isnan(u)) throw_nan_angle();
  if (u <= 0) {
    if (u < 0) clamped = true;
    return {0, 0.0, u < 0 ? 0.0 : a.inv};
  }
  if (u > a.top) clamped = true;
  return {a.last_cell, 1.0, u > a.top ? 0.0 : a.inv};
}

// (1−t)·a + t·b, for a double or a pair of doubles (the two activation levels of a brick, computed at once).
template <class T>
[[gnu::always_inline]] inline T lerp(T a, T b, double t) {
  return (1.0 - t) * a + t * b;
}

// Two doubles in one SSE register (GCC/Clang vector extension; baseline x86-64, no -march needed).
typedef double Pair __attribute__((vector_size(16)));

template <class T>
struct Tri {
  T v, g_ar, g_pe, g_se;
};

// ScalarMap's trilinear interpolant (same operations), on corners that live in different bricks: corner
// (di, dj, dk) is at p + o_ar[di] + o_pe[dj] + o_se[dk]; `load` reads one corner (one level, or both).
template <class T, class Load>
[[gnu::always_inline]] inline Tri<T> trilinear(const float* p, const std::size_t* o_ar, const std::size_t* o_pe, const std::size_t* o_se,
                        double ti, double tj, double tk, Load load) {
  auto c = [&](int i, int j, int k) { return load(p + o_ar[i] + o_pe[j] + o_se[k]); };
  const T c000 = c(0, 0, 0), c001 = c(0, 0, 1), c010 = c(0, 1, 0), c011 = c(0, 1, 1);
  const T c100 = c(1, 0, 0), c101 = c(1, 0, 1), c110 = c(1, 1, 0), c111 = c(1, 1, 1);
  const T c00 = lerp(c000, c001, tk), c01 = lerp(c010, c011, tk);
  const T c10 = lerp(c100, c101, tk), c11 = lerp(c110, c111, tk);
  const T c0 = lerp(c00, c01, tj), c1 = lerp(c10, c11, tj);
  Tri<T> r;
  r.v = lerp(c0, c1, ti);
  r.g_ar = c1 - c0;
  r.g_pe = lerp(c01 - c00, c11 - c10, ti);
  r.g_se = lerp(lerp(c001 - c000, c011 - c010, tj), lerp(c101 - c100, c111 - c110, tj), ti);
  return r;
}

constexpr std::size_t kHugePage = std::size_t{2} << 20;

}  // namespace

struct MapLookup::Place {
  const float* slab;   // the level slab's first float
  std::size_t o_ar[2], o_pe[2], o_se[2];
  double ti, tj, tk, d_ar, d_pe, d_se;
  double w, dw;        // activation weight of the upper level and its derivative scale
  bool two_levels;
  bool clamped;
};

MapLookup::MapLookup(const ScalarMap& map, Layout layout)
    : layout_(layout), grid_(map.grid), levels_(map.activation_levels), element_(map.info.element) {
  map.validate("map lookup of " + map.info.element, true);
  for (std::size_t n = 0; n < map.values.size(); ++n)
    if (std::abs(map.values[n]) > static_cast<double>(std::numeric_limits<float>::max()))
      throw MapError("map lookup of " + map.info.element + ": value " + std::to_string(n) + " (" +
                         std::to_string(map.values[n]) + ") is beyond float32's range",
                     "values");
  const std::size_t L = map.level_count();
  planes_ = L >= 2 ? 2 : 1;
  const std::size_t slabs = L >= 2 ? L - 1 : 1;
  brick_floats_ = 8 * static_cast<std::size_t>(planes_);
  // Bricks per axis: pairs of nodes (the last one padded on an odd axis), or, along an overlapped axis, one brick per
  // cell (nodes c, c + 1: every node in two bricks), so that a cell never straddles two bricks along that axis.
  const common::PoseAxis* pose_axes[3] = {&grid_.ar, &grid_.pe, &grid_.se};
  const bool overlapped[3] = {layout == Layout::overlapped, layout == Layout::overlapped, false};
  std::size_t bricks[3];
  for (int x = 0; x < 3; ++x)
    bricks[x] = static_cast<std::size_t>(overlapped[x] ? pose_axes[x]->count - 1 : (pose_axes[x]->count + 1) / 2);
  s_bse_ = brick_floats_;
  s_bpe_ = s_bse_ * bricks[2];
  s_bar_ = s_bpe_ * bricks[1];
  s_slab_ = s_bar_ * bricks[0];
  table_floats_ = s_slab_ * slabs;
  if (L >= 2) level_guess_scale_ = static_cast<double>(L - 1) / (levels_.back() - levels_.front());
  // Divisions are the lookup's slowest instructions: 1/step is the very double ScalarMap::sample scales a gradient
  // by, and when it is exact (step a power of two) x · (1/step) rounds to the same double as x / step.
  const std::size_t brick_stride[3] = {s_bar_, s_bpe_, s_bse_};
  const std::size_t in_brick[3] = {4 * static_cast<std::size_t>(planes_), 2 * static_cast<std::size_t>(planes_),
                                   static_cast<std::size_t>(planes_)};
  cell_offsets_.reserve(2 * static_cast<std::size_t>(grid_.ar.count + grid_.pe.count + grid_.se.count));
  for (int x = 0; x < 3; ++x)
    for (int c = 0; c + 1 < pose_axes[x]->count; ++c) {
      if (overlapped[x]) {   // cell c's own brick: node c first in it, c + 1 second
        cell_offsets_.push_back(static_cast<std::size_t>(c) * brick_stride[x]);
        cell_offsets_.push_back(static_cast<std::size_t>(c) * brick_stride[x] + in_brick[x]);
      } else {
        for (int n : {c, c + 1})
          cell_offsets_.push_back(static_cast<std::size_t>(n >> 1) * brick_stride[x] +
                                  static_cast<std::size_t>(n & 1) * in_brick[x]);
      }
    }
  const std::size_t* next = cell_offsets_.data();
  for (int x = 0; x < 3; ++x) {
    const common::PoseAxis& a = *pose_axes[x];
    Axis& b = axes_[x];
    b.start = a.start_deg, b.step = a.step_deg, b.inv = 1.0 / a.step_deg, b.top = a.count - 1;
    int exponent = 0;
    b.exact_inv = std::frexp(a.step_deg, &exponent) == 0.5;
    b.last_cell = a.count - 2;
    b.cell = next;
    next += 2 * static_cast<std::size_t>(a.count - 1);
  }
  for (std::size_t l = 0; l + 1 < levels_.size(); ++l) inv_spacing_.push_back(1.0 / (levels_[l + 1] - levels_[l]));

  // A table of tens of MB is spread over thousands of 4 KB pages, so random lookups also miss the TLB; 2 MB pages
  // (transparent huge pages, granted on request in "madvise" mode) keep the whole table in a few dozen entries.
  std::size_t bytes = table_floats_ * sizeof(float);
  const bool huge = bytes >= 2 * kHugePage;
  const std::size_t align = huge ? kHugePage : 64;
  bytes = (bytes + align - 1) / align * align;
  float* raw = static_cast<float*>(std::aligned_alloc(align, bytes));
  if (raw == nullptr) throw std::bad_alloc();
  table_.reset(raw);
  if (huge) ::madvise(raw, bytes, MADV_HUGEPAGE);   // advice only: without huge pages the lookup is just slower
  std::fill(raw, raw + bytes / sizeof(float), 0.0f);   // padding nodes of odd axes are never read, but defined

  // Every brick's nodes; the nodes past an odd axis's last stay 0 (never read).
  const std::size_t n_pe = grid_.pe.count, n_se = grid_.se.count;
  auto node_of = [&](int x, std::size_t brick, int d) { return static_cast<int>(overlapped[x] ? brick + d : 2 * brick + d); };
  for (std::size_t s = 0; s < slabs; ++s)
    for (std::size_t bi = 0; bi < bricks[0]; ++bi)
      for (std::size_t bj = 0; bj < bricks[1]; ++bj)
        for (std::size_t bk = 0; bk < bricks[2]; ++bk) {
          float* brick = raw + s * s_slab_ + bi * s_bar_ + bj * s_bpe_ + bk * s_bse_;
          for (int di = 0; di < 2; ++di)
            for (int dj = 0; dj < 2; ++dj)
              for (int dk = 0; dk < 2; ++dk) {
                const int i = node_of(0, bi, di), j = node_of(1, bj, dj), k = node_of(2, bk, dk);
                if (i >= grid_.ar.count || j >= grid_.pe.count || k >= grid_.se.count) continue;
                const std::size_t node = (static_cast<std::size_t>(i) * n_pe + j) * n_se + k;
                const std::size_t at = static_cast<std::size_t>(di * 4 + dj * 2 + dk) * planes_;
                for (int p = 0; p < planes_; ++p) brick[at + p] = static_cast<float>(map.values[node * L + s + p]);
              }
        }
}

template <bool TwoLevels>
[[gnu::always_inline]] inline MapLookup::Place MapLookup::locate(double ar_deg, double pe_deg, double se_deg, double activation) const {
  Place p;
  p.clamped = false;
  const AxisPlace a = place(axes_[0], ar_deg, p.clamped);
  const AxisPlace b = place(axes_[1], pe_deg, p.clamped);
  const AxisPlace c = place(axes_[2], se_deg, p.clamped);
  p.ti = a.t, p.tj = b.t, p.tk = c.t, p.d_ar = a.d, p.d_pe = b.d, p.d_se = c.d;
  p.o_ar[0] = axes_[0].cell[2 * a.i], p.o_ar[1] = axes_[0].cell[2 * a.i + 1];
  p.o_pe[0] = axes_[1].cell[2 * b.i], p.o_pe[1] = axes_[1].cell[2 * b.i + 1];
  p.o_se[0] = axes_[2].cell[2 * c.i], p.o_se[1] = axes_[2].cell[2 * c.i + 1];
  p.w = 0, p.dw = 0, p.two_levels = false;
  std::size_t l = 0;
  if (TwoLevels || is_active()) {
    if (std::isnan(activation)) [[unlikely]] throw_no_activation(element_, levels_.size());
    const std::vector<double>& lv = levels_;
    const std::size_t L = lv.size();
    if (!TwoLevels && L == 1) {
      if (activation != lv[0]) p.clamped = true;
    } else {
      p.two_levels = true;
      if (activation <= lv.front()) {
        if (activation < lv.front()) p.clamped = true;
        l = 0, p.w = 0, p.dw = activation < lv.front() ? 0.0 : inv_spacing_[0];
      } else if (activation >= lv.back()) {
        if (activation > lv.back()) p.clamped = true;
        l = L - 2, p.w = 1, p.dw = activation > lv.back() ? 0.0 : inv_spacing_[l];
      } else [[likely]] {
        // The l with lv[l] ≤ activation < lv[l + 1] (ScalarMap's upper_bound − 1), found from a guess that is
        // exact or one off on evenly spaced levels: a random activation then costs no mispredicted binary search.
        const double guess = (activation - lv.front()) * level_guess_scale_;
        l = guess < static_cast<double>(L - 2) ? static_cast<std::size_t>(guess) : L - 2;
        while (l > 0 && lv[l] > activation) --l;
        while (lv[l + 1] <= activation) ++l;
        p.dw = inv_spacing_[l];
        p.w = (activation - lv[l]) * p.dw;
      }
    }
  }
  p.slab = table_.get() + l * s_slab_;
  return p;
}

template <bool TwoLevels>
[[gnu::always_inline]] inline MapSample MapLookup::interpolate(const Place& p) const {
  if (!TwoLevels && !p.two_levels) {
    const Tri<double> t = trilinear<double>(p.slab, p.o_ar, p.o_pe, p.o_se, p.ti, p.tj, p.tk,
                                            [](const float* f) { return static_cast<double>(*f); });
    return {t.v, {t.g_ar * p.d_ar, t.g_pe * p.d_pe, t.g_se * p.d_se}, 0.0, p.clamped};
  }
  // Both levels at once: a corner's two levels are adjacent floats, widened to one pair of doubles.
  // One 8-byte load and one widening (cvtps2pd) per corner, rather than two scalar conversions and a shuffle.
  const Tri<Pair> t = trilinear<Pair>(p.slab, p.o_ar, p.o_pe, p.o_se, p.ti, p.tj, p.tk, [](const float* f) {
    return static_cast<Pair>(_mm_cvtps_pd(_mm_castpd_ps(_mm_load_sd(reinterpret_cast<const double*>(f)))));
  });
  // The level interpolation two quantities per instruction, lanes (value, d/dAR) then (d/dPE, d/dSE): each
  // lerp(level l's, level l + 1's, w), then scaled per degree (the value by 1.0, which is exact). The sample is
  // built once at the end, so no field is stored twice.
  const Pair lo_a = _mm_unpacklo_pd(t.v, t.g_ar), hi_a = _mm_unpackhi_pd(t.v, t.g_ar);
  const Pair lo_b = _mm_unpacklo_pd(t.g_pe, t.g_se), hi_b = _mm_unpackhi_pd(t.g_pe, t.g_se);
  const Pair a = lerp(lo_a, hi_a, p.w) * Pair{1.0, p.d_ar};
  const Pair b = lerp(lo_b, hi_b, p.w) * Pair{p.d_pe, p.d_se};
  return {a[0], {a[1], b[0], b[1]}, (t.v[1] - t.v[0]) * p.dw, p.clamped};
}

// An active map's lookups (two levels per brick) get their own straight path; passive and one-level ones the other.
MapSample MapLookup::sample(double ar_deg, double pe_deg, double se_deg, double activation) const {
  if (planes_ == 2) [[likely]]
    return interpolate<true>(locate<true>(ar_deg, pe_deg, se_deg, activation));
  return interpolate<false>(locate<false>(ar_deg, pe_deg, se_deg, activation));
}

void MapLookup::sample_many(std::span<const MapQuery> queries, std::span<MapSample> out) const {
  if (queries.size() != out.size())
    throw MapError("map lookup: " + std::to_string(queries.size()) + " queries but room for " +
                       std::to_string(out.size()) + " samples",
                   "out");
  if (planes_ == 2)
    sample_blocks<true>(queries, out);
  else
    sample_blocks<false>(queries, out);
}

template <bool TwoLevels>
void MapLookup::sample_blocks(std::span<const MapQuery> queries, std::span<MapSample> out) const {
  // Blocks of queries: locate each and prefetch its 8 corner bricks (both levels share each brick's line), then
  // interpolate them, by which time the first block members' lines are (mostly) in.
  constexpr std::size_t kBlock = 32;
  Place places[kBlock];
  for (std::size_t first = 0; first < queries.size(); first += kBlock) {
    const std::size_t n = std::min(kBlock, queries.size() - first);
    for (std::size_t q = 0; q < n; ++q) {
      const MapQuery& x = queries[first + q];
      Place& p = places[q];
      try {
        p = locate<TwoLevels>(x.ar_deg, x.pe_deg, x.se_deg, x.activation);
      } catch (const MapError&) {   // keep the promise: every sample before the bad query is written
        for (std::size_t r = 0; r < q; ++r) out[first + r] = interpolate<TwoLevels>(places[r]);
        throw;
      }
      for (int i = 0; i < 2; ++i)
        for (int j = 0; j < 2; ++j)
          for (int k = 0; k < 2; ++k) __builtin_prefetch(p.slab + p.o_ar[i] + p.o_pe[j] + p.o_se[k]);
    }
    for (std::size_t q = 0; q < n; ++q) out[first + q] = interpolate<TwoLevels>(places[q]);
  }
}

}  // namespace cuffwatch::maps
