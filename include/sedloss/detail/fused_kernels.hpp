#pragma once
/// \file fused_kernels.hpp
/// Tile kernels of the soft histogram (paper eq. 4–5): up to `tile_size` samples × m bins at a
/// time, in a per-thread workspace of O(m) values, never an n×m buffer. All exponentials go
/// through detail::vexp in batches of (samples in the tile) × m arguments.
///
/// Precision: the kernels compute in `T`, the Scalar type of the inputs (float for float32
/// networks), because the exponentials dominate the cost and a float exp is ≈ 4× cheaper than a
/// double one here. What float would lose is kept in double: the distances C_j − x_t are formed
/// in double (the centres are large numbers close to the samples; rounding them to float first
/// would shift every bin systematically) and rounded once, and every sum over samples (the
/// histogram sums, Σ_t ∂L/∂C_j) is accumulated in double. T = double is the reference path.
///
/// Layout: bin-major, element (j, t) at j·cnt + t, so every per-bin loop runs over contiguous
/// samples and vectorises.

#include <algorithm>
#include <cstddef>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/vector_math.hpp"

namespace sedloss::detail {

/// Scratch of one thread: three m × tile_size arrays of T plus per-sample values.
template <class T = double>
struct tile_workspace {
  explicit tile_workspace(std::size_t bins)
      : m(bins),
        diff(bins * tile_size),
        weight(bins * tile_size),
        prob(bins * tile_size),
        grad_bins(bins) {}
  std::size_t m;
  std::vector<T> diff;       ///< C_j − x_t
  std::vector<T> weight;     ///< w_jt = λ1·exp(−(C_j − x_t)²/λ2) (exponent arguments before)
  std::vector<T> prob;       ///< e_jt = exp(w_jt − shift), normalised to p_jt in backward; terms
  std::vector<T> grad_bins;  ///< ∂L/∂(Σ_t p_jt) rounded to T
  T per_sample[tile_size];   ///< per-sample scratch (maxima, 1/Σ_k e_kt in T)
  double inv_sum[tile_size]; ///< 1/Σ_k e_kt, e_kt = exp(w_kt − shift)
  T grad_sample[tile_size];  ///< Σ_j ∂L/∂x_t terms
  double inner[tile_size];   ///< Σ_k p_kt g_k
};

/// Σ v[0, n) in double; the tile is summed in 16 interleaved T lanes (≤ tile_size/16 terms
/// each) so that it vectorises, then the lanes in double. Deterministic order.
template <class T>
inline double sum_as_double(const T* v, std::size_t n) noexcept {
  constexpr std::size_t lanes = 16;
  T acc[lanes] = {};
  const std::size_t full = n / lanes * lanes;
  for (std::size_t t = 0; t < full; t += lanes)
    for (std::size_t l = 0; l < lanes; ++l) acc[l] += v[t + l];
  double sum = 0.0;
  for (std::size_t t = full; t < n; ++t) sum += static_cast<double>(v[t]);
  for (std::size_t l = 0; l < lanes; ++l) sum += static_cast<double>(acc[l]);
  return sum;
}

/// Σ_t v[t]·u[t] in double, in 8 interleaved lanes (vectorises; deterministic order).
template <class T>
inline double dot_as_double(const T* v, const double* u, std::size_t n) noexcept {
  constexpr std::size_t lanes = 8;
  double acc[lanes] = {};
  const std::size_t full = n / lanes * lanes;
  for (std::size_t t = 0; t < full; t += lanes)
    for (std::size_t l = 0; l < lanes; ++l) acc[l] += static_cast<double>(v[t + l]) * u[t + l];
  double sum = 0.0;
  for (std::size_t t = full; t < n; ++t) sum += static_cast<double>(v[t]) * u[t];
  for (std::size_t l = 0; l < lanes; ++l) sum += acc[l];
  return sum;
}

/// The softmax can be shifted by the constant λ1 instead of each sample's maximum when
/// w − λ1 ∈ [−λ1, 0] neither overflows nor underflows to 0 in T (w ∈ [0, λ1]).
template <class T>
inline bool constant_softmax_shift(double lambda1) noexcept {
  constexpr double limit = sizeof(T) == sizeof(float) ? 80.0 : 700.0;
  return lambda1 >= 0.0 && lambda1 <= limit;
}

/// Fills ws.diff, ws.weight and ws.prob for samples x[0, cnt), cnt ≤ tile_size.
template <class T>
inline void soft_assign_tile(const double* x, std::size_t cnt, const double* centres,
                             double lambda1, double lambda2, tile_workspace<T>& ws) {
  const std::size_t m = ws.m, size = m * cnt;
  T* d = ws.diff.data();
  T* w = ws.weight.data();
  T* p = ws.prob.data();
  const double inv_lambda2 = 1.0 / lambda2;
  for (std::size_t j = 0; j < m; ++j) {
    const double c = centres[j];
    T* dj = d + j * cnt;
    T* aj = w + j * cnt;
    for (std::size_t t = 0; t < cnt; ++t) {
      const double dist = c - x[t];
      dj[t] = static_cast<T>(dist);
      aj[t] = static_cast<T>(-(dist * dist) * inv_lambda2);
    }
  }
  vexp(w, w, size);
  const T l1 = static_cast<T>(lambda1);
  T* s = ws.per_sample;
  if (constant_softmax_shift<T>(lambda1)) {
    for (std::size_t i = 0; i < size; ++i) {
      w[i] *= l1;
      p[i] = w[i] - l1;
    }
  } else {  // shift by each sample's maximum
    for (std::size_t i = 0; i < size; ++i) w[i] *= l1;
    for (std::size_t t = 0; t < cnt; ++t) s[t] = w[t];
    for (std::size_t j = 1; j < m; ++j)
      for (std::size_t t = 0; t < cnt; ++t) s[t] = std::max(s[t], w[j * cnt + t]);
    for (std::size_t j = 0; j < m; ++j)
      for (std::size_t t = 0; t < cnt; ++t) p[j * cnt + t] = w[j * cnt + t] - s[t];
  }
  vexp(p, p, size);
  // 1/Σ_k e_kt in double: the histogram sums below are formed as e_jt · (1/Σ_k e_kt) in double,
  // so that they carry no float rounding of p (e.g. b = 0 gives exactly uniform histograms).
  double* inv = ws.inv_sum;
  for (std::size_t t = 0; t < cnt; ++t) inv[t] = static_cast<double>(p[t]);
  for (std::size_t j = 1; j < m; ++j)
    for (std::size_t t = 0; t < cnt; ++t) inv[t] += static_cast<double>(p[j * cnt + t]);
  for (std::size_t t = 0; t < cnt; ++t) inv[t] = 1.0 / inv[t];
}

/// Forward: hist[j] += Σ_t p_jt (unnormalised; the caller divides by n).
template <class T>
inline void soft_histogram_tile(const double* x, std::size_t cnt, const double* centres,
                                double lambda1, double lambda2, tile_workspace<T>& ws,
                                double* hist) {
  soft_assign_tile(x, cnt, centres, lambda1, lambda2, ws);
  const T* e = ws.prob.data();
  const double* inv = ws.inv_sum;
  for (std::size_t j = 0; j < ws.m; ++j) hist[j] += dot_as_double(e + j * cnt, inv, cnt);
}

/// Backward, from g_j = ∂L/∂(Σ_t p_jt) (i.e. ∂L/∂H_j divided by n):
///   ∂L/∂w_jt = p_jt (g_j − Σ_k p_kt g_k),  ∂w_jt/∂x_t = w_jt · 2(C_j − x_t)/λ2 = −∂w_jt/∂C_j.
/// Writes grad_x[t] (cnt values) and adds into grad_centres[j] (m values).
/// Guard: where w_jt == 0 (sample infinitely far from the bin, e.g. σ = e^{s} overflowed) the
/// term is 0, avoiding 0·∞.
template <class T>
inline void soft_histogram_tile_backward(const double* x, std::size_t cnt, const double* centres,
                                         double lambda1, double lambda2, const double* grad_hist,
                                         tile_workspace<T>& ws, double* grad_x,
                                         double* grad_centres) {
  soft_assign_tile(x, cnt, centres, lambda1, lambda2, ws);
  const std::size_t m = ws.m;
  const T* d = ws.diff.data();
  const T* w = ws.weight.data();
  T* e = ws.prob.data();  // e_jt, overwritten by the terms
  const double* inv = ws.inv_sum;
  // With p_jt = e_jt·inv_t: ∂L/∂w_jt = e_jt · inv_t (g_j − Σ_k e_kt inv_t g_k). The factor
  // inv_t (g_j − ...) is formed in double: the difference cancels when the g_j are close, and
  // in float that cancellation would cost the gradient its last digits.
  double* inner = ws.inner;
  for (std::size_t t = 0; t < cnt; ++t) inner[t] = static_cast<double>(e[t]) * grad_hist[0];
  for (std::size_t j = 1; j < m; ++j)
    for (std::size_t t = 0; t < cnt; ++t)
      inner[t] += static_cast<double>(e[j * cnt + t]) * grad_hist[j];
  for (std::size_t t = 0; t < cnt; ++t) inner[t] *= inv[t];
  T* gx = ws.grad_sample;
  const T two_over_lambda2 = static_cast<T>(2.0 / lambda2);
  for (std::size_t t = 0; t < cnt; ++t) gx[t] = T(0);
  for (std::size_t j = 0; j < m; ++j) {
    const double gj = grad_hist[j];
    T* term = e + j * cnt;
    const T* wj = w + j * cnt;
    const T* dj = d + j * cnt;
    for (std::size_t t = 0; t < cnt; ++t) {
      const T centred = static_cast<T>(inv[t] * (gj - inner[t]));
      const T value = term[t] * centred * wj[t] * (dj[t] * two_over_lambda2);
      term[t] = wj[t] == T(0) ? T(0) : value;
      gx[t] += term[t];
    }
    grad_centres[j] -= sum_as_double(term, cnt);
  }
  for (std::size_t t = 0; t < cnt; ++t) grad_x[t] = static_cast<double>(gx[t]);
}

/// σ_t = exp(s_t) through vexp and 1/σ_t by a division, in double: s = ±100 gives finite
/// values in both (their product is 1 to rounding).
inline void sigma_tile(const double* log_sigma, std::size_t cnt, double* sigma,
                       double* inv_sigma) {
  vexp(log_sigma, sigma, cnt);
  for (std::size_t t = 0; t < cnt; ++t) inv_sigma[t] = 1.0 / sigma[t];
}

}  // namespace sedloss::detail
