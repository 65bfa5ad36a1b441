// A dense primal-dual interior-point solver for small convex QPs with second-order cones (the problem RMR solves
// every frame), on Eigen: warm-startable, allocation-free per solve, bounded in iterations and time, checked against Ipopt.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "cuffwatch/opt/nlp.hpp"

namespace cuffwatch::opt {

// One second-order cone on an affine image of x:   ‖C x + d‖₂ ≤ eᵀx + f   (C: (dim − 1) × n, d: dim − 1, e: n).
// RMR's glenohumeral cone is dim 3: C x + d the two components of the reaction force perpendicular to the
// humeral-head → glenoid axis, eᵀx + f = tan θ_max times its axial component.
struct SecondOrderCone {
  Eigen::MatrixXd C;
  Vector d, e;
  double f = 0;
  int dim() const { return static_cast<int>(C.rows()) + 1; }
};

// The problem
//
//     minimise   ½ xᵀ H x + gᵀ x                      (H symmetric positive semidefinite, n × n)
//     subject to A_eq x = b_eq                        (num_eq rows; may be 0)
//                l_A ≤ A_in x ≤ u_A                   (num_in two-sided rows; ±infinity for a missing side)
//                lb ≤ x ≤ ub                          (±infinity for a missing bound)
//                ‖C_k x + d_k‖ ≤ e_kᵀ x + f_k          (every cone k)
//
// Multiplier signs follow nlp.hpp (Ipopt's convention): at a solution
//
//     H x + g + A_eqᵀ y_eq + A_inᵀ lambda_in − z_lower + z_upper − Σ_k (e_k u_k,0 + C_kᵀ u_k,1:) = 0,
//
// with z_lower, z_upper ≥ 0, lambda_in,i ≥ 0 on u_A,i and ≤ 0 on l_A,i, and each cone multiplier u_k in the same
// second-order cone (u_k,0 ≥ ‖u_k,1:‖), complementary to its constraint.
//
// Meant to be filled once and overwritten in place frame after frame (same sizes): assignments into existing
// matrices of the same size do not allocate.
struct DenseSocpProblem {
  Eigen::MatrixXd H;
  Vector g;
  Eigen::MatrixXd A_eq;
  Vector b_eq;
  Eigen::MatrixXd A_in;
  Vector l_A, u_A;
  Vector lb, ub;
  std::vector<SecondOrderCone> cones;

  int num_variables() const { return static_cast<int>(g.size()); }
};

// The sizes a workspace is made for: a problem must match them exactly (which bounds are finite may change).
struct DenseSocpSizes {
  int n = 0, num_eq = 0, num_in = 0;
  std::vector<int> cone_dims;

