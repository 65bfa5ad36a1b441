// The dense SOCP interior-point solver: validation, the conic standard form (bounds and rows as orthant
// constraints, cones as they are), Nesterov–Todd scaling, the reduced KKT system and the homogeneous
// self-dual Mehrotra iteration (the formulation of ECOS and Clarabel, derived again for this code).
#include "cuffwatch/opt/dense_socp.hpp"

#include <Eigen/QR>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>

namespace cuffwatch::opt {

std::string_view to_string(DenseSocpStatus s) {
  switch (s) {
    case DenseSocpStatus::solved: return "solved";
    case DenseSocpStatus::acceptable: return "acceptable";
    case DenseSocpStatus::infeasible: return "infeasible";
    case DenseSocpStatus::dual_infeasible: return "dual_infeasible";
    case DenseSocpStatus::max_iterations: return "max_iterations";
    case DenseSocpStatus::time_limit: return "time_limit";
    case DenseSocpStatus::invalid_problem: return "invalid_problem";
    case DenseSocpStatus::numerical_error: return "numerical_error";
  }
  return "numerical_error";
}

DenseSocpSizes DenseSocpSizes::of(const DenseSocpProblem& p) {
  DenseSocpSizes s;
  s.n = p.num_variables();
  s.num_eq = static_cast<int>(p.b_eq.size());
  s.num_in = static_cast<int>(p.l_A.size());
  for (const SecondOrderCone& c : p.cones) s.cone_dims.push_back(c.dim());
  return s;
}

namespace {
int total(const std::vector<int>& dims) {
  int t = 0;
  for (int d : dims) t += d;
  return t;
}
}  // namespace

DenseSocpResult::DenseSocpResult(const DenseSocpSizes& sz)
    : x(Vector::Zero(sz.n)), y_eq(Vector::Zero(sz.num_eq)), lambda_in(Vector::Zero(sz.num_in)), z_lower(Vector::Zero(sz.n)),
      z_upper(Vector::Zero(sz.n)), u_cones(Vector::Zero(total(sz.cone_dims))) {
  message.reserve(512);   // so that the messages of a running solve never allocate
}

DenseSocpWorkspace::DenseSocpWorkspace(const DenseSocpSizes& sz) : sizes_(sz), ldlt_(sz.n + sz.num_eq), ldlt_eq_(sz.num_eq) {
  const int n = sz.n, p = sz.num_eq, ni = sz.num_in;
  m_orthant_max_ = 2 * n + 2 * ni;
  m_cone_ = total(sz.cone_dims);
  const int m = m_orthant_max_ + m_cone_;
  o_kind_.setZero(m_orthant_max_), o_index_.setZero(m_orthant_max_);
  o_sign_.setZero(m_orthant_max_), o_h_.setZero(m_orthant_max_);
  lower_slot_.setConstant(n, -1), upper_slot_.setConstant(n, -1);
  for (Vector* v : {&gdx_, &gdx_total_, &best_z_, &h_, &s_, &z_, &ds_, &dz_, &lambda_, &w_orth_, &w_orth_inv_, &tmp_m1_, &tmp_m2_, &tmp_m3_, &dsa_, &dza_, &x1z_, &x2z_, &rz_, &e3_, &cz_, &rz3_, &x1zs_, &x2zs_})
    v->setZero(m);
  for (Vector* v : {&best_x_, &x_, &x1_, &x2_, &rx_, &dx_, &tmp_n_, &tmp_n2_, &hx_, &e1_, &cx_, &gtz_}) v->setZero(n);
  for (Vector* v : {&best_y_, &y_, &y1_, &y2_, &ry_, &dy_, &e2_, &cy_}) v->setZero(p);
  row_w_.setZero(ni), tmp_in_.setZero(ni);
  for (Vector* v : {&rhs_, &sol_}) v->setZero(n + p);
  K_.setZero(n + p, n + p), k_diagonal_.setZero(n + p), aat_.setZero(p, p);
  d_inv_.setZero(n), wb_rhs_.setZero(n), t_rows_.setZero(ni + m_cone_), S_.setZero(ni + m_cone_, ni + m_cone_);
  G_dense_.setZero(ni + m_cone_, n), B_.setZero(ni + m_cone_, n), V_.setZero(ni + m_cone_, n);
  dense_in_.setZero(ni + m_cone_), dense_out_.setZero(ni + m_cone_);
  int row = ni;
  for (int q : sz.cone_dims) {
    Cone c;
    c.dim = q, c.row = row;
    c.wbar.setZero(q), c.t1.setZero(q), c.t2.setZero(q);
    cones_.push_back(std::move(c));
    row += q;
  }
  cone_offset_.assign(sz.cone_dims.size(), 0);
}

// ---- the solver, with access to the workspace -----------------------------------------------------------

struct DenseSocpSolverAccess {
  using Clock = std::chrono::steady_clock;
  const DenseSocpProblem& P;
  DenseSocpWorkspace& w;
  DenseSocpResult& r;
  const DenseSocpOptions& o;
  int n, p, ni, m_o = 0, m = 0;
  int m_b = 0;      // the orthant's first m_b entries are bounds (of x), the rest sides of A_in's rows
  int degree = 0;   // orthant entries + cones: the rank of the cone's Jordan algebra, for μ = sᵀz / degree

  DenseSocpSolverAccess(const DenseSocpProblem& problem, DenseSocpWorkspace& ws, DenseSocpResult& res, const DenseSocpOptions& opt)
      : P(problem), w(ws), r(res), o(opt), n(ws.sizes_.n), p(ws.sizes_.num_eq), ni(ws.sizes_.num_in) {}

  // ---- validation (the only part that may allocate: it builds the message) ----

  static std::string num(double v) {
    std::ostringstream s;
    s.precision(10);
    s << v;
    return s.str();
  }
  static std::string dims(Eigen::Index rows, Eigen::Index cols) { return std::to_string(rows) + " x " + std::to_string(cols); }

