// The Ipopt wrapper: validates the problem and options, adapts an Nlp to Ipopt's TNLP (finite-value checks,
// exception capture, time limits in the intermediate callback), and maps Ipopt's outcome onto SolveResult.
#include "cuffwatch/opt/ipopt_solver.hpp"

#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <exception>
#include <mutex>
#include <sstream>
#include <string>

#include <IpIpoptApplication.hpp>
#include <IpTNLP.hpp>

namespace cuffwatch::opt {
namespace {

using Clock = std::chrono::steady_clock;
using Ipopt::Index;
using Ipopt::Number;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// CPU of this thread only: Ipopt's own CpuTime() is process-wide (getrusage(RUSAGE_SELF)).
double thread_cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// One lock for every solve in the process (see the thread note in ipopt_solver.hpp): MUMPS is not
// thread-safe, and Ipopt 3.11 does not serialise its calls into it.
std::timed_mutex& ipopt_mutex() {
  static std::timed_mutex m;
  return m;
}
// Set while this thread holds the lock: a callback that starts a nested solve would otherwise lock a
// mutex its own thread owns (undefined behaviour).
thread_local bool solving = false;

std::string num(double v) {
  std::ostringstream s;
  s.precision(10);
  s << v;
  return s.str();
}

// ---- validation ---------------------------------------------------------------------------------------

struct Prepared {
  int n = 0, m = 0;
  Bounds bounds;
  Vector x0;
  SparsityPattern jacobian, hessian;
  bool exact_hessian = false;
  bool warm_multipliers = false;
};

std::string check_positive(const char* name, double v) {
  if (!(std::isfinite(v) && v > 0)) return std::string("options.") + name + " must be a positive finite number (got " + num(v) + ")";
  return {};
}

std::string validate_options(const IpoptOptions& o) {
  for (auto [name, v] : {std::pair{"tolerance", o.tolerance}, {"acceptable_tolerance", o.acceptable_tolerance},
                         {"max_wall_time", o.max_wall_time}, {"max_cpu_time", o.max_cpu_time},
                         {"warm_start_push", o.warm_start_push}, {"warm_start_mu_init", o.warm_start_mu_init},
                         {"derivative_test_tolerance", o.derivative_test_tolerance},
                         {"derivative_test_perturbation", o.derivative_test_perturbation}})
    if (auto e = check_positive(name, v); !e.empty()) return e;
  if (o.max_iterations < 0) return "options.max_iterations must be >= 0 (got " + std::to_string(o.max_iterations) + ")";
  if (o.acceptable_iterations < 0)
    return "options.acceptable_iterations must be >= 0 (got " + std::to_string(o.acceptable_iterations) + ")";
  if (o.mumps_mem_percent < 0) return "options.mumps_mem_percent must be >= 0 (got " + std::to_string(o.mumps_mem_percent) + ")";
  if (o.print_level < 0 || o.print_level > 12) return "options.print_level must be in 0..12 (got " + std::to_string(o.print_level) + ")";
  if (!(std::isfinite(o.bound_relax_factor) && o.bound_relax_factor >= 0))
    return "options.bound_relax_factor must be a finite number >= 0 (got " + num(o.bound_relax_factor) + ")";
  if (o.warm_start_push >= 0.5) return "options.warm_start_push must be below 0.5 (got " + num(o.warm_start_push) + ")";
  return {};
}

std::string check_size(const std::string& what, Eigen::Index size, int expected, const char* n_or_m) {
  if (size == expected) return {};
  return what + " has " + std::to_string(size) + " entries, expected " + n_or_m + " = " + std::to_string(expected);
}

std::string check_finite(const std::string& what, const Vector& v) {
  for (Eigen::Index i = 0; i < v.size(); ++i)
    if (!std::isfinite(v[i])) return what + "[" + std::to_string(i) + "] = " + num(v[i]) + " is not finite";
  return {};
}

// Bounds may be infinite, but not NaN, not a lower bound of +infinity or an upper bound of -infinity,
// and never lower > upper.
std::string check_bounds(const char* lower_name, const Vector& lower, const char* upper_name, const Vector& upper) {
  const std::string l = std::string("bounds().") + lower_name, u = std::string("bounds().") + upper_name;
  for (Eigen::Index i = 0; i < lower.size(); ++i) {
    const std::string at = "[" + std::to_string(i) + "]";
    if (std::isnan(lower[i])) return l + at + " is NaN";
    if (std::isnan(upper[i])) return u + at + " is NaN";
    if (lower[i] == infinity) return l + at + " is +infinity";
    if (upper[i] == -infinity) return u + at + " is -infinity";
    if (lower[i] > upper[i]) return l + at + " = " + num(lower[i]) + " > " + u + at + " = " + num(upper[i]);
  }
  return {};
}

std::string check_pattern(const char* what, const SparsityPattern& p, int rows, int cols, bool lower_triangle) {
  const std::string name = std::string(what) + "()";
  if (p.rows.size() != p.cols.size())
    return name + " has " + std::to_string(p.rows.size()) + " row indices but " + std::to_string(p.cols.size()) + " column indices";
  for (std::size_t k = 0; k < p.rows.size(); ++k) {
    const int r = p.rows[k], c = p.cols[k];
    const std::string entry = name + " entry " + std::to_string(k) + " (" + std::to_string(r) + ", " + std::to_string(c) + ")";
    if (r < 0 || r >= rows || c < 0 || c >= cols)
      return entry + " is outside the " + std::to_string(rows) + " x " + std::to_string(cols) + " matrix";
    if (lower_triangle && r < c) return entry + " is above the diagonal: give the lower triangle (row >= col)";
  }
  return {};
}

std::string prepare(Nlp& nlp, const IpoptOptions& o, Prepared& p) {
  p.n = nlp.num_variables();
  p.m = nlp.num_constraints();
  if (p.n <= 0) return "num_variables() = " + std::to_string(p.n) + ": a problem needs at least one variable";
  if (p.m < 0) return "num_constraints() = " + std::to_string(p.m) + " is negative";

  p.bounds = nlp.bounds();
  const Bounds& b = p.bounds;
  for (auto e : {check_size("bounds().x_lower", b.x_lower.size(), p.n, "n"), check_size("bounds().x_upper", b.x_upper.size(), p.n, "n"),
                 check_size("bounds().g_lower", b.g_lower.size(), p.m, "m"), check_size("bounds().g_upper", b.g_upper.size(), p.m, "m"),
                 check_bounds("x_lower", b.x_lower, "x_upper", b.x_upper), check_bounds("g_lower", b.g_lower, "g_upper", b.g_upper)})
    if (!e.empty()) return e;

  if (o.warm_start) {
    const WarmStart& w = *o.warm_start;
    p.x0 = w.x;
    for (auto e : {check_size("options.warm_start.x", w.x.size(), p.n, "n"), check_finite("options.warm_start.x", w.x)})
      if (!e.empty()) return e;
    p.warm_multipliers = w.z_lower.size() + w.z_upper.size() + w.lambda.size() > 0;
    if (p.warm_multipliers)
      for (auto e : {check_size("options.warm_start.z_lower", w.z_lower.size(), p.n, "n"),
                     check_size("options.warm_start.z_upper", w.z_upper.size(), p.n, "n"),
                     check_size("options.warm_start.lambda", w.lambda.size(), p.m, "m"),
                     check_finite("options.warm_start.z_lower", w.z_lower), check_finite("options.warm_start.z_upper", w.z_upper),
                     check_finite("options.warm_start.lambda", w.lambda)})
        if (!e.empty()) return e + " (give all three multiplier vectors, or none)";
  } else {
    p.x0 = nlp.starting_point();
    for (auto e : {check_size("starting_point()", p.x0.size(), p.n, "n"), check_finite("starting_point()", p.x0)})
      if (!e.empty()) return e;
  }

  p.jacobian = nlp.jacobian_structure();
  if (auto e = check_pattern("jacobian_structure", p.jacobian, p.m, p.n, false); !e.empty()) return e;

  const bool has = nlp.has_hessian();
  if (o.hessian_approximation == HessianApproximation::exact && !has)
    return "options.hessian_approximation = exact, but the problem has no Hessian (has_hessian() is false)";
  p.exact_hessian = has && o.hessian_approximation != HessianApproximation::limited_memory;
  if (o.derivative_test == DerivativeTest::second_order && !p.exact_hessian)
    return "options.derivative_test = second_order needs the problem's exact Hessian";
  if (p.exact_hessian) {
    p.hessian = nlp.hessian_structure();
    if (auto e = check_pattern("hessian_structure", p.hessian, p.n, p.n, true); !e.empty()) return e;
  }
  return {};
}

// ---- the TNLP adapter -------------------------------------------------------------------------------

// Collects what Ipopt prints into a string (Ipopt never gets a console journal: the server's stdout is
// its log).
class StringJournal final : public Ipopt::Journal {
 public:
  explicit StringJournal(const std::string& name) : Ipopt::Journal(name, Ipopt::J_NONE) {}
  std::string text;