  static DenseSocpSizes of(const DenseSocpProblem& p);
  bool operator==(const DenseSocpSizes&) const = default;
};

enum class DenseSocpStatus {
  solved,             // primal and dual residuals and the duality gap below the tolerances
  acceptable,         // numerical trouble stopped the solve at a point meeting the acceptable tolerances
  infeasible,         // a certificate of primal infeasibility was found: the constraints cannot all be met
  dual_infeasible,    // a certificate of dual infeasibility: the objective is unbounded below on the feasible set
  max_iterations,     // options.max_iterations reached; x is the last iterate
  time_limit,         // options.max_time reached (checked once per iteration); x is the last iterate
  invalid_problem,    // sizes, non-finite entries, inverted bounds, bad options or warm start: not run
  numerical_error,    // the KKT factorisation failed, or the iterates stalled (step length below min_step)
};
std::string_view to_string(DenseSocpStatus s);

// Every default is ours; Clarabel's defaults are given where they differ (docs/solvers.md, "Dense SOCP").
struct DenseSocpOptions {
  double tolerance_feasibility = 1e-9;   // primal and dual residual, relative (Clarabel tol_feas 1e-8)
  // Duality gap (sᵀz and |primal − dual objective|), absolute or relative to max(1, |objective|) (Clarabel 1e-8):
  // tight, because with an active cone x converges like √gap (at 1e-9, x was 2e-5 from Ipopt's).
  double tolerance_gap_abs = 1e-12;
  double tolerance_gap_rel = 1e-12;
  double tolerance_infeasibility = 1e-8; // certificate residual relative to its objective (Clarabel 1e-8)
  double acceptable_feasibility = 1e-7;  // residuals and gap of a point that ends as `acceptable` when numerical
  double acceptable_gap = 1e-8;          //   trouble stops the solve (Clarabel's reduced-accuracy tolerances: 1e-4, 5e-5)
  int max_iterations = 50;               // a synthetic RMR frame takes ≈ 18 cold, ≈ 6 warm (Clarabel 200)
  double max_time = 0.005;               // s of wall time from the call, checked once per iteration (one RMR frame at 200 Hz)
  double step_fraction = 0.99;           // fraction of the step to the cone boundary taken (Clarabel max_step_fraction)
  double min_step = 1e-8;                // a step shorter than this, twice in a row, is numerical_error
  double regularization = 1e-8;          // static regularisation of the reduced KKT system, + ε²·max diagonal (Clarabel's)
  int refinement_steps = 3;              // iterative-refinement passes per KKT solve on the full system, stopping early (Clarabel: up to 10)
  // Warm start: the previous solution's slacks (recomputed for the new problem) and multipliers are pushed at
  // least this far inside their cones, times max(1, the group's largest magnitude); κ starts at the mean
  // complementarity. 1e-6 took the fewest iterations on the bench's motion (docs/solvers.md, "Warm start").
  double warm_start_push = 1e-6;
};

// The result, per constraint group. Allocated once for the sizes (DenseSocpResult(sizes)) and overwritten by
// every solve: a solve never allocates into it (the message is reserved; only invalid_problem may grow it).
struct DenseSocpResult {
  DenseSocpStatus status = DenseSocpStatus::invalid_problem;
  std::string message;        // empty when solved; otherwise what happened, naming the field at fault

  int iterations = 0;
  double solve_time = 0;      // s of wall time, validation included

  double objective = 0;       // ½ xᵀHx + gᵀx at x
  double primal_residual = 0; // max over groups of ‖violation‖∞ / (1 + ‖rhs‖∞), at x (cones: by their slack)
  double dual_residual = 0;   // ‖stationarity‖∞ / max(1, ‖g‖∞, ‖Hx‖∞, ‖A_eqᵀy + Gᵀz‖∞), with the multipliers below
  double gap = 0;             // sᵀz: complementarity left at the final iterate

  Vector x;                   // n
  Vector y_eq;                // num_eq
  Vector lambda_in;           // num_in
  Vector z_lower, z_upper;    // n
  Vector u_cones;             // Σ dims, cone after cone (u_k,0 first)

  DenseSocpResult() = default;
  explicit DenseSocpResult(const DenseSocpSizes& sizes);
  bool solved() const { return status == DenseSocpStatus::solved; }
  bool converged() const { return status == DenseSocpStatus::solved || status == DenseSocpStatus::acceptable; }
};

// The per-thread scratch of the solver, sized once: iterates, scalings, the reduced KKT matrix and its
// factorisation. Not shared between threads; reusable for any problem of the same sizes.
class DenseSocpWorkspace {
 public:
  explicit DenseSocpWorkspace(const DenseSocpSizes& sizes);
  const DenseSocpSizes& sizes() const { return sizes_; }

 private:
  friend struct DenseSocpSolverAccess;
  DenseSocpSizes sizes_;
  int m_orthant_max_ = 0, m_cone_ = 0;

  // Orthant constraints of the current problem (bounds and sides of A_in that are finite): kind (0 bound,
  // 1 row), index into x or A_in, sign (+1 upper, −1 lower), right-hand side.
  Eigen::VectorXi o_kind_, o_index_;
  Vector o_sign_, o_h_;
  Eigen::VectorXi lower_slot_, upper_slot_;   // per variable: the orthant entry of its lower / upper bound, or −1
  int m_orthant_ = 0;