  bool fail(std::string message) {
    r.status = DenseSocpStatus::invalid_problem;
    r.message = std::move(message);
    return false;
  }
  // A field's name, built only when a check fails (so that validating a good problem never allocates).
  struct Name {
    const char* base;
    int k = -1;
    const char* field = "";
    std::string str() const { return std::string(base) + (k >= 0 ? "[" + std::to_string(k) + "]" : "") + field; }
  };
  bool check_matrix(Name name, const Eigen::MatrixXd& M, Eigen::Index rows, Eigen::Index cols) {
    if (M.rows() != rows || M.cols() != cols)
      return fail(name.str() + " is " + dims(M.rows(), M.cols()) + ", the workspace was made for " + dims(rows, cols));
    for (Eigen::Index j = 0; j < cols; ++j)
      for (Eigen::Index i = 0; i < rows; ++i)
        if (!std::isfinite(M(i, j)))
          return fail(name.str() + "(" + std::to_string(i) + ", " + std::to_string(j) + ") = " + num(M(i, j)) + " is not finite");
    return true;
  }
  bool check_vector(Name name, const Vector& v, Eigen::Index size, bool finite = true) {
    if (v.size() != size)
      return fail(name.str() + " has " + std::to_string(v.size()) + " entries, the workspace was made for " + std::to_string(size));
    for (Eigen::Index i = 0; i < size; ++i)
      if (finite ? !std::isfinite(v[i]) : std::isnan(v[i]))
        return fail(name.str() + "[" + std::to_string(i) + "] = " + num(v[i]) + (finite ? " is not finite" : " is NaN"));
    return true;
  }
  bool check_bounds(Name lo, const Vector& l, Name up, const Vector& u, Eigen::Index size) {
    if (!check_vector(lo, l, size, false) || !check_vector(up, u, size, false)) return false;
    for (Eigen::Index i = 0; i < size; ++i) {
      const auto at = [&](Name nm) { return nm.str() + "[" + std::to_string(i) + "]"; };
      if (l[i] == infinity) return fail(at(lo) + " is +infinity");
      if (u[i] == -infinity) return fail(at(up) + " is -infinity");
      if (l[i] > u[i]) return fail(at(up) + " = " + num(u[i]) + " < " + at(lo) + " = " + num(l[i]));
    }
    return true;
  }
  bool check_options() {
    for (auto [name, v] : {std::pair{"tolerance_feasibility", o.tolerance_feasibility}, {"tolerance_gap_abs", o.tolerance_gap_abs},
                           {"tolerance_gap_rel", o.tolerance_gap_rel}, {"tolerance_infeasibility", o.tolerance_infeasibility},
                           {"max_time", o.max_time}, {"min_step", o.min_step}, {"warm_start_push", o.warm_start_push},
                           {"acceptable_feasibility", o.acceptable_feasibility}, {"acceptable_gap", o.acceptable_gap}})
      if (!(std::isfinite(v) && v > 0)) return fail(std::string("options.") + name + " must be a positive finite number (got " + num(v) + ")");
    if (o.max_iterations < 1) return fail("options.max_iterations must be >= 1 (got " + std::to_string(o.max_iterations) + ")");
    if (!(o.step_fraction > 0 && o.step_fraction < 1)) return fail("options.step_fraction must be in (0, 1) (got " + num(o.step_fraction) + ")");
    if (!(std::isfinite(o.regularization) && o.regularization >= 0))
      return fail("options.regularization must be a finite number >= 0 (got " + num(o.regularization) + ")");
    if (o.refinement_steps < 0) return fail("options.refinement_steps must be >= 0 (got " + std::to_string(o.refinement_steps) + ")");
    return true;
  }
  bool validate(const DenseSocpWarmStart& ws) {
    if (!check_options()) return false;
    if (n <= 0) return fail("the workspace has n = " + std::to_string(n) + " variables: a problem needs at least one");
    if (r.x.size() != n || r.y_eq.size() != p || r.lambda_in.size() != ni || r.z_lower.size() != n || r.z_upper.size() != n ||
        r.u_cones.size() != w.m_cone_)
      return fail("result was not made for the workspace's sizes: construct it as DenseSocpResult(workspace.sizes())");
    if (!check_matrix({"problem.H"}, P.H, n, n) || !check_vector({"problem.g"}, P.g, n) || !check_matrix({"problem.A_eq"}, P.A_eq, p, n) ||
        !check_vector({"problem.b_eq"}, P.b_eq, p) || !check_matrix({"problem.A_in"}, P.A_in, ni, n) ||
        !check_bounds({"problem.l_A"}, P.l_A, {"problem.u_A"}, P.u_A, ni) || !check_bounds({"problem.lb"}, P.lb, {"problem.ub"}, P.ub, n))
      return false;
    const double h_scale = std::max(1.0, P.H.cwiseAbs().maxCoeff());
    for (int j = 0; j < n; ++j)
      for (int i = j + 1; i < n; ++i)
        if (std::abs(P.H(i, j) - P.H(j, i)) > 1e-10 * h_scale)
          return fail("problem.H is not symmetric: H(" + std::to_string(i) + ", " + std::to_string(j) + ") = " + num(P.H(i, j)) + " but H(" +
                      std::to_string(j) + ", " + std::to_string(i) + ") = " + num(P.H(j, i)));
    const auto& cd = w.sizes_.cone_dims;
    if (P.cones.size() != cd.size())
      return fail("problem.cones has " + std::to_string(P.cones.size()) + " cones, the workspace was made for " + std::to_string(cd.size()));
    for (std::size_t k = 0; k < cd.size(); ++k) {
      const SecondOrderCone& c = P.cones[k];
      const int kk = static_cast<int>(k);
      if (cd[k] < 2) return fail(Name{"problem.cones", kk}.str() + ": the workspace was made for a cone of dimension " + std::to_string(cd[k]) + " (at least 2)");
      if (!check_matrix({"problem.cones", kk, ".C"}, c.C, cd[k] - 1, n) || !check_vector({"problem.cones", kk, ".d"}, c.d, cd[k] - 1) ||
          !check_vector({"problem.cones", kk, ".e"}, c.e, n))
        return false;
      if (!std::isfinite(c.f)) return fail(Name{"problem.cones", kk, ".f"}.str() + " = " + num(c.f) + " is not finite");
    }
    if (const DenseSocpResult* prev = ws.previous) {
      if (!check_vector({"warm_start.previous->x"}, prev->x, n) || !check_vector({"warm_start.previous->y_eq"}, prev->y_eq, p) ||
          !check_vector({"warm_start.previous->lambda_in"}, prev->lambda_in, ni) ||
          !check_vector({"warm_start.previous->z_lower"}, prev->z_lower, n) ||
          !check_vector({"warm_start.previous->z_upper"}, prev->z_upper, n) ||
          !check_vector({"warm_start.previous->u_cones"}, prev->u_cones, w.m_cone_))
        return false;
    }
    return true;
  }

  // ---- the conic standard form: G x + s = h, s ∈ K = orthant × cones ----

  bool h_diagonal = false;   // RMR's H is diagonal: its products are then n multiplications
  // H diagonal with a positive diagonal, no equality rows and fewer dense rows than variables: the reduced KKT
  // matrix is then diagonal plus a low-rank Gram matrix, solved by Woodbury's identity (factor()).
  bool woodbury_possible = false;
  bool kkt_failed = false;   // a KKT solve's fallback factorisation failed (its direction is not to be used)

  // out = H v
  template <class Out>
  void H_mul(const Vector& v, Out&& out) {
    if (h_diagonal) out = P.H.diagonal().cwiseProduct(v);
    else out.noalias() = P.H * v;
  }

  void setup() {
    h_diagonal = true;
    for (int j = 0; j < n && h_diagonal; ++j)
      for (int i = 0; i < n; ++i)
        if (i != j && P.H(i, j) != 0) {
          h_diagonal = false;
          break;
        }
    woodbury_possible = h_diagonal && p == 0 && w.B_.rows() < n && (P.H.diagonal().array() > 0).all();
    m_o = 0;
    auto add = [&](int kind, int index, double sign, double h) {
      w.o_kind_[m_o] = kind, w.o_index_[m_o] = index, w.o_sign_[m_o] = sign, w.o_h_[m_o] = h;
      ++m_o;
    };
    for (int j = 0; j < n; ++j) {
      w.lower_slot_[j] = w.upper_slot_[j] = -1;
      if (std::isfinite(P.lb[j])) w.lower_slot_[j] = m_o, add(0, j, -1, -P.lb[j]);
      if (std::isfinite(P.ub[j])) w.upper_slot_[j] = m_o, add(0, j, +1, P.ub[j]);
    }
    m_b = m_o;
    for (int i = 0; i < ni; ++i) {
      if (std::isfinite(P.l_A[i])) add(1, i, -1, -P.l_A[i]);
      if (std::isfinite(P.u_A[i])) add(1, i, +1, P.u_A[i]);
    }
    m = m_o;
    w.h_.head(m_o) = w.o_h_.head(m_o);
    if (ni > 0) w.G_dense_.topRows(ni) = P.A_in;
    for (std::size_t k = 0; k < w.cones_.size(); ++k) {
      const SecondOrderCone& c = P.cones[k];
      auto& wc = w.cones_[k];
      const int q = c.dim();
      w.cone_offset_[k] = m;
      w.G_dense_.row(wc.row) = -c.e.transpose();
      w.G_dense_.middleRows(wc.row + 1, q - 1) = -c.C;
      w.h_[m] = c.f;
      w.h_.segment(m + 1, q - 1) = c.d;
      m += q;
    }
    degree = m_o + static_cast<int>(w.cones_.size());
  }

  // Row a of a row-major matrix as a column vector (contiguous: Eigen's vectorised kernels, no transposes)
  Eigen::Map<const Vector> row_of(const DenseSocpWorkspace::RowMatrix& M, Eigen::Index a) const { return {M.data() + a * M.cols(), M.cols()}; }

