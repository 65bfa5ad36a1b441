// The problem interface every optimisation in the core implements, and the result every solver returns:
// a smooth NLP with bounds, exact first derivatives, sparse structures and (optionally) an exact Hessian.
#pragma once

#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

namespace cuffwatch::opt {

// The NLP
//
//     minimise f(x)   over x ∈ Rⁿ
//     subject to  x_lower ≤ x ≤ x_upper,   g_lower ≤ g(x) ≤ g_upper   (g: Rⁿ → Rᵐ)
//
// An infinite bound (±infinity) means "no bound"; g_lower[j] == g_upper[j] makes constraint j an equality.
//
// Multiplier signs (the KKT conditions every solver's result satisfies at a local solution):
//
//     ∇f(x) + J(x)ᵀ λ − z_lower + z_upper = 0          (stationarity; J = ∂g/∂x, m × n)
//     z_lower ≥ 0,  z_lower,i · (x_i − x_lower,i) = 0    (z_lower,i > 0 only where x_i sits on its lower bound)
//     z_upper ≥ 0,  z_upper,i · (x_upper,i − x_i) = 0
//     λ_j ≥ 0 where g_j sits on g_upper,j;  λ_j ≤ 0 where it sits on g_lower,j;  λ_j = 0 strictly inside;
//     any sign for an equality.
//
// So λ_j = ∂f*/∂g_upper,j: raising an active upper bound by δ lowers the optimal cost by about λ_j·δ. The
// Hessian of the Lagrangian the problem provides is  σ ∇²f(x) + Σ_j λ_j ∇²g_j(x)  with this same λ.
//
// Model/Data split: an Nlp object is a per-thread workspace. It may hold references to an immutable model
// and mutable scratch (that is why the evaluations are non-const); two solves never share one Nlp object.
// Set-up queries (sizes, bounds, structures, starting point) are called once per solve and may allocate;
// the evaluations are called every iteration and should not.
using Vector = Eigen::VectorXd;
using VectorRef = Eigen::Ref<Eigen::VectorXd>;
using ConstVectorRef = Eigen::Ref<const Eigen::VectorXd>;

inline constexpr double infinity = std::numeric_limits<double>::infinity();

struct Bounds {
  Vector x_lower, x_upper;   // n each
  Vector g_lower, g_upper;   // m each
};

// Triplet structure of a sparse matrix: entry k is at (rows[k], cols[k]), 0-based. Duplicates are summed.
struct SparsityPattern {
  std::vector<int> rows, cols;
  int nonzeros() const { return static_cast<int>(rows.size()); }
};

// Every entry of a rows × cols matrix, row by row (values are then expected in the same order).
inline SparsityPattern dense_pattern(int rows, int cols) {
  SparsityPattern p;
  for (int i = 0; i < rows; ++i)
    for (int j = 0; j < cols; ++j) p.rows.push_back(i), p.cols.push_back(j);
  return p;
}

// The lower triangle (row ≥ col) of a dense symmetric n × n matrix, row by row.
inline SparsityPattern lower_triangle_pattern(int n) {
  SparsityPattern p;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j <= i; ++j) p.rows.push_back(i), p.cols.push_back(j);
  return p;
}

class Nlp {
 public:
  virtual ~Nlp() = default;

  virtual int num_variables() const = 0;     // n > 0
  virtual int num_constraints() const = 0;   // m ≥ 0

  virtual Bounds bounds() const = 0;
  virtual Vector starting_point() const = 0;   // n values; a solver moves it inside the bounds as it needs

  // Called before the first evaluation at an x that differs from the previous evaluation's: work shared by
  // several evaluations at one point (kinematics, muscle equilibria) belongs here.
  virtual void new_point(const ConstVectorRef& x) {}

  virtual double objective(const ConstVectorRef& x) = 0;
  virtual void gradient(const ConstVectorRef& x, VectorRef grad) = 0;       // n values
  virtual void constraints(const ConstVectorRef& x, VectorRef g) = 0;       // m values

  // Constraint Jacobian J = ∂g/∂x: the structure once, then the values in the structure's order.
  virtual SparsityPattern jacobian_structure() const = 0;
  virtual void jacobian_values(const ConstVectorRef& x, VectorRef values) = 0;

  // Exact Hessian of the Lagrangian, lower triangle only (row ≥ col), as σ ∇²f + Σ λ_j ∇²g_j. A problem that
  // returns false from has_hessian() leaves the other two alone; solvers then use a quasi-Newton
  // approximation (Ipopt: limited-memory BFGS).
  virtual bool has_hessian() const { return false; }
  virtual SparsityPattern hessian_structure() const { return {}; }
  virtual void hessian_values(const ConstVectorRef& x, double objective_factor, const ConstVectorRef& lambda,
                              VectorRef values) {}
};

// How a solve ended. The Ipopt wrapper maps Ipopt's ApplicationReturnStatus onto these (docs/solvers.md).
enum class SolveStatus {
  solved,              // converged to the requested tolerance
  acceptable,          // stopped at a point that meets the looser "acceptable" tolerances
  infeasible,          // converged to a point of local infeasibility: the constraints cannot all be met
  max_iterations,      // iteration limit reached; x is the last iterate
  time_limit,          // wall-clock or CPU-time limit reached (or could not start in time); x is the last iterate
  diverging,           // the iterates grew without bound (|x| beyond the divergence limit)
  restoration_failed,  // the feasibility restoration phase could not make progress
  invalid_problem,     // sizes, bounds, structures or options are malformed; the solver was not run
  invalid_number,      // a callback returned NaN/Inf where the solver could not step back from it
  error,               // anything else: step computation failed, internal error, out of memory
};

inline std::string_view to_string(SolveStatus s) {
  switch (s) {
    case SolveStatus::solved: return "solved";
    case SolveStatus::acceptable: return "acceptable";
    case SolveStatus::infeasible: return "infeasible";
    case SolveStatus::max_iterations: return "max_iterations";
    case SolveStatus::time_limit: return "time_limit";
    case SolveStatus::diverging: return "diverging";
    case SolveStatus::restoration_failed: return "restoration_failed";
    case SolveStatus::invalid_problem: return "invalid_problem";
    case SolveStatus::invalid_number: return "invalid_number";
    case SolveStatus::error: return "error";
  }
  return "error";
}

struct SolveResult {
  SolveStatus status = SolveStatus::error;
  std::string message;             // what happened, for people (and for logs): names the input at fault
  std::optional<int> backend_status;   // the solver's own code (Ipopt: ApplicationReturnStatus); empty if not run

  int iterations = 0;
  double wall_time = 0;            // s, from the call to the return, waiting for a serialised solver included
  double cpu_time = 0;             // s of the calling thread's CPU

  // The final (or last) iterate. Empty when the solver produced none (invalid_problem, errors at set-up).
  double objective = std::numeric_limits<double>::quiet_NaN();
  Vector x, g;                     // n, m
  Vector lambda;                   // m: constraint multipliers, signs as in the KKT conditions above
  Vector z_lower, z_upper;         // n: bound multipliers, ≥ 0

  // Filled when the solver was asked to check the problem's derivatives against finite differences.
  struct DerivativeCheck {
    int errors = 0;                // entries whose relative error exceeded the test tolerance
    std::string report;            // the checker's lines for those entries
  };
  std::optional<DerivativeCheck> derivative_check;

  std::string log;                 // the solver's own output when its print level is above 0 (never stdout)

  bool converged() const { return status == SolveStatus::solved || status == SolveStatus::acceptable; }
};

}  // namespace cuffwatch::opt
