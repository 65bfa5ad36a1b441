#include "cuffwatch/model/static_optimization.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>

#include "cuffwatch/model/dynamics.hpp"
#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/motion_dynamics.hpp"
#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/opt/ipopt_solver.hpp"

namespace cuffwatch::model {

namespace {

double muscle_property(const Muscle& m, const std::string& name, double fallback) {
  auto it = m.properties.find(name);
  return it == m.properties.end() ? fallback : it->second;
}

// The per-frame NLP. Everything but the constraint matrix B and the targets τ is fixed at construction; the
// constraints are linear (g = B x) and the objective separable, so the Hessian is diagonal and exact.
class FrameNlp final : public opt::Nlp {
 public:
  FrameNlp(double exponent, Eigen::VectorXd lower, Eigen::VectorXd upper, opt::SparsityPattern jac, int rows)
      : p_(exponent), lower_(std::move(lower)), upper_(std::move(upper)), jac_(std::move(jac)), rows_(rows),
        b_(Eigen::MatrixXd::Zero(rows, lower_.size())), tau_(Eigen::VectorXd::Zero(rows)) {}

  Eigen::MatrixXd& matrix() { return b_; }
  Eigen::VectorXd& target() { return tau_; }

  int num_variables() const override { return static_cast<int>(lower_.size()); }
  int num_constraints() const override { return rows_; }
  opt::Bounds bounds() const override { return {lower_, upper_, tau_, tau_}; }
  // OpenSim's initial guess (zeros); the solver moves it inside the bounds. Warm starts replace it.
  opt::Vector starting_point() const override { return Eigen::VectorXd::Zero(lower_.size()); }

  double objective(const opt::ConstVectorRef& x) override {
    if (p_ == 2.0) return x.squaredNorm();
    double f = 0;
    for (Eigen::Index i = 0; i < x.size(); ++i) f += std::pow(std::abs(x[i]), p_);
    return f;
  }
  void gradient(const opt::ConstVectorRef& x, opt::VectorRef grad) override {
    for (Eigen::Index i = 0; i < x.size(); ++i)
      grad[i] = p_ == 2.0 ? 2.0 * x[i] : p_ * std::copysign(std::pow(std::abs(x[i]), p_ - 1.0), x[i]);
  }
  void constraints(const opt::ConstVectorRef& x, opt::VectorRef g) override { g.noalias() = b_ * x; }
  opt::SparsityPattern jacobian_structure() const override { return jac_; }
  void jacobian_values(const opt::ConstVectorRef&, opt::VectorRef values) override {
    for (int k = 0; k < jac_.nonzeros(); ++k) values[k] = b_(jac_.rows[k], jac_.cols[k]);
  }
  bool has_hessian() const override { return true; }
  opt::SparsityPattern hessian_structure() const override {
    opt::SparsityPattern h;
    for (int i = 0; i < num_variables(); ++i) h.rows.push_back(i), h.cols.push_back(i);
    return h;
  }
  // Linear constraints add nothing. For 1 ≤ p < 2 the curvature p(p−1)|x|^(p−2) is unbounded at 0; it is taken
  // at |x| ≥ 1e-8 there (the objective and gradient stay exact).
  void hessian_values(const opt::ConstVectorRef& x, double sigma, const opt::ConstVectorRef&, opt::VectorRef values) override {
    for (Eigen::Index i = 0; i < x.size(); ++i)
      values[i] = sigma * (p_ == 2.0 ? 2.0 : p_ * (p_ - 1.0) * std::pow(std::max(std::abs(x[i]), 1e-8), p_ - 2.0));
  }

 private:
  double p_;
  Eigen::VectorXd lower_, upper_;
  opt::SparsityPattern jac_;
  int rows_;
  Eigen::MatrixXd b_;
  Eigen::VectorXd tau_;
};

}  // namespace

struct StaticOptimizationSolver::Impl {
  const Model& model;
  StaticOptimizationOptions options;
  std::vector<std::string> columns;
  std::vector<int> coordinates;          // constrained coordinates (rows)
  std::vector<int> row_of;               // per model coordinate: its row, or -1 when locked
  std::vector<MillardMuscle> millard;    // with use_muscle_physiology
  std::vector<double> max_force;         // without it
  std::vector<int> actuators;            // indices into model.actuators that apply force
  Data data;
  Eigen::VectorXd r, capacity;
  std::unique_ptr<FrameNlp> nlp;
  std::optional<opt::SolveResult> previous;