  // The dense rows (A_in's, then the cones'), as plain loops over contiguous rows: at these sizes (a few rows of
  // n ≈ 25) Eigen's general matrix–vector kernels cost more in dispatch than in arithmetic. Two rows at a time
  // (two independent chains of additions), each summed in order (so as a single row's loop would).
  // out_r = G_dense_.row(r) · v
  void dense_mul(const Vector& v, Vector& out) {
    const Eigen::Index rows = w.G_dense_.rows();
    const double* vp = v.data();
    Eigen::Index ri = 0;
    for (; ri + 1 < rows; ri += 2) {
      const double* g0 = w.G_dense_.data() + ri * n;
      const double* g1 = g0 + n;
      double a0 = 0, a1 = 0;
      for (int j = 0; j < n; ++j) a0 += g0[j] * vp[j], a1 += g1[j] * vp[j];
      out[ri] = a0, out[ri + 1] = a1;
    }
    if (ri < rows) {
      const double* g = w.G_dense_.data() + ri * n;
      double acc = 0;
      for (int j = 0; j < n; ++j) acc += g[j] * vp[j];
      out[ri] = acc;
    }
  }
  // out += G_denseᵀ c, row after row (Eigen's elementwise axpy: vectorised, where the plain loop was not)
  void dense_t_mul_add(const Vector& c, Vector& out) {
    const Eigen::Index rows = w.G_dense_.rows();
    Eigen::Map<Vector> op(out.data(), n);
    for (Eigen::Index ri = 0; ri < rows; ++ri) op += c[ri] * Eigen::Map<const Vector>(w.G_dense_.data() + ri * n, n);
  }
  // out = G v, or (scaled) Ĝ v = W⁻¹G v — W⁻¹ applied in the same pass, with the same arithmetic as apply_W
  template <bool scaled = false>
  void G_mul(const Vector& v, Vector& out) {
    dense_mul(v, w.dense_out_);
    const double* wi = w.w_orth_inv_.data();
    for (int k = 0; k < m_b; ++k) {
      const double a = w.o_sign_[k] * v[w.o_index_[k]];
      out[k] = scaled ? a * wi[k] : a;
    }
    for (int k = m_b; k < m_o; ++k) {
      const double a = w.o_sign_[k] * w.dense_out_[w.o_index_[k]];
      out[k] = scaled ? a * wi[k] : a;
    }
    for (int i = ni, k = m_o; i < w.dense_out_.size(); ++i, ++k) out[k] = w.dense_out_[i];
    if (scaled)
      for (std::size_t k = 0; k < w.cones_.size(); ++k) {
        double* oc = out.data() + w.cone_offset_[k];
        apply_cone_W(w.cones_[k], oc, oc, true);
      }
  }
  // out += Gᵀ u, or (scaled) out += Ĝᵀ u = Gᵀ W⁻¹ u (W symmetric)
  template <bool scaled = false>
  void Gt_mul_add(const Vector& u, Vector& out) {
    const double* wi = w.w_orth_inv_.data();
    const auto at = [&](int k) { return scaled ? u[k] * wi[k] : u[k]; };
    w.dense_in_.head(ni).setZero();
    // The bounds by variable (a gather: scattering into out[j] twice in a row chained each add to the last store)
    for (int j = 0; j < n; ++j) {
      double a = out[j];
      if (const int k = w.lower_slot_[j]; k >= 0) a -= at(k);
      if (const int k = w.upper_slot_[j]; k >= 0) a += at(k);
      out[j] = a;
    }
    for (int k = m_b; k < m_o; ++k) w.dense_in_[w.o_index_[k]] += w.o_sign_[k] * at(k);
    if (scaled) {
      for (std::size_t k = 0; k < w.cones_.size(); ++k) {
        const auto& wc = w.cones_[k];
        apply_cone_W(wc, u.data() + w.cone_offset_[k], w.dense_in_.data() + wc.row, true);
      }
    } else {
      for (int i = ni, k = m_o; i < w.dense_in_.size(); ++i, ++k) w.dense_in_[i] = u[k];
    }
    dense_t_mul_add(w.dense_in_, out);
  }

  // ---- cone algebra (orthant: elementwise; second-order cones: Jordan product with e = (1, 0, …)) ----

  template <class V>
  static double soc_residual(const V& v) {   // v0² − ‖v1‖², > 0 inside; as a product, which keeps its digits near the boundary
    const double r = v.tail(v.size() - 1).norm();
    return (v[0] - r) * (v[0] + r);
  }
  // Largest α ≤ cap with v + α dv in the cone (the first positive root of the cone's quadratic).
  template <class V>
  static double soc_max_step(const V& v, const V& dv, double cap) {
    const Eigen::Index q1 = v.size() - 1;
    const double a = dv[0] * dv[0] - dv.tail(q1).squaredNorm();
    const double b = v[0] * dv[0] - v.tail(q1).dot(dv.tail(q1));
    const double c = std::max(soc_residual(v), 0.0);
    double alpha = cap;
    if (std::abs(a) < 1e-14 * (std::abs(b) + c + 1e-300)) {
      if (b < 0) alpha = std::min(alpha, -c / (2 * b));
    } else {
      const double disc = b * b - a * c;
      if (disc >= 0) {
        const double sq = std::sqrt(disc);
        const double qq = -(b + (b >= 0 ? sq : -sq));
        for (double root : {qq / a, qq != 0 ? c / qq : std::numeric_limits<double>::infinity()})
          if (root > 0) alpha = std::min(alpha, root);
      }
    }
    if (dv[0] < 0) alpha = std::min(alpha, -v[0] / dv[0]);   // never onto the other nappe
    return alpha;
  }
  double max_step(const Vector& v, const Vector& dv, double cap) {
    double alpha = cap;
    for (int k = 0; k < m_o; ++k)
      if (dv[k] < 0) alpha = std::min(alpha, -v[k] / dv[k]);
    for (std::size_t k = 0; k < w.cones_.size(); ++k) {
      const int off = w.cone_offset_[k], q = w.cones_[k].dim;
      alpha = std::min(alpha, soc_max_step(v.segment(off, q), dv.segment(off, q), alpha));
    }
    return alpha;
  }
  // Nesterov–Todd scaling W (symmetric) with W z = W⁻¹ s = λ (the construction of Vandenberghe's CVXOPT notes).
  bool update_scaling() {
    for (int k = 0; k < m_o; ++k) {
      if (!(w.s_[k] > 0 && w.z_[k] > 0)) return false;
      w.w_orth_[k] = std::sqrt(w.s_[k] / w.z_[k]);
      w.w_orth_inv_[k] = 1 / w.w_orth_[k];   // W⁻¹ is applied far more often than W: products, not quotients
      w.lambda_[k] = w.w_orth_[k] * w.z_[k];   // √(s z), without a second square root
    }
    for (std::size_t k = 0; k < w.cones_.size(); ++k) {
      auto& wc = w.cones_[k];
      const int off = w.cone_offset_[k], q = wc.dim;
      auto s = w.s_.segment(off, q);
      auto z = w.z_.segment(off, q);
      const double sr = soc_residual(s), zr = soc_residual(z);
      if (!(sr > 0 && zr > 0 && s[0] > 0 && z[0] > 0)) return false;
      const double ss = std::sqrt(sr), zs = std::sqrt(zr);
      wc.t1 = s / ss;   // s̄
      wc.t2 = z / zs;   // z̄
      const double gamma = std::sqrt(0.5 * (1 + wc.t1.dot(wc.t2)));
      // w̄ = (s̄ + J z̄) / (2γ), with w̄ᵀJw̄ = 1: w̄0 from w̄1 so that it holds to rounding (W⁻¹ depends on it).
      wc.wbar.tail(q - 1) = (wc.t1.tail(q - 1) - wc.t2.tail(q - 1)) / (2 * gamma);
      wc.wbar[0] = std::sqrt(1 + wc.wbar.tail(q - 1).squaredNorm());
      // W = η [w̄0, w̄1ᵀ; w̄1, I + w̄1w̄1ᵀ/(1 + w̄0)] (so W² = η²(2w̄w̄ᵀ − J)); W⁻¹ the same with −w̄1 and 1/η.
      wc.eta = std::sqrt(ss / zs);
      apply_cone_W(wc, z.data(), w.lambda_.data() + off, false);
    }
    return true;
  }
  void identity_scaling() {
    w.w_orth_.head(m_o).setOnes(), w.w_orth_inv_.head(m_o).setOnes();
    for (auto& wc : w.cones_) wc.eta = 1, wc.wbar.setZero(), wc.wbar[0] = 1;
  }
  // out = W v (inverse: W⁻¹ v) on one cone, in closed form (O(dim)): with d = w̄1ᵀv1,
  // W v = η [w̄0 v0 + d; v1 + (v0 + d/(1 + w̄0)) w̄1], W⁻¹v = [w̄0 v0 − d; v1 + (−v0 + d/(1 + w̄0)) w̄1] / η.
  // out may be v itself.
  static void apply_cone_W(const DenseSocpWorkspace::Cone& wc, const double* v, double* out, bool inverse) {
    const int q = wc.dim;
    const double* wb = wc.wbar.data();
    double d = 0;
    for (int i = 1; i < q; ++i) d += wb[i] * v[i];
    const double v0 = v[0], sg = inverse ? -1.0 : 1.0, e = inverse ? 1 / wc.eta : wc.eta;
    const double c = sg * v0 + d / (1 + wb[0]);
    for (int i = 1; i < q; ++i) out[i] = e * (v[i] + c * wb[i]);
    out[0] = e * (wb[0] * v0 + sg * d);
  }
  void apply_W(const Vector& v, Vector& out, bool inverse) {
    if (inverse) out.head(m_o) = v.head(m_o).cwiseProduct(w.w_orth_inv_.head(m_o));
    else out.head(m_o) = v.head(m_o).cwiseProduct(w.w_orth_.head(m_o));
    for (std::size_t k = 0; k < w.cones_.size(); ++k) {
      const int off = w.cone_offset_[k];
      apply_cone_W(w.cones_[k], v.data() + off, out.data() + off, inverse);
    }
  }
  // out = u ∘ v
  void jordan_product(const Vector& u, const Vector& v, Vector& out) {
    for (int k = 0; k < m_o; ++k) out[k] = u[k] * v[k];
    for (std::size_t k = 0; k < w.cones_.size(); ++k) {
      const int off = w.cone_offset_[k], q = w.cones_[k].dim;
      auto uu = u.segment(off, q), vv = v.segment(off, q);
      auto oo = out.segment(off, q);
      const double first = uu.dot(vv);
      oo.tail(q - 1) = uu[0] * vv.tail(q - 1) + vv[0] * uu.tail(q - 1);
      oo[0] = first;
    }
  }
  // out solves λ ∘ out = d
  void jordan_divide(const Vector& lambda, const Vector& d, Vector& out) {
    for (int k = 0; k < m_o; ++k) out[k] = d[k] / lambda[k];
    for (std::size_t k = 0; k < w.cones_.size(); ++k) {
      const int off = w.cone_offset_[k], q = w.cones_[k].dim;
      auto l = lambda.segment(off, q), dd = d.segment(off, q);
      auto oo = out.segment(off, q);
      const double x0 = (l[0] * dd[0] - l.tail(q - 1).dot(dd.tail(q - 1))) / soc_residual(l);
      oo.tail(q - 1) = (dd.tail(q - 1) - x0 * l.tail(q - 1)) / l[0];
      oo[0] = x0;
    }
  }
  // v += a·e
  void add_identity(Vector& v, double a) {
    for (int k = 0; k < m_o; ++k) v[k] += a;
    for (std::size_t k = 0; k < w.cones_.size(); ++k) v[w.cone_offset_[k]] += a;
  }
  // How far v is outside the cone: max over parts of −(min eigenvalue); orthant −v_k, cone ‖v1‖ − v0.
  double outside(const Vector& v) {
    double a = -std::numeric_limits<double>::infinity();
    for (int k = 0; k < m_o; ++k) a = std::max(a, -v[k]);
    for (std::size_t k = 0; k < w.cones_.size(); ++k) {
      const int off = w.cone_offset_[k], q = w.cones_[k].dim;
      a = std::max(a, v.segment(off + 1, q - 1).norm() - v[off]);
    }
    return a;
  }

