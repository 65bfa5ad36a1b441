// cuffwatch-rmr: rapid muscle redundancy (issue 6) over a motion file, in batch.
//   cuffwatch-rmr MODEL --motion FILE [--loads FILE --load-body NAME] [--no-cone] [--lowpass HZ] --out-prefix P
//                 [--export-frames FILE.jsonl]
// writes P_activation.sto (muscle activations, one column per muscle, as OpenSim's StaticOptimization activation
// file), P_reserves.sto (reserve controls), P_gh.sto (GH reaction on the scapula in ground, N; cone angle and limit,
// degrees; per-frame status codes, iterations and times, with a legend in the header). MODEL: an .osim file or a
// product model file (.cwmodel.json). Exit status: 0 every frame solved, 3 some frames not (their status says why;
// the files are still written), 1 a file that cannot be used, 2 a usage error. docs/rmr.md, "Batch runs and the CLI".
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <numbers>
#include <optional>
#include <string>
#include <vector>

#include "cuffwatch/common/text.hpp"
#include "cuffwatch/model/model_file.hpp"
#include "cuffwatch/model/motion.hpp"
#include "cuffwatch/rmr/frame_export.hpp"
#include "cuffwatch/rmr/motion_run.hpp"

using namespace cuffwatch;

namespace {

constexpr const char* kUsage =
    "usage: cuffwatch-rmr MODEL --motion FILE [--loads FILE --load-body NAME] [--no-cone] [--lowpass HZ] --out-prefix P\n"
    "                     [--export-frames FILE.jsonl]\n"
    "MODEL: an OpenSim .osim file or a cuffwatch model file (data/models/*.cwmodel.json)\n"
    "--motion: coordinates (.mot/.sto; degrees or radians as its header says) with every free coordinate of the model\n"
    "--loads: force_x force_y force_z [torque_x torque_y torque_z] [point_x point_y point_z] over time (N, N·m in ground;\n"
    "         the point in the body's frame, m), on the body --load-body names (the elbow brace: ulna)\n"
    "--lowpass HZ: zero-phase low-pass of the coordinates (default 3, the authors'; a negative value: none)\n"
    "--no-cone: without the glenohumeral stability cone\n"
    "writes P_activation.sto, P_reserves.sto, P_gh.sto; --export-frames: every frame's problem as JSON Lines\n";

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// The legend of the coded columns of P_gh.sto, one header line each (write_sto's notes).
template <class Enum, int N>
std::string legend(const char* column) {
  std::string s = std::string(column) + ":";
  for (int i = 0; i < N; ++i) s += (i ? ", " : " ") + std::to_string(i) + " " + std::string(rmr::to_string(static_cast<Enum>(i)));
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) return std::fputs(kUsage, stderr), 2;
  const std::string model_file = argv[1];
  if (model_file.rfind("--", 0) == 0) return std::fputs(kUsage, stderr), 2;
  std::string motion_file, loads_file, load_body, prefix, export_file;
  rmr::MotionRunOptions options;
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--motion" && i + 1 < argc) motion_file = argv[++i];
    else if (a == "--loads" && i + 1 < argc) loads_file = argv[++i];
    else if (a == "--load-body" && i + 1 < argc) load_body = argv[++i];
    else if (a == "--out-prefix" && i + 1 < argc) prefix = argv[++i];
    else if (a == "--export-frames" && i + 1 < argc) export_file = argv[++i];
    else if (a == "--no-cone") options.solver.cone = false;
    else if (a == "--lowpass" && i + 1 < argc) {
      if (!common::parse_finite_number(argv[++i], options.lowpass_cutoff_hz) || options.lowpass_cutoff_hz == 0)
        return std::fprintf(stderr, "cuffwatch-rmr: --lowpass needs a number of Hz (> 0, or < 0 for none), not '%s'\n", argv[i]), 2;
    }
    else return std::fprintf(stderr, "cuffwatch-rmr: unknown option or missing value: %s\n%s", a.c_str(), kUsage), 2;
  }
  if (motion_file.empty() || prefix.empty()) return std::fputs(kUsage, stderr), 2;
  if (loads_file.empty() != load_body.empty())
    return std::fprintf(stderr, "cuffwatch-rmr: --loads and --load-body go together (the body the load acts on, e.g. ulna)\n"), 2;

  try {
    const model::Model m = model::read_model_file(model_file);
    const rmr::RmrModel rmr(m);
    // Non-finite values are read: RMR refuses their frames one by one (a status per frame) instead of the whole file.
    const model::MotionTable motion = model::read_motion_file(motion_file, true);
    options.motion_source = motion_file;
    std::optional<rmr::LoadTrack> load;
    if (!loads_file.empty()) load = rmr::load_track_from_table(m, model::read_motion_file(loads_file, true), load_body, loads_file);

    std::ofstream exported;
    if (!export_file.empty()) {
      exported.open(export_file);
      if (!exported) throw model::ModelError(export_file + ": cannot write the file");
    }
    const rmr::FrameExportContext context{options.solver.cone, options.solver.retry_band, options.frame.acceleration_band};
    // Progress about once a second on stderr, for long runs.
    using Clock = std::chrono::steady_clock;
    const Clock::time_point start = Clock::now();
    Clock::time_point reported = start;
    const double t_end = motion.time.empty() ? 0 : motion.time.back();
    int unsolved = 0;
    const rmr::MotionFrameCallback on_frame = [&](std::size_t k, double t, const rmr::FrameProblem& p, const rmr::FrameSolution& s) {
      if (exported.is_open()) rmr::write_frame_jsonl(exported, rmr, k, t, p, s, context);
      unsolved += !s.converged();
      const Clock::time_point now = Clock::now();
      if (now - reported >= std::chrono::seconds(1)) {
        reported = now;
        std::fprintf(stderr, "cuffwatch-rmr: %zu frames, t = %.3f of %.3f s, %d not solved\n", k + 1, t, t_end, unsolved);
      }
    };
    const rmr::MotionRunResult r = rmr::run_motion(rmr, motion, load ? &*load : nullptr, options, on_frame);
    const double wall = std::chrono::duration<double>(Clock::now() - start).count();
    if (exported.is_open()) {
      exported.close();
      if (!exported) throw model::ModelError(export_file + ": write failed");
    }
    for (const auto& n : r.notes) std::fprintf(stderr, "cuffwatch-rmr: note: %s\n", n.c_str());
    int shown = 0;
    for (std::size_t k = 0; k < r.frames.size(); ++k) {
      const auto& f = r.frames[k];
      if (f.outcome == rmr::SolveOutcome::solved) continue;
      if (++shown <= 20)
        std::fprintf(stderr, "cuffwatch-rmr: t = %.6g s: %s: %s\n", r.time[k], std::string(rmr::to_string(f.outcome)).c_str(), f.message.c_str());
    }
    if (shown > 20) std::fprintf(stderr, "cuffwatch-rmr: ... and %d more frames not solved at once (P_gh.sto has every frame's status)\n", shown - 20);

    const auto frames = static_cast<Eigen::Index>(r.time.size());
    model::write_sto(prefix + "_activation.sto", "RMR activations", r.muscles, r.time, r.activations);
    model::write_sto(prefix + "_reserves.sto", "RMR reserve controls", r.reserves, r.time, r.reserve_controls);
    const std::vector<std::string> gh_columns = {"gh_force_x", "gh_force_y", "gh_force_z", "cone_angle_deg", "cone_limit_deg",
                                                 "frame_status", "outcome", "iterations", "solve_ms", "build_ms"};
    Eigen::MatrixXd gh(frames, static_cast<Eigen::Index>(gh_columns.size()));
    std::vector<double> solve_ms, build_ms;
    for (Eigen::Index k = 0; k < frames; ++k) {
      const auto& f = r.frames[static_cast<std::size_t>(k)];
      gh.row(k).head(3) = r.gh_force.row(k);
      gh(k, 3) = r.cone_angle[k] * 180.0 / std::numbers::pi;
      gh(k, 4) = r.cone_limit[k] * 180.0 / std::numbers::pi;
      gh(k, 5) = static_cast<int>(f.frame_status);
      gh(k, 6) = static_cast<int>(f.outcome);
      gh(k, 7) = f.iterations;
      gh(k, 8) = 1e3 * f.solve_seconds;
      gh(k, 9) = 1e3 * f.build_seconds;
      solve_ms.push_back(gh(k, 8)), build_ms.push_back(gh(k, 9));
    }
    const std::vector<std::string> notes = {
        "GH reaction: the force the humerus exerts on the scapula, in ground, N; cone angle from the humeral-head to glenoid-centre axis, degrees",
        legend<rmr::FrameStatus, 6>("frame_status"), legend<rmr::SolveOutcome, 4>("outcome"),
        std::string("cone: ") + (options.solver.cone ? "on" : "off (--no-cone)") + "; solve_ms, build_ms: wall time per frame"};
    model::write_sto(prefix + "_gh.sto", "RMR glenohumeral reaction", gh_columns, r.time, gh, false, notes);

    const int not_converged = static_cast<int>(r.frames.size()) - r.converged_frames();
    std::printf("wrote %zu activations, %zu reserves and the GH reaction at %lld frames (t = %.6g .. %.6g s) to %s_activation.sto, "
                "%s_reserves.sto, %s_gh.sto\n",
                r.muscles.size(), r.reserves.size(), static_cast<long long>(frames), r.time.front(), r.time.back(), prefix.c_str(), prefix.c_str(),
                prefix.c_str());
    std::printf("frames: %d solved, %d solved with the retry band, %d kept the previous solution, %d refused; cone %s\n",
                r.count(rmr::SolveOutcome::solved), r.count(rmr::SolveOutcome::solved_retry), r.count(rmr::SolveOutcome::kept_previous),
                r.count(rmr::SolveOutcome::refused), options.solver.cone ? "on" : "off");
    std::printf("time: median solve %.3f ms, median build %.3f ms per frame; %.3f s in all\n", median(solve_ms), median(build_ms), wall);
    if (!export_file.empty()) std::printf("exported %lld frames to %s\n", static_cast<long long>(frames), export_file.c_str());
    return not_converged == 0 ? 0 : 3;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "cuffwatch-rmr: %s\n", e.what());
    return 1;
  }
}
