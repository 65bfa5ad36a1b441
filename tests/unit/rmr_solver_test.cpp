// RMR's solve (rmr::FrameSolver, rmr::RmrStream) on the scaled shoulder model — issue 6, "Must show" 1, 2, 3 and 6:
//  (1) without the cone and the activation-rate bounds, with μ = 1 and the band 0, RMR is the model core's static
//      optimisation (OpenSim's StaticOptimization, Ipopt) on the same frames, within 1e-4 in every activation; with
//      μ = 10, static optimisation with the reserves weighted alike;
//  (2) with the cone, over a sweep of poses × elbow loads 0–2 kg, every solved frame meets the cone, the band and
//      the activation-dynamics bounds; without it, frames violate the cone;
//  (3) the seed's qualitative result (the cone raises the rotator cuff's activations, superficial muscles barely
//      change) on synthesised abduction and flexion, unloaded and loaded;
//  (6) bad input through the stream gives a status per frame, never a crash, a hang or a NaN;
// and the dense SOCP's cone-on frames against Ipopt on the same problem.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "cuffwatch/model/dynamics.hpp"
#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/millard_muscle.hpp"
#include "cuffwatch/model/model_file.hpp"
#include "cuffwatch/model/static_optimization.hpp"
#include "cuffwatch/opt/ipopt_solver.hpp"
#include "cuffwatch/opt/nlp.hpp"
#include "cuffwatch/rmr/frame_problem.hpp"
#include "cuffwatch/rmr/frame_solver.hpp"
#include "cuffwatch/rmr/rmr_model.hpp"
#include "cuffwatch/rmr/rmr_stream.hpp"

using namespace cuffwatch;
using Eigen::Index;
using Eigen::Vector3d;
using Eigen::VectorXd;
using model::ExternalForce;
using model::Vec3;