  // ---- the reduced KKT system [H + GᵀW⁻²G, A_eqᵀ; A_eq, 0], regularised, LDLᵀ ----

  // M = H + GᵀW⁻²G = H + (the bounds' W⁻², diagonal) + BᵀB, B the dense rows scaled: √(W⁻² of row i) a_i
  // (summed over its finite sides) and the cones' Ĝ_k = W⁻¹G_k. Factorised by Woodbury's identity when
  // possible, else K_ = M (+ regularisation) itself.
  bool factor() {
    if (ni > 0) w.row_w_.setZero();
    for (int k = m_b; k < m_o; ++k) w.row_w_[w.o_index_[k]] += w.w_orth_inv_[k] * w.w_orth_inv_[k];
    for (int i = 0; i < ni; ++i) w.B_.row(i) = std::sqrt(w.row_w_[i]) * w.G_dense_.row(i);
    for (const auto& wc : w.cones_) {
      // Ĝ = W⁻¹G by columns, in closed form: with d = w̄1ᵀG1 (a row), Ĝ0 = (w̄0 G0 − d)/η, Ĝi = (Gi + (−G0 + d/(1 + w̄0)) w̄1,i)/η.
      const int q = wc.dim;
      const double* wb = wc.wbar.data();
      const double e = 1 / wc.eta;
      auto G0 = w.G_dense_.row(wc.row);
      auto dd = w.tmp_n2_.transpose();
      dd.setZero();
      for (int i = 1; i < q; ++i) dd += wb[i] * w.G_dense_.row(wc.row + i);
      w.B_.row(wc.row) = e * (wb[0] * G0 - dd);
      w.tmp_n_.transpose() = dd / (1 + wb[0]) - G0;
      for (int i = 1; i < q; ++i) w.B_.row(wc.row + i) = e * (w.G_dense_.row(wc.row + i) + wb[i] * w.tmp_n_.transpose());
    }
    const Eigen::Index rows = w.B_.rows();
    w.woodbury_ = false;
    if (woodbury_possible) {
      w.k_diagonal_.head(n) = P.H.diagonal();
      for (int k = 0; k < m_b; ++k) w.k_diagonal_[w.o_index_[k]] += w.w_orth_inv_[k] * w.w_orth_inv_[k];
      // M = D + BᵀB with D diagonal and positive and B a few rows (RMR: 3 acceleration rows and the cone's 3):
      // M⁻¹ = D⁻¹ − D⁻¹Bᵀ S⁻¹ B D⁻¹, S = I + B D⁻¹ Bᵀ (rows × rows, ≥ I: its Cholesky factor cannot fail
      // for want of definiteness). Only S is factorised; a solve is O(n·rows) instead of O(n²).
      auto D = w.k_diagonal_.head(n);
      w.tmp_n_ = D;   // M's diagonal, D + Σ_rows B_a², for the regularisation's scale
      for (Eigen::Index a = 0; a < rows; ++a) w.tmp_n_ += row_of(w.B_, a).cwiseAbs2();
      const double eps = std::numeric_limits<double>::epsilon();
      const double delta = o.regularization + eps * eps * w.tmp_n_.maxCoeff();
      D.array() += delta;   // k_diagonal_ keeps D + δ for the refinement in kkt_solve_in_place
      w.d_inv_ = D.cwiseInverse();
      // V_ ← B D⁻¹ (L⁻¹ of it below) and S = I + (B D⁻¹) Bᵀ, row by row (contiguous rows)
      for (Eigen::Index a = 0; a < rows; ++a) w.V_.row(a) = w.B_.row(a).cwiseProduct(w.d_inv_.transpose());
      auto& S = w.S_;
      for (Eigen::Index a = 0; a < rows; ++a)
        for (Eigen::Index b = 0; b <= a; ++b) S(a, b) = S(b, a) = (a == b ? 1.0 : 0.0) + row_of(w.V_, a).dot(row_of(w.B_, b));
      // S's Cholesky factor in place (lower triangle; a few rows, plain loops: Eigen's dispatch costs more here).
      bool ok = std::isfinite(w.d_inv_.sum());
      for (Eigen::Index j = 0; j < rows && ok; ++j) {
        double d = S(j, j);
        for (Eigen::Index k = 0; k < j; ++k) d -= S(j, k) * S(j, k);
        ok = d > 0 && std::isfinite(d);
        if (!ok) break;
        S(j, j) = std::sqrt(d);
        for (Eigen::Index i = j + 1; i < rows; ++i) {
          double a = S(i, j);
          for (Eigen::Index k = 0; k < j; ++k) a -= S(i, k) * S(j, k);
          S(i, j) = a / S(j, j);
        }
      }
      if (ok) {
        // V = L⁻¹B D⁻¹ (S = LLᵀ), by forward substitution over B's rows: then every solve of this iteration
        // is two passes over V (woodbury_solve_in_place) with no triangular solve (a chain of divisions) in it.
        for (Eigen::Index i = 0; i < rows; ++i) {
          auto vi = w.V_.row(i);
          for (Eigen::Index k = 0; k < i; ++k) vi -= S(i, k) * w.V_.row(k);
          vi *= 1 / S(i, i);
        }
        w.woodbury_ = true;
        return true;
      }
    }
    return factor_dense();
  }

