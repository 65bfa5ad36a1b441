#include "cuffwatch/rmr/frame_solver.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

namespace cuffwatch::rmr {

namespace {

using Eigen::Index;
using Clock = std::chrono::steady_clock;

constexpr std::size_t kMessageCapacity = 512;

// The SOCP's shape for one RmrModel: n = nx variables, one row per free coordinate — two-sided (the acceleration
// band) or, `exact`, an equality — and the cone when it is on. Sized here once; every solve overwrites the numbers in place.
opt::DenseSocpProblem shaped_problem(const RmrModel& rmr, bool cone, bool exact) {
  const Index nx = rmr.num_variables(), nf = rmr.num_free();
  opt::DenseSocpProblem p;
  p.H.setZero(nx, nx);
  p.g.setZero(nx);
  p.A_eq.setZero(exact ? nf : 0, nx);
  p.b_eq.setZero(exact ? nf : 0);
  p.A_in.setZero(exact ? 0 : nf, nx);
  p.l_A.setZero(exact ? 0 : nf), p.u_A.setZero(exact ? 0 : nf);
  p.lb.setZero(nx), p.ub.setZero(nx);
  if (cone) {
    opt::SecondOrderCone c;
    c.C.setZero(2, nx);
    c.d.setZero(2);
    c.e.setZero(nx);
    p.cones.push_back(std::move(c));
  }
  return p;
}

double seconds_since(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

}  // namespace

std::string_view to_string(SolveOutcome o) {
  switch (o) {
    case SolveOutcome::solved: return "solved";
    case SolveOutcome::solved_retry: return "solved_retry";
    case SolveOutcome::kept_previous: return "kept_previous";
    case SolveOutcome::refused: return "refused";
  }
  return "unknown";
}

FrameSolution::FrameSolution(const RmrModel& rmr) {
  message.reserve(kMessageCapacity);
  x.setZero(rmr.num_variables());
  activations.setZero(rmr.num_muscles());
  reserves.setZero(rmr.num_free());
  cone_limit = rmr.theta_max();
}

FrameSolver::Shape::Shape(const RmrModel& rmr, bool cone, bool exact)
    : problem(shaped_problem(rmr, cone, exact)),
      workspace(opt::DenseSocpSizes::of(problem)),
      result(opt::DenseSocpSizes::of(problem)),
      previous(opt::DenseSocpSizes::of(problem)) {}

FrameSolver::FrameSolver(const RmrModel& rmr, const FrameSolverOptions& options)
    : rmr_(&rmr), options_(options), band_(rmr, options.cone, false), exact_(rmr, options.cone, true) {
  if (!(options.socp.max_time > 0) || !std::isfinite(options.retry_band))
    throw RmrError("FrameSolver: socp.max_time must be > 0 and retry_band finite");
  last_good_.setZero(rmr.num_variables());   // storage kept across reset(): a new motion allocates nothing
  band_lower_.setZero(rmr.num_free()), band_upper_.setZero(rmr.num_free()), ax_.setZero(rmr.num_free());
  row_scale_.setOnes(rmr.num_free());
}

void FrameSolver::reset() {
  band_.have_previous = exact_.have_previous = false;
  have_last_good_ = false;
}

// One solve of `frame`: with the frame's own band, or (retry) with the band rebuilt around b at retry_band. Warm
// from the previous converged frame, never from a failed first try. Leaves the solver's result in last().result.
bool FrameSolver::attempt(const FrameProblem& frame, bool retry, FrameSolution& out, double budget) {
  if (retry) {
    acceleration_band(frame.b, options_.retry_band, band_lower_, band_upper_);
  } else {
    band_lower_ = frame.acc_lower, band_upper_ = frame.acc_upper;
  }
  last_exact_ = (band_lower_.array() == band_upper_.array()).all();   // band 0: equalities
  Shape& shape = last();
  opt::DenseSocpProblem& p = shape.problem;
  p.H.diagonal() = 2.0 * frame.weights;
  // Rows equilibrated (each acceleration row and the cone divided by its largest coefficient): the same feasible
  // set and minimiser, but rows of 1/s² per activation (up to ~1e4) and the cone's newtons (~1e3) no longer swamp
  // the unit-scaled cost in the interior point's KKT system, which otherwise fails to factorise on frames where
  // the cone is active (22 of the 1,000 bench frames did).
  for (Index j = 0; j < frame.A_acc.rows(); ++j) {
    const double m = frame.A_acc.row(j).cwiseAbs().maxCoeff();
    row_scale_[j] = m > 0 ? 1.0 / m : 1.0;
  }
  if (last_exact_) {
    p.A_eq = row_scale_.asDiagonal() * frame.A_acc;
    p.b_eq = row_scale_.cwiseProduct(band_lower_);
  } else {
    p.A_in = row_scale_.asDiagonal() * frame.A_acc;
    p.l_A = row_scale_.cwiseProduct(band_lower_), p.u_A = row_scale_.cwiseProduct(band_upper_);
  }
  p.lb = frame.lower, p.ub = frame.upper;
  if (options_.cone) {
    opt::SecondOrderCone& c = p.cones[0];
    const double m = std::max(frame.cone_C.cwiseAbs().maxCoeff(), frame.cone_e.cwiseAbs().maxCoeff());
    const double k = m > 0 ? 1.0 / m : 1.0;   // a positive multiple of both sides: the same cone
    c.C = k * frame.cone_C, c.d = k * frame.cone_d, c.e = k * frame.cone_e, c.f = k * frame.cone_f;
  }
  opt::DenseSocpOptions o = options_.socp;
  o.max_time = budget;
  const opt::DenseSocpWarmStart warm{options_.warm_start && shape.have_previous ? &shape.previous : nullptr};
  opt::solve_dense_socp(p, shape.workspace, shape.result, o, warm);
  out.iterations += shape.result.iterations;
  out.solver_status = shape.result.status;
  return shape.result.converged();
}

// A frame that cannot be solved still yields finite numbers: the last good solution, or before any, the bounds'
// projection of zero (activations at their lower bounds, reserves at 0). The message is already written.
void FrameSolver::keep_previous(const FrameProblem& frame, SolveOutcome outcome, FrameSolution& out) const {
  out.outcome = outcome;
  if (have_last_good_) {
    out.x = last_good_;
  } else if (frame.ok()) {
    out.x = frame.lower.cwiseMax(0.0).cwiseMin(frame.upper);
  } else {
    out.x.setZero();
  }
}

const FrameSolution& FrameSolver::solve(const FrameProblem& frame, FrameSolution& out) {
  const Clock::time_point start = Clock::now();
  const Index nx = rmr_->num_variables(), nm = rmr_->num_muscles(), nf = rmr_->num_free();
  if (frame.A_acc.cols() != nx || frame.A_acc.rows() != nf || out.x.size() != nx)
    throw RmrError("FrameSolver::solve: the frame or the solution was made for another model");

  out.iterations = 0;
  out.cone_limit = frame.theta_max;
  out.message.clear();

  if (!frame.ok()) {
    out.solver_status = opt::DenseSocpStatus::invalid_problem;
    out.message.assign("frame not solved: ").append(to_string(frame.status)).append(": ").append(frame.message);
    keep_previous(frame, SolveOutcome::refused, out);
  } else if (attempt(frame, false, out, options_.socp.max_time)) {
    out.outcome = SolveOutcome::solved;
  } else {
    out.message.assign(to_string(last().result.status)).append(": ").append(last().result.message);
    const double left = options_.socp.max_time - seconds_since(start);
    if (options_.retry_band > 0 && left > 0 && attempt(frame, true, out, left)) {
      out.outcome = SolveOutcome::solved_retry;
      out.message.insert(0, "solved with the retry band; the frame's band failed: ");
    } else {
      if (options_.retry_band > 0)
        out.message.append(left > 0 ? "; retry band: " : "; no time left for the retry").append(left > 0 ? last().result.message : "");
      out.message.insert(0, "kept the last good solution: ");
      keep_previous(frame, SolveOutcome::kept_previous, out);
    }
  }
  if (out.converged()) {
    Shape& shape = last();
    // The interior point's x can lie a rounding error outside a bound (an activation of 1 + 5e-14): clipped, so
    // that the next frame's activation-dynamics bounds (build_frame wants previous activations in [0, 1]) and the
    // caller see activations inside their bounds.
    out.x = shape.result.x.cwiseMax(frame.lower).cwiseMin(frame.upper);
    shape.previous = shape.result;
    shape.have_previous = true;
    last_good_ = out.x;
    have_last_good_ = true;
  }

  out.activations = out.x.head(nm);
  out.reserves = out.x.tail(nf);
  if (frame.ok()) {
    // Reported against the band of the last attempt (the frame's own when the first try converged or kept_previous
    // followed a failed retry's band: then the residual says how far the kept x is from this frame's constraint).
    if (out.outcome != SolveOutcome::solved_retry) band_lower_ = frame.acc_lower, band_upper_ = frame.acc_upper;
    ax_.noalias() = frame.A_acc * out.x;
    out.acceleration_residual = std::max(0.0, std::max((band_lower_ - ax_).maxCoeff(), (ax_ - band_upper_).maxCoeff()));
    out.gh_force = frame.reaction(out.x);
    out.cone_angle = frame.cone_angle(out.x);
    out.objective = frame.weights.dot(out.x.cwiseAbs2());
  }
  out.solve_seconds = seconds_since(start);
  return out;
}

}  // namespace cuffwatch::rmr