 protected:
  void PrintImpl(Ipopt::EJournalCategory, Ipopt::EJournalLevel, const char* str) override { text += str; }
  void PrintfImpl(Ipopt::EJournalCategory, Ipopt::EJournalLevel, const char* format, va_list ap) override {
    va_list copy;
    va_copy(copy, ap);
    const int size = std::vsnprintf(nullptr, 0, format, copy);
    va_end(copy);
    if (size <= 0) return;
    const std::size_t at = text.size();
    text.resize(at + static_cast<std::size_t>(size) + 1);
    std::vsnprintf(text.data() + at, static_cast<std::size_t>(size) + 1, format, ap);
    text.resize(at + static_cast<std::size_t>(size));
  }
  void FlushBufferImpl() override {}
};

class Adapter final : public Ipopt::TNLP {
 public:
  Adapter(Nlp& nlp, const Prepared& p, const IpoptOptions& o, Clock::time_point start, double cpu_start)
      : nlp_(nlp), p_(p), o_(o), start_(start), cpu_start_(cpu_start) {}

  // What the solve left behind, read once Ipopt has returned.
  SolveResult result;
  bool finalized = false;
  std::string stopped_for;          // why the intermediate callback stopped the solve ("" if it did not)
  std::exception_ptr exception;     // the first exception a callback threw
  int nonfinite = 0;                // evaluations that returned NaN/Inf
  std::string first_nonfinite;      // the first of them, for the message
  int iterations = 0;

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag, IndexStyleEnum& index_style) override {
    n = p_.n, m = p_.m;
    nnz_jac_g = p_.jacobian.nonzeros();
    nnz_h_lag = p_.exact_hessian ? p_.hessian.nonzeros() : 0;
    index_style = C_STYLE;
    return true;
  }