  // The factorisation of K_ itself (after factor() built B): the lower triangle of M, then Cholesky (num_eq = 0)
  // or LDLᵀ. Also the fallback when Woodbury's solves do not refine (solve_kkt).
  bool factor_dense() {
    auto& K = w.K_;
    const Eigen::Index rows = w.B_.rows();
    w.woodbury_ = false;
    if (h_diagonal) {
      for (int j = 0; j < n; ++j) K.col(j).segment(j, n - j).setZero();
      K.topLeftCorner(n, n).diagonal() = P.H.diagonal();
    } else {
      for (int j = 0; j < n; ++j) K.col(j).segment(j, n - j) = P.H.col(j).segment(j, n - j);
    }
    for (int k = 0; k < m_b; ++k) K(w.o_index_[k], w.o_index_[k]) += w.w_orth_inv_[k] * w.w_orth_inv_[k];
    // (Eigen's segment expressions: vectorised, where the plain loops of these few-entry columns were not.)
    for (int j = 0; j < n; ++j) {
      auto kc = K.col(j).segment(j, n - j);
      for (Eigen::Index ri = 0; ri < rows; ++ri) {
        const double bj = w.B_(ri, j);
        if (bj != 0) kc += bj * w.B_.row(ri).segment(j, n - j).transpose();
      }
    }
    // Clarabel's static regularisation: a constant plus ε² times the largest diagonal entry (a multiple of the
    // largest entry would perturb the free directions as much as W⁻² grows on the active ones).
    const double eps = std::numeric_limits<double>::epsilon();
    const double delta = o.regularization + eps * eps * K.topLeftCorner(n, n).diagonal().cwiseAbs().maxCoeff();
    K.topLeftCorner(n, n).diagonal().array() += delta;
    if (p == 0) {
      // Symmetric positive definite: a Cholesky factor, in place (the cheapest factorisation; LDLᵀ if it fails).
      // Its strict upper triangle and diagonal kept for the fallback.
      w.K_.topLeftCorner(n, n).triangularView<Eigen::StrictlyUpper>() = w.K_.topLeftCorner(n, n).transpose();
      w.k_diagonal_ = w.K_.diagonal();
      w.cholesky_ = cholesky_in_place();
      if (w.cholesky_) return true;
      w.K_.topLeftCorner(n, n).triangularView<Eigen::StrictlyLower>() = w.K_.topLeftCorner(n, n).transpose();
      w.K_.diagonal() = w.k_diagonal_;
    } else {
      w.K_.topRightCorner(n, p) = P.A_eq.transpose();
      w.K_.bottomLeftCorner(p, n) = P.A_eq;
      w.K_.bottomRightCorner(p, p).setZero();
      w.K_.bottomRightCorner(p, p).diagonal().setConstant(-std::max(delta, 1e-14));
      w.K_.topLeftCorner(n, n).triangularView<Eigen::StrictlyUpper>() = w.K_.topLeftCorner(n, n).transpose();
    }
    w.ldlt_.compute(w.K_);
    return w.ldlt_.info() == Eigen::Success;
  }

  // K_'s lower triangle (n × n) → its Cholesky factor L (K = LLᵀ), column by column (left-looking, contiguous
  // columns), and Lᵀ into the strict upper triangle, so that both triangular solves run down contiguous columns.
  // False on a pivot that is not positive or finite (the strict upper triangle is then untouched).
  bool cholesky_in_place() {
    auto& K = w.K_;
    for (int j = 0; j < n; ++j) {
      auto cj = K.col(j).segment(j, n - j);
      for (int k = 0; k < j; ++k) {
        const double l = K(j, k);
        if (l != 0) cj -= l * K.col(k).segment(j, n - j);
      }
      if (!(cj[0] > 0) || !std::isfinite(cj[0])) return false;
      const double d = std::sqrt(cj[0]);
      cj.tail(n - j - 1) *= 1 / d;
      cj[0] = d;
    }
    K.topLeftCorner(n, n).triangularView<Eigen::StrictlyUpper>() = K.topLeftCorner(n, n).transpose();
    return true;
  }
  // v ← D⁻¹v − D⁻¹Bᵀ S⁻¹ B D⁻¹v = D⁻¹v − Vᵀ(V v), V = L⁻¹B D⁻¹ (factor()): two passes over V's few rows
  void woodbury_solve_in_place(Vector& v) {
    const Eigen::Index rows = w.V_.rows();
    for (Eigen::Index a = 0; a < rows; ++a) w.t_rows_[a] = row_of(w.V_, a).dot(v);
    v.array() *= w.d_inv_.array();
    for (Eigen::Index a = 0; a < rows; ++a) v -= w.t_rows_[a] * row_of(w.V_, a);
  }
  // v ← K⁻¹ v with the factorisation of factor().
  void kkt_solve_in_place(Vector& v) {
    if (w.woodbury_) {
      // Woodbury's solve, then refined once against K = D + BᵀB itself (O(n·rows) too): the subtraction in
      // the identity costs digits that K's Cholesky factor keeps, and this gets them back.
      w.wb_rhs_ = v;
      woodbury_solve_in_place(v);
      const Eigen::Index rows = w.B_.rows();
      for (Eigen::Index a = 0; a < rows; ++a) w.t_rows_[a] = row_of(w.B_, a).dot(v);
      w.wb_rhs_ -= w.k_diagonal_.head(n).cwiseProduct(v);   // the residual: minus (D + δ)v, minus BᵀBv
      for (Eigen::Index a = 0; a < rows; ++a) w.wb_rhs_ -= w.t_rows_[a] * row_of(w.B_, a);
      woodbury_solve_in_place(w.wb_rhs_);
      v += w.wb_rhs_;
      return;
    }
    if (!w.cholesky_) {
      w.ldlt_.solveInPlace(v);
      return;
    }
    const auto& K = w.K_;
    for (int j = 0; j < n; ++j) {   // L y = v, by L's columns
      const double yj = v[j] / K(j, j);
      v[j] = yj;
      v.segment(j + 1, n - j - 1) -= yj * K.col(j).segment(j + 1, n - j - 1);
    }
    for (int j = n - 1; j >= 0; --j) {   // Lᵀ x = y, by Lᵀ's columns (the upper triangle)
      const double xj = v[j] / K(j, j);
      v[j] = xj;
      v.head(j) -= xj * K.col(j).head(j);
    }
  }

  // The KKT system K [dx; dy; dz] = [r1; r2; r3], K = [H, A_eqᵀ, Gᵀ; A_eq, 0, 0; G, 0, −W²], is solved in the
  // scaled multiplier ẑ = W dz (as CVXOPT does): with Ĝ = W⁻¹G it reads H dx + A_eqᵀdy + Ĝᵀẑ = r1, A_eq dx = r2,
  // Ĝ dx − ẑ = W⁻¹r3, so ẑ = Ĝ dx − W⁻¹r3 and [H + ĜᵀĜ, A_eqᵀ; A_eq, 0] [dx; dy] = [r1 + ĜᵀW⁻¹r3; r2]. Never
  // forming W² or W⁻² keeps the digits that a cone near its boundary (W badly conditioned) would cost.
  void reduced_solve(const Vector& r1, const Vector& r2, const Vector& r3_scaled, Vector& dx, Vector& dy, Vector& dz_scaled) {
    w.rhs_.head(n) = r1;
    w.gtz_.setZero();
    Gt_mul_add<true>(r3_scaled, w.gtz_);   // Ĝᵀ (W⁻¹ r3)
    w.rhs_.head(n) += w.gtz_;
    if (p > 0) w.rhs_.tail(p) = r2;
    w.sol_ = w.rhs_;
    kkt_solve_in_place(w.sol_);
    dx = w.sol_.head(n);
    if (p > 0) dy = w.sol_.tail(p);
    G_mul<true>(dx, w.gdx_);   // Ĝ dx, kept for the refinement's residual
    dz_scaled.head(m) = w.gdx_.head(m) - r3_scaled.head(m);
  }