  Vector h_, s_, z_, ds_, dz_, lambda_, w_orth_, tmp_m1_, tmp_m2_, tmp_m3_, dsa_, dza_, x1z_, x2z_, rz_;
  Vector w_orth_inv_, gdx_, gdx_total_;   // 1 / the orthant's scaling; Ĝ dx of one pass of a KKT solve, and of its sum
  Vector best_x_, best_y_, best_z_;   // the best iterate meeting the acceptable tolerances (x, y, z; its τ in the solve)
  Vector x_, y_, x1_, y1_, x2_, y2_, rx_, ry_, dx_, dy_, tmp_n_, tmp_n2_, row_w_, tmp_in_, rhs_, sol_, hx_;
  Vector e1_, e2_, e3_, cx_, cy_, cz_, gtz_, rz3_, x1zs_, x2zs_;   // iterative refinement: residuals and corrections
  Vector dense_in_, dense_out_;   // the dense rows' products: A_in v then the cones' G v; their coefficients in Gᵀu
  using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  // The dense rows of G, row-major (each row's products are contiguous): A_in's rows, then every cone's
  // G_k = −[e_kᵀ; C_k]. B_: the rows whose Gram matrix BᵀB is their part of H + GᵀW⁻²G (√(row weight) a_i, W⁻¹G_k).
  RowMatrix G_dense_, B_, V_;   // V_: Woodbury's L⁻¹B D⁻¹ (S = LLᵀ), so that a solve is D⁻¹v − V_ᵀ(V_ v)
  Eigen::MatrixXd K_;       // the regularised reduced KKT matrix (n + num_eq), lower triangle; its Cholesky factor when num_eq = 0
  Vector k_diagonal_;       // K_'s diagonal before the Cholesky factorisation (for the LDLᵀ fallback); on Woodbury's path D + δ
  Vector d_inv_, t_rows_, wb_rhs_;   // Woodbury's solve: 1 / (M's diagonal part D + regularisation δ); V_ v or B_ v; its refinement
  Eigen::MatrixXd S_;                 // Woodbury's I + B D⁻¹ Bᵀ (rows of B × rows of B), then its Cholesky factor
  bool woodbury_ = false;   // the factorisation is Woodbury's (factor()); else Cholesky or LDLᵀ of K_
  bool cholesky_ = false;   // K_ holds a Cholesky factor (num_eq = 0 and it succeeded); otherwise ldlt_ is used
  Eigen::LDLT<Eigen::MatrixXd> ldlt_;
  Eigen::MatrixXd aat_;                    // A_eq A_eqᵀ, for the consistency check of the equalities
  Eigen::LDLT<Eigen::MatrixXd> ldlt_eq_;
  struct Cone {
    int dim = 0, row = 0;   // its size; its first row in G_dense_
    double eta = 1;         // NT scaling W = η [w̄0, w̄1ᵀ; w̄1, I + w̄1w̄1ᵀ/(1 + w̄0)], applied in closed form
    Vector wbar, t1, t2;
  };
  std::vector<Cone> cones_;
  std::vector<int> cone_offset_;
  double tau_ = 1, kappa_ = 1;
};

// A start from a previous solve: its x and all its multipliers, e.g. {&previous_frame_result}. Only read at the
// start of the call, so `previous` may be the very result the call overwrites.
struct DenseSocpWarmStart {
  const DenseSocpResult* previous = nullptr;
};

// Solves `problem` with a homogeneous self-dual primal-dual interior-point method (Mehrotra predictor–corrector,
// Nesterov–Todd scaling on the cones; docs/solvers.md, "Dense SOCP"). The problem's sizes must be the
// workspace's; `result` must have been made for them too. Never throws for a bad problem: invalid_problem and a
// message naming the field (e.g. "problem.ub[3] = 0.2 < problem.lb[3] = 0.5"); infeasible frames are reported
// by certificate, never by looping or NaN. With a warm start whose previous result did not converge, the
// previous x is still used (pushed inside); a warm-started solve that ends in numerical_error or max_iterations is
// run once more from a cold start (within the same max_time; result.iterations counts both). Returns result.status.
DenseSocpStatus solve_dense_socp(const DenseSocpProblem& problem, DenseSocpWorkspace& workspace, DenseSocpResult& result,
                                 const DenseSocpOptions& options = {}, const DenseSocpWarmStart& warm_start = {});

}  // namespace cuffwatch::opt
