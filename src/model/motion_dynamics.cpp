#include "cuffwatch/model/motion_dynamics.hpp"

#include <cmath>
#include <cstdio>

#include "cuffwatch/model/dynamics.hpp"
#include "cuffwatch/model/osim_reader.hpp"

namespace cuffwatch::model {

std::string generalized_force_label(const Coordinate& coordinate) {
  switch (coordinate.motion_type) {
    case MotionType::rotational: return coordinate.name + "_moment";
    case MotionType::translational: return coordinate.name + "_force";
    case MotionType::coupled: break;
  }
  return coordinate.name;
}

PreparedMotion prepare_motion(const Model& model, const MotionTable& motion, const CoordinatePreprocessing& preprocessing, double start_time,
                              double end_time, const std::string& analysis, std::vector<std::string>* missing) {
  if (motion.time.empty()) throw ModelError(motion.name + ": the motion has no frames");
  if (std::isnan(start_time) || std::isnan(end_time) || start_time > end_time) {
    char buf[128];
    std::snprintf(buf, sizeof buf, ": start time %g s is after end time %g s", start_time, end_time);
    throw ModelError(analysis + buf);
  }
  const Eigen::MatrixXd q = coordinates_from_motion(model, motion, missing);
  std::vector<std::string> names;
  for (const Coordinate& c : model.coordinates) names.push_back(c.name);
  PreparedMotion out;
  out.states = preprocess_coordinates(motion.time, q, preprocessing, names);
  const double start = std::isfinite(start_time) ? start_time : motion.time.front();
  const double end = std::isfinite(end_time) ? end_time : motion.time.back();
  out.first = frame_at_or_before(out.states.time, start), out.last = frame_at_or_before(out.states.time, end);
  return out;
}

GeneralizedForceTable inverse_dynamics_over_motion(const Model& model, const MotionTable& motion, const InverseDynamicsRun& run,
                                                   std::vector<std::string>* missing) {
  const PreparedMotion prepared = prepare_motion(model, motion, run.preprocessing, run.start_time, run.end_time, "inverse dynamics", missing);
  const CoordinateTrajectories& states = prepared.states;
  const std::size_t first = prepared.first, last = prepared.last;

  GeneralizedForceTable out;
  for (const Coordinate& c : model.coordinates) out.columns.push_back(generalized_force_label(c));
  const auto frames = static_cast<Eigen::Index>(last - first + 1);
  const auto nc = static_cast<Eigen::Index>(model.coordinates.size());
  out.values.resize(frames, nc);
  out.time.reserve(static_cast<std::size_t>(frames));
  Data data(model);
  Eigen::VectorXd qf(nc), uf(nc), af(nc), tau(nc);
  for (Eigen::Index k = 0; k < frames; ++k) {
    const auto f = static_cast<Eigen::Index>(first) + k;
    out.time.push_back(states.time[static_cast<std::size_t>(f)]);
    qf = states.q.row(f).transpose();
    uf = states.qdot.row(f).transpose();
    af = states.qddot.row(f).transpose();
    inverse_dynamics(model, data, qf, uf, af, {}, tau);
    out.values.row(k) = tau.transpose();
  }
  return out;
}

}  // namespace cuffwatch::model