namespace {

const std::string kShared = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/";
constexpr double kDeg = std::numbers::pi / 180.0;
constexpr double kGravity = 9.80665;

const model::Model& scaled() {
  static const model::Model m = model::read_model_file(kShared + "models/right_arm_GH_full_scaled_preservingMass_muscles.osim");
  return m;
}

// The robot's brace on the ulna just below the elbow (the ulna's origin is the elbow joint centre): the point
// rmr_frame_test uses.
const Vec3 kBracePoint(0.0, -0.02, 0.01);

// A mass hanging at the brace: its weight, in ground (the model's gravity is −9.80665 ŷ).
std::vector<ExternalForce> mass_at_brace(double kg) {
  if (kg == 0) return {};
  return {{scaled().body_index("ulna"), kBracePoint, Vec3(0.0, -kg * kGravity, 0.0)}};
}

VectorXd full_q(const rmr::RmrModel& rmr, const Vector3d& free) {
  VectorXd q = rmr.default_coordinates();
  for (int k = 0; k < 3; ++k) q[rmr.free_coordinates()[static_cast<std::size_t>(k)]] = free[k];
  return q;
}
VectorXd full_rates(const rmr::RmrModel& rmr, const Vector3d& free) {
  VectorXd v = VectorXd::Zero(static_cast<Index>(rmr.model().coordinates.size()));
  for (int k = 0; k < 3; ++k) v[rmr.free_coordinates()[static_cast<std::size_t>(k)]] = free[k];
  return v;
}

// The solver's budget in these tests: 1 s a frame instead of the 5 ms default, so that the 2 cores shared with
// other builds never turn a frame into time_limit. Correctness, not speed, is checked here (speed: bench/).
rmr::FrameSolverOptions solver_options(bool cone) {
  rmr::FrameSolverOptions o;
  o.cone = cone;
  o.socp.max_time = 1.0;
  return o;
}

int muscle(const model::Model& m, const std::string& name) {
  const int i = m.muscle_index(name);
  if (i < 0) throw std::runtime_error("no muscle " + name);
  return i;
}

// ---------------------------------------------------------------------------------------------------------------
// (1) RMR without the cone against static optimisation.

// Frames across the GH ranges (plane_elv [−1.5, π], shoulder_elv [−0.78, 2.53], axial_rot [−π/2, π/2]), kept
// 0.2 rad off shoulder_elv = 0 where the Euler angles lock, with speeds up to ±1.5 rad/s and accelerations up to
// ±6 rad/s² (an exercise's size): a Kronecker sequence (fractional parts of k·√p), spread and reproducible.
struct Kinematics {
  Vector3d q, qdot, qddot;
};
std::vector<Kinematics> spread_frames(int n) {
  auto frac = [](double x) { return x - std::floor(x); };
  const double s[9] = {std::sqrt(2.0), std::sqrt(3.0), std::sqrt(5.0), std::sqrt(7.0), std::sqrt(11.0),
                       std::sqrt(13.0), std::sqrt(17.0), std::sqrt(19.0), std::sqrt(23.0)};
  std::vector<Kinematics> out;
  for (int k = 1; k <= n; ++k) {
    double u[9];
    for (int j = 0; j < 9; ++j) u[j] = frac(0.5 + k * s[j]);
    Kinematics f;
    f.q = Vector3d(-1.3 + 4.2 * u[0], 0.2 + 2.2 * u[1], -1.45 + 2.9 * u[2]);
    f.qdot = Vector3d(-1.5 + 3 * u[3], -1.5 + 3 * u[4], -1.5 + 3 * u[5]);
    f.qddot = Vector3d(-6 + 12 * u[6], -6 + 12 * u[7], -6 + 12 * u[8]);
    out.push_back(f);
  }
  return out;
}

// The brace's wrench for (1): a force and a couple (the sensor measures both), as in rmr_frame_test.
std::vector<ExternalForce> brace_wrench(const model::Model& m) {
  return {{m.body_index("ulna"), kBracePoint, Vec3(6.0, -20.0, 9.0), Vec3(0.4, -0.3, 0.6)}};
}

// The copy of the model both sides solve in (1): the six pennated muscles (pennation_angle_at_optimal 5° or 10°)
// made parallel-fibred. Why: OpenSim's StaticOptimization capacity (model::static_optimization_capacity, kept from
// OpenSim 4.x) takes cos φ at the *normalised* fibre length l/l_opt — cos φ ≈ 1 — while the muscle's own force,
// which RMR uses (model::rigid_tendon_force), takes cos φ at l: 0.4 % (5°) to 1.5 % (10°) more capacity in SO,
// which moves the activations by up to 1.3e-2 on these frames (printed), a hundred times the comparison's bar. With φ = 0 the two muscle models
// are the same function, so what is compared is the optimisation alone. The test also reports the difference on the
// file's own pennation.
model::Model unpennated(const model::Model& m) {
  model::Model out = m;
  for (model::Muscle& mu : out.muscles) mu.properties["pennation_angle_at_optimal"] = 0.0;
  return out;
}

// The model static optimisation solves, made to state RMR's problem:
//  - constraints not enforced: SO refuses the enforced AC PointConstraint. It joins clavicle and scapula, both
//    locked, so it changes neither the free coordinates' dynamics nor the GH reaction (docs/rmr.md): dropping it
//    changes nothing here;
//  - each muscle's control bounds [minimum_activation, 1] (0.01 in the file): SO bounds a muscle by its
//    min_control/max_control, [0, 1] by default, RMR by [minimum_activation, 1];
//  - reserves weighted by μ: SO minimises Σ a² + Σ c'², one weight for all. A reserve of optimal force F and weight μ
//    (cost μ c², force F c) is the SO actuator of optimal force F/√μ with control c' = √μ c: force (F/√μ)·√μ c = F c
//    and cost c'² = μ c². RMR bounds c to ±reserve_bound (600; the file's controls are unbounded), so c' to
//    ±600·√μ.
model::Model static_optimization_model(const model::Model& m, double mu, double reserve_bound) {
  model::Model out = m;
  for (auto& c : out.constraints) c.enforced = false;
  for (model::Muscle& mus : out.muscles) {
    mus.properties["min_control"] = model::MillardMuscle::from(mus).minimum_activation;
    mus.properties["max_control"] = 1.0;
  }
  for (model::CoordinateActuator& a : out.actuators) {
    a.optimal_force /= std::sqrt(mu);
    a.min_control = std::sqrt(mu) * std::max(a.min_control, -reserve_bound);
    a.max_control = std::sqrt(mu) * std::min(a.max_control, reserve_bound);
  }
  return out;
}

// The generalised forces static optimisation must match. RMR's tension is a·A + P with P the passive fibre force
// (elastic and damping); OpenSim's SO overrides the muscles' actuation, so its tension is a·capacity alone. The
// passive forces are therefore moved to the other side: SO gets τ = τ_ID(q, q̇, q̈, brace) − Σ_i r_i P_i, r_i the
// generalised forces muscle i applies per unit tension (model::applied_moment_arms, what SO itself uses) and P_i
// the model core's rigid-tendon passive force at the path's length and lengthening speed — computed here from the
// model core, not read from RMR's frame. Returns the largest |P_i − frame.passive_force_i| (N) as a check.
double static_optimization_target(const model::Model& m, const VectorXd& q, const VectorXd& qdot, const VectorXd& qddot,
                                  const std::vector<ExternalForce>& load, const rmr::FrameProblem& frame, VectorXd& tau) {
  model::Data d(m);
  tau.resize(q.size());
  model::inverse_dynamics(m, d, q, qdot, qddot, load, tau);
  model::forward_kinematics(m, d, q);
  VectorXd r(q.size());
  double worst = 0;
  for (std::size_t i = 0; i < m.muscles.size(); ++i) {
    const double v = model::applied_moment_arms(m, d, m.muscles[i].path, q, qdot, r);
    const double l = model::path_nodes_length(d.path_nodes);
    const double p = model::rigid_tendon_force(model::MillardMuscle::from(m.muscles[i]), l, v).passive;
    tau -= r * p;
    worst = std::max(worst, std::abs(p - frame.passive_force[static_cast<Index>(i)]));
  }
  return worst;
}

struct Agreement {
  double activation = 0, reserve = 0, passive = 0;
  int frames = 0;
};

// RMR (cone off, activation bounds off, reserve weight μ, band 0) and SO on the 12 spread frames, unloaded and with
// the brace wrench. Both converge on every frame (asserted); returns the largest differences.
Agreement rmr_against_static_optimization(const model::Model& m, double mu) {
  const rmr::RmrModel rmr(m);
  rmr::RmrData data(rmr);
  rmr::FrameProblem frame(rmr);
  rmr::FrameSolver solver(rmr, solver_options(false));
  rmr::FrameSolution sol(rmr);
  rmr::FrameOptions fo;
  fo.activation_dynamics = false;
  fo.reserve_weight = mu;
  fo.acceleration_band = 0;

  const model::Model so_model = static_optimization_model(m, mu, fo.reserve_bound);
  model::StaticOptimizationOptions so_options;
  so_options.activation_exponent = 2;
  // Ipopt's tol: OpenSim's 1e-4 leaves activations ~1e-4 from the minimiser; 1e-10 puts the reference well
  // inside the comparison's 1e-4.
  so_options.convergence_tolerance = 1e-10;
  so_options.max_iterations = 1000;
  model::StaticOptimizationSolver so(so_model, so_options);
  const std::vector<std::string>& cols = so.columns();
  const int nm = rmr.num_muscles();
  EXPECT_EQ(static_cast<int>(cols.size()), rmr.num_variables());
  for (int i = 0; i < rmr.num_variables(); ++i) EXPECT_EQ(cols[static_cast<std::size_t>(i)], rmr.columns()[static_cast<std::size_t>(i)]);
  EXPECT_EQ(so.constrained_coordinates(), rmr.free_coordinates());   // both match the three GH coordinates

  Agreement out;
  VectorXd tau, x(rmr.num_variables()), forces(rmr.num_variables());
  for (bool loaded : {false, true}) {
    const std::vector<ExternalForce> load = loaded ? brace_wrench(m) : std::vector<ExternalForce>{};
    for (const Kinematics& k : spread_frames(12)) {
      const auto where = [&] {
        char buf[160];
        std::snprintf(buf, sizeof buf, "q (%.3f, %.3f, %.3f) %s, μ = %g", k.q[0], k.q[1], k.q[2], loaded ? "with the brace wrench" : "unloaded", mu);
        return std::string(buf);
      };
      EXPECT_EQ(rmr::build_frame(rmr, data, k.q, k.qdot, k.qddot, load, VectorXd(), 0.01, fo, frame), rmr::FrameStatus::ok) << where();
      solver.solve(frame, sol);
      EXPECT_EQ(sol.outcome, rmr::SolveOutcome::solved) << where() << ": " << sol.message;

      const VectorXd q = full_q(rmr, k.q), qdot = full_rates(rmr, k.qdot), qddot = full_rates(rmr, k.qddot);
      out.passive = std::max(out.passive, static_optimization_target(so_model, q, qdot, qddot, load, frame, tau));
      const model::StaticOptimizationFrame f = so.solve(q, qdot, tau, x, forces);
      EXPECT_TRUE(f.converged()) << where() << ": " << f.message;
      // Ipopt's own stop (tol 1e-10 on the scaled KKT error) leaves ~1e-6 N·m in Σ r F = τ: ~1e-7 of an activation
      // for a muscle of ~10 N·m per unit activation.
      EXPECT_LT(f.constraint_violation, 1e-5) << where();

      const double da = (sol.activations - x.head(nm)).cwiseAbs().maxCoeff();
      const double dc = (sol.reserves - x.tail(3) / std::sqrt(mu)).cwiseAbs().maxCoeff();   // c = c'/√μ
      out.activation = std::max(out.activation, da);
      out.reserve = std::max(out.reserve, dc);
      ++out.frames;
    }
  }
  return out;
}

// (1) The bar: 1e-4 in every activation (issue 6, Must show 1), on 24 frames, for μ = 1 and μ = 10.
TEST(RmrSolver, WithoutTheConeEqualsStaticOptimization) {
  const model::Model m = unpennated(scaled());
  for (double mu : {1.0, 10.0}) {
    const Agreement a = rmr_against_static_optimization(m, mu);
    std::printf("[rmr] vs static optimisation, μ = %g, %d frames: max |Δa| %.2e, max |Δc| %.2e (c in N·m), passive forces agree to %.1e N\n",
                mu, a.frames, a.activation, a.reserve, a.passive);
    EXPECT_EQ(a.frames, 24);
    EXPECT_LT(a.activation, 1e-4) << "μ = " << mu;
    EXPECT_LT(a.reserve, 1e-4) << "μ = " << mu;
    EXPECT_LT(a.passive, 1e-6) << "μ = " << mu;
  }
  // On the file's own pennation, OpenSim's cos φ(l/l_opt) (above) separates the two: reported, not asserted.
  const Agreement file = rmr_against_static_optimization(scaled(), 10.0);
  std::printf("[rmr] vs static optimisation on the file's pennation (SO's cos φ(l/l_opt) quirk), μ = 10: max |Δa| %.2e\n", file.activation);
}

// Ipopt on RMR's frames: the same problem as an opt::Nlp, the cone as the smooth pair
// ‖Cx + d‖² − (eᵀx + f)² ≤ 0, eᵀx + f ≥ 0 when it is on (the form tests/unit/dense_socp_test.cpp checks the solver with).
class FrameNlp : public opt::Nlp {
 public:
  FrameNlp(const rmr::FrameProblem& f, bool cone) : f_(f), cone_(cone) {}
  int num_variables() const override { return static_cast<int>(f_.weights.size()); }
  int num_constraints() const override { return static_cast<int>(f_.b.size()) + (cone_ ? 2 : 0); }
  opt::Bounds bounds() const override {
    const int nf = static_cast<int>(f_.b.size());
    opt::Bounds b{f_.lower, f_.upper, opt::Vector(num_constraints()), opt::Vector(num_constraints())};
    b.g_lower.head(nf) = f_.acc_lower, b.g_upper.head(nf) = f_.acc_upper;
    if (!cone_) return b;
    b.g_lower[nf] = -opt::infinity, b.g_upper[nf] = 0;
    b.g_lower[nf + 1] = 0, b.g_upper[nf + 1] = opt::infinity;
    return b;
  }
  // The authors' first guess (a = 0.1, c = 0; seed-002a §2, "Solver"), inside the bounds.
  opt::Vector starting_point() const override {
    opt::Vector x = opt::Vector::Zero(num_variables());
    x.head(22).setConstant(0.1);
    return x.cwiseMax(f_.lower).cwiseMin(f_.upper);
  }
  double objective(const opt::ConstVectorRef& x) override { return f_.weights.dot(x.cwiseAbs2()); }
  void gradient(const opt::ConstVectorRef& x, opt::VectorRef g) override { g = 2.0 * f_.weights.cwiseProduct(x); }
  void constraints(const opt::ConstVectorRef& x, opt::VectorRef g) override {
    const Index nf = f_.b.size();
    g.head(nf) = f_.A_acc * x;
    if (!cone_) return;
    const double t = f_.cone_e.dot(x) + f_.cone_f;
    g[nf] = (f_.cone_C * x + f_.cone_d).squaredNorm() - t * t;
    g[nf + 1] = t;
  }
  opt::SparsityPattern jacobian_structure() const override { return opt::dense_pattern(num_constraints(), num_variables()); }
  void jacobian_values(const opt::ConstVectorRef& x, opt::VectorRef v) override {
    const Index nf = f_.b.size(), n = num_variables();
    Eigen::MatrixXd J(num_constraints(), n);
    J.topRows(nf) = f_.A_acc;
    if (cone_) {
      const double t = f_.cone_e.dot(x) + f_.cone_f;
      J.row(nf) = 2 * (f_.cone_C.transpose() * (f_.cone_C * x + f_.cone_d) - t * f_.cone_e).transpose();
      J.row(nf + 1) = f_.cone_e.transpose();
    }
    for (Index i = 0, k = 0; i < J.rows(); ++i)
      for (Index j = 0; j < n; ++j) v[k++] = J(i, j);
  }
  bool has_hessian() const override { return true; }
  opt::SparsityPattern hessian_structure() const override { return opt::lower_triangle_pattern(num_variables()); }
  void hessian_values(const opt::ConstVectorRef&, double s, const opt::ConstVectorRef& l, opt::VectorRef v) override {
    const Index nf = f_.b.size();
    Eigen::MatrixXd L = Eigen::MatrixXd(2.0 * s * f_.weights.asDiagonal());
    if (cone_) L += l[nf] * (2 * f_.cone_C.transpose() * f_.cone_C - 2 * f_.cone_e * f_.cone_e.transpose());
    for (Index i = 0, k = 0; i < L.rows(); ++i)
      for (Index j = 0; j <= i; ++j) v[k++] = L(i, j);
  }

