// cuffwatch-model: the musculoskeletal model from the command line.
//   cuffwatch-model info MODEL [--json]
//   cuffwatch-model lengths MODEL --motion FILE --out FILE.sto
//   cuffwatch-model moment-arms MODEL --motion FILE --out FILE.sto   (m/rad or m/m; r = -dl/dq, exact)
//   cuffwatch-model convert MODEL.osim --out FILE --licence TEXT --attribution TEXT
//   cuffwatch-model inverse-dynamics MODEL --motion FILE [--lowpass HZ] [--start T] [--end T] --out FILE.sto
//     (generalised forces as OpenSim's AnalyzeTool/InverseDynamics writes them: <coord>_moment, <coord>_force)
//   cuffwatch-model static-optimization MODEL --motion FILE [--lowpass HZ] [--start T] [--end T] [--exponent P]
//       [--renamed-thelen] --out-prefix P   (P_activation.sto, P_force.sto as OpenSim's StaticOptimization writes them)
// MODEL is an OpenSim .osim file (3.x or 4.x) or one of the product's model files (data/models/*.cwmodel.json,
// written by `convert`); the content decides which. Angles are shown in degrees, lengths in metres.
#include <cstdio>
#include <cstring>
#include <limits>
#include <numbers>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cuffwatch/common/text.hpp"
#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/millard_muscle.hpp"
#include "cuffwatch/model/model_file.hpp"
#include "cuffwatch/model/motion.hpp"
#include "cuffwatch/model/motion_dynamics.hpp"
#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/model/static_optimization.hpp"

using namespace cuffwatch;
using namespace cuffwatch::model;

