#include "cuffwatch/maps/render.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <zlib.h>

#include "cuffwatch/common/error.hpp"

namespace cuffwatch::maps {
namespace {

// Margins around the plot, pixels: room for the title (top), SE ticks (left), PE ticks (bottom), legend (right).
constexpr int kTop = 36, kLeft = 46, kBottom = 38, kRight = 92;
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kFontScale = 0.38;
const cv::Scalar kInk(30, 30, 30), kPaper(255, 255, 255);

int cv_colormap(Colormap c) { return c == Colormap::cividis ? cv::COLORMAP_CIVIDIS : cv::COLORMAP_VIRIDIS; }

std::string format_number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", std::abs(v) < 1e-12 ? 0.0 : v);
  return buf;
}

// Ticks at multiples of 20° when the axis has nodes there (the standard 4° grid), else every few nodes.
std::vector<int> tick_nodes(double start, double step, int count) {
  std::vector<int> t;
  for (int i = 0; i < count; ++i) {
    const double v = start + i * step;
    if (std::abs(v / 20.0 - std::round(v / 20.0)) < 1e-9) t.push_back(i);
  }
  if (t.size() >= 2 && t.size() <= 12) return t;
  t.clear();
  const int every = std::max(1, count / 8);
  for (int i = 0; i < count; i += every) t.push_back(i);
  return t;
}

void centred_text(cv::Mat& img, const std::string& s, cv::Point centre) {
  int base = 0;
  const cv::Size sz = cv::getTextSize(s, kFont, kFontScale, 1, &base);
  cv::putText(img, s, {centre.x - sz.width / 2, centre.y + sz.height / 2}, kFont, kFontScale, kInk, 1, cv::LINE_AA);
}

void put_be32(std::string& out, std::uint32_t v) {
  const char b[4] = {char(v >> 24), char(v >> 16), char(v >> 8), char(v)};
  out.append(b, 4);
}

void put_chunk(std::string& out, const char type[4], const std::string& data) {
  put_be32(out, static_cast<std::uint32_t>(data.size()));
  const std::size_t start = out.size();
  out.append(type, 4);
  out += data;
  const auto* p = reinterpret_cast<const Bytef*>(out.data() + start);
  put_be32(out, static_cast<std::uint32_t>(crc32(0L, p, static_cast<uInt>(out.size() - start))));
}

// An 8-bit RGB PNG with filter "none" on every row and one zlib stream at level 1. OpenCV's encoder (libpng)
// spends most of a slice's render in its adaptive row filtering, ~5 ms on this machine even at level 0; the
// heatmap is runs of flat colour, which deflate compresses well unfiltered (≈ 38 KB for a standard slice).
// Buffers and the deflate state are kept per thread and reused: fresh half-megabyte buffers cost more in page
// faults on this VM than the compression itself.
struct PngScratch {
  std::string raw, idat;
  z_stream z{};
  bool z_ready = false;
  ~PngScratch() {
    if (z_ready) deflateEnd(&z);
  }
};

std::string encode_png_rgb(const cv::Mat& bgr) {
  thread_local PngScratch scratch;
  const int w = bgr.cols, h = bgr.rows;
  std::string& raw = scratch.raw;
  raw.resize(static_cast<std::size_t>(h) * (1 + 3 * static_cast<std::size_t>(w)));
  char* r = raw.data();
  for (int y = 0; y < h; ++y) {
    *r++ = 0;   // filter type none
    const cv::Vec3b* row = bgr.ptr<cv::Vec3b>(y);
    for (int x = 0; x < w; ++x) *r++ = char(row[x][2]), *r++ = char(row[x][1]), *r++ = char(row[x][0]);
  }
  z_stream& z = scratch.z;
  if (!scratch.z_ready) {
    if (deflateInit(&z, 1) != Z_OK)
      throw common::Error(common::ErrorKind::internal, "render_failed", "render: zlib could not start deflate");
    scratch.z_ready = true;
  } else {
    deflateReset(&z);
  }
  std::string& idat = scratch.idat;
  idat.resize(deflateBound(&z, static_cast<uLong>(raw.size())));
  z.next_in = reinterpret_cast<Bytef*>(raw.data());
  z.avail_in = static_cast<uInt>(raw.size());
  z.next_out = reinterpret_cast<Bytef*>(idat.data());
  z.avail_out = static_cast<uInt>(idat.size());
  if (deflate(&z, Z_FINISH) != Z_STREAM_END)
    throw common::Error(common::ErrorKind::internal, "render_failed", "render: zlib could not compress the PNG");
  const std::size_t n = z.total_out;
  std::string ihdr;
  put_be32(ihdr, static_cast<std::uint32_t>(w));
  put_be32(ihdr, static_cast<std::uint32_t>(h));
  ihdr += std::string("\x08\x02\x00\x00\x00", 5);   // 8 bits, RGB, deflate, adaptive filtering method, no interlace
  std::string png("\x89PNG\r\n\x1a\n", 8);
  put_chunk(png, "IHDR", ihdr);
  put_chunk(png, "IDAT", idat.substr(0, n));
  put_chunk(png, "IEND", {});
  return png;
}

}  // namespace