 private:
  const rmr::FrameProblem& f_;
  bool cone_;
};

// Ipopt's verdict on a frame (tol 1e-10, bounds not relaxed): whether it converges, for frames the SOCP did not solve.
bool ipopt_converges(const rmr::FrameProblem& frame, bool cone) {
  FrameNlp nlp(frame, cone);
  opt::IpoptOptions o;
  o.tolerance = 1e-10;
  o.bound_relax_factor = 0;
  return opt::solve_with_ipopt(nlp, o).converged();
}

// ---------------------------------------------------------------------------------------------------------------
// (2) The cone over a sweep of poses and loads.

// The sweep: plane_elv −60°…150° (7), shoulder_elv 15°…140° (6), axial_rot −80°…80° (5) — the model's ranges are
// [−86°, 180°], [−45°, 145°], [−90°, 90°]; shoulder_elv kept off 0 where the Euler angles lock — × a mass of 0,
// 1, 2 kg at the brace. Each pose is two frames 10 ms apart of a slow elevation (q̇ = (0.2, 0.5, −0.3) rad/s,
// q̈ = (0.5, −1, 1) rad/s²): the first without previous activations (bounds [0.01, 1]), the second with the
// activation-dynamics bounds from the first's solution (τ_act 10 ms, τ_deact 40 ms, Δt 10 ms).
struct SweepResult {
  int frames = 0, solved = 0, retried = 0, failed = 0, violating = 0;
  int failed_ipopt_solves = 0;   // frames the SOCP did not solve (with either band) that Ipopt solves with the frame's band
  double max_angle = 0, max_excess = -1e9, max_residual = 0, max_bound_violation = 0;
  int bound_limited = 0;   // second frames where some activation bound is inside [0.01, 1]
};

SweepResult sweep(bool cone, std::vector<std::pair<rmr::FrameProblem, rmr::FrameSolution>>* keep = nullptr) {
  const rmr::RmrModel rmr(scaled());
  rmr::RmrData data(rmr);
  rmr::FrameProblem frame(rmr);
  rmr::FrameSolver solver(rmr, solver_options(cone));
  rmr::FrameSolution sol(rmr);
  const rmr::FrameOptions fo;   // the defaults: w = 1, μ = 10, band 0.001, activation dynamics on, reserves ±600
  const double dt = 0.01;
  const Vector3d v(0.2, 0.5, -0.3), acc(0.5, -1.0, 1.0);
  const double min_act = 0.01;   // every muscle's minimum_activation in the file
  SweepResult out;
  VectorXd previous;
  for (double kg : {0.0, 1.0, 2.0}) {
    const std::vector<ExternalForce> load = mass_at_brace(kg);
    for (int i = 0; i < 7; ++i)
      for (int j = 0; j < 6; ++j)
        for (int k = 0; k < 5; ++k) {
          const Vector3d q0((-60.0 + 35.0 * i) * kDeg, (15.0 + 25.0 * j) * kDeg, (-80.0 + 40.0 * k) * kDeg);
          solver.reset();
          for (int step = 0; step < 2; ++step) {
            const Vector3d q = q0 + step * (v * dt + 0.5 * acc * dt * dt), qd = v + step * acc * dt;
            const bool second = step == 1 && previous.size() > 0;
            const rmr::FrameStatus s = rmr::build_frame(rmr, data, q, qd, acc, load, second ? previous : VectorXd(), dt, fo, frame);
            EXPECT_EQ(s, rmr::FrameStatus::ok) << frame.message;
            solver.solve(frame, sol);
            ++out.frames;
            EXPECT_TRUE(sol.activations.allFinite() && sol.reserves.allFinite());
            if (!sol.converged()) {
              ++out.failed;
              if (ipopt_converges(frame, cone)) ++out.failed_ipopt_solves;
              previous.resize(0);
              if (out.failed <= 10)
                std::printf("[rmr] sweep (cone %s): %.0f kg, q (%.0f°, %.0f°, %.0f°) frame %d: %s: %s\n", cone ? "on" : "off", kg, q[0] / kDeg,
                          q[1] / kDeg, q[2] / kDeg, step, std::string(rmr::to_string(sol.outcome)).c_str(), sol.message.c_str());
              continue;
            }
            ++out.solved;
            if (sol.outcome == rmr::SolveOutcome::solved_retry) ++out.retried;
            out.max_angle = std::max(out.max_angle, sol.cone_angle);
            out.max_excess = std::max(out.max_excess, sol.cone_angle - sol.cone_limit);
            if (sol.cone_angle > sol.cone_limit + 0.1 * kDeg) ++out.violating;
            out.max_residual = std::max(out.max_residual, sol.acceleration_residual / (1.0 + frame.b.cwiseAbs().maxCoeff()));
            const VectorXd a = sol.activations;
            const VectorXd lo = frame.lower.head(22), hi = frame.upper.head(22);
            out.max_bound_violation = std::max({out.max_bound_violation, (lo - a).maxCoeff(), (a - hi).maxCoeff()});
            if (step == 1 && second && ((lo.array() > min_act + 1e-12).any() || (hi.array() < 1 - 1e-12).any())) ++out.bound_limited;
            previous = a;
            if (keep && cone && step == 0 && kg == 2.0 && sol.outcome == rmr::SolveOutcome::solved &&
                sol.cone_angle > sol.cone_limit - 0.01 * kDeg && keep->size() < 6)   // the frame's own band, cone binding
              keep->emplace_back(frame, sol);
          }
        }
  }
  return out;
}

// (2) Issue 6, Must show 2: with the cone every solved frame within 0.1° of θ_max (19.03°, seed-002a §2 from the
// glenoid markers; the bar is the issue's), the accelerations inside their band, the activations inside their
// bounds. The solver stops at a primal residual of 1e-9 relative to 1 + ‖rhs‖∞ (solved) or 1e-7 (acceptable;
// DenseSocpOptions), so 1e-6·(1 + ‖b‖∞) rad/s² outside the band — 1000× less than the band's own half-width
// 0.001·|b| — and 1e-7 outside an activation bound are the tolerances. Without the cone some frames leave it (the
// seed: the force direction "can grossly exceed joint stability limits", seed-002a §2, Table 2.2 paragraph).
TEST(RmrSolver, ConeHoldsOverASweepOfPosesAndLoadsAndIsViolatedWithoutIt) {
  const SweepResult on = sweep(true), off = sweep(false);
  std::printf("[rmr] sweep with the cone: %d frames, %d solved (%d with the retry band), %d not; largest angle %.3f° (limit %.3f°), "
              "largest band residual %.1e (relative), largest bound violation %.1e, %d second frames with an activation bound inside [0.01, 1]; "
              "Ipopt solves %d of the %d not solved\n",
              on.frames, on.solved, on.retried, on.failed, on.max_angle / kDeg, rmr::RmrModel(scaled()).theta_max() / kDeg,
              on.max_residual, on.max_bound_violation, on.bound_limited, on.failed_ipopt_solves, on.failed);
  std::printf("[rmr] sweep without the cone: %d frames, %d solved (Ipopt solves %d of the %d not solved); %d beyond the cone (+0.1°), "
              "largest angle %.2f°\n", off.frames, off.solved, off.failed_ipopt_solves, off.failed, off.violating, off.max_angle / kDeg);
  EXPECT_EQ(on.frames, 2 * 3 * 7 * 6 * 5);
  // Every frame the reference (Ipopt, the same problem) solves, the dense SOCP solves (the first failures are printed).
  EXPECT_EQ(on.failed_ipopt_solves, 0);
  EXPECT_EQ(on.violating, 0);
  EXPECT_LE(on.max_excess, 0.1 * kDeg);
  EXPECT_LE(on.max_residual, 1e-6);
  EXPECT_LE(on.max_bound_violation, 1e-7);
  EXPECT_GT(on.bound_limited, 0);   // the activation-dynamics bounds did act on the second frames
  EXPECT_EQ(off.failed_ipopt_solves, 0);
  EXPECT_GT(off.violating, 0);
  EXPECT_GT(off.max_angle, 2 * rmr::RmrModel(scaled()).theta_max());   // "grossly": more than twice the limit
}

// ---------------------------------------------------------------------------------------------------------------
// Cone-on frames of the sweep where the cone is active (2 kg at the brace): the dense SOCP's x equals Ipopt's
// (tol 1e-12, bounds not relaxed) within 1e-4 in every activation and reserve (the bar for Must show 1).
TEST(RmrSolver, ConeOnFramesEqualIpopt) {
  std::vector<std::pair<rmr::FrameProblem, rmr::FrameSolution>> frames;
  sweep(true, &frames);
  ASSERT_GE(frames.size(), 3u) << "too few frames with an active cone";
  double worst = 0;
  for (const auto& [frame, sol] : frames) {
    FrameNlp nlp(frame, true);
    opt::IpoptOptions o;
    o.tolerance = 1e-12;
    o.bound_relax_factor = 0;
    const opt::SolveResult r = opt::solve_with_ipopt(nlp, o);
    ASSERT_TRUE(r.converged()) << r.message;
    const double d = (r.x - sol.x).cwiseAbs().maxCoeff();
    worst = std::max(worst, d);
    EXPECT_LT(d, 1e-4) << "cone angle " << sol.cone_angle / kDeg << "°";
    EXPECT_NEAR(frame.cone_angle(r.x), frame.theta_max, 0.01 * kDeg);   // Ipopt too ends on the cone's boundary
  }
  std::printf("[rmr] dense SOCP vs Ipopt on %zu cone-active frames: max |Δx| %.2e\n", frames.size(), worst);
}

// ---------------------------------------------------------------------------------------------------------------
// (3) The cone's effect on synthesised movements.

// A minimum-jerk elevation (shoulder_elv from 15° to 110° over 2.5 s, a 0.5 s hold, back over 2.5 s, after a 0.5 s
// rest: 6 s) at a fixed plane of elevation and axial_rot 0, sampled at 100 Hz with its exact speed and
// acceleration. Abduction: plane_elv 0° (the frontal plane; seed-002b §1.6 does abduction at PE ≈ 0°, AR ≈ 0°);
// flexion: plane_elv 90° (the sagittal plane). Peak speed 0.71 rad/s, peak acceleration 1.4 rad/s².
struct Sample {
  double t;
  Vector3d q, qdot, qddot;
};
std::vector<Sample> elevation(double plane_deg) {
  const double lo = 15 * kDeg, hi = 110 * kDeg, T = 2.5;
  auto mj = [](double s) { return s * s * s * (10 - 15 * s + 6 * s * s); };
  auto mj1 = [](double s) { return 30 * s * s * (1 - s) * (1 - s); };
  auto mj2 = [](double s) { return 60 * s * (1 - s) * (1 - 2 * s); };
  std::vector<Sample> out;
  for (int k = 0; k <= 600; ++k) {
    const double t = 0.01 * k;
    double se = lo, sed = 0, sedd = 0;
    if (t > 0.5 && t <= 3.0) {
      const double s = (t - 0.5) / T;
      se = lo + (hi - lo) * mj(s), sed = (hi - lo) * mj1(s) / T, sedd = (hi - lo) * mj2(s) / (T * T);
    } else if (t > 3.0 && t <= 3.5) {
      se = hi;
    } else if (t > 3.5) {
      const double s = std::min((t - 3.5) / T, 1.0);
      se = hi - (hi - lo) * mj(s), sed = -(hi - lo) * mj1(s) / T, sedd = -(hi - lo) * mj2(s) / (T * T);
    }
    out.push_back({t, Vector3d(plane_deg * kDeg, se, 0.0), Vector3d(0, sed, 0), Vector3d(0, sedd, 0)});
  }
  return out;
}

struct MovementRun {
  Eigen::MatrixXd a;                  // frames × 22
  std::vector<double> angle;          // cone angle per frame, rad
  std::vector<char> converged;        // per frame
  int not_converged = 0;
};
MovementRun run_movement(const std::vector<Sample>& motion, double kg, bool cone) {
  const rmr::RmrModel rmr(scaled());
  rmr::StreamOptions so;
  so.solver = solver_options(cone);
  rmr::RmrStream stream(rmr, so);
  const std::vector<ExternalForce> load = mass_at_brace(kg);
  MovementRun out;
  out.a.resize(static_cast<Index>(motion.size()), rmr.num_muscles());
  for (std::size_t k = 0; k < motion.size(); ++k) {
    const rmr::StreamFrame& f = stream.push(motion[k].t, motion[k].q, motion[k].qdot, motion[k].qddot, load);
    EXPECT_EQ(f.frame_status, rmr::FrameStatus::ok) << f.solution.message;
    if (!f.ok()) ++out.not_converged;
    out.converged.push_back(f.ok() ? 1 : 0);
    out.a.row(static_cast<Index>(k)) = f.solution.activations.transpose();
    out.angle.push_back(f.solution.cone_angle);
  }
  return out;
}

// Issue 6, Must show 3, against seed-002a §2 (Table 2.2, 101 models × 3 repetitions): with GH stability the
// rotator cuff works harder, more with a weight — peak effects infraspinatus 0.10–0.17, subscapularis 0.13–0.27
// (0.27 in loaded abduction), supraspinatus ≤ 0.09 — while "superficial muscles stay ≤ 0.08". Our movements are
// synthesised and our load is a mass at the brace, not in the hand, so the sizes are not the seed's. Asserted: in
// every movement the cuff's largest rise is at least 0.05 (the seed's smallest significant effect is 0.10; 1e-7 is
// the solver's noise), larger loaded than unloaded; in abduction the superficial muscles (deltoids, pectoralis
// major, latissimus) move by ≤ 0.08, as the seed says. In flexion (plane_elv 90°) they do NOT: the clavicular and
// sternal pectoralis major rise by up to ~0.26 unloaded and ~0.44 loaded, the deltoids move by ~0.1–0.16 — the
// same with the activation-rate bounds off, so it is the cone's optimum, not a solver artefact. That disagreement
// with the seed is reported (docs/rmr.md, "Checked: the solve"), not asserted away.
TEST(RmrSolver, ConeRaisesRotatorCuffActivationsAndBarelyMovesSuperficialMuscles) {
  const model::Model& m = scaled();
  const std::vector<std::string> cuff = {"Supraspinatus_A", "Supraspinatus_P", "Infraspinatus_S", "Infraspinatus_I",
                                         "TeresMinor",      "Subscapularis_S", "Subscapularis_M", "Subscapularis_I"};
  const std::vector<std::string> superficial = {"DeltoideusClavicle_A", "DeltoideusScapula_M", "DeltoideusScapula_P",
                                                "PectoralisMajorClavicle_S", "PectoralisMajorThorax_M", "PectoralisMajorThorax_I",
                                                "LatissimusDorsi_S", "LatissimusDorsi_M", "LatissimusDorsi_I"};
  struct Case {
    const char* name;
    double plane_deg, kg;
  };
  double cuff_unloaded = 0;
  for (const Case& c : {Case{"abduction", 0, 0}, Case{"abduction", 0, 2}, Case{"flexion", 90, 0}, Case{"flexion", 90, 2}}) {
    const std::vector<Sample> motion = elevation(c.plane_deg);
    const MovementRun with = run_movement(motion, c.kg, true), without = run_movement(motion, c.kg, false);
    EXPECT_EQ(with.not_converged, 0) << c.name << " " << c.kg << " kg";
    EXPECT_EQ(without.not_converged, 0) << c.name << " " << c.kg << " kg";
    // Compared on the frames both runs solved (a frame that keeps its last good solution is not an estimate).
    std::vector<Index> both;
    double max_off = 0, max_on = 0;
    for (std::size_t k = 0; k < motion.size(); ++k)
      if (with.converged[k] && without.converged[k]) {
        both.push_back(static_cast<Index>(k));
        max_off = std::max(max_off, without.angle[k]), max_on = std::max(max_on, with.angle[k]);
      }
    ASSERT_FALSE(both.empty());
    const Eigen::MatrixXd delta = with.a(both, Eigen::all) - without.a(both, Eigen::all);
    std::printf("[rmr] %s, %.0f kg at the brace, %zu frames (%d / %d not solved with / without the cone), on the %zu both solved: "
                "cone angle without the cone up to %.1f°, with it up to %.2f°\n", c.name, c.kg, motion.size(), with.not_converged,
                without.not_converged, both.size(), max_off / kDeg, max_on / kDeg);
    std::printf("[rmr]   %-26s %8s %8s %8s   (Δa = a with cone − a without, per frame)\n", "muscle", "mean Δa", "max Δa", "min Δa");
    for (int i = 0; i < static_cast<int>(m.muscles.size()); ++i)
      std::printf("[rmr]   %-26s %+8.4f %+8.4f %+8.4f\n", m.muscles[static_cast<std::size_t>(i)].name.c_str(), delta.col(i).mean(),
                  delta.col(i).maxCoeff(), delta.col(i).minCoeff());

    double cuff_max = 0, superficial_max = 0;
    for (const std::string& n : cuff) cuff_max = std::max(cuff_max, delta.col(muscle(m, n)).maxCoeff());
    for (const std::string& n : superficial) superficial_max = std::max(superficial_max, delta.col(muscle(m, n)).cwiseAbs().maxCoeff());
    std::printf("[rmr]   rotator cuff: largest rise %+.4f; superficial: largest |Δa| %.4f\n", cuff_max, superficial_max);
    EXPECT_GT(max_off, rmr::RmrModel(m).theta_max() + 0.1 * kDeg) << c.name << ": the cone binds in every movement";
    EXPECT_GE(cuff_max, 0.05) << c.name << " " << c.kg << " kg";
    if (c.kg == 0) {
      cuff_unloaded = cuff_max;
    } else {
      EXPECT_GT(cuff_max, cuff_unloaded) << c.name << ": more with the load";
    }
    if (c.plane_deg == 0) {
      EXPECT_LE(superficial_max, 0.08) << c.name << " " << c.kg << " kg";   // the seed's "≤ 0.08"
    }
  }
}

// ---------------------------------------------------------------------------------------------------------------
// (6) Bad input through the stream.

// Issue 6, Must show 6: NaN or infinite coordinates, coordinates outside the range, an absurd wrench, an infeasible
// frame, times that do not increase — each a status and a message in its frame, finite activations (the last good
// ones), the stream going on; a good frame afterwards solves. Reserves bounded to ±1 N·m (FrameOptions::reserve_bound;
// optimal force 1) so that the muscles must carry the motion and an acceleration they cannot give is infeasible.
TEST(RmrSolver, BadInputThroughTheStreamGivesAStatusPerFrameNeverNaN) {
  const rmr::RmrModel rmr(scaled());
  rmr::StreamOptions so;
  so.solver = solver_options(true);
  so.frame.reserve_bound = 1.0;
  rmr::RmrStream stream(rmr, so);
  const Vector3d q(30 * kDeg, 60 * kDeg, 10 * kDeg), zero = Vector3d::Zero();
  const std::vector<ExternalForce> brace = mass_at_brace(1.0);

  auto expect_finite = [&](const rmr::StreamFrame& f, const std::string& what) {
    EXPECT_TRUE(f.solution.activations.allFinite() && f.solution.reserves.allFinite() && f.solution.x.allFinite()) << what;
    EXPECT_TRUE(f.solution.gh_force.allFinite() && std::isfinite(f.solution.cone_angle)) << what;
    EXPECT_TRUE((f.solution.activations.array() >= 0).all() && (f.solution.activations.array() <= 1).all()) << what;
  };
  auto report = [](const char* what, const rmr::StreamFrame& f) {
    std::printf("[rmr] bad input: %-34s frame %-17s solve %-14s %s\n", what, std::string(rmr::to_string(f.frame_status)).c_str(),
                std::string(rmr::to_string(f.solution.outcome)).c_str(), f.solution.message.c_str());
  };

  const rmr::StreamFrame& first = stream.push(0.0, q, zero, zero, brace);
  ASSERT_TRUE(first.ok()) << first.solution.message;
  const VectorXd good = first.solution.activations;
  double t = 0.0;

  struct Bad {
    const char* what;
    Vector3d q, qdot, qddot;
    std::vector<ExternalForce> load;
    rmr::FrameStatus status;
    rmr::SolveOutcome outcome;
    const char* names;   // what the message must name
  };
  std::vector<ExternalForce> huge = brace, nan_torque = brace, heavy = brace;
  huge[0].force_in_ground = Vec3(0, -1e6, 0);                 // a meganewton
  nan_torque[0].torque_in_ground = Vec3(0, std::nan(""), 0);
  heavy[0].force_in_ground = Vec3(0, -1500, 0);               // within the plausibility limit (2000 N), but 150 kg
  const double nan = std::nan(""), inf = std::numeric_limits<double>::infinity();
  const std::vector<Bad> bad = {
      {"NaN plane_elv", Vector3d(nan, q[1], q[2]), zero, zero, brace, rmr::FrameStatus::invalid_state, rmr::SolveOutcome::refused, "plane_elv"},
      {"infinite shoulder_elv", Vector3d(q[0], inf, q[2]), zero, zero, brace, rmr::FrameStatus::invalid_state, rmr::SolveOutcome::refused, "shoulder_elv"},
      {"infinite axial_rot speed", q, Vector3d(0, 0, -inf), zero, brace, rmr::FrameStatus::invalid_state, rmr::SolveOutcome::refused, "axial_rot"},
      {"NaN acceleration", q, zero, Vector3d(0, nan, 0), brace, rmr::FrameStatus::invalid_state, rmr::SolveOutcome::refused, "shoulder_elv"},
      {"plane_elv 200° (range to 180°)", Vector3d(200 * kDeg, q[1], q[2]), zero, zero, brace, rmr::FrameStatus::out_of_range,
       rmr::SolveOutcome::refused, "plane_elv"},
      {"axial_rot −100° (range from −90°)", Vector3d(q[0], q[1], -100 * kDeg), zero, zero, brace, rmr::FrameStatus::out_of_range,
       rmr::SolveOutcome::refused, "axial_rot"},
      {"1 MN at the brace", q, zero, zero, huge, rmr::FrameStatus::invalid_load, rmr::SolveOutcome::refused, "ulna"},
      {"NaN torque at the brace", q, zero, zero, nan_torque, rmr::FrameStatus::invalid_load, rmr::SolveOutcome::refused, "ulna"},
      {"1500 N at the brace (infeasible)", q, zero, zero, heavy, rmr::FrameStatus::ok, rmr::SolveOutcome::kept_previous, ""},
      {"5000 rad/s² elevation (infeasible)", q, zero, Vector3d(0, 5000, 0), brace, rmr::FrameStatus::ok, rmr::SolveOutcome::kept_previous, ""},
  };
  for (const Bad& b : bad) {
    t += 0.01;
    const rmr::StreamFrame& f = stream.push(t, b.q, b.qdot, b.qddot, b.load);
    report(b.what, f);
    EXPECT_EQ(f.frame_status, b.status) << b.what << ": " << f.solution.message;
    EXPECT_EQ(f.solution.outcome, b.outcome) << b.what << ": " << f.solution.message;
    EXPECT_FALSE(f.ok()) << b.what;
    EXPECT_FALSE(f.solution.message.empty()) << b.what;
    EXPECT_NE(f.solution.message.find(b.names), std::string::npos) << b.what << ": " << f.solution.message;
    EXPECT_EQ(f.time, t);
    expect_finite(f, b.what);
    EXPECT_TRUE(f.solution.activations.isApprox(good)) << b.what << ": the last good activations are kept";
  }

  // Times that do not follow: refused, the stream as it was.
  for (double bad_t : {t, t - 0.005, std::nan(""), -std::numeric_limits<double>::infinity()}) {
    const rmr::StreamFrame& f = stream.push(bad_t, q, zero, zero, brace);
    report("time not after the previous frame", f);
    EXPECT_EQ(f.frame_status, rmr::FrameStatus::invalid_previous) << bad_t;
    EXPECT_EQ(f.solution.outcome, rmr::SolveOutcome::refused) << bad_t;
    EXPECT_NE(f.solution.message.find("does not follow"), std::string::npos) << f.solution.message;
    expect_finite(f, "time");
  }
  // push_raw: non-finite coordinates refused before the filter.
  t += 0.01;
  const rmr::StreamFrame& raw = stream.push_raw(t, Vector3d(q[0], nan, q[2]), brace);
  report("push_raw with a NaN", raw);
  EXPECT_EQ(raw.frame_status, rmr::FrameStatus::invalid_state);
  expect_finite(raw, "push_raw NaN");

  // And the stream goes on: the good frame solves as it did, and a fresh stream agrees.
  t += 0.01;
  const rmr::StreamFrame& after = stream.push(t, q, zero, zero, brace);
  report("good frame afterwards", after);
  EXPECT_EQ(after.solution.outcome, rmr::SolveOutcome::solved) << after.solution.message;
  EXPECT_TRUE(after.solution.message.empty()) << after.solution.message;
  expect_finite(after, "after");
  EXPECT_LE(after.solution.cone_angle, after.solution.cone_limit + 0.1 * kDeg);
  EXPECT_LE((after.solution.activations - good).cwiseAbs().maxCoeff(), 1e-4);   // the same static frame as the first
  EXPECT_GT(after.sustainable_rate_hz, 0.0);
}

}  // namespace