  // With iterative refinement against K itself (in the scaled form): the regularisation and the elimination
  // each cost digits that the refinement recovers (as ECOS and Clarabel do). dz = W⁻¹ẑ on return, ẑ in dz_scaled.
  bool solve_kkt(const Vector& r1, const Vector& r2, const Vector& r3, Vector& dx, Vector& dy, Vector& dz, Vector& dz_scaled) {
    apply_W(r3, w.rz3_, true);   // W⁻¹ r3
    reduced_solve(r1, r2, w.rz3_, dx, dy, dz_scaled);
    w.gdx_total_.head(m) = w.gdx_.head(m);   // Ĝ dx of the current dx: the sum of the passes' Ĝ corrections
    const double scale = 1 + std::max(r1.cwiseAbs().maxCoeff(), m > 0 ? w.rz3_.head(m).cwiseAbs().maxCoeff() : 0.0);
    for (int it = 0; it < o.refinement_steps; ++it) {
      // e = r − K d: e1 = r1 − H dx − A_eqᵀdy − Ĝᵀẑ, e2 = r2 − A_eq dx, ê3 = W⁻¹r3 − Ĝ dx + ẑ
      H_mul(dx, w.e1_);
      w.e1_ = r1 - w.e1_;
      if (p > 0) {
        w.e1_.noalias() -= P.A_eq.transpose() * dy;
        w.e2_.noalias() = r2 - P.A_eq * dx;
      }
      w.gtz_.setZero();
      Gt_mul_add<true>(dz_scaled, w.gtz_);
      w.e1_ -= w.gtz_;
      w.e3_.head(m) = w.rz3_.head(m) - w.gdx_total_.head(m) + dz_scaled.head(m);
      const double err = std::max({w.e1_.cwiseAbs().maxCoeff(), p > 0 ? w.e2_.cwiseAbs().maxCoeff() : 0.0,
                                   m > 0 ? w.e3_.head(m).cwiseAbs().maxCoeff() : 0.0});
      if (!(err > 1e-15 * scale)) break;
      // Woodbury's solve can lose digits (D's entries spanning many decades, at extreme frames) where K's own
      // factor would not: if two corrections did not bring the residual near rounding, K_ is factorised and the
      // solve redone (for the rest of this iteration). Two, not one: on the RMR bench's motion one correction
      // left the residual above 1e-13 in 7 % of the iterations and a second brought every such solve below it;
      // falling back there instead cost 3 µs of the frame's 35 at the median.
      if (it >= 2 && w.woodbury_ && err > 1e-13 * scale) {
        if (!factor_dense()) return !(kkt_failed = true);
        return solve_kkt(r1, r2, r3, dx, dy, dz, dz_scaled);
      }
      reduced_solve(w.e1_, w.e2_, w.e3_, w.cx_, w.cy_, w.cz_);
      dx += w.cx_;
      if (p > 0) dy += w.cy_;
      dz_scaled.head(m) += w.cz_.head(m);
      w.gdx_total_.head(m) += w.gdx_.head(m);
    }
    apply_W(dz_scaled, dz, true);
    return true;
  }

  // ---- initial points ----

  bool cold_start() {
    identity_scaling();
    if (!factor()) return false;
    // Primal: min ½xᵀHx + ½‖Gx − h‖² s.t. A_eq x = b_eq, s = h − Gx; dual: the least-squares multipliers of −g.
    w.rx_.setZero();
    if (!solve_kkt(w.rx_, P.b_eq, w.h_, w.x_, w.y_, w.tmp_m1_, w.tmp_m2_)) return false;
    w.s_.head(m) = -w.tmp_m1_.head(m);
    w.rx_ = -P.g;
    w.ry_.setZero();
    w.rz_.head(m).setZero();
    if (!solve_kkt(w.rx_, w.ry_, w.rz_, w.dx_, w.y_, w.z_, w.tmp_m2_)) return false;
    // Shift both into the interior (ECOS's rule): by 1 + how far they are outside, if they are.
    if (const double a = outside(w.s_); a >= 0) add_identity(w.s_, 1 + a);
    if (const double a = outside(w.z_); a >= 0) add_identity(w.z_, 1 + a);
    w.tau_ = 1, w.kappa_ = 1;
    return true;
  }

  void warm_start(const DenseSocpResult& prev) {
    w.x_ = prev.x;
    if (p > 0) w.y_ = prev.y_eq;
    G_mul(w.x_, w.s_);
    w.s_.head(m) = w.h_.head(m) - w.s_.head(m);
    for (int k = 0; k < m_o; ++k) {
      const int i = w.o_index_[k];
      const bool up = w.o_sign_[k] > 0;
      w.z_[k] = w.o_kind_[k] == 0 ? (up ? prev.z_upper[i] : prev.z_lower[i]) : std::max(up ? prev.lambda_in[i] : -prev.lambda_in[i], 0.0);
    }
    for (std::size_t k = 0, src = 0; k < w.cones_.size(); ++k) {
      const int q = w.cones_[k].dim;
      w.z_.segment(w.cone_offset_[k], q) = prev.u_cones.segment(src, q);
      src += q;
    }
    // Push inside: every slack and multiplier at least push·max(1, scale) from its boundary.
    const double ps = o.warm_start_push * std::max(1.0, w.s_.head(m).cwiseAbs().maxCoeff());
    const double pz = o.warm_start_push * std::max(1.0, w.z_.head(m).cwiseAbs().maxCoeff());
    for (int k = 0; k < m_o; ++k) w.s_[k] = std::max(w.s_[k], ps), w.z_[k] = std::max(w.z_[k], pz);
    for (std::size_t k = 0; k < w.cones_.size(); ++k) {
      const int off = w.cone_offset_[k], q = w.cones_[k].dim;
      w.s_[off] = std::max(w.s_[off], w.s_.segment(off + 1, q - 1).norm() + ps);
      w.z_[off] = std::max(w.z_[off], w.z_.segment(off + 1, q - 1).norm() + pz);
    }
    w.tau_ = 1;
    w.kappa_ = std::max(w.s_.head(m).dot(w.z_.head(m)) / std::max(degree, 1), ps * pz);
  }

  // ---- the iteration ----

  DenseSocpStatus finish(DenseSocpStatus status, const char* message) {
    r.status = status;
    r.message.assign(message);
    return status;
  }

  // Writes x/τ and the multipliers by group into the result; residuals and objective at that point.
  void write_solution(double scale, double x_scale) {
    r.x = w.x_ * x_scale;
    if (p > 0) r.y_eq = w.y_ * scale;
    r.z_lower.setZero(), r.z_upper.setZero(), r.lambda_in.setZero();
    for (int k = 0; k < m_o; ++k) {
      const int i = w.o_index_[k];
      const double z = w.z_[k] * scale;
      if (w.o_kind_[k] == 0) (w.o_sign_[k] > 0 ? r.z_upper[i] : r.z_lower[i]) = z;
      else r.lambda_in[i] += w.o_sign_[k] * z;
    }
    for (std::size_t k = 0, dst = 0; k < w.cones_.size(); ++k) {
      const int q = w.cones_[k].dim;
      r.u_cones.segment(dst, q) = w.z_.segment(w.cone_offset_[k], q) * scale;
      dst += q;
    }
    w.tmp_n_.noalias() = P.H * r.x;
    r.objective = 0.5 * r.x.dot(w.tmp_n_) + P.g.dot(r.x);
  }