  Impl(const Model& m, const StaticOptimizationOptions& o) : model(m), options(o), data(m) {}
};

StaticOptimizationSolver::StaticOptimizationSolver(const Model& model, const StaticOptimizationOptions& options)
    : impl_(std::make_unique<Impl>(model, options)) {
  Impl& s = *impl_;
  if (!(options.activation_exponent >= 1.0) || !std::isfinite(options.activation_exponent)) {
    char buf[128];
    std::snprintf(buf, sizeof buf, "static optimisation: activation exponent %g must be finite and at least 1", options.activation_exponent);
    throw ModelError(buf);
  }
  if (!(options.convergence_tolerance > 0) || options.max_iterations < 1 || !(options.max_seconds_per_frame > 0) ||
      !std::isfinite(options.max_seconds_per_frame))
    throw ModelError("static optimisation: convergence tolerance, iteration and time limits must be positive and finite");
  for (const auto& c : model.constraints)
    if (c.enforced)
      throw ModelError("static optimisation: model '" + model.name + "' has the enforced constraint '" + c.name + "' (" + c.type_name +
                       "); kinematic constraints are not modelled here");

  const auto nc = static_cast<int>(model.coordinates.size());
  s.row_of.assign(static_cast<std::size_t>(nc), -1);
  for (int j = 0; j < nc; ++j)
    if (!model.coordinates[static_cast<std::size_t>(j)].locked) s.row_of[static_cast<std::size_t>(j)] = static_cast<int>(s.coordinates.size()), s.coordinates.push_back(j);
  const int rows = static_cast<int>(s.coordinates.size());

  std::vector<double> lower, upper;
  auto add_bounds = [&](const std::string& what, double lo, double hi) {
    if (std::isnan(lo) || std::isnan(hi) || lo > hi || lo == opt::infinity || hi == -opt::infinity)
      throw ModelError("static optimisation: " + what + " has bounds [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
    lower.push_back(lo), upper.push_back(hi);
  };
  for (const Muscle& mu : model.muscles) {
    s.columns.push_back(mu.name);
    if (options.use_muscle_physiology) {
      s.millard.push_back(MillardMuscle::from(mu, options.muscle_types));
    } else {
      const double f = muscle_property(mu, "max_isometric_force", std::nan(""));
      if (!(f > 0)) throw ModelError("static optimisation: muscle '" + mu.name + "' has no positive max_isometric_force");
      s.max_force.push_back(f);
    }
    // OpenSim bounds a muscle by its min_control/max_control; Muscle's defaults are 0 and 1.
    add_bounds("muscle '" + mu.name + "'", muscle_property(mu, "min_control", 0.0), muscle_property(mu, "max_control", 1.0));
  }
  for (std::size_t a = 0; a < model.actuators.size(); ++a) {
    const CoordinateActuator& act = model.actuators[a];
    if (!act.applies_force) continue;   // OpenSim removes disabled actuators before the analysis
    if (act.coordinate < 0 || act.coordinate >= nc) throw ModelError("static optimisation: actuator '" + act.name + "' names no coordinate");
    if (!(act.optimal_force > 0)) throw ModelError("static optimisation: actuator '" + act.name + "' has no positive optimal_force");
    s.actuators.push_back(static_cast<int>(a));
    s.columns.push_back(act.name);
    add_bounds("actuator '" + act.name + "'", act.min_control, act.max_control);
  }
  const int n = static_cast<int>(s.columns.size());
  if (n < rows) {
    throw ModelError("static optimisation: model '" + model.name + "' has " + std::to_string(n) + " muscles and actuators for " +
                     std::to_string(rows) + " unlocked coordinates (OpenSim: over-constrained system)");
  }

  opt::SparsityPattern jac;
  const int muscles = static_cast<int>(model.muscles.size());
  for (int r = 0; r < rows; ++r)
    for (int i = 0; i < muscles; ++i) jac.rows.push_back(r), jac.cols.push_back(i);
  for (std::size_t k = 0; k < s.actuators.size(); ++k) {
    const int row = s.row_of[static_cast<std::size_t>(model.actuators[static_cast<std::size_t>(s.actuators[k])].coordinate)];
    if (row >= 0) jac.rows.push_back(row), jac.cols.push_back(muscles + static_cast<int>(k));
  }
  s.nlp = std::make_unique<FrameNlp>(options.activation_exponent, Eigen::Map<Eigen::VectorXd>(lower.data(), n),
                                     Eigen::Map<Eigen::VectorXd>(upper.data(), n), std::move(jac), rows);
  s.r.resize(nc);
  s.capacity.resize(n);
}

StaticOptimizationSolver::~StaticOptimizationSolver() = default;

const std::vector<std::string>& StaticOptimizationSolver::columns() const { return impl_->columns; }
const std::vector<int>& StaticOptimizationSolver::constrained_coordinates() const { return impl_->coordinates; }
void StaticOptimizationSolver::reset() { impl_->previous.reset(); }

StaticOptimizationFrame StaticOptimizationSolver::solve(const Eigen::VectorXd& q, const Eigen::VectorXd& qdot, const Eigen::VectorXd& tau,
                                                        Eigen::Ref<Eigen::VectorXd> x, Eigen::Ref<Eigen::VectorXd> forces) {
  Impl& s = *impl_;
  const Model& model = s.model;
  const auto nc = static_cast<Eigen::Index>(model.coordinates.size());
  const auto n = static_cast<Eigen::Index>(s.columns.size());
  if (q.size() != nc || qdot.size() != nc || tau.size() != nc || x.size() != n || forces.size() != n) {
    char buf[200];
    std::snprintf(buf, sizeof buf, "static optimisation: q, qdot, tau have %lld, %lld, %lld entries (model: %lld); x, forces %lld, %lld (columns: %lld)",
                  static_cast<long long>(q.size()), static_cast<long long>(qdot.size()), static_cast<long long>(tau.size()),
                  static_cast<long long>(nc), static_cast<long long>(x.size()), static_cast<long long>(forces.size()),
                  static_cast<long long>(n));
    throw ModelError(buf);
  }

  // The constraint matrix of this frame: muscle i contributes r_ij·capacity_i, r the generalised forces OpenSim
  // applies per unit tension (applied_moment_arms).
  Eigen::MatrixXd& b = s.nlp->matrix();
  forward_kinematics(model, s.data, q);
  for (std::size_t i = 0; i < model.muscles.size(); ++i) {
    const double v = applied_moment_arms(model, s.data, model.muscles[i].path, q, qdot, s.r);
    const double l = path_nodes_length(s.data.path_nodes);   // the path applied_moment_arms just built
    const auto col = static_cast<Eigen::Index>(i);
    s.capacity[col] = s.options.use_muscle_physiology ? static_optimization_capacity(s.millard[i], l, v) : s.max_force[i];
    for (std::size_t r = 0; r < s.coordinates.size(); ++r)
      b(static_cast<Eigen::Index>(r), col) = s.r[s.coordinates[r]] * s.capacity[col];
  }
  for (std::size_t k = 0; k < s.actuators.size(); ++k) {
    const CoordinateActuator& act = model.actuators[static_cast<std::size_t>(s.actuators[k])];
    const auto col = static_cast<Eigen::Index>(model.muscles.size() + k);
    s.capacity[col] = act.optimal_force;
    const int row = s.row_of[static_cast<std::size_t>(act.coordinate)];
    if (row >= 0) b(row, col) = act.optimal_force;
  }
  for (std::size_t r = 0; r < s.coordinates.size(); ++r) s.nlp->target()[static_cast<Eigen::Index>(r)] = tau[s.coordinates[r]];

  opt::IpoptOptions io;
  io.tolerance = s.options.convergence_tolerance;
  io.max_iterations = s.options.max_iterations;
  io.max_wall_time = io.max_cpu_time = s.options.max_seconds_per_frame;
  io.hessian_approximation = opt::HessianApproximation::exact;
  if (s.options.warm_start && s.previous) io.warm_start = opt::WarmStart::from(*s.previous);
  opt::SolveResult r = opt::solve_with_ipopt(*s.nlp, io);

  StaticOptimizationFrame f;
  f.status = r.status;
  f.message = r.message;
  f.iterations = r.iterations;
  f.solve_seconds = r.wall_time;
  if (r.x.size() == n) {
    x = r.x;
    forces = r.x.cwiseProduct(s.capacity);
    f.constraint_violation = (b * r.x - s.nlp->target()).cwiseAbs().maxCoeff();
  } else {
    x.setConstant(std::nan(""));
    forces.setConstant(std::nan(""));
    f.constraint_violation = std::nan("");
  }
  if (r.converged()) s.previous = std::move(r);
  return f;
}

double applied_moment_arms(const Model& model, Data& data, const GeometryPath& path, const Eigen::VectorXd& q, const Eigen::VectorXd& qdot,
                           Eigen::Ref<Eigen::VectorXd> r) {
  compute_path(model, data, path, q, data.path_nodes);
  r.setZero();
  auto& ja = data.point_jacobian_a;
  auto& jb = data.point_jacobian_b;
  const auto& nodes = data.path_nodes;
  double same_body_speed = 0;
  for (std::size_t k = 0; k + 1 < nodes.size(); ++k) {
    const PathNode &a = nodes[k], &b = nodes[k + 1];
    if (a.body == b.body) {
      // No force between points of one body (a wrap's two tangent points among them), but a moving point
      // stretches its segment: GeometryPath::getLengtheningSpeed (every segment's speed between its points) counts it.
      const bool ma = a.point >= 0 && path.points[static_cast<std::size_t>(a.point)].kind == PathPointKind::moving;
      const bool mb = b.point >= 0 && path.points[static_cast<std::size_t>(b.point)].kind == PathPointKind::moving;
      if (!ma && !mb) continue;
      const Vec3 seg = b.ground - a.ground;
      const double len = seg.norm();
      if (len < 1e-15) continue;
      ja.setZero(3, q.size());
      jb.setZero(3, q.size());
      if (ma) add_moving_point_jacobian(data, path.points[static_cast<std::size_t>(a.point)], q, ja);
      if (mb) add_moving_point_jacobian(data, path.points[static_cast<std::size_t>(b.point)], q, jb);
      same_body_speed += (seg / len).dot((jb - ja) * qdot);
      continue;
    }
    const Vec3 seg = b.ground - a.ground;
    const double len = seg.norm();
    if (len < 1e-15) continue;
    const Vec3 u = seg / len;
    body_point_jacobian(model, data, a.body, a.ground, q, ja);
    body_point_jacobian(model, data, b.body, b.ground, q, jb);
    if (a.point >= 0) add_moving_point_jacobian(data, path.points[static_cast<std::size_t>(a.point)], q, ja);
    if (b.point >= 0) add_moving_point_jacobian(data, path.points[static_cast<std::size_t>(b.point)], q, jb);
    r.noalias() -= jb.transpose() * u;
    r.noalias() += ja.transpose() * u;
  }
  return -r.dot(qdot) + same_body_speed;
}

int StaticOptimizationResult::failed_frames() const {
  return static_cast<int>(std::count_if(frames.begin(), frames.end(), [](const StaticOptimizationFrame& f) { return !f.converged(); }));
}

StaticOptimizationResult static_optimization_over_motion(const Model& model, const MotionTable& motion, const StaticOptimizationRun& run,
                                                         std::vector<std::string>* missing) {
  if (motion.time.empty()) throw ModelError(motion.name + ": the motion has no frames");
  StaticOptimizationSolver solver(model, run.options);   // refuses the model before the preprocessing's work
  // The preprocessing and frame selection of inverse dynamics (motion_dynamics.hpp).
  const PreparedMotion prepared = prepare_motion(model, motion, run.preprocessing, run.start_time, run.end_time, "static optimisation", missing);
  const CoordinateTrajectories& states = prepared.states;
  const std::size_t first = prepared.first, last = prepared.last;

  StaticOptimizationResult out;
  out.columns = solver.columns();
  const auto frames = static_cast<Eigen::Index>(last - first + 1);
  const auto nc = static_cast<Eigen::Index>(model.coordinates.size());
  const auto n = static_cast<Eigen::Index>(out.columns.size());
  out.activations.resize(frames, n);
  out.forces.resize(frames, n);
  Data data(model);
  Eigen::VectorXd qf(nc), uf(nc), af(nc), tau(nc), x(n), force(n);
  for (Eigen::Index k = 0; k < frames; ++k) {
    const auto f = static_cast<Eigen::Index>(first) + k;
    out.time.push_back(states.time[static_cast<std::size_t>(f)]);
    qf = states.q.row(f).transpose();
    uf = states.qdot.row(f).transpose();
    af = states.qddot.row(f).transpose();
    inverse_dynamics(model, data, qf, uf, af, {}, tau);
    out.frames.push_back(solver.solve(qf, uf, tau, x, force));
    out.activations.row(k) = x.transpose();
    out.forces.row(k) = force.transpose();
  }
  return out;
}

}  // namespace cuffwatch::model