  bool get_bounds_info(Index n, Number* x_l, Number* x_u, Index m, Number* g_l, Number* g_u) override {
    Eigen::Map<Vector>(x_l, n) = p_.bounds.x_lower;
    Eigen::Map<Vector>(x_u, n) = p_.bounds.x_upper;
    Eigen::Map<Vector>(g_l, m) = p_.bounds.g_lower;
    Eigen::Map<Vector>(g_u, m) = p_.bounds.g_upper;
    return true;
  }

  bool get_starting_point(Index n, bool init_x, Number* x, bool init_z, Number* z_L, Number* z_U, Index m, bool init_lambda,
                          Number* lambda) override {
    if (init_x) Eigen::Map<Vector>(x, n) = p_.x0;
    if ((init_z || init_lambda) && !p_.warm_multipliers) return false;   // only asked for with a warm start
    if (init_z) {
      Eigen::Map<Vector>(z_L, n) = o_.warm_start->z_lower;
      Eigen::Map<Vector>(z_U, n) = o_.warm_start->z_upper;
    }
    if (init_lambda) Eigen::Map<Vector>(lambda, m) = o_.warm_start->lambda;
    return true;
  }

  bool eval_f(Index n, const Number* x, bool new_x, Number& obj_value) override {
    return evaluate(x, new_x, [&](const ConstVectorRef& xv) {
      obj_value = nlp_.objective(xv);
      return finite("objective()", &obj_value, 1);
    });
  }

