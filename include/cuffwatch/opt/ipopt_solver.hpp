// The thin Ipopt wrapper (in the spirit of Drake's IpoptSolver): an Nlp and options in, a SolveResult out
// with status, iterations, times, the final iterate and its multipliers. Never prints; never throws for a bad problem.
#pragma once

#include <optional>

#include "cuffwatch/opt/nlp.hpp"

namespace cuffwatch::opt {

// Debian's Ipopt is built with MUMPS only; the HSL solvers (ma27, ma57, ...) are not available.
enum class LinearSolver { mumps };

enum class HessianApproximation {
  automatic,       // exact when the problem has one (Nlp::has_hessian), limited-memory BFGS otherwise
  exact,           // the problem's Hessian; a problem without one is invalid_problem
  limited_memory,  // L-BFGS even when the problem has a Hessian
};

enum class MuStrategy { monotone, adaptive };   // Ipopt's barrier-parameter update (mu_strategy)

enum class DerivativeTest { none, first_order, second_order };

// A start from a previous solve: x, and optionally the multipliers (all three, or none) — typically
// WarmStart::from(previous_result) for the next frame of a motion or a slightly changed problem.
struct WarmStart {
  Vector x;                          // n
  Vector z_lower, z_upper, lambda;   // n, n, m — or all three empty for a primal-only start

  static WarmStart from(const SolveResult& r) { return {r.x, r.z_lower, r.z_upper, r.lambda}; }
};

// Every default is Ipopt 3.11's own unless its comment says otherwise (docs/solvers.md lists them all).
struct IpoptOptions {
  double tolerance = 1e-8;              // tol: the scaled NLP error (KKT residual) at which a solve is `solved`
  double acceptable_tolerance = 1e-6;   // acceptable_tol: stop as `acceptable` after acceptable_iterations
  int acceptable_iterations = 15;       //   consecutive iterates below this looser tolerance
  int max_iterations = 3000;            // max_iter

  // Time limits, checked once per iteration (one iteration's evaluations can overrun them). Not Ipopt's
  // max_cpu_time: 3.11 measures it with getrusage(RUSAGE_SELF), the CPU of the whole process, so every
  // other thread of the server would count. Both must be finite: every solve is bounded.
  double max_wall_time = 60.0;          // s, from the call; waiting for another solve's lock counts (ours)
  double max_cpu_time = 60.0;           // s of the calling thread's CPU (ours)

  // 0: silent (ours; Ipopt's default is 5). 1..12: Ipopt's levels; the text goes to SolveResult::log,
  // never to stdout (the server's stdout is its log).
  int print_level = 0;

  LinearSolver linear_solver = LinearSolver::mumps;
  // mumps_mem_percent: extra MUMPS workspace over its own estimate, in percent. Ipopt's 1000 makes MUMPS
  // allocate (and the kernel fault in) eleven times its own workspace estimate, every factorisation:
  // 6.7 instead of 4.5 ms per solve of the 25-variable QP in bench/opt_bench (docs/performance.md). 20 is
  // MUMPS's own default for ICNTL(14). Too little is safe: Ipopt doubles it and refactorises when MUMPS reports -8/-9.
  int mumps_mem_percent = 20;   // ours (Ipopt: 1000)
  HessianApproximation hessian_approximation = HessianApproximation::automatic;   // ours
  MuStrategy mu_strategy = MuStrategy::monotone;

  // Ipopt relaxes every bound by bound_relax_factor · max(1, |bound|) inside the algorithm; with
  // honor_original_bounds the final x is projected back into the original bounds.
  double bound_relax_factor = 1e-8;
  bool honor_original_bounds = true;

  // Replaces the problem's starting point. With multipliers, Ipopt's warm_start_init_point is switched on
  // and the start is pushed only warm_start_push inside its bounds (all five warm_start_*_push/frac
  // options; Ipopt's default 1e-3 throws most of a warm start away), and the barrier starts at
  // warm_start_mu_init instead of mu_init = 0.1. Both defaults are ours, chosen with the warm-start test.
  std::optional<WarmStart> warm_start;
  double warm_start_push = 1e-6;
  double warm_start_mu_init = 1e-6;

  // Ipopt's derivative checker (forward differences at a random point within 10 of the starting point,
  // clipped to the bounds) runs before the solve; its verdict is SolveResult::derivative_check.
  DerivativeTest derivative_test = DerivativeTest::none;
  double derivative_test_tolerance = 1e-4;     // derivative_test_tol: relative error that counts as an error
  double derivative_test_perturbation = 1e-8;  // derivative_test_perturbation: relative step
};

// Solves `problem` with Ipopt, bounded by options.max_iterations, max_wall_time and max_cpu_time.
//
// A malformed problem or options (sizes that disagree, NaN or inverted bounds, structure entries out of
// range or above the diagonal, a non-finite starting point, exact Hessian asked of a problem without one,
// non-positive limits) returns status invalid_problem with a message naming the field, before Ipopt is
// called. A callback returning NaN/Inf is stepped back from where Ipopt can (a trial point) and is
// status invalid_number where it cannot; the message names the callback and the entry. An exception
// thrown by a callback stops the solve and is rethrown to the caller unchanged once Ipopt has returned.
//
// Threads: Debian's Ipopt 3.11 with sequential MUMPS 5.5 is not safe to run from two threads at once
// (MUMPS keeps global state; Ipopt 3.14 added its own MUMPS mutex for that reason, 3.11 has none). This
// wrapper therefore serialises every solve in the process with one mutex: concurrent calls are safe but
// run one after the other. A call that cannot get the mutex within max_wall_time returns time_limit
// without running. The callbacks run on the calling thread, inside the lock; a callback that calls
// solve_with_ipopt gets invalid_problem (solves cannot nest).
SolveResult solve_with_ipopt(Nlp& problem, const IpoptOptions& options = {});

}  // namespace cuffwatch::opt