namespace {

constexpr const char* kUsage =
    "usage: cuffwatch-model info MODEL [--json]\n"
    "       cuffwatch-model lengths MODEL --motion FILE --out FILE.sto\n"
    "       cuffwatch-model moment-arms MODEL --motion FILE --out FILE.sto\n"
    "       cuffwatch-model convert MODEL.osim --out FILE --licence TEXT --attribution TEXT\n"
    "       cuffwatch-model inverse-dynamics MODEL --motion FILE [--lowpass HZ] [--start T] [--end T] --out FILE.sto\n"
    "       cuffwatch-model static-optimization MODEL --motion FILE [--lowpass HZ] [--start T] [--end T] [--exponent P]\n"
    "                       [--renamed-thelen] --out-prefix P\n"
    "       cuffwatch-model strain MODEL --motion FILE [--activation A] [--renamed-thelen] --out FILE.sto\n"
    "MODEL: an OpenSim .osim file or a cuffwatch model file (data/models/*.cwmodel.json)\n";

const char* motion_name(MotionType t) {
  return t == MotionType::rotational ? "rotational" : t == MotionType::translational ? "translational" : "coupled";
}
const char* shape_name(WrapShape s) {
  switch (s) {
    case WrapShape::sphere: return "WrapSphere";
    case WrapShape::cylinder: return "WrapCylinder";
    case WrapShape::ellipsoid: return "WrapEllipsoid";
    case WrapShape::torus: return "WrapTorus";
  }
  return "?";
}
double shown(const Coordinate& c, double v) { return c.motion_type == MotionType::translational ? v : v * 180.0 / std::numbers::pi; }

nlohmann::json info_json(const Model& m) {
  using nlohmann::json;
  json j = {{"name", m.name}, {"file", m.source_file}, {"opensim_version", m.version}};
  for (std::size_t b = 0; b < m.bodies.size(); ++b)
    j["bodies"].push_back({{"name", m.bodies[b].name}, {"mass_kg", m.bodies[b].mass}});
  for (const auto& jt : m.joints)
    j["joints"].push_back({{"name", jt.name}, {"type", jt.type_name}, {"parent", m.bodies[jt.parent_body].name}, {"child", m.bodies[jt.child_body].name}});
  for (const auto& c : m.coordinates) {
    const bool rot = c.motion_type != MotionType::translational;
    j["coordinates"].push_back({{"name", c.name}, {"joint", m.joints[c.joint].name}, {"motion_type", motion_name(c.motion_type)},
                                {"unit", rot ? "deg" : "m"}, {"default", shown(c, c.default_value)},
                                {"range", {shown(c, c.range_min), shown(c, c.range_max)}}, {"locked", c.locked}, {"clamped", c.clamped}});
  }
  for (const auto& mu : m.muscles) {
    json wraps = json::array();
    for (const auto& w : mu.path.wraps) wraps.push_back(m.wrap_objects[w.wrap_object].name);
    j["muscles"].push_back({{"name", mu.name}, {"type", mu.type_name}, {"path_points", mu.path.points.size()}, {"wraps", wraps}});
  }
  j["actuators"] = json::array();
  for (const auto& a : m.actuators)
    j["actuators"].push_back({{"name", a.name}, {"coordinate", m.coordinates[a.coordinate].name}, {"optimal_force", a.optimal_force}});
  j["gravity"] = {m.gravity.x(), m.gravity.y(), m.gravity.z()};
  for (const auto& w : m.wrap_objects)
    j["wrap_objects"].push_back({{"name", w.name}, {"type", shape_name(w.shape)}, {"body", m.bodies[w.body].name}, {"active", w.active}});
  for (const auto& mk : m.markers) j["markers"].push_back({{"name", mk.name}, {"body", m.bodies[mk.body].name}});
  for (const auto& c : m.constraints) j["constraints"].push_back({{"name", c.name}, {"type", c.type_name}, {"enforced", c.enforced}});
  return j;
}

void print_info(const Model& m) {
  std::printf("model %s (%s, OpenSim document version %d)\n", m.name.c_str(), m.source_file.c_str(), m.version);
  std::printf("\nbodies (%zu, incl. ground):\n", m.bodies.size());
  for (const auto& b : m.bodies) std::printf("  %-24s %8.4f kg\n", b.name.c_str(), b.mass);
  std::printf("\njoints (%zu):\n", m.joints.size());
  for (const auto& j : m.joints)
    std::printf("  %-24s %-22s %s -> %s\n", j.name.c_str(), j.type_name.c_str(), m.bodies[j.parent_body].name.c_str(),
                m.bodies[j.child_body].name.c_str());
  std::printf("\ncoordinates (%zu):\n", m.coordinates.size());
  for (const auto& c : m.coordinates) {
    const char* unit = c.motion_type == MotionType::translational ? "m" : "deg";
    std::printf("  %-24s %-13s default %10.4f %-3s range [%10.4f, %10.4f]%s%s\n", c.name.c_str(), motion_name(c.motion_type),
                shown(c, c.default_value), unit, shown(c, c.range_min), shown(c, c.range_max), c.locked ? " locked" : "",
                c.clamped ? " clamped" : "");
  }
  std::printf("\nmuscles (%zu):\n", m.muscles.size());
  for (const auto& mu : m.muscles) {
    std::string wraps;
    for (const auto& w : mu.path.wraps) wraps += (wraps.empty() ? " wraps: " : ", ") + m.wrap_objects[w.wrap_object].name;
    std::printf("  %-24s %-32s %2zu points%s\n", mu.name.c_str(), mu.type_name.c_str(), mu.path.points.size(), wraps.c_str());
  }
  if (!m.actuators.empty()) {
    std::printf("\ncoordinate actuators (%zu):\n", m.actuators.size());
    for (const auto& a : m.actuators)
      std::printf("  %-24s on %-16s optimal force %g\n", a.name.c_str(), m.coordinates[a.coordinate].name.c_str(), a.optimal_force);
  }
  std::printf("\nwrap objects (%zu):\n", m.wrap_objects.size());
  for (const auto& w : m.wrap_objects) std::printf("  %-24s %-14s on %s\n", w.name.c_str(), shape_name(w.shape), m.bodies[w.body].name.c_str());
  std::printf("\nmarkers (%zu):\n", m.markers.size());
  for (const auto& mk : m.markers) std::printf("  %-24s on %s\n", mk.name.c_str(), m.bodies[mk.body].name.c_str());
  std::printf("\nconstraints (%zu):\n", m.constraints.size());
  for (const auto& c : m.constraints) std::printf("  %-24s %s%s\n", c.name.c_str(), c.type_name.c_str(), c.enforced ? "" : " (not enforced)");
}

int lengths(const Model& m, const std::string& motion_file, const std::string& out) {
  const MotionTable motion = read_motion_file(motion_file);
  std::vector<std::string> missing;
  const Eigen::MatrixXd q = coordinates_from_motion(m, motion, &missing);
  for (const auto& c : missing) std::fprintf(stderr, "cuffwatch-model: note: %s is not in the motion; using its default value\n", c.c_str());
  Eigen::MatrixXd l(q.rows(), static_cast<Eigen::Index>(m.muscles.size()));
  Data data(m);
  for (Eigen::Index f = 0; f < q.rows(); ++f) {
    const Eigen::VectorXd qf = q.row(f).transpose();
    forward_kinematics(m, data, qf);
    for (std::size_t i = 0; i < m.muscles.size(); ++i) l(f, static_cast<Eigen::Index>(i)) = path_length(m, data, m.muscles[i].path, qf);
  }
  std::vector<std::string> columns;
  for (const auto& mu : m.muscles) columns.push_back("/forceset/" + mu.name + "|length");
  write_sto(out, "muscle_lengths", columns, motion.time, l);
  std::printf("wrote %zu muscle lengths at %lld frames to %s\n", m.muscles.size(), static_cast<long long>(q.rows()), out.c_str());
  return 0;
}

// One column per (muscle, coordinate) pair whose moment arm is not zero over the whole motion.
int moment_arms(const Model& m, const std::string& motion_file, const std::string& out) {
  const MotionTable motion = read_motion_file(motion_file);
  const Eigen::MatrixXd q = coordinates_from_motion(m, motion);
  const auto nc = static_cast<Eigen::Index>(m.coordinates.size());
  Eigen::MatrixXd all(q.rows(), static_cast<Eigen::Index>(m.muscles.size()) * nc);
  Data data(m);
  Eigen::VectorXd dl(nc);
  for (Eigen::Index f = 0; f < q.rows(); ++f) {
    const Eigen::VectorXd qf = q.row(f).transpose();
    forward_kinematics(m, data, qf);
    for (std::size_t i = 0; i < m.muscles.size(); ++i) {
      path_length_derivative(m, data, m.muscles[i].path, qf, dl);
      all.row(f).segment(static_cast<Eigen::Index>(i) * nc, nc) = -dl.transpose();
    }
  }
  std::vector<std::string> columns;
  std::vector<Eigen::Index> keep;
  for (std::size_t i = 0; i < m.muscles.size(); ++i)
    for (Eigen::Index c = 0; c < nc; ++c) {
      const Eigen::Index col = static_cast<Eigen::Index>(i) * nc + c;
      if (all.col(col).cwiseAbs().maxCoeff() < 1e-12) continue;  // rounding only: the coordinate moves the whole path rigidly
      keep.push_back(col);
      columns.push_back("/forceset/" + m.muscles[i].name + "|moment_arm_" + m.coordinates[static_cast<std::size_t>(c)].name);
    }
  Eigen::MatrixXd kept(q.rows(), static_cast<Eigen::Index>(keep.size()));
  for (std::size_t k = 0; k < keep.size(); ++k) kept.col(static_cast<Eigen::Index>(k)) = all.col(keep[k]);
  write_sto(out, "moment_arms", columns, motion.time, kept);
  std::printf("wrote %zu moment-arm columns at %lld frames to %s\n", keep.size(), static_cast<long long>(q.rows()), out.c_str());
  return 0;
}

// Gravity and the motion only (OpenSim's InverseDynamics analysis with use_model_force_set = false); coordinates
// padded, low-pass filtered (--lowpass) and differentiated as the AnalyzeTool does.
int inverse_dynamics_cmd(const Model& m, const std::string& motion_file, const std::string& out, const InverseDynamicsRun& run) {
  const MotionTable motion = read_motion_file(motion_file);
  std::vector<std::string> missing;
  const GeneralizedForceTable tau = inverse_dynamics_over_motion(m, motion, run, &missing);
  for (const auto& c : missing) std::fprintf(stderr, "cuffwatch-model: note: %s is not in the motion; using its default value\n", c.c_str());
  write_sto(out, "Inverse Dynamics", tau.columns, tau.time, tau.values);
  std::printf("wrote %zu generalised forces at %zu frames (t = %.6g .. %.6g s) to %s\n", tau.columns.size(), tau.time.size(),
              tau.time.front(), tau.time.back(), out.c_str());
  return 0;
}

// OpenSim's StaticOptimization analysis (model force set, muscle physiology on); --renamed-thelen reads Thelen2003Muscles
// as Millard2012EquilibriumMuscles, as OpenSim's own arm26 test does. A frame whose solve fails is reported and kept.
int static_optimization_cmd(const Model& m, const std::string& motion_file, const std::string& prefix, const StaticOptimizationRun& run) {
  const MotionTable motion = read_motion_file(motion_file);
  std::vector<std::string> missing;
  const StaticOptimizationResult so = static_optimization_over_motion(m, motion, run, &missing);
  for (const auto& c : missing) std::fprintf(stderr, "cuffwatch-model: note: %s is not in the motion; using its default value\n", c.c_str());
  for (std::size_t f = 0; f < so.frames.size(); ++f)
    if (!so.frames[f].converged())
      std::fprintf(stderr, "cuffwatch-model: warning: t = %.6g s: the optimiser stopped with %s after %d iterations (%s)\n", so.time[f],
                   std::string(opt::to_string(so.frames[f].status)).c_str(), so.frames[f].iterations, so.frames[f].message.c_str());
  write_sto(prefix + "_activation.sto", "Static Optimization", so.columns, so.time, so.activations);
  write_sto(prefix + "_force.sto", "Static Optimization", so.columns, so.time, so.forces);
  std::printf("wrote %zu activations and forces at %zu frames (t = %.6g .. %.6g s, %d not converged) to %s_activation.sto, %s_force.sto\n",
              so.columns.size(), so.time.size(), so.time.front(), so.time.back(), so.failed_frames(), prefix.c_str(), prefix.c_str());
  return so.failed_frames() == 0 ? 0 : 3;
}

}  // namespace