  bool eval_grad_f(Index n, const Number* x, bool new_x, Number* grad_f) override {
    return evaluate(x, new_x, [&](const ConstVectorRef& xv) {
      Eigen::Map<Vector> out(grad_f, n);
      nlp_.gradient(xv, out);
      return finite("gradient()", grad_f, n);
    });
  }

  bool eval_g(Index n, const Number* x, bool new_x, Index m, Number* g) override {
    return evaluate(x, new_x, [&](const ConstVectorRef& xv) {
      Eigen::Map<Vector> out(g, m);
      nlp_.constraints(xv, out);
      return finite("constraints()", g, m);
    });
  }

  bool eval_jac_g(Index n, const Number* x, bool new_x, Index m, Index nele_jac, Index* iRow, Index* jCol, Number* values) override {
    if (values == nullptr) return copy_structure(p_.jacobian, iRow, jCol);
    return evaluate(x, new_x, [&](const ConstVectorRef& xv) {
      Eigen::Map<Vector> out(values, nele_jac);
      nlp_.jacobian_values(xv, out);
      return finite("jacobian_values()", values, nele_jac);
    });
  }

  bool eval_h(Index n, const Number* x, bool new_x, Number obj_factor, Index m, const Number* lambda, bool new_lambda,
              Index nele_hess, Index* iRow, Index* jCol, Number* values) override {
    if (!p_.exact_hessian) return false;
    if (values == nullptr) return copy_structure(p_.hessian, iRow, jCol);
    return evaluate(x, new_x, [&](const ConstVectorRef& xv) {
      const Eigen::Map<const Vector> lam(lambda, m);
      Eigen::Map<Vector> out(values, nele_hess);
      nlp_.hessian_values(xv, obj_factor, lam, out);
      return finite("hessian_values()", values, nele_hess);
    });
  }

  void finalize_solution(Ipopt::SolverReturn, Index n, const Number* x, const Number* z_L, const Number* z_U, Index m, const Number* g,
                         const Number* lambda, Number obj_value, const Ipopt::IpoptData*, Ipopt::IpoptCalculatedQuantities*) override {
    if (x == nullptr) return;
    finalized = true;
    result.objective = obj_value;
    result.x = Eigen::Map<const Vector>(x, n);
    result.z_lower = z_L ? Vector(Eigen::Map<const Vector>(z_L, n)) : Vector::Zero(n);
    result.z_upper = z_U ? Vector(Eigen::Map<const Vector>(z_U, n)) : Vector::Zero(n);
    result.g = g ? Vector(Eigen::Map<const Vector>(g, m)) : Vector::Constant(m, std::nan(""));
    result.lambda = lambda ? Vector(Eigen::Map<const Vector>(lambda, m)) : Vector::Zero(m);
  }

  // Called once per iteration (also in the restoration phase): the only place a solve can be stopped.
  bool intermediate_callback(Ipopt::AlgorithmMode, Index iter, Number, Number, Number, Number, Number, Number, Number, Number, Index,
                             const Ipopt::IpoptData*, Ipopt::IpoptCalculatedQuantities*) override {
    iterations = iter;
    if (exception) return false;
    if (const double wall = seconds_since(start_); wall >= o_.max_wall_time) {
      stopped_for = "wall-clock limit max_wall_time = " + num(o_.max_wall_time) + " s reached (" + num(wall) + " s)";
      return false;
    }
    if (const double cpu = thread_cpu_seconds() - cpu_start_; cpu >= o_.max_cpu_time) {
      stopped_for = "CPU-time limit max_cpu_time = " + num(o_.max_cpu_time) + " s reached (" + num(cpu) + " s)";
      return false;
    }
    return true;
  }

 private:
  template <class F>
  bool evaluate(const Number* x, bool new_x, F&& f) {
    if (exception) return false;   // stop evaluating once the problem has thrown: Ipopt will stop next
    try {
      const Eigen::Map<const Vector> xm(x, p_.n);
      const ConstVectorRef xv(xm);
      if (new_x) nlp_.new_point(xv);
      return f(xv);
    } catch (...) {
      exception = std::current_exception();
      return false;
    }
  }

