#include "map_sets/slices.hpp"

#include <algorithm>

#include <cmath>
#include <cstdint>
#include <cstring>

#include <nlohmann/json.hpp>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/maps/render.hpp"
#include "http/responses.hpp"

namespace cuffwatch::server {

using common::Error;
using common::ErrorKind;

namespace {

std::string deg_text(double d) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", d);
  return buf;
}

std::string title_of(const SliceLabelsExtra& labels, const SliceQuery& q) {
  std::string t = labels.map_name + "  AR " + deg_text(q.ar_deg) + " deg  ";
  t += q.activation ? "activation " + deg_text(*q.activation) : "passive";
  return t;   // ASCII: the PNG's Hershey fonts have no degree sign
}

nlohmann::json header_of(const maps::MapSlice& slice, const SliceQuery& q, const SliceLabelsExtra& labels, std::string* data) {
  maps::SliceLabels l;
  l.element = labels.map_name;
  l.ar_deg = q.ar_deg;
  l.activation = q.activation;
  auto f32 = maps::slice_f32(slice, l);
  auto h = nlohmann::json::parse(f32.header);
  if (labels.map_set_id) h["map_set_id"] = *labels.map_set_id;
  if (labels.patient_id) h["patient_id"] = *labels.patient_id;
  if (data) *data = std::move(f32.data);
  return h;
}

}  // namespace

SliceQuery read_slice_query(const RequestContext& ctx, const strain::MapSetSpec& spec, bool with_format) {
  if (with_format) ctx.allow_query({"ar", "activation", "format"});
  else ctx.allow_query({"ar", "activation"});
  SliceQuery q;
  const auto& ar = spec.grid.ar;
  const double lo = std::min(ar.start_deg, ar.last_deg()), hi = std::max(ar.start_deg, ar.last_deg());
  const double want = ctx.query_double("ar", lo, hi).value_or(0.0);
  bool clamped = false;
  q.i_ar = common::nearest_index(ar, want, &clamped);
  q.ar_deg = ar.node(q.i_ar);
  if (spec.is_active()) {
    const auto& levels = spec.activation_levels;
    const double a = ctx.query_double("activation", levels.front(), levels.back()).value_or(levels.front());
    int best = 0;
    for (int l = 1; l < static_cast<int>(levels.size()); ++l)
      if (std::abs(levels[l] - a) < std::abs(levels[best] - a)) best = l;   // strict: a tie keeps the lower level
    q.level = best;
    q.activation = levels[best];
  } else if (ctx.query_string("activation")) {
    throw invalid_query("activation", "this map set is passive (every muscle at its minimum activation): omit 'activation', "
                                  "or build a set with activation_levels");
  }
  if (with_format) {
    const auto f = ctx.query_string("format").value_or("json");
    if (f == "json") q.format = SliceFormat::json;
    else if (f == "png") q.format = SliceFormat::png;
    else if (f == "f32") q.format = SliceFormat::f32;
    else throw invalid_query("format", "'format' must be json, png or f32");
  }
  return q;
}

Response slice_response(const maps::MapSlice& slice, const SliceQuery& q, const SliceLabelsExtra& labels,
                        const maps::ZoneThresholds& thresholds, const maps::ZoneSet* zones) {
  if (q.format == SliceFormat::png) {
    maps::RenderOptions o;
    o.thresholds = thresholds;
    o.zones = zones;
    o.title = title_of(labels, q);
    Response r{http::status::ok, 11};
    r.set(http::field::content_type, "image/png");
    r.body() = maps::render_slice_png(slice, o);
    r.prepare_payload();
    return r;
  }
  std::string data;
  auto h = header_of(slice, q, labels, &data);
  if (q.format == SliceFormat::json) {
    nlohmann::json values = nlohmann::json::array();
    for (int i = 0; i < slice.pe_count; ++i) {
      nlohmann::json row = nlohmann::json::array();
      for (int j = 0; j < slice.se_count; ++j) row.push_back(slice.at(i, j));
      values.push_back(std::move(row));
    }
    h.erase("dtype");
    h.erase("bytes");
    h["format"] = "cuffwatch-slice-json";
    h["values"] = std::move(values);
    return json_response(http::status::ok, h);
  }
  // float32: uint32 LE header length, the JSON header space-padded so the values start 4-byte aligned, the values.
  std::string header = h.dump();
  while ((4 + header.size()) % 4 != 0) header.push_back(' ');
  const auto n = static_cast<std::uint32_t>(header.size());
  std::string body(4, '\0');
  for (int b = 0; b < 4; ++b) body[b] = static_cast<char>((n >> (8 * b)) & 0xff);
  body += header;
  body += data;
  Response r{http::status::ok, 11};
  r.set(http::field::content_type, "application/octet-stream");
  r.body() = std::move(body);
  r.prepare_payload();
  return r;
}

