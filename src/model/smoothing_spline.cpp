#include "cuffwatch/model/smoothing_spline.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include <Eigen/Dense>
#include <Eigen/SparseCore>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseLU>

#include "cuffwatch/model/osim_reader.hpp"

// Two steps, each well conditioned for any smoothing parameter:
//  1. The smoothed values s(x_i) (only when p > 0). The jumps a_i of s^(2m-1) at the knots are orthogonal to the
//     polynomials of degree < m, so a = D^T c with D the m-th divided differences (rows scaled by
//     (x_{j+m} - x_j)/m); then s^(m) = (-1)^m/m! sum c_j N_j (N_j the B-spline of degree m-1 on x_j..x_{j+m}),
//     the penalty is c^T G c/(m!)^2 with G the B-splines' Gram matrix, and the optimality condition
//     y - s = (-1)^m p a becomes the banded symmetric positive definite system
//         (G/(m!)^2 + p D D^T) c = (-1)^m D y,   s = y - (-1)^m p D^T c
//     (Reinsch's scheme, generalised to any m). G is integrated exactly by Gauss-Legendre quadrature.
//  2. The spline itself: the natural interpolating spline through those values (a smoothing spline interpolates
//     its own values). Posed in Hermite form: the unknowns are the value and derivatives of order < m at every
//     knot (scaled by H^k, H the mean spacing), which fix each interval's polynomial of degree 2m-1 and make s
//     C^(m-1) by construction; the equations are continuity of the derivatives of order m..2m-2 at inner knots and
//     their vanishing at the end knots (the natural conditions). A sparse banded system, solved with pivoting.

