// One PE × SE slice of a map set as the API serves it: the slice query (AR, activation, format) read strictly
// against the set's grid and levels, and the slice or its zones answered as JSON, PNG or float32.
#pragma once

#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/maps/gaussian_fit.hpp"
#include "cuffwatch/strain/map_build_jobs.hpp"
#include "cuffwatch/maps/map_slice.hpp"
#include "cuffwatch/maps/zones.hpp"
#include "cuffwatch/strain/map_set.hpp"
#include "http/request_context.hpp"
#include "http/types.hpp"

namespace cuffwatch::server {

enum class SliceFormat { json, png, f32 };

// Which slice: the AR node nearest `ar` (default: the node nearest 0°; ties to the lower node, as
// PoseGrid::nearest_node), the activation level nearest `activation` on an active set (default its first level;
// refused on a passive set), the format (default json). invalid_query naming the parameter when one is out of
// the set's range, not a number, or unknown.
struct SliceQuery {
  int i_ar = 0;
  int level = 0;
  double ar_deg = 0;
  std::optional<double> activation;
  SliceFormat format = SliceFormat::json;
};
SliceQuery read_slice_query(const RequestContext& ctx, const strain::MapSetSpec& spec, bool with_format);

// The header of both the JSON and the float32 forms (maps::slice_f32's), with `extra` fields merged in.
struct SliceLabelsExtra {
  std::string map_name;
  std::optional<long long> map_set_id, patient_id;
};

// `zones` (optional) are outlined on a PNG instead of the zones of `thresholds` (a patient's cuff zones).
Response slice_response(const maps::MapSlice& slice, const SliceQuery& q, const SliceLabelsExtra& labels,
                        const maps::ZoneThresholds& thresholds, const maps::ZoneSet* zones = nullptr);
// The Gaussian fit of one slice (`slice`: the stored one, or a patient's scaled copy, of `fit`'s slice at q): its
// K components on the normalised axes with the axes' scales, the offset, and its RMSE and max error (docs/api.md).
Response fit_response(const maps::MapFit& fit, const maps::SliceFit& slice, const SliceQuery& q, const SliceLabelsExtra& labels);
// The fit's level nearest the slice query's (ties to the lower), which `q` then names: an active set's fits cover
// every level (strain::map_set_fit_levels), so this is the slice's own level; a fit of some levels would give the
// nearest of those. Returns fit.at's level index (0 on a passive set).
int nearest_fit_level(const maps::MapFit& fit, SliceQuery& q);
// 409 for a fit that is not stored yet (strain::load_map_set_fit's "fits_pending"): the error with the set's fit
// progress in error.fits {"status", "percent", "eta_s", …} (null when no job knows the set) and a Retry-After header (the fit's
// ETA, 1 … 30 s; 5 when unknown).
Response fits_pending_response(const common::Error& e, const std::optional<strain::JobStatus>& job);

// `thresholds`: what the zones were computed against, as the response states it ({"unsafe", "damped"} in strain %,
// or a patient's per-tendon thresholds for their cuff zones); null: zones.thresholds.
Response zones_response(const maps::ZoneSet& zones, const SliceQuery& q, const SliceLabelsExtra& labels,
                        const nlohmann::json& thresholds = nullptr);

}  // namespace cuffwatch::server
