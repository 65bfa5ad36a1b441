#include "cuffwatch/maps/zones.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <string>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "cuffwatch/common/error.hpp"

namespace cuffwatch::maps {

namespace {

constexpr double pi = 3.14159265358979323846;

struct Cell {
  double pe, se, value;
};

// Uniform scale about the centre to the smallest ellipse of this shape holding every cell strictly inside
// (relative margin 1e-6 on the level), axes floored at `floor_deg` (a single cell still gets a zone).
ZoneEllipse fit_size(ZoneEllipse e, const std::vector<Cell>& cells, double floor_deg) {
  double worst = 0.0;
  for (const Cell& c : cells) worst = std::max(worst, ellipse_level(e, c.pe, c.se));
  const double k = std::sqrt(worst / (1.0 - 1e-6));
  e.semi_axis_a_deg = std::max(e.semi_axis_a_deg * k, floor_deg);
  e.semi_axis_b_deg = std::max(e.semi_axis_b_deg * k, floor_deg);
  return normalised(e);
}

// Shape from the cells' mean and covariance: for a filled ellipse the semi-axes are 2·sqrt(eigenvalues).
std::optional<ZoneEllipse> covariance_shape(const std::vector<Cell>& cells) {
  double mp = 0, ms = 0;
  for (const Cell& c : cells) mp += c.pe, ms += c.se;
  mp /= cells.size(), ms /= cells.size();
  double spp = 0, sss = 0, sps = 0;
  for (const Cell& c : cells) {
    spp += (c.pe - mp) * (c.pe - mp);
    sss += (c.se - ms) * (c.se - ms);
    sps += (c.pe - mp) * (c.se - ms);
  }
  spp /= cells.size(), sss /= cells.size(), sps /= cells.size();
  const double tr = spp + sss, det = spp * sss - sps * sps;
  const double disc = std::sqrt(std::max(0.0, tr * tr / 4 - det));
  const double l1 = tr / 2 + disc, l2 = std::max(0.0, tr / 2 - disc);
  ZoneEllipse e;
  e.centre_pe_deg = mp;
  e.centre_se_deg = ms;
  // Tiny positive axes where the cells are a point or a line: fit_size scales and floors them.
  e.semi_axis_a_deg = std::max(2 * std::sqrt(l1), 1e-9);
  e.semi_axis_b_deg = std::max(2 * std::sqrt(l2), 1e-9 * std::max(1.0, e.semi_axis_a_deg));
  e.angle_deg = 0.5 * std::atan2(2 * sps, spp - sss) * 180.0 / pi;
  return e;
}

// Shape from cv::fitEllipse on the region's outer contour (cell centres in degrees, relative to the region's
// mean so the float fit keeps its precision). Empty when OpenCV cannot fit or the fit is degenerate.
std::optional<ZoneEllipse> contour_shape(const std::vector<cv::Point>& contour, const MapSlice& s, const Cell& mean) {
  if (contour.size() < 5) return std::nullopt;
  std::vector<cv::Point2f> pts;
  pts.reserve(contour.size());
  for (const cv::Point& p : contour)  // x = SE column, y = PE row
    pts.emplace_back(float(s.pe_deg(p.y) - mean.pe), float(s.se_deg(p.x) - mean.se));
  cv::RotatedRect box;
  try {
    box = cv::fitEllipse(pts);
  } catch (const cv::Exception&) {
    return std::nullopt;
  }
  ZoneEllipse e;
  e.centre_pe_deg = mean.pe + box.center.x;
  e.centre_se_deg = mean.se + box.center.y;
  // RotatedRect: `width` lies along `angle` (degrees from +x, here +PE, towards +y, here +SE).
  e.semi_axis_a_deg = box.size.width / 2.0;
  e.semi_axis_b_deg = box.size.height / 2.0;
  e.angle_deg = box.angle;
  const double extent = std::hypot(s.pe_count * s.pe_step_deg, s.se_count * s.se_step_deg);
  auto ok = [&](double v) { return std::isfinite(v) && v > 1e-9 && v < 4 * extent; };
  if (!ok(e.semi_axis_a_deg) || !ok(e.semi_axis_b_deg) || !std::isfinite(e.angle_deg) ||
      !std::isfinite(e.centre_pe_deg) || !std::isfinite(e.centre_se_deg))
    return std::nullopt;
  return e;
}

}  // namespace

void validate_thresholds(const ZoneThresholds& t) {
  if (!std::isfinite(t.unsafe)) throw common::invalid_field("thresholds.unsafe", "zones: the unsafe threshold must be finite");
  if (!std::isfinite(t.damped)) throw common::invalid_field("thresholds.damped", "zones: the damped threshold must be finite");
  if (!(t.damped < t.unsafe))
    throw common::invalid_field("thresholds.damped", "zones: the damped threshold (" + std::to_string(t.damped) +
                                                         ") must be below the unsafe threshold (" + std::to_string(t.unsafe) + ")");
}

ZoneSet compute_zones(const MapSlice& slice, const ZoneThresholds& thresholds) {
  validate_slice(slice);
  validate_thresholds(thresholds);
  if (std::abs(slice.pe_step_deg - slice.se_step_deg) > 1e-9 * std::max(slice.pe_step_deg, slice.se_step_deg))
    throw common::invalid_field("slice.se_step_deg", "zones: the distance field needs square cells, got PE step " +
                                                         std::to_string(slice.pe_step_deg) + " deg and SE step " +
                                                         std::to_string(slice.se_step_deg) + " deg");
  ZoneSet z;
  z.thresholds = thresholds;
  z.slice = slice;
  const int rows = slice.pe_count, cols = slice.se_count;
  const std::size_t n = static_cast<std::size_t>(rows) * cols;

  cv::Mat mask(rows, cols, CV_8U);
  z.unsafe_mask.assign(n, 0);
  for (int i = 0; i < rows; ++i)
    for (int j = 0; j < cols; ++j) {
      const bool u = slice.at(i, j) > thresholds.unsafe;
      mask.at<std::uint8_t>(i, j) = u ? 255 : 0;
      z.unsafe_mask[z.cell(i, j)] = u;
    }

  // Regions are 8-connected, as findContours traces them; the labels tell which cells each contour owns.
  cv::Mat labels;
  const int n_labels = cv::connectedComponents(mask, labels, 8, CV_32S);
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(mask.clone(), contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
  std::vector<std::vector<Cell>> cells(n_labels);
  for (int i = 0; i < rows; ++i)
    for (int j = 0; j < cols; ++j)
      if (const int l = labels.at<int>(i, j); l > 0) cells[l].push_back({slice.pe_deg(i), slice.se_deg(j), slice.at(i, j)});

  const double floor_deg = 0.5 * std::min(slice.pe_step_deg, slice.se_step_deg);
  std::vector<int> zone_label;
  for (const auto& contour : contours) {
    const int l = labels.at<int>(contour.front().y, contour.front().x);
    const std::vector<Cell>& region = cells[l];
    Cell mean{0, 0, 0};
    for (const Cell& c : region) mean.pe += c.pe, mean.se += c.se;
    mean.pe /= region.size(), mean.se /= region.size();
    // Both shapes sized to hold the region; the one covering less area wins (best precision).
    ZoneEllipse best = fit_size(*covariance_shape(region), region, floor_deg);
    if (auto fitted = contour_shape(contour, slice, mean)) {
      const ZoneEllipse e = fit_size(*fitted, region, floor_deg);
      if (e.semi_axis_a_deg * e.semi_axis_b_deg < best.semi_axis_a_deg * best.semi_axis_b_deg) best = e;
    }
    Zone zone;
    zone.ellipse = best;
    zone.unsafe_cells = static_cast<int>(region.size());
    const Cell& top = *std::max_element(region.begin(), region.end(), [](const Cell& a, const Cell& b) { return a.value < b.value; });
    zone.peak = top.value, zone.peak_pe_deg = top.pe, zone.peak_se_deg = top.se;
    z.zones.push_back(zone);
    zone_label.push_back(l);
  }

  // Rasterise the ellipses once: zone mask, damped band, and per-zone fit statistics.
  z.zone_mask.assign(n, 0);
  z.damped_band.assign(n, 0);
  for (int i = 0; i < rows; ++i)
    for (int j = 0; j < cols; ++j) {
      const double pe = slice.pe_deg(i), se = slice.se_deg(j), v = slice.at(i, j);
      bool in_any = false;
      for (std::size_t k = 0; k < z.zones.size(); ++k) {
        Zone& zone = z.zones[k];
        if (!inside(zone.ellipse, pe, se)) continue;
        in_any = true;
        ++zone.covered_cells;
        if (v > thresholds.unsafe) zone.precision += 1;
        if (labels.at<int>(i, j) == zone_label[k]) ++zone.region_cells_inside;
      }
      z.zone_mask[z.cell(i, j)] = in_any;
      z.damped_band[z.cell(i, j)] = !in_any && v > thresholds.damped;
    }
  for (Zone& zone : z.zones) {
    zone.precision = zone.covered_cells ? zone.precision / zone.covered_cells : 0.0;
    const int uni = zone.covered_cells + (zone.unsafe_cells - zone.region_cells_inside);
    zone.iou = uni ? double(zone.region_cells_inside) / uni : 0.0;
  }
  std::vector<std::size_t> order(z.zones.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](auto a, auto b) { return z.zones[a].unsafe_cells > z.zones[b].unsafe_cells; });
  std::vector<Zone> sorted;
  for (auto k : order) sorted.push_back(z.zones[k]);
  z.zones = std::move(sorted);

  // distanceTransform measures from each non-zero pixel to the nearest zero one: zones are the zeros.
  z.distance_deg.assign(n, std::numeric_limits<double>::infinity());
  if (!z.zones.empty()) {
    cv::Mat outside(rows, cols, CV_8U), dist;
    for (int i = 0; i < rows; ++i)
      for (int j = 0; j < cols; ++j) outside.at<std::uint8_t>(i, j) = z.zone_mask[z.cell(i, j)] ? 0 : 255;
    cv::distanceTransform(outside, dist, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
    for (int i = 0; i < rows; ++i)
      for (int j = 0; j < cols; ++j) z.distance_deg[z.cell(i, j)] = double(dist.at<float>(i, j)) * slice.pe_step_deg;
  }
  return z;
}

ZoneClass ZoneSet::classify(double pe_deg, double se_deg) const {
  for (const Zone& zone : zones)
    if (inside(zone.ellipse, pe_deg, se_deg)) return ZoneClass::unsafe;
  return value_at(slice, pe_deg, se_deg) > thresholds.damped ? ZoneClass::damped : ZoneClass::safe;
}

std::optional<ZoneSet::Nearest> ZoneSet::nearest_contour_point(double pe_deg, double se_deg) const {
  std::optional<Nearest> best;
  for (std::size_t k = 0; k < zones.size(); ++k) {
    const ContourPoint p = closest_contour_point(zones[k].ellipse, pe_deg, se_deg);
    if (!best || p.signed_distance_deg < best->point.signed_distance_deg) best = Nearest{static_cast<int>(k), p};
  }
  return best;
}

}  // namespace cuffwatch::maps