  // Contradictory equalities make the KKT system inconsistent (the regularisation then sends y to 1/δ before
  // the embedding can show a certificate), so they are checked first: the least-squares residual
  // r = b − A_eq A_eqᵀ (A_eq A_eqᵀ)⁺ b (LDLᵀ with pivoting; a zero pivot acts as a pseudo-inverse) must vanish,
  // and if it does not, y = −r/‖r‖² is a certificate (A_eqᵀy = 0, b_eqᵀy = −1).
  bool equalities_consistent() {
    if (p == 0) return true;
    w.aat_.noalias() = P.A_eq * P.A_eq.transpose();
    w.ldlt_eq_.compute(w.aat_);
    w.e2_ = P.b_eq;
    w.ldlt_eq_.solveInPlace(w.e2_);
    w.tmp_n_.noalias() = P.A_eq.transpose() * w.e2_;
    w.e2_ = P.b_eq;
    w.e2_.noalias() -= P.A_eq * w.tmp_n_;
    const double scale = (1 + P.b_eq.cwiseAbs().maxCoeff()) * std::max(1.0, P.A_eq.cwiseAbs().maxCoeff());
    if (w.e2_.cwiseAbs().maxCoeff() <= 1e-9 * scale) return true;
    // An infeasible frame: the exact least-squares residual (a basic solution's is not orthogonal to the
    // range of A_eq) for the certificate; this path may allocate.
    const Eigen::CompleteOrthogonalDecomposition<Eigen::MatrixXd> cod(P.A_eq);
    const Vector residual = P.b_eq - P.A_eq * cod.solve(P.b_eq);
    w.x_.setZero(), w.z_.setZero();
    w.y_ = -residual / residual.squaredNorm();
    write_solution(1.0, 1.0);
    return false;
  }