  bool finite(const char* what, const Number* v, Index size) {
    for (Index i = 0; i < size; ++i) {
      if (std::isfinite(v[i])) continue;
      if (nonfinite++ == 0)
        first_nonfinite = std::string(what) + (size == 1 && what == std::string_view("objective()") ? "" : "[" + std::to_string(i) + "]") +
                          " = " + num(v[i]) + " at iteration " + std::to_string(iterations);
      return false;
    }
    return true;
  }

  static bool copy_structure(const SparsityPattern& p, Index* rows, Index* cols) {
    for (std::size_t k = 0; k < p.rows.size(); ++k) rows[k] = p.rows[k], cols[k] = p.cols[k];
    return true;
  }

  Nlp& nlp_;
  const Prepared& p_;
  const IpoptOptions& o_;
  Clock::time_point start_;
  double cpu_start_;
};

// ---- options and outcome ------------------------------------------------------------------------------

// Sets every option the wrapper controls; returns the name of one Ipopt refused ("" if all were taken).
std::string set_options(Ipopt::OptionsList& ip, const IpoptOptions& o, const Prepared& p) {
  auto num_opt = [&](const char* k, double v) { return ip.SetNumericValue(k, v) ? std::string() : std::string(k); };
  auto int_opt = [&](const char* k, int v) { return ip.SetIntegerValue(k, v) ? std::string() : std::string(k); };
  auto str_opt = [&](const char* k, const char* v) { return ip.SetStringValue(k, v) ? std::string() : std::string(k); };
  const char* hessian = p.exact_hessian ? "exact" : "limited-memory";
  const char* mu = o.mu_strategy == MuStrategy::adaptive ? "adaptive" : "monotone";
  const char* test = o.derivative_test == DerivativeTest::first_order    ? "first-order"
                     : o.derivative_test == DerivativeTest::second_order ? "second-order"
                                                                          : "none";
  for (const std::string& refused :
       {num_opt("tol", o.tolerance), num_opt("acceptable_tol", o.acceptable_tolerance), int_opt("acceptable_iter", o.acceptable_iterations),
        int_opt("max_iter", o.max_iterations), int_opt("print_level", o.print_level), str_opt("linear_solver", "mumps"),
        int_opt("mumps_mem_percent", o.mumps_mem_percent),
        str_opt("hessian_approximation", hessian), str_opt("mu_strategy", mu), num_opt("bound_relax_factor", o.bound_relax_factor),
        str_opt("honor_original_bounds", o.honor_original_bounds ? "yes" : "no"), str_opt("derivative_test", test),
        num_opt("derivative_test_tol", o.derivative_test_tolerance), num_opt("derivative_test_perturbation", o.derivative_test_perturbation)})
    if (!refused.empty()) return refused;
  if (p.warm_multipliers) {
    for (const std::string& refused :
         {str_opt("warm_start_init_point", "yes"), num_opt("warm_start_bound_push", o.warm_start_push),
          num_opt("warm_start_bound_frac", o.warm_start_push), num_opt("warm_start_slack_bound_push", o.warm_start_push),
          num_opt("warm_start_slack_bound_frac", o.warm_start_push), num_opt("warm_start_mult_bound_push", o.warm_start_push),
          num_opt("mu_init", o.warm_start_mu_init)})
      if (!refused.empty()) return refused;
  }
  return {};
}

struct Outcome {
  SolveStatus status;
  const char* text;
};

Outcome map_status(Ipopt::ApplicationReturnStatus s) {
  using A = Ipopt::ApplicationReturnStatus;
  switch (s) {
    case A::Solve_Succeeded: return {SolveStatus::solved, "optimal solution found"};
    case A::Solved_To_Acceptable_Level: return {SolveStatus::acceptable, "solved to acceptable level"};
    // A square system (n equalities in n unknowns) solved: nothing was left to optimise.
    case A::Feasible_Point_Found: return {SolveStatus::solved, "feasible point of a square problem found"};
    case A::Infeasible_Problem_Detected: return {SolveStatus::infeasible, "converged to a point of local infeasibility"};
    case A::Search_Direction_Becomes_Too_Small: return {SolveStatus::error, "search direction became too small"};
    case A::Diverging_Iterates: return {SolveStatus::diverging, "iterates diverging"};
    case A::User_Requested_Stop: return {SolveStatus::error, "stopped by the intermediate callback"};
    case A::Maximum_Iterations_Exceeded: return {SolveStatus::max_iterations, "maximum number of iterations exceeded"};
    case A::Maximum_CpuTime_Exceeded: return {SolveStatus::time_limit, "Ipopt's CPU-time limit exceeded"};
    case A::Restoration_Failed: return {SolveStatus::restoration_failed, "restoration phase failed"};
    case A::Error_In_Step_Computation: return {SolveStatus::error, "error in step computation"};
    case A::Not_Enough_Degrees_Of_Freedom: return {SolveStatus::invalid_problem, "not enough degrees of freedom (more equalities than variables)"};
    case A::Invalid_Problem_Definition: return {SolveStatus::invalid_problem, "invalid problem definition"};
    case A::Invalid_Option: return {SolveStatus::invalid_problem, "invalid option"};
    case A::Invalid_Number_Detected: return {SolveStatus::invalid_number, "invalid number in a function or derivative"};
    case A::Insufficient_Memory: return {SolveStatus::error, "insufficient memory"};
    case A::Unrecoverable_Exception:
    case A::NonIpopt_Exception_Thrown:
    case A::Internal_Error: break;
  }
  return {SolveStatus::error, "internal error or unrecoverable exception"};
}

// The derivative checker's verdict: its summary line, and the lines of the entries it flagged ('*').
std::optional<SolveResult::DerivativeCheck> derivative_check(const std::string& text) {
  SolveResult::DerivativeCheck check;
  bool verdict = false;
  std::istringstream lines(text);
  for (std::string line; std::getline(lines, line);) {
    // Flagged entries start with '*'; Ipopt's banner (first solve of a process) is rows of '*' only.
    if (line.rfind("*", 0) == 0 && line.find_first_not_of("* \t\r") != std::string::npos) check.report += line + "\n";
    if (line.find("No errors detected by derivative checker") != std::string::npos) verdict = true;
    if (int n = 0; std::sscanf(line.c_str(), "Derivative checker detected %d error", &n) == 1) check.errors = n, verdict = true;
  }
  if (!verdict) return std::nullopt;
  return check;
}

// Ipopt 3.11 removes fixed variables (x_lower == x_upper; fixed_variable_treatment = make_parameter) and
// reports 0 for both of their bound multipliers. Their net multiplier follows from stationarity,
// z_lower − z_upper = ∇f + Jᵀλ in that entry, so the result satisfies the KKT conditions of nlp.hpp for them
// too. One gradient and one Jacobian evaluation, only when the problem has fixed variables.
void fixed_variable_multipliers(Nlp& nlp, const Prepared& p, SolveResult& r) {
  if (r.x.size() != p.n || r.lambda.size() != p.m) return;
  const Bounds& b = p.bounds;
  if (!(b.x_lower.array() == b.x_upper.array()).any()) return;
  nlp.new_point(r.x);
  Vector residual(p.n), jac(p.jacobian.nonzeros());
  nlp.gradient(r.x, residual);
  nlp.jacobian_values(r.x, jac);
  for (int k = 0; k < p.jacobian.nonzeros(); ++k) residual[p.jacobian.cols[k]] += jac[k] * r.lambda[p.jacobian.rows[k]];
  for (int i = 0; i < p.n; ++i) {
    if (b.x_lower[i] != b.x_upper[i]) continue;
    r.z_lower[i] = std::max(residual[i], 0.0);
    r.z_upper[i] = std::max(-residual[i], 0.0);
  }
}

}  // namespace

