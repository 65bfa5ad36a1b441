#include "cuffwatch/maps/gaussian_fit.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include <ceres/ceres.h>

#include "cuffwatch/common/error.hpp"

namespace cuffwatch::maps {

namespace {

constexpr int params_per_component = 5;   // A, x0, y0, sx, sy; the offset is the last parameter

// Evaluations share this: one exp per component, then whatever derivatives were asked for.
double evaluate_sum(const std::vector<GaussianComponent>& g, double offset, double pe_deg, double se_deg,
                    Eigen::Vector2d* gradient, Eigen::Matrix2d* hessian) {
  const double x = pe_deg / fit_pe_scale_deg, y = se_deg / fit_se_scale_deg;
  double v = offset, gx = 0, gy = 0, hxx = 0, hxy = 0, hyy = 0;
  for (const GaussianComponent& c : g) {
    const double u = (x - c.x0) / c.sx, w = (y - c.y0) / c.sy;
    const double e = c.A * std::exp(-0.5 * (u * u + w * w));
    v += e;
    if (gradient || hessian) {
      const double du = u / c.sx, dw = w / c.sy;   // −∂ exponent / ∂x, ∂y
      gx -= e * du;
      gy -= e * dw;
      if (hessian) {
        hxx += e * (du * du - 1.0 / (c.sx * c.sx));
        hxy += e * du * dw;
        hyy += e * (dw * dw - 1.0 / (c.sy * c.sy));
      }
    }
  }
  if (gradient) *gradient = {gx / fit_pe_scale_deg, gy / fit_se_scale_deg};
  if (hessian) {
    const double cxy = hxy / (fit_pe_scale_deg * fit_se_scale_deg);
    *hessian << hxx / (fit_pe_scale_deg * fit_pe_scale_deg), cxy, cxy, hyy / (fit_se_scale_deg * fit_se_scale_deg);
  }
  return v;
}

// All residuals (fit − data) of a slice in one cost function with the analytic Jacobian: one parameter block
// [A, x0, y0, sx, sy]×K + [offset].
//
// Each component is separable on the grid: exp(−u²/2 − w²/2) = exp(−u²/2)·exp(−w²/2) with u depending on the PE
// node alone and w on the SE node alone. So an evaluation takes K·(45 + 36) exps, not K·1,620, and the Jacobian's
// per-node divisions become per-axis tables; each node then costs a few multiplications per component. The
// product differs from the exp of the sum by an ulp or two: the passive cuff map's fits moved by < 1e-12 pp.
class SliceCost final : public ceres::CostFunction {
 public:
  SliceCost(const MapSlice& s, int K)
      : s_(s), K_(K), pe_(static_cast<std::size_t>(K) * s.pe_count), se_(static_cast<std::size_t>(K) * s.se_count) {
    set_num_residuals(s.pe_count * s.se_count);
    mutable_parameter_block_sizes()->push_back(params_per_component * K + 1);
    x_.reserve(static_cast<std::size_t>(s.pe_count));
    y_.reserve(static_cast<std::size_t>(s.se_count));
    for (int i = 0; i < s.pe_count; ++i) x_.push_back(s.pe_deg(i) / fit_pe_scale_deg);
    for (int j = 0; j < s.se_count; ++j) y_.push_back(s.se_deg(j) / fit_se_scale_deg);
  }

  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    const double* p = parameters[0];
    const int n = params_per_component * K_ + 1;
    const int P = s_.pe_count, S = s_.se_count;
    for (int k = 0; k < K_; ++k) {
      const double* c = p + params_per_component * k;
      fill_axis(x_, c[1], c[3], &pe_[static_cast<std::size_t>(k) * P]);
      fill_axis(y_, c[2], c[4], &se_[static_cast<std::size_t>(k) * S]);
    }
    double* J = jacobians ? jacobians[0] : nullptr;
    for (int i = 0; i < P; ++i)
      for (int j = 0; j < S; ++j) {
        const int r = i * S + j;
        double v = p[n - 1];
        double* row = J ? J + static_cast<std::size_t>(r) * n : nullptr;
        for (int k = 0; k < K_; ++k) {
          const Factor& fx = pe_[static_cast<std::size_t>(k) * P + i];
          const Factor& fy = se_[static_cast<std::size_t>(k) * S + j];
          const double e = fx.e * fy.e;
          const double ae = p[params_per_component * k] * e;
          v += ae;
          if (row) {
            double* jr = row + params_per_component * k;
            jr[0] = e;
            jr[1] = ae * fx.d_centre;
            jr[2] = ae * fy.d_centre;
            jr[3] = ae * fx.d_sigma;
            jr[4] = ae * fy.d_sigma;
          }
        }
        if (row) row[n - 1] = 1.0;
        residuals[r] = v - s_.values[static_cast<std::size_t>(r)];
      }
    return true;
  }

