#pragma once
/// \file fused_kernels.hpp
/// Tile kernels of the soft histogram (paper eq. 4–5): up to `tile_size` samples × m bins at a
/// time, in a per-thread workspace of O(m) doubles, never an n×m buffer. All exponentials go
/// through detail::vexp in batches of (samples in the tile) × m arguments.
///
/// Layout: bin-major, element (j, t) at j·cnt + t, so every per-bin loop runs over contiguous
/// samples. Everything is computed in double (inputs are converted on load).

#include <algorithm>
#include <cstddef>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/vector_math.hpp"

namespace sedloss::detail {

/// Scratch of one thread: three m × tile_size arrays plus per-sample scalars.
struct tile_workspace {
  explicit tile_workspace(std::size_t bins)
      : m(bins), weight(bins * tile_size), prob(bins * tile_size), scratch(bins * tile_size) {}
  std::size_t m;
  std::vector<double> weight;   ///< w_jt = λ1·exp(−(C_j − x_t)²/λ2)
  std::vector<double> prob;     ///< p_jt = softmax_j(w_jt)
  std::vector<double> scratch;  ///< exponent arguments / backward terms
  double sample_max[tile_size];
  double sample_sum[tile_size];
};

/// Fills ws.weight and ws.prob for samples x[0, cnt), cnt ≤ tile_size.
inline void soft_assign_tile(const double* x, std::size_t cnt, const double* centres,
                             double lambda1, double lambda2, tile_workspace& ws) {
  const std::size_t m = ws.m;
  double* w = ws.weight.data();
  double* p = ws.prob.data();
  double* a = ws.scratch.data();
  const double inv_lambda2 = 1.0 / lambda2;
  for (std::size_t j = 0; j < m; ++j) {
    const double c = centres[j];
    for (std::size_t t = 0; t < cnt; ++t) {
      const double d = c - x[t];
      a[j * cnt + t] = -(d * d) * inv_lambda2;
    }
  }
  vexp(a, w, m * cnt);
  for (std::size_t i = 0; i < m * cnt; ++i) w[i] *= lambda1;
  // Softmax over bins, shifted by the per-sample maximum so exp never overflows.
  for (std::size_t t = 0; t < cnt; ++t) ws.sample_max[t] = w[t];
  for (std::size_t j = 1; j < m; ++j)
    for (std::size_t t = 0; t < cnt; ++t)
      ws.sample_max[t] = std::max(ws.sample_max[t], w[j * cnt + t]);
  for (std::size_t j = 0; j < m; ++j)
    for (std::size_t t = 0; t < cnt; ++t) a[j * cnt + t] = w[j * cnt + t] - ws.sample_max[t];
  vexp(a, p, m * cnt);
  for (std::size_t t = 0; t < cnt; ++t) ws.sample_sum[t] = 0.0;
  for (std::size_t j = 0; j < m; ++j)
    for (std::size_t t = 0; t < cnt; ++t) ws.sample_sum[t] += p[j * cnt + t];
  for (std::size_t t = 0; t < cnt; ++t) ws.sample_sum[t] = 1.0 / ws.sample_sum[t];
  for (std::size_t j = 0; j < m; ++j)
    for (std::size_t t = 0; t < cnt; ++t) p[j * cnt + t] *= ws.sample_sum[t];
}

/// Forward: hist[j] += Σ_t p_jt (unnormalised; the caller divides by n).
inline void soft_histogram_tile(const double* x, std::size_t cnt, const double* centres,
                                double lambda1, double lambda2, tile_workspace& ws,
                                double* hist) {
  soft_assign_tile(x, cnt, centres, lambda1, lambda2, ws);
  const double* p = ws.prob.data();
  for (std::size_t j = 0; j < ws.m; ++j) {
    double sum = 0.0;
    for (std::size_t t = 0; t < cnt; ++t) sum += p[j * cnt + t];
    hist[j] += sum;
  }
}

/// Backward, from g_j = ∂L/∂(Σ_t p_jt) (i.e. ∂L/∂H_j divided by n):
///   ∂L/∂w_jt = p_jt (g_j − Σ_k p_kt g_k),  ∂w_jt/∂x_t = w_jt · 2(C_j − x_t)/λ2 = −∂w_jt/∂C_j.
/// Writes grad_x[t] (cnt values) and adds into grad_centres[j] (m values).
/// Guard: where w_jt == 0 (sample infinitely far from the bin, e.g. σ = e^{s} overflowed) the
/// term is 0, avoiding 0·∞.
inline void soft_histogram_tile_backward(const double* x, std::size_t cnt, const double* centres,
                                         double lambda1, double lambda2, const double* grad_hist,
                                         tile_workspace& ws, double* grad_x,
                                         double* grad_centres) {
  soft_assign_tile(x, cnt, centres, lambda1, lambda2, ws);
  const std::size_t m = ws.m;
  const double* w = ws.weight.data();
  const double* p = ws.prob.data();
  double* term = ws.scratch.data();
  const double two_over_lambda2 = 2.0 / lambda2;
  double* inner = ws.sample_sum;  // Σ_k p_kt g_k
  for (std::size_t t = 0; t < cnt; ++t) inner[t] = 0.0;
  for (std::size_t j = 0; j < m; ++j)
    for (std::size_t t = 0; t < cnt; ++t) inner[t] += p[j * cnt + t] * grad_hist[j];
  for (std::size_t j = 0; j < m; ++j) {
    const double c = centres[j];
    const double g = grad_hist[j];
    for (std::size_t t = 0; t < cnt; ++t) {
      const std::size_t k = j * cnt + t;
      const double d_w = p[k] * (g - inner[t]);
      term[k] = w[k] == 0.0 ? 0.0 : d_w * w[k] * ((c - x[t]) * two_over_lambda2);
    }
  }
  for (std::size_t t = 0; t < cnt; ++t) grad_x[t] = 0.0;
  for (std::size_t j = 0; j < m; ++j) {
    double sum = 0.0;
    for (std::size_t t = 0; t < cnt; ++t) {
      grad_x[t] += term[j * cnt + t];
      sum += term[j * cnt + t];
    }
    grad_centres[j] -= sum;
  }
}

/// σ_t = exp(s_t) and 1/σ_t = exp(−s_t) for a tile (both through vexp; no division, so
/// s = ±100 gives finite values in double).
inline void sigma_tile(const double* log_sigma, std::size_t cnt, double* sigma,
                       double* inv_sigma) {
  double neg[tile_size];
  for (std::size_t t = 0; t < cnt; ++t) neg[t] = -log_sigma[t];
  vexp(log_sigma, sigma, cnt);
  vexp(neg, inv_sigma, cnt);
}

}  // namespace sedloss::detail