SolveResult solve_with_ipopt(Nlp& problem, const IpoptOptions& options) {
  const Clock::time_point start = Clock::now();
  const double cpu_start = thread_cpu_seconds();
  auto finish = [&](SolveResult r) {
    r.wall_time = seconds_since(start);
    r.cpu_time = thread_cpu_seconds() - cpu_start;
    return r;
  };
  auto refuse = [&](SolveStatus status, std::string message) {
    SolveResult r;
    r.status = status;
    r.message = std::move(message);
    return finish(std::move(r));
  };

  if (solving)
    return refuse(SolveStatus::invalid_problem, "solve_with_ipopt was called from a callback of another Ipopt solve on the same thread; "
                                                "Ipopt solves cannot nest (they are serialised by one lock)");
  if (auto e = validate_options(options); !e.empty()) return refuse(SolveStatus::invalid_problem, e);
  Prepared prepared;
  if (auto e = prepare(problem, options, prepared); !e.empty()) return refuse(SolveStatus::invalid_problem, e);

  SolveResult r;
  std::exception_ptr thrown;
  {
    std::unique_lock lock(ipopt_mutex(), std::defer_lock);
    if (!lock.try_lock_for(std::chrono::duration<double>(options.max_wall_time)))
      return refuse(SolveStatus::time_limit, "could not start within max_wall_time = " + num(options.max_wall_time) +
                                                 " s: another Ipopt solve held the process-wide lock (Ipopt 3.11 + MUMPS is not thread-safe)");

    solving = true;
    struct Unmark {
      ~Unmark() { solving = false; }
    } unmark;
    // The application, its journals and the adapter live and die inside the lock: destroying them
    // releases MUMPS's instance.
    Ipopt::SmartPtr<Ipopt::IpoptApplication> app = new Ipopt::IpoptApplication(/*create_console_out=*/false);
    Ipopt::SmartPtr<StringJournal> log_journal, check_journal;
    if (options.print_level > 0) {
      log_journal = new StringJournal("cuffwatch-log");
      log_journal->SetAllPrintLevels(static_cast<Ipopt::EJournalLevel>(options.print_level));
      app->Jnlst()->AddJournal(Ipopt::GetRawPtr(log_journal));
    }
    if (options.derivative_test != DerivativeTest::none) {
      // The checker prints its summary at J_SUMMARY and each flagged entry at J_WARNING, category J_NLP.
      check_journal = new StringJournal("cuffwatch-derivative-check");
      check_journal->SetPrintLevel(Ipopt::J_NLP, Ipopt::J_WARNING);
      app->Jnlst()->AddJournal(Ipopt::GetRawPtr(check_journal));
    }
    if (auto refused = set_options(*app->Options(), options, prepared); !refused.empty())
      return refuse(SolveStatus::invalid_problem, "Ipopt refused its option '" + refused + "'");
    if (app->Initialize("") != Ipopt::Solve_Succeeded)   // "": read no ipopt.opt from the working directory
      return refuse(SolveStatus::error, "Ipopt failed to initialise");

    Ipopt::SmartPtr<Adapter> adapter = new Adapter(problem, prepared, options, start, cpu_start);
    const Ipopt::ApplicationReturnStatus status = app->OptimizeTNLP(Ipopt::GetRawPtr(adapter));

    r = std::move(adapter->result);
    r.backend_status = static_cast<int>(status);
    r.iterations = adapter->iterations;
    const Outcome outcome = map_status(status);
    r.status = outcome.status;
    r.message = std::string("Ipopt: ") + outcome.text;
    if (status == Ipopt::User_Requested_Stop && !adapter->stopped_for.empty()) {
      r.status = SolveStatus::time_limit;
      r.message = "Ipopt stopped: " + adapter->stopped_for;
    }
    r.message += " after " + std::to_string(r.iterations) + " iteration" + (r.iterations == 1 ? "" : "s");
    if (adapter->nonfinite > 0)
      r.message += "; " + std::to_string(adapter->nonfinite) + " evaluation(s) returned a non-finite value, first " + adapter->first_nonfinite;
    if (!adapter->finalized && r.status != SolveStatus::invalid_problem) r.message += "; no iterate was produced";
    if (Ipopt::IsValid(log_journal)) r.log = std::move(log_journal->text);
    if (Ipopt::IsValid(check_journal)) {
      r.derivative_check = derivative_check(check_journal->text);
      if (!r.derivative_check) r.message += "; the derivative checker did not finish (a callback failed during it)";
    }
    thrown = adapter->exception;
  }
  if (thrown) std::rethrow_exception(thrown);
  fixed_variable_multipliers(problem, prepared, r);
  return finish(std::move(r));
}

}  // namespace cuffwatch::opt