 private:
  // One component's factor at one node of one axis: exp(−u²/2) and the logarithmic derivatives of the
  // component's value by its centre (u/σ) and width (u²/σ), u = (t − t0)/σ.
  struct Factor {
    double e, d_centre, d_sigma;
  };

  static void fill_axis(const std::vector<double>& t, double t0, double sigma, Factor* out) {
    for (std::size_t i = 0; i < t.size(); ++i) {
      const double u = (t[i] - t0) / sigma;
      out[i] = {std::exp(-0.5 * u * u), u / sigma, u * u / sigma};
    }
  }

  const MapSlice& s_;
  int K_;
  std::vector<double> x_, y_;   // the nodes on the normalised axes
  // Scratch of Evaluate, [component][node]. Ceres evaluates this cost from one thread (num_threads = 1 and one
  // residual block per problem), and each solve has its own cost, so the tables need no lock.
  mutable std::vector<Factor> pe_, se_;
};

std::vector<double> pack(const std::vector<GaussianComponent>& g, double offset) {
  std::vector<double> p;
  p.reserve(g.size() * params_per_component + 1);
  for (const auto& c : g) p.insert(p.end(), {c.A, c.x0, c.y0, c.sx, c.sy});
  p.push_back(offset);
  return p;
}

SliceFit unpack(const std::vector<double>& p, int K) {
  SliceFit f;
  for (int k = 0; k < K; ++k) {
    const double* c = p.data() + params_per_component * k;
    f.g.push_back({c[0], c[1], c[2], c[3], c[4]});
  }
  f.offset = p.back();
  return f;
}

void measure(SliceFit& f, const MapSlice& s) {
  double sum2 = 0, worst = 0;
  for (int i = 0; i < s.pe_count; ++i)
    for (int j = 0; j < s.se_count; ++j) {
      const double e = f.value(s.pe_deg(i), s.se_deg(j)) - s.at(i, j);
      sum2 += e * e;
      worst = std::max(worst, std::abs(e));
    }
  f.rmse_pp = std::sqrt(sum2 / static_cast<double>(s.values.size()));
  f.max_abs_pp = worst;
}

struct Box {
  double x_lo, x_hi, y_lo, y_hi;
};

Box box_of(const MapSlice& s, const GaussianFitOptions& o) {
  const double a = s.pe_deg(0) / fit_pe_scale_deg, b = s.pe_deg(s.pe_count - 1) / fit_pe_scale_deg;
  const double c = s.se_deg(0) / fit_se_scale_deg, d = s.se_deg(s.se_count - 1) / fit_se_scale_deg;
  return {std::min(a, b) - o.centre_margin, std::max(a, b) + o.centre_margin, std::min(c, d) - o.centre_margin,
          std::max(c, d) + o.centre_margin};
}

// A starting point may come from anywhere (a neighbour's fit, a greedy guess): move it inside the bounds.
void clamp_into_bounds(std::vector<GaussianComponent>& g, const Box& box, const GaussianFitOptions& o) {
  for (auto& c : g) {
    c.A = std::clamp(c.A, -o.amplitude_bound, o.amplitude_bound);
    c.x0 = std::clamp(c.x0, box.x_lo, box.x_hi);
    c.y0 = std::clamp(c.y0, box.y_lo, box.y_hi);
    c.sx = std::clamp(c.sx, o.sigma_min, o.sigma_max);
    c.sy = std::clamp(c.sy, o.sigma_min, o.sigma_max);
  }
}

SliceFit solve(const MapSlice& s, std::vector<GaussianComponent> g, double offset, const GaussianFitOptions& o) {
  const int K = static_cast<int>(g.size());
  const Box box = box_of(s, o);
  clamp_into_bounds(g, box, o);
  std::vector<double> p = pack(g, offset);
  ceres::Problem::Options problem_options;
  problem_options.cost_function_ownership = ceres::TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  problem.AddResidualBlock(new SliceCost(s, K), nullptr, p.data());
  for (int k = 0; k < K; ++k) {
    const int b = params_per_component * k;
    const double lo[] = {-o.amplitude_bound, box.x_lo, box.y_lo, o.sigma_min, o.sigma_min};
    const double hi[] = {o.amplitude_bound, box.x_hi, box.y_hi, o.sigma_max, o.sigma_max};
    for (int q = 0; q < params_per_component; ++q) {
      problem.SetParameterLowerBound(p.data(), b + q, lo[q]);
      problem.SetParameterUpperBound(p.data(), b + q, hi[q]);
    }
  }
  ceres::Solver::Options so;
  // The normal equations: J'J is only (5K + 1)² (16 × 16 at K = 3) and takes m·n²/2 multiply-adds to form, where
  // dense QR factors the whole 1,620 × n Jacobian (2·m·n²) at every step. The Jacobian is Jacobi-scaled (Ceres'
  // default) and conditioned well enough here: on the passive cuff map every slice's fit equals QR's to 1e-12 pp
  // with the same iterations; with the separable exp above that fit takes 2.3 × less CPU (docs/maps.md).
  so.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;
  so.max_num_iterations = o.max_iterations;
  so.max_solver_time_in_seconds = o.max_seconds_per_solve;
  so.function_tolerance = o.function_tolerance;
  so.gradient_tolerance = o.gradient_tolerance;
  so.parameter_tolerance = o.parameter_tolerance;
  so.num_threads = 1;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  SliceFit f = unpack(p, K);
  f.iterations = static_cast<int>(summary.iterations.size());
  f.converged = summary.termination_type == ceres::CONVERGENCE;
  measure(f, s);
  return f;
}

double median_of(std::vector<double> v) {
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

// The half-maximum extent of the residual around node (i, j) along PE (di = 1) or SE (dj = 1), as a σ on the
// normalised axis: the half-width at half maximum of a Gaussian is σ·√(2 ln 2).
double half_max_sigma(const std::vector<double>& r, const MapSlice& s, int i, int j, int di, int dj, double step_norm,
                      double fallback) {
  const double peak = r[static_cast<std::size_t>(i) * s.se_count + j];
  auto above_half = [&](int a, int b) {
    if (a < 0 || b < 0 || a >= s.pe_count || b >= s.se_count) return false;
    const double v = r[static_cast<std::size_t>(a) * s.se_count + b];
    return v * peak > 0 && std::abs(v) >= 0.5 * std::abs(peak);
  };
  int up = 0, down = 0;
  while (above_half(i + di * (up + 1), j + dj * (up + 1))) ++up;
  while (above_half(i - di * (down + 1), j - dj * (down + 1))) ++down;
  if (up + down == 0) return fallback;
  // A run cut by the slice's edge says only that side's half-width; use the longer side.
  const double half_width = (std::max(up, down) + 0.5) * step_norm;
  return half_width / std::sqrt(2.0 * std::log(2.0));
}

SliceFit greedy_fit(const MapSlice& s, int K, const GaussianFitOptions& o) {
  double offset = median_of(s.values);
  std::vector<GaussianComponent> g;
  SliceFit f;
  std::vector<double> r(s.values.size());
  for (int k = 0; k < K; ++k) {
    std::size_t best = 0;
    for (int i = 0; i < s.pe_count; ++i)
      for (int j = 0; j < s.se_count; ++j) {
        const std::size_t idx = static_cast<std::size_t>(i) * s.se_count + j;
        r[idx] = s.values[idx] - evaluate_sum(g, offset, s.pe_deg(i), s.se_deg(j), nullptr, nullptr);
        if (std::abs(r[idx]) > std::abs(r[best])) best = idx;
      }
    const int i = static_cast<int>(best / s.se_count), j = static_cast<int>(best % s.se_count);
    GaussianComponent c;
    c.A = r[best];
    c.x0 = s.pe_deg(i) / fit_pe_scale_deg;
    c.y0 = s.se_deg(j) / fit_se_scale_deg;
    c.sx = half_max_sigma(r, s, i, j, 1, 0, std::abs(s.pe_step_deg) / fit_pe_scale_deg, o.initial_sigma);
    c.sy = half_max_sigma(r, s, i, j, 0, 1, std::abs(s.se_step_deg) / fit_se_scale_deg, o.initial_sigma);
    if (c.A == 0) c.A = 1e-6;   // an exact fit already: a zero amplitude would make the widths unidentifiable
    g.push_back(c);
    f = solve(s, g, offset, o);
    g = f.g;
    offset = f.offset;
  }
  return f;
}

void check_k(int K) {
  if (K < 1)
    throw common::invalid_field("K", "Gaussian fit: the number of components K must be >= 1 (got " + std::to_string(K) + ")");
}

}  // namespace

double SliceFit::value(double pe_deg, double se_deg) const { return evaluate_sum(g, offset, pe_deg, se_deg, nullptr, nullptr); }

Eigen::Vector2d SliceFit::gradient(double pe_deg, double se_deg) const {
  Eigen::Vector2d d;
  evaluate_sum(g, offset, pe_deg, se_deg, &d, nullptr);
  return d;
}

Eigen::Matrix2d SliceFit::hessian(double pe_deg, double se_deg) const {
  Eigen::Matrix2d h;
  evaluate_sum(g, offset, pe_deg, se_deg, nullptr, &h);
  return h;
}

double SliceFit::evaluate(double pe_deg, double se_deg, Eigen::Vector2d* grad, Eigen::Matrix2d* hess) const {
  return evaluate_sum(g, offset, pe_deg, se_deg, grad, hess);
}

void validate(const GaussianFitOptions& o) {
  auto bad = [](const char* field, const std::string& why) {
    return common::invalid_field(std::string("gaussian_fit.") + field, std::string("Gaussian fit option ") + field + " " + why);
  };
  if (!(o.amplitude_bound > 0)) throw bad("amplitude_bound", "must be > 0");
  if (!(o.sigma_min > 0) || !(o.sigma_max > o.sigma_min) || !std::isfinite(o.sigma_max))
    throw bad("sigma_min", "must satisfy 0 < sigma_min < sigma_max < inf");
  if (!(o.centre_margin >= 0) || !std::isfinite(o.centre_margin)) throw bad("centre_margin", "must be finite and >= 0");
  if (o.max_iterations < 1) throw bad("max_iterations", "must be >= 1");
  if (!(o.max_seconds_per_solve > 0)) throw bad("max_seconds_per_solve", "must be > 0");
  if (!(o.initial_sigma > 0)) throw bad("initial_sigma", "must be > 0");
}

SliceFit fit_slice(const MapSlice& slice, int K, const GaussianFitOptions& options, const SliceFit* warm_start) {
  check_k(K);
  validate(options);
  validate_slice(slice, "Gaussian fit slice");
  SliceFit best = greedy_fit(slice, K, options);
  if (warm_start && static_cast<int>(warm_start->g.size()) == K) {
    SliceFit warm = solve(slice, warm_start->g, warm_start->offset, options);
    if (warm.rmse_pp < best.rmse_pp) best = std::move(warm);
  }
  return best;
}

SliceFit refit_slice(const MapSlice& slice, const SliceFit& start, const GaussianFitOptions& options) {
  check_k(static_cast<int>(start.g.size()));
  validate(options);
  validate_slice(slice, "Gaussian fit slice");
  return solve(slice, start.g, start.offset, options);
}

KChoice choose_k(const ScalarMap& map, double max_rmse_pp, int k_max, const GaussianFitOptions& options) {
  if (!(max_rmse_pp > 0)) throw common::invalid_field("max_rmse_pp", "choose_k: the RMSE target must be > 0");
  check_k(k_max);
  KChoice c;
  for (int K = 1; K <= k_max; ++K) {
    c.fit = fit_map(map, K, options);
    c.max_rmse_by_k.push_back(c.fit.max_rmse_pp());
    if (c.max_rmse_by_k.back() <= max_rmse_pp) {
      c.K = K;
      break;
    }
  }
  return c;
}

}  // namespace cuffwatch::maps