// Tendon strain of every muscle at every frame: compliant-tendon static equilibrium (fibre speed 0) at the
// muscle–tendon length of the frame and `activation` (clamped to each muscle's [minimum_activation, 1]; default:
// the minimum, i.e. excitation 0). Percent, (l_T − l_TS)/l_TS · 100; a slack tendon (fibre at its minimum length)
// shows its actual, non-positive strain. A frame whose equilibrium fails is NaN, named on stderr, exit status 3.
int strain_cmd(const Model& m, const std::string& motion_file, const std::string& out, double activation, MillardMuscle::Types types) {
  const MotionTable motion = read_motion_file(motion_file);
  std::vector<std::string> missing;
  const Eigen::MatrixXd q = coordinates_from_motion(m, motion, &missing);
  for (const auto& c : missing) std::fprintf(stderr, "cuffwatch-model: note: %s is not in the motion; using its default value\n", c.c_str());
  // A muscle that has no tendon strain (e.g. a tendon slack length of 0, as some rigid-tendon muscles of the generic
  // model have) is left out with a note; a muscle type that is not Millard is an error (see --renamed-thelen).
  std::vector<MillardMuscle> muscles;
  std::vector<std::size_t> index;
  for (std::size_t i = 0; i < m.muscles.size(); ++i) {
    const auto& mu = m.muscles[i];
    if (mu.type_name != "Millard2012EquilibriumMuscle" && types != MillardMuscle::Types::rename_to_millard)
      (void)MillardMuscle::from(mu, types);   // refuses with its clear message: not a note, an error
    try {
      muscles.push_back(MillardMuscle::from(mu, types));
      index.push_back(i);
    } catch (const ModelError& e) {
      std::fprintf(stderr, "cuffwatch-model: note: %s left out: %s\n", mu.name.c_str(), e.what());
    }
  }
  Eigen::MatrixXd strain(q.rows(), static_cast<Eigen::Index>(muscles.size()));
  Data data(m);
  int failed = 0;
  for (Eigen::Index f = 0; f < q.rows(); ++f) {
    const Eigen::VectorXd qf = q.row(f).transpose();
    forward_kinematics(m, data, qf);
    for (std::size_t c = 0; c < muscles.size(); ++c) {
      const double l_mt = path_length(m, data, m.muscles[index[c]].path, qf);
      const MuscleEquilibrium eq = static_equilibrium(muscles[c], l_mt, activation);
      const auto col = static_cast<Eigen::Index>(c);
      if (!eq.converged) {
        strain(f, col) = std::numeric_limits<double>::quiet_NaN();
        std::fprintf(stderr, "cuffwatch-model: %s: no equilibrium at t = %g s (muscle-tendon length %.6f m)\n",
                     m.muscles[index[c]].name.c_str(), motion.time[static_cast<std::size_t>(f)], l_mt);
        ++failed;
      } else {
        strain(f, col) = 100 * eq.tendon_strain;
      }
    }
  }
  std::vector<std::string> columns;
  for (std::size_t i : index) columns.push_back("/forceset/" + m.muscles[i].name + "|tendon_strain_percent");
  write_sto(out, "tendon_strain", columns, motion.time, strain);
  std::printf("wrote the tendon strain (percent) of %zu muscles at %lld frames to %s\n", muscles.size(), static_cast<long long>(q.rows()),
              out.c_str());
  return failed ? 3 : 0;
}