  DenseSocpStatus run(const DenseSocpWarmStart& ws, Clock::time_point start) {
    setup();
    if (!equalities_consistent())
      return finish(DenseSocpStatus::infeasible, "primal infeasible: the equalities A_eq x = b_eq contradict each other (y_eq is the certificate)");
    if (ws.previous) warm_start(*ws.previous);
    else if (!cold_start()) return finish(DenseSocpStatus::numerical_error, "the initial KKT factorisation failed");

    const double b_norm = p > 0 ? P.b_eq.cwiseAbs().maxCoeff() : 0.0;
    const double h_norm = m > 0 ? w.h_.head(m).cwiseAbs().maxCoeff() : 0.0;
    const double g_norm = P.g.cwiseAbs().maxCoeff();
    int stalls = 0;
    bool acceptable = false;   // the current iterate meets the acceptable tolerances
    // The best iterate so far that met them (by its largest relative measure), kept in the workspace: near a
    // cone's boundary a step after such a point can throw the iterates far off again (the dual residual from
    // 1e-14 to 1e-7 on one of the test's random problems) before the trouble shows.
    bool have_best = false;
    double best_measure = std::numeric_limits<double>::infinity(), best_pres = 0, best_dres = 0, best_gap = 0, best_tau = 1;
    // Numerical trouble (a cone's scaling losing its digits near the boundary) after the iterate already met
    // the acceptable tolerances ends the solve as `acceptable` rather than numerical_error.
    auto trouble = [&](const char* message) {
      if (have_best) {   // back to the best acceptable iterate (the current one, if it is the best)
        w.x_ = w.best_x_, w.y_ = w.best_y_, w.z_.head(m) = w.best_z_.head(m), w.tau_ = best_tau;
        write_solution(1 / w.tau_, 1 / w.tau_);
        r.primal_residual = best_pres, r.dual_residual = best_dres, r.gap = best_gap;
        return finish(DenseSocpStatus::acceptable, "stopped at the acceptable tolerances: numerical trouble before the tight ones");
      }
      write_solution(1 / w.tau_, 1 / w.tau_);
      return finish(DenseSocpStatus::numerical_error, message);
    };
    Vector& x = w.x_;
    Vector& s = w.s_;
    Vector& z = w.z_;
    double& tau = w.tau_;
    double& kappa = w.kappa_;

    for (int iter = 0;; ++iter) {
      r.iterations = iter;
      // Residuals of the homogeneous embedding.
      H_mul(x, w.hx_);
      const double xhx = x.dot(w.hx_);
      w.tmp_n2_.setZero();   // A_eqᵀy + Gᵀz: the constraints' part of stationarity, also its scale below
      if (p > 0) w.tmp_n2_.noalias() += P.A_eq.transpose() * w.y_;
      Gt_mul_add(z, w.tmp_n2_);
      w.rx_ = w.hx_ + tau * P.g + w.tmp_n2_;
      if (p > 0) {
        w.ry_.noalias() = P.A_eq * x;
        w.ry_ -= tau * P.b_eq;
      }
      G_mul(x, w.rz_);
      w.rz_.head(m) += s.head(m) - tau * w.h_.head(m);
      const double bty_htz = (p > 0 ? P.b_eq.dot(w.y_) : 0.0) + w.h_.head(m).dot(z.head(m));
      const double gtx = P.g.dot(x);
      const double rtau = kappa + gtx + bty_htz + xhx / tau;

      // Convergence, on the unscaled point x/τ, s/τ, y/τ, z/τ.
      const double pres = std::max(p > 0 ? w.ry_.cwiseAbs().maxCoeff() / tau / (1 + b_norm) : 0.0,
                                   m > 0 ? w.rz_.head(m).cwiseAbs().maxCoeff() / tau / (1 + h_norm) : 0.0);
      // Relative to the largest of its terms (Clarabel's measure): with an active cone whose multiplier is large,
      // stationarity is a difference of large terms and cannot get below their rounding; relative to 1 + ‖g‖ alone
      // it stalled near 1e-6 on real RMR frames whose gap and primal residual were at 1e-15.
      const double dscale = std::max({1.0, g_norm, w.hx_.cwiseAbs().maxCoeff() / tau, w.tmp_n2_.cwiseAbs().maxCoeff() / tau});
      const double dres = w.rx_.cwiseAbs().maxCoeff() / tau / dscale;
      const double gap = s.head(m).dot(z.head(m)) / (tau * tau);
      const double pobj = (0.5 * xhx / tau + gtx) / tau, dobj = -0.5 * xhx / (tau * tau) - bty_htz / tau;
      const double gap_measure = std::max(gap, std::abs(pobj - dobj));
      r.primal_residual = pres, r.dual_residual = dres, r.gap = gap;
      acceptable = pres <= o.acceptable_feasibility && dres <= o.acceptable_feasibility &&
                   (gap_measure <= o.acceptable_gap || gap_measure <= o.acceptable_gap * std::max(1.0, std::min(std::abs(pobj), std::abs(dobj))));
      if (acceptable) {
        const double measure = std::max({pres / o.acceptable_feasibility, dres / o.acceptable_feasibility,
                                         gap_measure / (o.acceptable_gap * std::max(1.0, std::min(std::abs(pobj), std::abs(dobj))))});
        if (measure < best_measure) {
          have_best = true, best_measure = measure, best_pres = pres, best_dres = dres, best_gap = gap, best_tau = tau;
          w.best_x_ = x, w.best_y_ = w.y_, w.best_z_.head(m) = z.head(m);
        }
      }
      if (pres <= o.tolerance_feasibility && dres <= o.tolerance_feasibility &&
          (gap_measure <= o.tolerance_gap_abs || gap_measure <= o.tolerance_gap_rel * std::max(1.0, std::min(std::abs(pobj), std::abs(dobj))))) {
        write_solution(1 / tau, 1 / tau);
        r.message.clear();
        r.status = DenseSocpStatus::solved;
        return r.status;
      }
      // Certificates: primal infeasibility A_eqᵀy + Gᵀz ≈ 0 with bᵀy + hᵀz < 0; dual: Hx ≈ 0, A_eq x ≈ 0,
      // Gx + s ≈ 0 with gᵀx < 0. Only once κ has overtaken τ (the embedding's sign of a certificate).
      if (kappa > tau) {
        if (bty_htz < 0) {
          w.tmp_n_.setZero();
          if (p > 0) w.tmp_n_.noalias() += P.A_eq.transpose() * w.y_;
          Gt_mul_add(z, w.tmp_n_);
          if (w.tmp_n_.cwiseAbs().maxCoeff() <= o.tolerance_infeasibility * -bty_htz) {
            write_solution(1 / -bty_htz, 1 / tau);   // the certificate, normalised to bᵀy + hᵀz = −1
            return finish(DenseSocpStatus::infeasible, "primal infeasible: a certificate (y_eq, lambda_in, z, u_cones with b_eqᵀy + hᵀz = -1) was found");
          }
        }
        if (gtx < 0) {
          G_mul(x, w.tmp_m1_);
          w.tmp_m1_.head(m) += s.head(m);
          if (p > 0) w.dy_.noalias() = P.A_eq * x;
          const double worst = std::max({w.hx_.cwiseAbs().maxCoeff(), p > 0 ? w.dy_.cwiseAbs().maxCoeff() : 0.0,
                                         m > 0 ? w.tmp_m1_.head(m).cwiseAbs().maxCoeff() : 0.0});
          if (worst <= o.tolerance_infeasibility * -gtx) {
            write_solution(1 / tau, 1 / -gtx);
            return finish(DenseSocpStatus::dual_infeasible, "dual infeasible: the objective is unbounded below along x (normalised to gᵀx = -1)");
          }
        }
      }
      if (iter >= o.max_iterations) {
        write_solution(1 / tau, 1 / tau);
        return finish(DenseSocpStatus::max_iterations, "options.max_iterations reached; x is the last iterate");
      }
      if (std::chrono::duration<double>(Clock::now() - start).count() >= o.max_time) {
        write_solution(1 / tau, 1 / tau);
        return finish(DenseSocpStatus::time_limit, "options.max_time reached; x is the last iterate");
      }

      if (!update_scaling() || !factor()) return trouble("the KKT factorisation failed (iterate left the cone interior or the matrix is singular)");
      // The direction that the τ column of the embedding contributes: K [x1; y1; z1] = [−g; b; h].
      w.tmp_n_ = -P.g;
      kkt_failed = false;
      if (!solve_kkt(w.tmp_n_, P.b_eq, w.h_, w.x1_, w.y1_, w.x1z_, w.x1zs_)) return trouble("the KKT factorisation failed (iterate left the cone interior or the matrix is singular)");
      // c = g + 2Hx/τ: the derivative of the quadratic term xᵀHx/τ in the τ row.
      auto c_dot = [&](const Vector& dx) { return P.g.dot(dx) + 2 * w.hx_.dot(dx) / tau; };
      // The τ row's pivot −κ/τ − ξᵀHξ + cᵀx1 + bᵀy1 + hᵀz1 equals −κ/τ − ‖x1 − ξ‖²_H − ‖W z1‖² (substituting the
      // K system): the second form has no cancellation, which matters near the end where it is O(gap).
      w.tmp_n_ = w.x1_ - x / tau;
      H_mul(w.tmp_n_, w.gtz_);
      const double denom = -kappa / tau - w.tmp_n_.dot(w.gtz_) - w.x1zs_.head(m).squaredNorm();
      const double mu = (s.head(m).dot(z.head(m)) + tau * kappa) / (degree + 1);

      // One Newton direction for residual scale `keep` (1: affine, 1 − σ: combined) and complementarity target ds, dkappa.
      double dtau = 0, dkappa = 0;
      auto direction = [&](double keep, const Vector& ds_target, double dk_target) {
        jordan_divide(w.lambda_, ds_target, w.tmp_m1_);                 // λ \ d_s
        apply_W(w.tmp_m1_, w.tmp_m2_, false);                           // W (λ \ d_s)
        w.tmp_m2_.head(m) -= keep * w.rz_.head(m);                      // −d_z + W(λ\d_s)
        w.tmp_n_ = -keep * w.rx_;
        w.dy_ = -keep * w.ry_;
        solve_kkt(w.tmp_n_, w.dy_, w.tmp_m2_, w.x2_, w.y2_, w.x2z_, w.x2zs_);
        dtau = (-keep * rtau + dk_target / tau - c_dot(w.x2_) - (p > 0 ? P.b_eq.dot(w.y2_) : 0.0) - w.h_.head(m).dot(w.x2z_.head(m))) / denom;
        w.dx_ = w.x2_ + dtau * w.x1_;
        if (p > 0) w.dy_ = w.y2_ + dtau * w.y1_;
        w.dz_.head(m) = w.x2z_.head(m) + dtau * w.x1z_.head(m);
        // Δs from the linearised constraint G Δx + Δs − h Δτ = −d_z rather than from the complementarity row
        // (Δs = −W(λ\d_s + WΔz), equal in exact arithmetic): W loses digits as a cone nears its boundary, and
        // this way the primal residual still shrinks by exactly 1 − α·keep, the complementarity absorbing the error.
        G_mul(w.dx_, w.ds_);
        w.ds_.head(m) = dtau * w.h_.head(m) - keep * w.rz_.head(m) - w.ds_.head(m);
        dkappa = -(dk_target + kappa * dtau) / tau;
      };
      auto step_length = [&](double cap) {
        double a = std::min(max_step(s, w.ds_, cap), max_step(z, w.dz_, cap));
        if (dtau < 0) a = std::min(a, -tau / dtau);
        if (dkappa < 0) a = std::min(a, -kappa / dkappa);
        return a;
      };

      // Predictor (affine scaling).
      jordan_product(w.lambda_, w.lambda_, w.tmp_m3_);
      w.dsa_.head(m) = w.tmp_m3_.head(m);   // d_s = λ∘λ (kept: the corrector adds to it)
      direction(1.0, w.dsa_, tau * kappa);
      const double alpha_aff = step_length(1.0);
      const double sigma = std::pow(1 - alpha_aff, 3);
      // Corrector: d_s = λ∘λ + (W⁻¹Δs_a)∘(WΔz_a) − σμe, d_κ = τκ + Δτ_aΔκ_a − σμ.
      apply_W(w.ds_, w.tmp_m1_, true);
      apply_W(w.dz_, w.tmp_m2_, false);
      jordan_product(w.tmp_m1_, w.tmp_m2_, w.dza_);
      w.dsa_.head(m) += w.dza_.head(m);
      add_identity(w.dsa_, -sigma * mu);
      const double dk_comb = tau * kappa + dtau * dkappa - sigma * mu;
      direction(1 - sigma, w.dsa_, dk_comb);
      if (kkt_failed) return trouble("the KKT factorisation failed (iterate left the cone interior or the matrix is singular)");
      const double alpha = o.step_fraction * step_length(1.0 / o.step_fraction);
      const double a = std::min(alpha, 1.0);
      if (!(a > o.min_step)) {
        if (++stalls >= 2) return trouble("the iterates stalled: two steps in a row shorter than options.min_step");
      } else {
        stalls = 0;
      }
      x += a * w.dx_;
      if (p > 0) w.y_ += a * w.dy_;
      s.head(m) += a * w.ds_.head(m);
      z.head(m) += a * w.dz_.head(m);
      tau += a * dtau;
      kappa += a * dkappa;
      if (!std::isfinite(tau + kappa + x.sum() + s.head(m).sum() + z.head(m).sum()) || !(tau > 0)) {
        w.x_.setZero(), w.y_.setZero(), w.z_.setZero();
        write_solution(1.0, 1.0);
        return finish(DenseSocpStatus::numerical_error, "a non-finite iterate: the problem is badly scaled");
      }
    }
  }
};

DenseSocpStatus solve_dense_socp(const DenseSocpProblem& problem, DenseSocpWorkspace& workspace, DenseSocpResult& result,
                                 const DenseSocpOptions& options, const DenseSocpWarmStart& warm_start) {
  const auto start = DenseSocpSolverAccess::Clock::now();
  DenseSocpSolverAccess solver(problem, workspace, result, options);
  result.iterations = 0;
  if (!solver.validate(warm_start)) {
    result.solve_time = std::chrono::duration<double>(DenseSocpSolverAccess::Clock::now() - start).count();
    return result.status;
  }
  solver.run(warm_start, start);
  // A warm start that went wrong (stalled, or ran out of iterations) gets one cold start within what is left
  // of the time limit: a bad start must not cost the frame. The iterations of both count.
  if (warm_start.previous && (result.status == DenseSocpStatus::numerical_error || result.status == DenseSocpStatus::max_iterations)) {
    const int warm_iterations = result.iterations;
    solver.run({}, start);
    result.iterations += warm_iterations;
  }
  result.solve_time = std::chrono::duration<double>(DenseSocpSolverAccess::Clock::now() - start).count();
  return result.status;
}

}  // namespace cuffwatch::opt