int nearest_fit_level(const maps::MapFit& fit, SliceQuery& q) {
  if (!q.activation || fit.activation_levels.empty()) return 0;
  const auto& lv = fit.activation_levels;
  int best = 0;
  for (int l = 1; l < static_cast<int>(lv.size()); ++l)
    if (std::abs(lv[l] - *q.activation) < std::abs(lv[best] - *q.activation)) best = l;
  q.activation = lv[best];
  return best;
}

Response fit_response(const maps::MapFit& fit, const maps::SliceFit& f, const SliceQuery& q, const SliceLabelsExtra& labels) {
  nlohmann::json components = nlohmann::json::array();
  for (const auto& c : f.g) components.push_back({{"A", c.A}, {"x0", c.x0}, {"y0", c.y0}, {"sigma_x", c.sx}, {"sigma_y", c.sy}});
  nlohmann::json body = {
      {"map", labels.map_name},
      {"ar_deg", q.ar_deg},
      {"activation", q.activation ? nlohmann::json(*q.activation) : nlohmann::json(nullptr)},
      {"units", "percent"},
      {"form", "offset + sum_k A_k exp(-(x - x0_k)^2 / (2 sigma_x_k^2) - (y - y0_k)^2 / (2 sigma_y_k^2)), "
               "x = pe_deg / axes.x.scale_deg, y = se_deg / axes.y.scale_deg"},
      {"axes", {{"x", {{"of", "pe_deg"}, {"scale_deg", fit.pe_scale_deg}}}, {"y", {{"of", "se_deg"}, {"scale_deg", fit.se_scale_deg}}}}},
      {"K", fit.K},
      {"components", std::move(components)},
      {"offset", f.offset},
      {"rmse_pp", f.rmse_pp},
      {"max_abs_error_pp", f.max_abs_pp},
      {"converged", f.converged},
  };
  if (labels.map_set_id) body["map_set_id"] = *labels.map_set_id;
  if (labels.patient_id) body["patient_id"] = *labels.patient_id;
  return json_response(http::status::ok, body);
}

Response zones_response(const maps::ZoneSet& zs, const SliceQuery& q, const SliceLabelsExtra& labels,
                        const nlohmann::json& thresholds) {
  nlohmann::json zones = nlohmann::json::array();
  for (const auto& z : zs.zones) {
    zones.push_back({{"ellipse",
                      {{"centre_pe_deg", z.ellipse.centre_pe_deg}, {"centre_se_deg", z.ellipse.centre_se_deg},
                       {"semi_axis_a_deg", z.ellipse.semi_axis_a_deg}, {"semi_axis_b_deg", z.ellipse.semi_axis_b_deg},
                       {"angle_deg", z.ellipse.angle_deg}}},
                     {"unsafe_cells", z.unsafe_cells},
                     {"covered_cells", z.covered_cells},
                     {"peak", z.peak},
                     {"peak_pe_deg", z.peak_pe_deg},
                     {"peak_se_deg", z.peak_se_deg},
                     {"recall", z.recall()},
                     {"precision", z.precision},
                     {"iou", z.iou}});
  }
  std::size_t unsafe = 0, damped = 0;
  for (auto v : zs.unsafe_mask) unsafe += v != 0;
  for (auto v : zs.damped_band) damped += v != 0;
  nlohmann::json body = {{"map", labels.map_name},
                         {"ar_deg", q.ar_deg},
                         {"activation", q.activation ? nlohmann::json(*q.activation) : nlohmann::json(nullptr)},
                         {"units", "percent"},
                         {"thresholds", thresholds.is_null() ? nlohmann::json{{"unsafe", zs.thresholds.unsafe}, {"damped", zs.thresholds.damped}}
                                                             : thresholds},
                         {"zones", std::move(zones)},
                         {"unsafe_cells", unsafe},
                         {"damped_band_cells", damped}};
  if (labels.map_set_id) body["map_set_id"] = *labels.map_set_id;
  if (labels.patient_id) body["patient_id"] = *labels.patient_id;
  return json_response(http::status::ok, body);
}

Response fits_pending_response(const common::Error& e, const std::optional<strain::JobStatus>& job) {
  nlohmann::json body = {{"error", {{"code", e.code()}, {"message", e.what()}, {"fits", nullptr}}}};
  double retry = 5;
  if (job) {
    body["error"]["fits"] = strain::job_status_json(*job)["fits"];
    if (job->state != strain::JobState::ready) retry = job->eta_seconds > 0 ? job->eta_seconds + 5 : 5;
    else if (job->fits.eta_seconds > 0) retry = job->fits.eta_seconds;
  }
  Response r = json_response(http::status::conflict, body);
  r.set(http::field::retry_after, std::to_string(static_cast<int>(std::clamp(std::ceil(retry), 1.0, 30.0))));
  return r;
}

}  // namespace cuffwatch::server
