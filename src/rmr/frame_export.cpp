#include "cuffwatch/rmr/frame_export.hpp"

#include <cmath>

#include <nlohmann/json.hpp>

namespace cuffwatch::rmr {

namespace {

using nlohmann::json;

json number(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

template <class V>
json vector_json(const V& v) {
  json a = json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(number(v[i]));
  return a;
}

template <class M>
json rows_json(const M& m) {
  json a = json::array();
  for (Eigen::Index r = 0; r < m.rows(); ++r) a.push_back(vector_json(m.row(r)));
  return a;
}

}  // namespace

std::string frame_json(const RmrModel& rmr, std::size_t frame, double time, const FrameProblem& p, const FrameSolution& s,
                       const FrameExportContext& context) {
  json j;
  j["frame"] = frame;
  j["time"] = number(time);
  j["status"] = std::string(to_string(p.status));
  j["message"] = p.message;
  j["columns"] = rmr.columns();
  j["num_muscles"] = rmr.num_muscles();
  j["cone"] = context.cone;
  j["band"] = number(context.band);
  j["retry_band"] = number(context.retry_band);
  if (p.ok()) {
    j["weights"] = vector_json(p.weights);
    j["A_acc"] = rows_json(p.A_acc);
    j["b"] = vector_json(p.b);
    j["acc_lower"] = vector_json(p.acc_lower);
    j["acc_upper"] = vector_json(p.acc_upper);
    j["lower"] = vector_json(p.lower);
    j["upper"] = vector_json(p.upper);
    j["A_F"] = rows_json(p.A_F);
    j["F0"] = vector_json(p.F0);
    j["cone_axis"] = vector_json(p.axis);
    j["normal_plane"] = rows_json(p.normal_plane);
    j["theta_max"] = number(p.theta_max);
  }
  j["ours"] = {{"x", vector_json(s.x)},
               {"outcome", std::string(to_string(s.outcome))},
               {"solver_status", std::string(opt::to_string(s.solver_status))},
               {"iterations", s.iterations},
               {"solve_seconds", number(s.solve_seconds)},
               {"gh_force", vector_json(s.gh_force)},
               {"cone_angle", number(s.cone_angle)}};
  return j.dump();
}

void write_frame_jsonl(std::ostream& out, const RmrModel& rmr, std::size_t frame, double time, const FrameProblem& problem,
                       const FrameSolution& solution, const FrameExportContext& context) {
  out << frame_json(rmr, frame, time, problem, solution, context) << '\n';
}

}  // namespace cuffwatch::rmr