std::string render_slice_png(const MapSlice& slice, const RenderOptions& o) {
  validate_slice(slice, "render: slice");
  if (o.cell_px < 2 || o.cell_px > 64)
    throw common::invalid_field("cell_px", "render: cell_px must be 2 … 64, not " + std::to_string(o.cell_px));
  const auto [lo_it, hi_it] = std::minmax_element(slice.values.begin(), slice.values.end());
  double lo = o.scale_min.value_or(*lo_it), hi = o.scale_max.value_or(*hi_it);
  if (o.scale_min || o.scale_max) {
    if (!std::isfinite(lo) || !std::isfinite(hi) || !(lo < hi))
      throw common::invalid_field("scale", "render: the colour scale needs finite min < max, not " + format_number(lo) +
                                               " … " + format_number(hi));
  } else if (!(lo < hi)) {
    hi = lo + 1.0;   // a flat slice: one colour, still a valid scale
  }
  if (o.show_zones) validate_thresholds(o.thresholds);

  const int c = o.cell_px, np = slice.pe_count, ns = slice.se_count;
  const int pw = np * c, ph = ns * c;
  thread_local cv::Mat img;   // reused per thread (see PngScratch)
  img.create(kTop + ph + kBottom, kLeft + pw + kRight, CV_8UC3);
  img.setTo(kPaper);

  // Values → 0…255 in image orientation (row 0 = the highest SE), coloured once, scaled up by nearest neighbour.
  cv::Mat levels(ns, np, CV_8UC1);
  const double span = hi - lo;
  for (int i = 0; i < np; ++i)
    for (int j = 0; j < ns; ++j) {
      const double t = std::clamp((slice.at(i, j) - lo) / span, 0.0, 1.0);
      levels.at<std::uint8_t>(ns - 1 - j, i) = static_cast<std::uint8_t>(std::lround(t * 255.0));
    }
  cv::Mat coloured;
  cv::applyColorMap(levels, coloured, cv_colormap(o.colormap));
  cv::Mat plot = img(cv::Rect(kLeft, kTop, pw, ph));
  cv::resize(coloured, plot, plot.size(), 0, 0, cv::INTER_NEAREST);

  if (o.show_zones) {
    if (o.zones && (o.zones->slice.pe_count != np || o.zones->slice.se_count != ns ||
                    o.zones->slice.pe_start_deg != slice.pe_start_deg || o.zones->slice.se_start_deg != slice.se_start_deg ||
                    o.zones->slice.pe_step_deg != slice.pe_step_deg || o.zones->slice.se_step_deg != slice.se_step_deg))
      throw common::Error(common::ErrorKind::invalid_input, "invalid_input", "render_slice_png: the zones given are of a slice with other axes", "zones");
    const ZoneSet computed = o.zones ? ZoneSet{} : compute_zones(slice, o.thresholds);
    const ZoneSet& zs = o.zones ? *o.zones : computed;
    // The damped band's boundary: cell edges between a band cell and a non-band cell (crisp, on the grid).
    auto band = [&](int i, int j) { return i >= 0 && j >= 0 && i < np && j < ns && zs.damped_band[zs.cell(i, j)] != 0; };
    const cv::Scalar band_ink(255, 255, 255);
    for (int i = 0; i < np; ++i)
      for (int j = 0; j < ns; ++j) {
        if (!band(i, j)) continue;
        const int x0 = kLeft + i * c, y0 = kTop + (ns - 1 - j) * c;
        if (!band(i - 1, j)) cv::line(img, {x0, y0}, {x0, y0 + c}, band_ink, 1);
        if (!band(i + 1, j)) cv::line(img, {x0 + c, y0}, {x0 + c, y0 + c}, band_ink, 1);
        if (!band(i, j + 1)) cv::line(img, {x0, y0}, {x0 + c, y0}, band_ink, 1);
        if (!band(i, j - 1)) cv::line(img, {x0, y0 + c}, {x0 + c, y0 + c}, band_ink, 1);
      }
    // Unsafe ellipses: black under white, visible on every colour of the map. SE grows upwards, so the angle
    // (from +PE towards +SE) turns the other way in image coordinates.
    const double px_pe = c / slice.pe_step_deg, px_se = c / slice.se_step_deg;
    cv::Mat clip = img(cv::Rect(kLeft, kTop, pw, ph));
    for (const Zone& z : zs.zones) {
      const ZoneEllipse& e = z.ellipse;
      const cv::Point2d centre((e.centre_pe_deg - slice.pe_start_deg) * px_pe + c / 2.0,
                               (ns - 1) * c - (e.centre_se_deg - slice.se_start_deg) * px_se + c / 2.0);
      const cv::RotatedRect r(cv::Point2f(centre), cv::Size2f(2 * e.semi_axis_a_deg * px_pe, 2 * e.semi_axis_b_deg * px_se),
                              static_cast<float>(-e.angle_deg));
      cv::ellipse(clip, r, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
      cv::ellipse(clip, r, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    }
  }
  cv::rectangle(img, cv::Rect(kLeft - 1, kTop - 1, pw + 2, ph + 2), kInk, 1);

  // Axes: ticks at node centres, labelled in degrees.
  for (int i : tick_nodes(slice.pe_start_deg, slice.pe_step_deg, np)) {
    const int x = kLeft + i * c + c / 2;
    cv::line(img, {x, kTop + ph}, {x, kTop + ph + 4}, kInk, 1);
    centred_text(img, format_number(slice.pe_deg(i)), {x, kTop + ph + 12});
  }
  centred_text(img, "plane of elevation PE (deg)", {kLeft + pw / 2, kTop + ph + 28});
  for (int j : tick_nodes(slice.se_start_deg, slice.se_step_deg, ns)) {
    const int y = kTop + (ns - 1 - j) * c + c / 2;
    cv::line(img, {kLeft - 5, y}, {kLeft - 1, y}, kInk, 1);
    const std::string s = format_number(slice.se_deg(j));
    int base = 0;
    const cv::Size sz = cv::getTextSize(s, kFont, kFontScale, 1, &base);
    cv::putText(img, s, {kLeft - 8 - sz.width, y + sz.height / 2}, kFont, kFontScale, kInk, 1, cv::LINE_AA);
  }
  cv::putText(img, "SE (deg)", {4, kTop - 8}, kFont, kFontScale, kInk, 1, cv::LINE_AA);
  if (!o.title.empty()) cv::putText(img, o.title, {kLeft, 15}, kFont, 0.45, kInk, 1, cv::LINE_AA);

  // Legend: the colormap from lo (bottom) to hi (top), labelled at both ends and the middle, with the units.
  const int lx = kLeft + pw + 14, lw = 14;
  cv::Mat ramp(ph, 1, CV_8UC1);
  for (int y = 0; y < ph; ++y)
    ramp.at<std::uint8_t>(y, 0) = static_cast<std::uint8_t>(std::lround(255.0 * (ph - 1 - y) / std::max(1, ph - 1)));
  cv::Mat ramp_c;
  cv::applyColorMap(ramp, ramp_c, cv_colormap(o.colormap));
  cv::Mat bar = img(cv::Rect(lx, kTop, lw, ph));
  cv::resize(ramp_c, bar, bar.size(), 0, 0, cv::INTER_NEAREST);
  cv::rectangle(img, cv::Rect(lx - 1, kTop - 1, lw + 2, ph + 2), kInk, 1);
  const std::string unit = o.units == "percent" ? "%" : o.units;
  // Decimals from the span, so the three labels read alike (0.00, 2.49, 4.98).
  const int decimals = std::clamp(2 - static_cast<int>(std::floor(std::log10(span))), 0, 6);
  for (int k = 0; k <= 2; ++k) {
    const int y = kTop + ph - 1 - k * (ph - 1) / 2;
    cv::line(img, {lx + lw, y}, {lx + lw + 4, y}, kInk, 1);
    char label[32];
    std::snprintf(label, sizeof label, "%.*f", decimals, lo + k * span / 2);
    cv::putText(img, label, {lx + lw + 7, y + 4}, kFont, kFontScale, kInk, 1, cv::LINE_AA);
  }
  cv::putText(img, unit, {lx, kTop + ph + 14}, kFont, kFontScale, kInk, 1, cv::LINE_AA);

  return encode_png_rgb(img);
}

SliceF32 slice_f32(const MapSlice& slice, const SliceLabels& labels) {
  validate_slice(slice, "slice_f32: slice");
  SliceF32 out;
  out.data.resize(slice.values.size() * 4);
  for (std::size_t n = 0; n < slice.values.size(); ++n) {
    std::uint32_t bits = std::bit_cast<std::uint32_t>(static_cast<float>(slice.values[n]));
    if constexpr (std::endian::native == std::endian::big) bits = __builtin_bswap32(bits);
    std::memcpy(out.data.data() + 4 * n, &bits, 4);
  }
  const auto [lo, hi] = std::minmax_element(slice.values.begin(), slice.values.end());
  nlohmann::json h = {
      {"format", "cuffwatch-slice-f32"}, {"version", 1}, {"dtype", "<f4"}, {"layout", "[PE][SE]"},
      {"pe", {{"start_deg", slice.pe_start_deg}, {"step_deg", slice.pe_step_deg}, {"count", slice.pe_count}}},
      {"se", {{"start_deg", slice.se_start_deg}, {"step_deg", slice.se_step_deg}, {"count", slice.se_count}}},
      {"units", labels.units}, {"element", labels.element}, {"ar_deg", labels.ar_deg},
      {"activation", labels.activation ? nlohmann::json(*labels.activation) : nlohmann::json(nullptr)},
      {"min", *lo}, {"max", *hi}, {"bytes", out.data.size()}};
  out.header = h.dump();
  return out;
}

MapSlice slice_of(const ScalarMap& map, int i_ar, int l_activation) {
  if (i_ar < 0 || i_ar >= map.grid.ar.count)
    throw MapError("slice_of: AR index " + std::to_string(i_ar) + " outside 0 … " + std::to_string(map.grid.ar.count - 1));
  if (map.is_active() && (l_activation < 0 || l_activation >= static_cast<int>(map.activation_levels.size())))
    throw MapError("slice_of: activation level index " + std::to_string(l_activation) + " outside 0 … " +
                   std::to_string(map.activation_levels.size() - 1));
  MapSlice s{.pe_start_deg = map.grid.pe.start_deg, .pe_step_deg = map.grid.pe.step_deg, .pe_count = map.grid.pe.count,
             .se_start_deg = map.grid.se.start_deg, .se_step_deg = map.grid.se.step_deg, .se_count = map.grid.se.count, .values = {}};
  s.values.resize(static_cast<std::size_t>(s.pe_count) * s.se_count);
  for (int j = 0; j < s.pe_count; ++j)
    for (int k = 0; k < s.se_count; ++k)
      s.values[static_cast<std::size_t>(j) * s.se_count + k] = map.is_active() ? map.at(i_ar, j, k, l_activation) : map.at(i_ar, j, k);
  return s;
}

}  // namespace cuffwatch::maps