namespace cuffwatch::model {

namespace {

constexpr int kMaxOrder = 8;   // 2m for degree 7
using Small = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxOrder, kMaxOrder>;
using SmallRow = Eigen::Matrix<double, 1, Eigen::Dynamic, Eigen::RowMajor, 1, kMaxOrder>;

double factorial(int k) {
  double f = 1.0;
  for (int i = 2; i <= k; ++i) f *= i;
  return f;
}
// The factor r!/(r-k)! that the k-th derivative brings to u^r.
double falling(int r, int k) {
  double f = 1.0;
  for (int i = 0; i < k; ++i) f *= r - i;
  return f;
}

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

// The map from an interval's Hermite data [z_i; z_{i+1}] (z_k = H^k s^(k) at the knot, k < m) to its power
// coefficients e_r of s = sum e_r u^r, u in [0, 1]. rho = h/H.
Small interval_map(int m, double rho, const Small& a_inverse) {
  Small l = Small::Zero(2 * m, 2 * m);
  for (int k = 0; k < m; ++k) l(k, k) = std::pow(rho, k) / factorial(k);
  // The top coefficients match the right end: sum_{r>=m} e_r r!/(r-k)! = rho^k z_{i+1,k} - sum_{r<m} ...
  Small b = Small::Zero(m, 2 * m);
  for (int k = 0; k < m; ++k) {
    for (int r = k; r < m; ++r) b(k, r) = -std::pow(rho, r) / factorial(r - k);
    b(k, m + k) = std::pow(rho, k);
  }
  l.bottomRows(m) = a_inverse * b;
  return l;
}

// Gauss-Legendre nodes on [0, 1] and weights, exact for polynomials of degree 2m-1 (the Gram integrands have
// degree 2m-2).
void gauss_legendre(int m, double* node, double* weight) {
  static const double r3 = std::sqrt(3.0 / 5.0);
  switch (m) {
    case 1: node[0] = 0.0, weight[0] = 2.0; break;
    case 2: node[0] = -1.0 / std::sqrt(3.0), node[1] = -node[0], weight[0] = weight[1] = 1.0; break;
    case 3: node[0] = -r3, node[1] = 0.0, node[2] = r3, weight[0] = weight[2] = 5.0 / 9.0, weight[1] = 8.0 / 9.0; break;
    default: {
      const double a = std::sqrt(3.0 / 7.0 - 2.0 / 7.0 * std::sqrt(6.0 / 5.0)), b = std::sqrt(3.0 / 7.0 + 2.0 / 7.0 * std::sqrt(6.0 / 5.0));
      const double wa = (18.0 + std::sqrt(30.0)) / 36.0, wb = (18.0 - std::sqrt(30.0)) / 36.0;
      node[0] = -b, node[1] = -a, node[2] = a, node[3] = b, weight[0] = weight[3] = wb, weight[1] = weight[2] = wa;
    }
  }
  for (int i = 0; i < m; ++i) node[i] = 0.5 * (node[i] + 1.0), weight[i] *= 0.5;
}

// The B-spline of degree m-1 on the knots x[j..j+m] at t (Cox-de Boor), partition-of-unity normalisation.
double bspline(std::span<const double> x, int j, int m, double t) {
  double v[kMaxOrder];
  for (int r = 0; r < m; ++r) v[r] = (x[j + r] <= t && t < x[j + r + 1]) ? 1.0 : 0.0;
  for (int k = 2; k <= m; ++k)
    for (int r = 0; r + k <= m; ++r) {
      const int i = j + r;
      v[r] = (t - x[i]) / (x[i + k - 1] - x[i]) * v[r] + (x[i + k] - t) / (x[i + k] - x[i + 1]) * v[r + 1];
    }
  return v[0];
}

// Step 1 of the fit: s(x_i) of the smoothing spline, from the banded SPD system (G/(m!)^2 + p D D^T) c = (-1)^m D y.
std::vector<double> smoothed_values(std::span<const double> x, std::span<const double> y, int m, double p) {
  const int n = static_cast<int>(x.size());
  const int nc = n - m;   // one coefficient per window x[j..j+m]
  const double sign = m % 2 == 0 ? 1.0 : -1.0;
  // Scaled divided differences: D(j, j+r) = ((x_{j+m} - x_j)/m) / prod_{s != r} (x_{j+r} - x_{j+s}).
  Eigen::MatrixXd d(nc, m + 1);
  for (int j = 0; j < nc; ++j)
    for (int r = 0; r <= m; ++r) {
      double prod = 1.0;
      for (int q = 0; q <= m; ++q)
        if (q != r) prod *= x[j + r] - x[j + q];
      d(j, r) = (x[j + m] - x[j]) / m / prod;
    }
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(static_cast<std::size_t>(nc) * static_cast<std::size_t>(2 * m + 1));
  // p D D^T: windows j and l overlap when |j - l| <= m.
  for (int j = 0; j < nc; ++j)
    for (int l = std::max(0, j - m); l <= std::min(nc - 1, j + m); ++l) {
      double sum = 0.0;
      for (int i = std::max(j, l); i <= std::min(j, l) + m; ++i) sum += d(j, i - j) * d(l, i - l);
      t.emplace_back(j, l, p * sum);
    }
  // G/(m!)^2, G_jl = integral N_j N_l, interval by interval: on [x_i, x_i+1] the B-splines j = i-m+1 .. i live.
  double node[4], weight[4];
  gauss_legendre(m, node, weight);
  const double scale = 1.0 / (factorial(m) * factorial(m));
  double b[kMaxOrder];
  for (int i = 0; i + 1 < n; ++i) {
    const int j0 = std::max(0, i - m + 1), j1 = std::min(i, nc - 1);
    if (j0 > j1) continue;
    const double h = x[i + 1] - x[i];
    for (int g = 0; g < m; ++g) {
      const double tg = x[i] + node[g] * h;
      for (int j = j0; j <= j1; ++j) b[j - j0] = bspline(x, j, m, tg);
      for (int j = j0; j <= j1; ++j)
        for (int l = j0; l <= j1; ++l) t.emplace_back(j, l, scale * weight[g] * h * b[j - j0] * b[l - j0]);
    }
  }
  Eigen::SparseMatrix<double> system(nc, nc);
  system.setFromTriplets(t.begin(), t.end());
  Eigen::VectorXd rhs(nc);
  for (int j = 0; j < nc; ++j) {
    double sum = 0.0;
    for (int r = 0; r <= m; ++r) sum += d(j, r) * y[j + r];
    rhs(j) = sign * sum;
  }
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(system);
  const Eigen::VectorXd c = ldlt.solve(rhs);
  if (ldlt.info() != Eigen::Success || !c.allFinite())
    throw ModelError("smoothing spline: the smoothing system could not be solved (" + std::to_string(n) + " samples)");
  std::vector<double> s(y.begin(), y.end());
  for (int j = 0; j < nc; ++j)
    for (int r = 0; r <= m; ++r) s[static_cast<std::size_t>(j + r)] -= sign * p * d(j, r) * c(j);
  return s;
}

}  // namespace

SmoothingSpline::SmoothingSpline(std::span<const double> x, std::span<const double> y, int degree, double smoothing)
    : m_((degree + 1) / 2), p_(smoothing) {
  const std::string where = "smoothing spline";
  if (degree != 1 && degree != 3 && degree != 5 && degree != 7)
    throw ModelError(where + ": degree " + std::to_string(degree) + " is not one of 1, 3, 5, 7 (GCVSPL's odd degrees)");
  if (!(std::isfinite(smoothing) && smoothing >= 0.0))
    throw ModelError(where + ": smoothing parameter " + num(smoothing) + " must be finite and >= 0");
  const int m = m_;
  const auto n = static_cast<int>(x.size());
  if (y.size() != x.size())
    throw ModelError(where + ": " + std::to_string(x.size()) + " times but " + std::to_string(y.size()) + " values");
  if (n < 2 * m)
    throw ModelError(where + ": " + std::to_string(n) + " samples; degree " + std::to_string(degree) + " needs at least " +
                     std::to_string(2 * m));
  for (int i = 0; i < n; ++i) {
    if (!std::isfinite(x[i])) throw ModelError(where + ": time[" + std::to_string(i) + "] is not a finite number");
    if (!std::isfinite(y[i]))
      throw ModelError(where + ": value[" + std::to_string(i) + "] at t = " + num(x[i]) + " is not a finite number");
    if (i > 0 && !(x[i] > x[i - 1]))
      throw ModelError(where + ": time[" + std::to_string(i) + "] = " + num(x[i]) + " does not follow time[" +
                       std::to_string(i - 1) + "] = " + num(x[i - 1]) + " (times must increase strictly)");
  }
  x_.assign(x.begin(), x.end());

  const double big_h = (x[n - 1] - x[0]) / (n - 1);
  Small a = Small::Zero(m, m);
  for (int k = 0; k < m; ++k)
    for (int j = 0; j < m; ++j) a(k, j) = falling(m + j, k);
  const Small a_inverse = a.inverse();

  // Step 1: the values the spline takes at the knots.
  const std::vector<double> values = p_ > 0.0 ? smoothed_values(x, y, m, p_) : std::vector<double>(y.begin(), y.end());

  // Step 2: the natural interpolating spline through them.
  const int size = m * n;
  std::vector<Eigen::Triplet<double>> triplets;
  triplets.reserve(static_cast<std::size_t>(n) * static_cast<std::size_t>(4 * m * m + 1));
  // Rows of knot j: j*m fixes the value, j*m + (k - m + 1) is the continuity (or, at an end, the vanishing) of
  // s^(k), k = m..2m-2.
  std::vector<Small> maps(static_cast<std::size_t>(n - 1));
  for (int i = 0; i + 1 < n; ++i) {
    const double rho = (x[i + 1] - x[i]) / big_h;
    maps[static_cast<std::size_t>(i)] = interval_map(m, rho, a_inverse);
    const Small& l = maps[static_cast<std::size_t>(i)];
    for (int k = m; k < 2 * m - 1; ++k) {
      // H^k s^(k) at the interval's left end (just right of knot i) and right end (just left of knot i+1).
      SmallRow at_left = SmallRow::Zero(2 * m), at_right = SmallRow::Zero(2 * m);
      at_left(k) = factorial(k) / std::pow(rho, k);
      for (int r = k; r < 2 * m; ++r) at_right(r) = falling(r, k) / std::pow(rho, k);
      const SmallRow g_left = at_left * l, g_right = at_right * l;
      for (int col = 0; col < 2 * m; ++col) {
        const int unknown = i * m + col;   // columns of z_i then z_{i+1}: consecutive in the global vector
        if (g_left(col) != 0.0) triplets.emplace_back(i * m + (k - m + 1), unknown, g_left(col));
        if (g_right(col) != 0.0) triplets.emplace_back((i + 1) * m + (k - m + 1), unknown, -g_right(col));
      }
    }
  }
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(size);
  for (int j = 0; j < n; ++j) {
    triplets.emplace_back(j * m, j * m, 1.0);
    rhs(j * m) = values[static_cast<std::size_t>(j)];
  }
  Eigen::SparseMatrix<double> system(size, size);
  system.setFromTriplets(triplets.begin(), triplets.end());
  Eigen::SparseLU<Eigen::SparseMatrix<double>, Eigen::COLAMDOrdering<int>> lu;
  lu.compute(system);
  if (lu.info() != Eigen::Success)
    throw ModelError(where + ": the spline system is singular (" + std::to_string(n) + " samples from t = " + num(x[0]) + ")");
  const Eigen::VectorXd z = lu.solve(rhs);
  if (lu.info() != Eigen::Success || !z.allFinite())
    throw ModelError(where + ": solving the spline system failed (" + std::to_string(n) + " samples from t = " + num(x[0]) + ")");

  coef_.resize(static_cast<std::size_t>((n - 1) * 2 * m));
  for (int i = 0; i + 1 < n; ++i) {
    const Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxOrder, 1> e = maps[static_cast<std::size_t>(i)] * z.segment(i * m, 2 * m);
    for (int r = 0; r < 2 * m; ++r) coef_[static_cast<std::size_t>(i * 2 * m + r)] = e(r);
  }
  left_.resize(static_cast<std::size_t>(m));
  right_.resize(static_cast<std::size_t>(m));
  for (int k = 0; k < m; ++k) {
    left_[static_cast<std::size_t>(k)] = z(k) / std::pow(big_h, k);
    right_[static_cast<std::size_t>(k)] = z((n - 1) * m + k) / std::pow(big_h, k);
  }
}

double SmoothingSpline::derivative(double t, int order) const {
  if (order < 0) throw ModelError("smoothing spline: derivative order " + std::to_string(order) + " is negative");
  const int m = m_;
  if (order >= 2 * m) return 0.0;
  const std::size_t n = x_.size();
  if (t < x_.front() || t > x_.back()) {
    // Beyond the ends the natural spline is the polynomial of degree m-1 that continues it.
    if (order >= m) return 0.0;
    const bool before = t < x_.front();
    const std::vector<double>& d = before ? left_ : right_;
    const double dt = t - (before ? x_.front() : x_.back());
    double sum = 0.0;
    for (int k = m - 1; k >= order; --k) sum = sum * dt / (k + 1 - order) + d[static_cast<std::size_t>(k)];
    return sum;
  }
  const auto upper = std::upper_bound(x_.begin(), x_.end(), t);
  std::size_t i = static_cast<std::size_t>(upper - x_.begin());
  i = i == 0 ? 0 : std::min(i - 1, n - 2);
  const double h = x_[i + 1] - x_[i];
  const double u = (t - x_[i]) / h;
  const double* e = &coef_[i * static_cast<std::size_t>(2 * m)];
  double sum = 0.0;
  for (int r = 2 * m - 1; r >= order; --r) sum = sum * u + e[r] * falling(r, order);
  return sum / std::pow(h, order);
}

}  // namespace cuffwatch::model
