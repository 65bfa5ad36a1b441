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

GeneralizedForceTable inverse_dynamics_over_motion(const Model& model, const MotionTable& motion, const InverseDynamicsRun& run,
                                                   std::vector<std::string>* missing) {
  if (motion.time.empty()) throw ModelError(motion.name + ": the motion has no frames");
  if (std::isnan(run.start_time) || std::isnan(run.end_time) || run.start_time > run.end_time) {
    char buf[128];
    std::snprintf(buf, sizeof buf, "inverse dynamics: start time %g s is after end time %g s", run.start_time, run.end_time);
    throw ModelError(buf);
  }
  const Eigen::MatrixXd q = coordinates_from_motion(model, motion, missing);
  std::vector<std::string> names;
  for (const Coordinate& c : model.coordinates) names.push_back(c.name);
  const CoordinateTrajectories states = preprocess_coordinates(motion.time, q, run.preprocessing, names);

  const double start = std::isfinite(run.start_time) ? run.start_time : motion.time.front();
  const double end = std::isfinite(run.end_time) ? run.end_time : motion.time.back();
  const std::size_t first = frame_at_or_before(states.time, start), last = frame_at_or_before(states.time, end);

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
