#include "cuffwatch/rmr/motion_run.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>

#include "cuffwatch/model/osim_reader.hpp"

namespace cuffwatch::rmr {

namespace {

using Eigen::Index;

std::string seconds_text(double t) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", t);
  return buf;
}

// Column index by label, -1 when absent.
Index column_of(const model::MotionTable& table, const std::string& label) {
  for (std::size_t c = 0; c < table.columns.size(); ++c)
    if (table.columns[c] == label) return static_cast<Index>(c);
  return -1;
}

// A triple of columns prefix_x/y/z: all three (their indices), none (empty), or RmrError for a partial one.
std::vector<Index> triple(const model::MotionTable& table, const std::string& source, const std::string& prefix, bool required) {
  std::vector<Index> at;
  std::string missing;
  for (const char* axis : {"_x", "_y", "_z"}) {
    const Index c = column_of(table, prefix + axis);
    if (c < 0) missing += (missing.empty() ? "" : ", ") + prefix + axis;
    at.push_back(c);
  }
  if (missing.empty()) return at;
  if (!required && missing.size() == (prefix + "_x, " + prefix + "_y, " + prefix + "_z").size()) return {};
  throw RmrError(source + ": no column " + missing + (required ? " (a loads file needs force_x, force_y, force_z)"
                                                               : " (" + prefix + "_x/_y/_z come all three or not at all)"));
}

// Replaces the non-finite entries of each column by the straight line between its nearest finite neighbours (the
// nearest one at either end; `fallback` for a column with none), so the filter and the splines can run.
void bridge_non_finite(const std::vector<double>& time, Eigen::MatrixXd& q, const Eigen::VectorXd& fallback) {
  const Index n = q.rows();
  for (Index c = 0; c < q.cols(); ++c) {
    Index previous = -1;
    for (Index k = 0; k < n; ++k) {
      if (std::isfinite(q(k, c))) {
        previous = k;
        continue;
      }
      Index next = k + 1;
      while (next < n && !std::isfinite(q(next, c))) ++next;
      for (Index j = k; j < next; ++j) {
        if (previous < 0 && next >= n) q(j, c) = fallback[c];
        else if (previous < 0) q(j, c) = q(next, c);
        else if (next >= n) q(j, c) = q(previous, c);
        else {
          const double s = (time[static_cast<std::size_t>(j)] - time[static_cast<std::size_t>(previous)]) /
                           (time[static_cast<std::size_t>(next)] - time[static_cast<std::size_t>(previous)]);
          q(j, c) = q(previous, c) + s * (q(next, c) - q(previous, c));
        }
      }
      k = next - 1;
    }
  }
}

}  // namespace

model::ExternalForce LoadTrack::at(double t) const {
  const std::size_t n = time.size();
  std::size_t i = model::frame_at_or_before(time, t);
  double s = 0;
  if (i + 1 < n) {
    s = (t - time[i]) / (time[i + 1] - time[i]);
    s = std::clamp(s, 0.0, 1.0);
  }
  const std::size_t j = std::min(i + 1, n - 1);
  auto lerp = [&](const Eigen::MatrixXd& m) -> model::Vec3 {
    const model::Vec3 a = m.row(static_cast<Index>(i)).transpose(), b = m.row(static_cast<Index>(j)).transpose();
    return s == 0 ? a : s == 1 ? b : model::Vec3(a + s * (b - a));
  };
  return {body, lerp(point), lerp(force), lerp(torque)};
}

LoadTrack load_track_from_table(const model::Model& model, const model::MotionTable& table, const std::string& body_name,
                                const std::string& source) {
  LoadTrack out;
  out.source = source;
  out.body = model.body_index(body_name);
  if (out.body <= 0) {
    std::string names;
    for (std::size_t b = 1; b < model.bodies.size(); ++b) names += (names.empty() ? "" : ", ") + model.bodies[b].name;
    throw RmrError(source + ": the load's body '" + body_name + "' " + (out.body == 0 ? "is ground, which takes no load" : "is not in model '" + model.name + "'") +
                   " (bodies: " + names + ")");
  }
  if (table.time.size() < 1) throw RmrError(source + ": the loads file has no rows");
  for (std::size_t k = 1; k < table.time.size(); ++k)
    if (!(table.time[k] > table.time[k - 1]))
      throw RmrError(source + ": times must increase; row " + std::to_string(k + 1) + " has t = " + seconds_text(table.time[k]) + " s after " +
                     seconds_text(table.time[k - 1]) + " s");
  out.time = table.time;
  const auto rows = static_cast<Index>(table.time.size());
  auto take = [&](const std::string& prefix, bool required, Eigen::MatrixXd& m) {
    const std::vector<Index> at = triple(table, source, prefix, required);
    m.setZero(rows, 3);
    for (std::size_t a = 0; a < at.size(); ++a) m.col(static_cast<Index>(a)) = table.values.col(at[a]);
  };
  take("force", true, out.force);
  take("torque", false, out.torque);
  take("point", false, out.point);
  return out;
}