int main(int argc, char** argv) {
  if (argc < 3) return std::fputs(kUsage, stderr), 2;
  const std::string command = argv[1], model_file = argv[2];
  std::string motion, out, licence, attribution, out_prefix;
  bool json = false;
  double activation = 0.0;   // below every muscle's minimum activation: evaluated at the minimum (excitation 0)
  InverseDynamicsRun run;
  StaticOptimizationOptions so_options;
  for (int i = 3; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--json") json = true;
    else if (a == "--motion" && i + 1 < argc) motion = argv[++i];
    else if (a == "--out" && i + 1 < argc) out = argv[++i];
    else if (a == "--licence" && i + 1 < argc) licence = argv[++i];
    else if (a == "--attribution" && i + 1 < argc) attribution = argv[++i];
    else if (a == "--out-prefix" && i + 1 < argc) out_prefix = argv[++i];
    else if (a == "--renamed-thelen") so_options.muscle_types = MillardMuscle::Types::rename_to_millard;
    else if (a == "--activation" && i + 1 < argc) {
      if (!common::parse_finite_number(argv[++i], activation) || !(activation >= 0 && activation <= 1))
        return std::fprintf(stderr, "cuffwatch-model: --activation needs a number in [0, 1], not '%s'\n", argv[i]), 2;
    }
    else if (a == "--exponent" && i + 1 < argc) {
      if (!common::parse_finite_number(argv[++i], so_options.activation_exponent))
        return std::fprintf(stderr, "cuffwatch-model: %s needs a number, not '%s'\n", a.c_str(), argv[i]), 2;
    }
    else if ((a == "--lowpass" || a == "--start" || a == "--end") && i + 1 < argc) {
      double v = 0.0;
      if (!common::parse_finite_number(argv[++i], v)) return std::fprintf(stderr, "cuffwatch-model: %s needs a number, not '%s'\n", a.c_str(), argv[i]), 2;
      (a == "--lowpass" ? run.preprocessing.lowpass_cutoff_hz : a == "--start" ? run.start_time : run.end_time) = v;
    }
    else return std::fprintf(stderr, "cuffwatch-model: unknown option %s\n%s", a.c_str(), kUsage), 2;
  }
  try {
    if (command == "convert") {
      if (out.empty() || licence.empty() || attribution.empty()) return std::fputs(kUsage, stderr), 2;
      const ModelFile converted = convert_osim_file(model_file, licence, attribution);
      write_model_file(out, converted.model, *converted.header);
      std::printf("wrote %s (%s, %s, sha256 %s)\n", out.c_str(), converted.header->source_file.c_str(), licence.c_str(),
                  converted.header->source_sha256.c_str());
      return 0;
    }
    const ModelFile file = load_model_file(model_file);   // read_model_file, keeping a product file's header
    const Model& m = file.model;
    if (command == "info") {
      const auto& h = file.header;
      if (json) {
        nlohmann::json j = info_json(m);
        if (h) j["source"] = {{"file", h->source_file}, {"sha256", h->source_sha256}, {"licence", h->licence}, {"attribution", h->attribution}, {"converter", h->converter}};
        std::printf("%s\n", j.dump(2).c_str());
      } else {
        print_info(m);
        if (h) std::printf("\nconverted from %s (sha256 %s) by %s\nlicence: %s\nattribution: %s\n", h->source_file.c_str(), h->source_sha256.c_str(),
                           h->converter.c_str(), h->licence.c_str(), h->attribution.c_str());
      }
      return 0;
    }
    if (command == "lengths") {
      if (motion.empty() || out.empty()) return std::fputs(kUsage, stderr), 2;
      return lengths(m, motion, out);
    }
    if (command == "moment-arms") {
      if (motion.empty() || out.empty()) return std::fputs(kUsage, stderr), 2;
      return moment_arms(m, motion, out);
    }
    if (command == "inverse-dynamics") {
      if (motion.empty() || out.empty()) return std::fputs(kUsage, stderr), 2;
      return inverse_dynamics_cmd(m, motion, out, run);
    }
    if (command == "static-optimization") {
      if (motion.empty() || out_prefix.empty()) return std::fputs(kUsage, stderr), 2;
      StaticOptimizationRun so{.start_time = run.start_time, .end_time = run.end_time, .preprocessing = run.preprocessing, .options = so_options};
      return static_optimization_cmd(m, motion, out_prefix, so);
    }
    if (command == "strain") {
      if (motion.empty() || out.empty()) return std::fputs(kUsage, stderr), 2;
      return strain_cmd(m, motion, out, activation, so_options.muscle_types);
    }
    return std::fprintf(stderr, "cuffwatch-model: unknown command %s\n%s", command.c_str(), kUsage), 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "cuffwatch-model: %s\n", e.what());
    return 1;
  }
}