int MotionRunResult::count(SolveOutcome o) const {
  return static_cast<int>(std::count_if(frames.begin(), frames.end(), [o](const MotionFrameRecord& f) { return f.outcome == o; }));
}

MotionRunResult run_motion(const RmrModel& rmr, const model::MotionTable& motion, const LoadTrack* load, const MotionRunOptions& options,
                           const MotionFrameCallback& on_frame) {
  const model::Model& m = rmr.model();
  const std::string& source = options.motion_source;
  const Index nf = rmr.num_free(), nm = rmr.num_muscles();
  if (std::isnan(options.lowpass_cutoff_hz) || options.lowpass_cutoff_hz == 0)
    throw RmrError("low-pass cutoff " + seconds_text(options.lowpass_cutoff_hz) + " Hz: give a cutoff > 0, or < 0 for no filtering");
  if (motion.time.empty()) throw RmrError(source + ": the motion has no frames");

  MotionRunResult out;
  for (Index i = 0; i < nm; ++i) out.muscles.push_back(rmr.columns()[static_cast<std::size_t>(i)]);
  for (Index j = 0; j < nf; ++j) out.reserves.push_back(rmr.columns()[static_cast<std::size_t>(nm + j)]);

  // The free coordinates' columns (name or state path), in radians (metres). A locked coordinate's column is noted.
  const auto samples = static_cast<Index>(motion.time.size());
  Eigen::MatrixXd raw(samples, nf);
  Eigen::VectorXd defaults(nf);
  std::vector<std::string> names;
  std::vector<char> is_free(m.coordinates.size(), 0);
  for (Index j = 0; j < nf; ++j) {
    const int ci = rmr.free_coordinates()[static_cast<std::size_t>(j)];
    is_free[static_cast<std::size_t>(ci)] = 1;
    const model::Coordinate& c = m.coordinates[static_cast<std::size_t>(ci)];
    const std::string state = "/jointset/" + m.joints[c.joint].name + "/" + c.name + "/value";
    Index col = column_of(motion, c.name);
    if (col < 0) col = column_of(motion, state);
    if (col < 0)
      throw RmrError(source + ": no column for the free coordinate '" + c.name + "' (or '" + state + "'); RMR needs every free coordinate");
    raw.col(j) = motion.values.col(col);
    if (motion.in_degrees && c.motion_type == model::MotionType::rotational) raw.col(j) *= std::numbers::pi / 180.0;
    defaults[j] = c.default_value;
    names.push_back(c.name);
  }
  for (std::size_t ci = 0; ci < m.coordinates.size(); ++ci)
    if (!is_free[ci] && (column_of(motion, m.coordinates[ci].name) >= 0))
      out.notes.push_back(m.coordinates[ci].name + " is in the motion but locked in the model: held at its default value");

  // Non-finite samples: bridged for the preprocessing, their frames refused below.
  std::vector<char> bad_sample(static_cast<std::size_t>(samples), 0);
  int bad_count = 0;
  for (Index k = 0; k < samples; ++k)
    if (!raw.row(k).allFinite()) bad_sample[static_cast<std::size_t>(k)] = 1, ++bad_count;
  Eigen::MatrixXd filled = raw;
  if (bad_count) {
    bridge_non_finite(motion.time, filled, defaults);
    out.notes.push_back(std::to_string(bad_count) + " sample(s) with a coordinate that is not finite: bridged for the filter, their frames refused");
  }

  model::CoordinatePreprocessing pre;
  pre.lowpass_cutoff_hz = options.lowpass_cutoff_hz;
  pre.spline_degree = options.spline_degree;
  pre.derivatives = options.derivatives;
  model::CoordinateTrajectories states;
  try {
    states = model::preprocess_coordinates(motion.time, filled, pre, names);
  } catch (const std::exception& e) {
    throw RmrError(source + ": " + e.what());
  }
  // The frames that stand on the motion's first and last samples. The filter resamples unless the steps are uniform
  // to the last bit (k/100 s in a file is not), and its grid then sits a few ulps off the samples: a tolerance of a
  // millionth of a step keeps the first and last sample's frames whichever side of them the grid falls.
  const double step = motion.time.size() > 1 ? (motion.time.back() - motion.time.front()) / static_cast<double>(motion.time.size() - 1) : 1.0;
  const double tol = 1e-6 * step;
  auto frame_at = [&](double t) { return model::frame_at_or_before(states.time, t + tol); };
  const std::size_t first = frame_at(motion.time.front()), last = frame_at(motion.time.back());
  const auto frames = static_cast<Index>(last - first + 1);

  if (load) {
    const double t0 = states.time[first], t1 = states.time[last];
    // The load must be known at every frame: a relative slack of 1e-9 of the span absorbs the resampling's rounding.
    const double slack = 1e-9 * std::max(1.0, std::abs(t1 - t0));
    if (load->time.empty() || load->time.front() > t0 + slack || load->time.back() < t1 - slack)
      throw RmrError(load->source + ": the load covers t = " + (load->time.empty() ? std::string("nothing") : seconds_text(load->time.front()) + " .. " +
                     seconds_text(load->time.back()) + " s") + ", the motion t = " + seconds_text(t0) + " .. " + seconds_text(t1) +
                     " s: the load must cover the whole motion");
  }

  out.time.assign(states.time.begin() + static_cast<std::ptrdiff_t>(first), states.time.begin() + static_cast<std::ptrdiff_t>(last) + 1);
  out.q = states.q.middleRows(static_cast<Index>(first), frames);
  out.qdot = states.qdot.middleRows(static_cast<Index>(first), frames);
  out.qddot = states.qddot.middleRows(static_cast<Index>(first), frames);
  out.activations.setZero(frames, nm);
  out.reserve_controls.setZero(frames, nf);
  out.gh_force.setZero(frames, 3);
  out.cone_angle.setZero(frames);
  out.cone_limit.setZero(frames);
  out.frames.resize(static_cast<std::size_t>(frames));

  // A frame is bad where a raw sample it stands on is bad: the sample itself, or both neighbours after resampling.
  auto frame_is_bad = [&](double t, Index& bad_column) {
    if (!bad_count) return false;
    const std::size_t j = model::frame_at_or_before(motion.time, t + tol);
    std::vector<std::size_t> on{j};
    if (std::abs(motion.time[j] - t) > tol && j + 1 < motion.time.size()) on.push_back(j + 1);
    for (std::size_t s : on)
      if (bad_sample[s])
        for (Index c = 0; c < nf; ++c)
          if (!std::isfinite(raw(static_cast<Index>(s), c))) return bad_column = c, true;
    return false;
  };

  RmrData data(rmr);
  FrameProblem problem(rmr);
  FrameSolution solution(rmr);
  FrameSolver solver(rmr, options.solver);
  Eigen::VectorXd q(nf), qdot(nf), qddot(nf), previous(nm), none(0);
  bool have_previous = false;
  double previous_time = 0;
  std::vector<model::ExternalForce> external;
  using Clock = std::chrono::steady_clock;
  for (Index k = 0; k < frames; ++k) {
    const double t = out.time[static_cast<std::size_t>(k)];
    q = out.q.row(k).transpose(), qdot = out.qdot.row(k).transpose(), qddot = out.qddot.row(k).transpose();
    Index bad_column = -1;
    if (frame_is_bad(t, bad_column)) q[bad_column] = std::numeric_limits<double>::quiet_NaN();   // build_frame names it
    external.clear();
    if (load) external.push_back(load->at(t));
    const Clock::time_point b0 = Clock::now();
    build_frame(rmr, data, q, qdot, qddot, external, have_previous ? Eigen::Ref<const Eigen::VectorXd>(previous) : Eigen::Ref<const Eigen::VectorXd>(none),
                t - previous_time, options.frame, problem);
    const double build_seconds = std::chrono::duration<double>(Clock::now() - b0).count();
    solver.solve(problem, solution);

    MotionFrameRecord& r = out.frames[static_cast<std::size_t>(k)];
    r.frame_status = problem.status;
    r.outcome = solution.outcome;
    r.solver_status = solution.solver_status;
    r.message = solution.message;
    r.iterations = solution.iterations;
    r.solve_seconds = solution.solve_seconds;
    r.build_seconds = build_seconds;
    r.acceleration_residual = solution.acceleration_residual;
    out.activations.row(k) = solution.activations.transpose();
    out.reserve_controls.row(k) = solution.reserves.transpose();
    out.gh_force.row(k) = solution.gh_force.transpose();
    out.cone_angle[k] = solution.cone_angle;
    out.cone_limit[k] = solution.cone_limit;
    if (!problem.ok()) out.q.row(k) = q.transpose();   // the frame as refused (NaN where the motion had it)
    if (solution.outcome != SolveOutcome::refused) {   // as RmrStream: solved or kept bound the next frame
      previous = solution.activations;
      previous_time = t;
      have_previous = true;
    }
    if (on_frame) on_frame(static_cast<std::size_t>(k), t, problem, solution);
  }
  return out;
}

}  // namespace cuffwatch::rmr
