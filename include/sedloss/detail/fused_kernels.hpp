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
#include <cmath>
#include <cstddef>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/vector_math.hpp"

namespace sedloss::detail {

/// Every tile kernel works on a full tile of N = tile_size samples (a compile-time trip count:
/// no remainder loops, every loop vectorises). A shorter last tile is padded with copies of its
/// first sample whose weight 1/Σ_k e_kt is set to 0, so they add exact zeros to every sum.
inline constexpr std::size_t tile_samples = tile_size;

/// Scratch of one thread: three m × N arrays of T plus per-sample values.
template <class T = double>
struct tile_workspace {
  explicit tile_workspace(std::size_t bins)
      : m(bins),
        diff(bins * tile_samples),
        weight(bins * tile_samples),
        prob(bins * tile_samples),
        kernel(bins * tile_samples) {}
  std::size_t m;
  std::vector<T> diff;    ///< C_j − x_t
  std::vector<T> weight;  ///< w_jt = λ1·exp(−(C_j − x_t)²/λ2)
  std::vector<T> prob;    ///< e_jt = exp(w_jt − shift) (arguments before); backward terms after
  std::vector<T> kernel;         ///< exp(−(C_j − x_t)²/λ2) (exponent before)
  double x[tile_samples];        ///< the (padded) samples
  double inv_sum[tile_samples];  ///< 1/Σ_k e_kt (0 for padding), so p_jt = e_jt · inv_sum_t
  double inner[tile_samples];    ///< Σ_k p_kt g_k
  T row[tile_samples];           ///< one row of per-sample factors in T
  T grad[tile_samples];          ///< Σ_j ∂L/∂x_t terms
};

/// Σ_t v[t] (t < N) in double: N/16 terms per T lane, then the 16 lanes in double.
/// Deterministic order; vectorises.
template <class T>
SEDLOSS_ALWAYS_INLINE double sum_as_double(const T* v) noexcept {
  constexpr std::size_t lanes = 16;
  static_assert(tile_samples % lanes == 0, "tile size must be a multiple of 16");
  T acc[lanes] = {};
  for (std::size_t t = 0; t < tile_samples; t += lanes)
    for (std::size_t l = 0; l < lanes; ++l) acc[l] += v[t + l];
  double sum = 0.0;
  for (std::size_t l = 0; l < lanes; ++l) sum += static_cast<double>(acc[l]);
  return sum;
}

/// Σ_t v[t]·u[t] (t < N) in double, in 8 interleaved lanes (deterministic; vectorises).
template <class T>
SEDLOSS_ALWAYS_INLINE double dot_as_double(const T* v, const double* u) noexcept {
  constexpr std::size_t lanes = 8;
  double acc[lanes] = {};
  for (std::size_t t = 0; t < tile_samples; t += lanes)
    for (std::size_t l = 0; l < lanes; ++l) acc[l] += static_cast<double>(v[t + l]) * u[t + l];
  double sum = 0.0;
  for (std::size_t l = 0; l < lanes; ++l) sum += acc[l];
  return sum;
}

/// Lower bound of the kernel-weight exponent −(C − x)²/λ2 (see soft_assign_tile).
template <class T>
inline constexpr T kernel_floor = sizeof(T) == sizeof(float) ? T(-87) : T(-708);  // ≥ −708

/// The softmax can be shifted by the constant λ1 instead of each sample's maximum when
/// w − λ1 ∈ [−λ1, 0] neither overflows nor underflows to 0 in T (w ∈ [0, λ1]).
template <class T>
inline bool constant_softmax_shift(double lambda1) noexcept {
  constexpr double limit = sizeof(T) == sizeof(float) ? 80.0 : 700.0;
  return lambda1 >= 0.0 && lambda1 <= limit;
}

/// ws.inv_sum[t] = 1/Σ_k e_kt in double (0 for padding, t ≥ cnt). Every histogram sum is
/// formed as e_jt · (1/Σ_k e_kt) in double, so it carries no float rounding of p (b = 0 gives
/// exactly uniform histograms), and the backward's g_j − Σ_k p_kt g_k, which cancels, is
/// formed in double too.
template <class T>
SEDLOSS_ALWAYS_INLINE void normalisers(std::size_t cnt, tile_workspace<T>& ws) {
  constexpr std::size_t N = tile_samples;
  const std::size_t m = ws.m;
  const T* e = ws.prob.data();
  double* inv = ws.inv_sum;
  for (std::size_t t = 0; t < N; ++t) inv[t] = static_cast<double>(e[t]);
  for (std::size_t j = 1; j < m; ++j)
    for (std::size_t t = 0; t < N; ++t) inv[t] += static_cast<double>(e[j * N + t]);
  for (std::size_t t = 0; t < N; ++t) inv[t] = 1.0 / inv[t];
  for (std::size_t t = cnt; t < N; ++t) inv[t] = 0.0;  // padding
}

/// Fills ws.x, ws.diff, ws.weight, ws.prob (= e) and ws.inv_sum for samples x[0, cnt),
/// 0 < cnt ≤ tile_size.
template <std::size_t Bytes, class T>
SEDLOSS_ALWAYS_INLINE void soft_assign_tile(const double* x, std::size_t cnt, const double* centres,
                                            double lambda1, double lambda2, tile_workspace<T>& ws) {
  constexpr std::size_t N = tile_samples;
  const std::size_t m = ws.m, size = m * N;
  double* xs = ws.x;
  for (std::size_t t = 0; t < cnt; ++t) xs[t] = x[t];
  for (std::size_t t = cnt; t < N; ++t) xs[t] = x[0];
  T* d = ws.diff.data();
  T* w = ws.weight.data();
  T* e = ws.prob.data();
  T* g = ws.kernel.data();
  // Everything per (sample, bin) is in T; only the distance C_j − x_t is formed in double and
  // rounded once. For float this leaves ≈ 1e-6 relative error in p (the softmax multiplies the
  // kernel weight's float rounding by λ1), well inside float32 autograd's own error of the same
  // formula (≈ 1e-5); every sum over samples is still accumulated in double.
  // Numeric guard: the exponent is floored at kernel_floor<T> (exp ≈ 1.6e-38 for float,
  // 3e-308 for double, just above the smallest normal number): a smaller weight changes no
  // output (it is added to e^0-sized terms), but would cost subnormal arithmetic.
  const T neg_inv_lambda2 = static_cast<T>(-1.0 / lambda2);
  const T floor = kernel_floor<T>;
  for (std::size_t j = 0; j < m; ++j) {
    const double c = centres[j];
    T* dj = d + j * N;
    T* gj = g + j * N;
    for (std::size_t t = 0; t < N; ++t) {
      const T dist = static_cast<T>(c - xs[t]);
      dj[t] = dist;
      const T arg = dist * dist * neg_inv_lambda2;
      gj[t] = arg < floor ? floor : arg;
    }
  }
  vexp_nonpositive_for<Bytes>(g, g, size);
  const T l1 = static_cast<T>(lambda1);
  if (constant_softmax_shift<T>(lambda1)) {
    // Shift by the constant λ1: every exponent λ1·g − λ1 lies in [−λ1, 0] ⊂ [−80, 0], so the
    // range-restricted exp applies (the dominant bins, w ≈ λ1, get an exponent ≈ 0).
    for (std::size_t i = 0; i < size; ++i) {
      w[i] = g[i] * l1;
      e[i] = g[i] * l1 - l1;
    }
    vexp_nonpositive_for<Bytes>(e, e, size);
  } else {  // shift by each sample's maximum
    T* mx = ws.row;
    for (std::size_t i = 0; i < size; ++i) w[i] = g[i] * l1;
    for (std::size_t t = 0; t < N; ++t) mx[t] = w[t];
    for (std::size_t j = 1; j < m; ++j)
      for (std::size_t t = 0; t < N; ++t) mx[t] = std::max(mx[t], w[j * N + t]);
    for (std::size_t j = 0; j < m; ++j)
      for (std::size_t t = 0; t < N; ++t) e[j * N + t] = w[j * N + t] - mx[t];
    vexp_for<Bytes>(e, e, size);
  }
  normalisers(cnt, ws);
}

/// Forward body: hist[j] += Σ_t p_jt.
template <std::size_t Bytes, class T>
SEDLOSS_ALWAYS_INLINE void soft_histogram_tile_impl(const double* x, std::size_t cnt,
                                                    const double* centres, double lambda1,
                                                    double lambda2, tile_workspace<T>& ws,
                                                    double* hist) {
  soft_assign_tile<Bytes>(x, cnt, centres, lambda1, lambda2, ws);
  const T* e = ws.prob.data();
  for (std::size_t j = 0; j < ws.m; ++j) hist[j] += dot_as_double(e + j * tile_samples, ws.inv_sum);
}

/// Backward, from g_j = ∂L/∂(Σ_t p_jt) (i.e. ∂L/∂H_j divided by n):
///   ∂L/∂w_jt = p_jt (g_j − Σ_k p_kt g_k),  ∂w_jt/∂x_t = w_jt · 2(C_j − x_t)/λ2 = −∂w_jt/∂C_j.
/// Writes grad_x[t] (cnt values) and adds into grad_centres[j] (m values).
/// Guard: where the kernel exponent was floored (|w_jt| ≤ |λ1|·e^{kernel_floor}: the sample is
/// ≥ 20 λ2-widths from the bin, or infinitely far, e.g. σ = e^{s} overflowed) the term is 0:
/// its true value is below 1e-36 and 0·∞ is avoided.
template <std::size_t Bytes, class T>
SEDLOSS_ALWAYS_INLINE void soft_histogram_tile_backward_impl(
    const double* x, std::size_t cnt, const double* centres, double lambda1, double lambda2,
    const double* grad_hist, tile_workspace<T>& ws, double* grad_x, double* grad_centres) {
  constexpr std::size_t N = tile_samples;
  soft_assign_tile<Bytes>(x, cnt, centres, lambda1, lambda2, ws);
  const std::size_t m = ws.m;
  const T* d = ws.diff.data();
  const T* w = ws.weight.data();
  T* e = ws.prob.data();  // e_jt, overwritten by the terms
  const double* inv = ws.inv_sum;
  // With p_jt = e_jt·inv_t: ∂L/∂w_jt = e_jt · inv_t (g_j − Σ_k e_kt inv_t g_k), the factor
  // inv_t (g_j − ...) in double (padding: inv_t = 0, so its terms are 0).
  double* inner = ws.inner;
  for (std::size_t t = 0; t < N; ++t) inner[t] = static_cast<double>(e[t]) * grad_hist[0];
  for (std::size_t j = 1; j < m; ++j)
    for (std::size_t t = 0; t < N; ++t)
      inner[t] += static_cast<double>(e[j * N + t]) * grad_hist[j];
  for (std::size_t t = 0; t < N; ++t) inner[t] *= inv[t];
  T* centred = ws.row;
  T* gx = ws.grad;
  const T two_over_lambda2 = static_cast<T>(2.0 / lambda2);
  T floor_kernel = kernel_floor<T>;
  vexp_nonpositive_for<Bytes>(&floor_kernel, &floor_kernel, 1);
  const T floor_weight = std::abs(floor_kernel * static_cast<T>(lambda1));
  for (std::size_t t = 0; t < N; ++t) gx[t] = T(0);
  for (std::size_t j = 0; j < m; ++j) {
    const double gj = grad_hist[j];
    for (std::size_t t = 0; t < N; ++t) centred[t] = static_cast<T>(inv[t] * (gj - inner[t]));
    T* term = e + j * N;
    const T* wj = w + j * N;
    const T* dj = d + j * N;
    for (std::size_t t = 0; t < N; ++t) {
      const T value = term[t] * centred[t] * wj[t] * (dj[t] * two_over_lambda2);
      term[t] = std::abs(wj[t]) <= floor_weight ? T(0) : value;
      gx[t] += term[t];
    }
    grad_centres[j] -= sum_as_double(term);
  }
  for (std::size_t t = 0; t < cnt; ++t) grad_x[t] = static_cast<double>(gx[t]);
}

// The public tile kernels. On x86-64 builds without AVX-512 flags they are compiled three
// times, like vexp (AVX-512, AVX2+FMA, baseline), and the widest one the CPU runs is called:
// the arithmetic around the exponentials then vectorises as wide as the exponentials do.
#if defined(SEDLOSS_VEXP_DISPATCH)
template <class T>
__attribute__((target("avx512f,fma"))) void soft_histogram_tile_avx512(
    const double* x, std::size_t cnt, const double* centres, double lambda1, double lambda2,
    tile_workspace<T>& ws, double* hist) {
  soft_histogram_tile_impl<64>(x, cnt, centres, lambda1, lambda2, ws, hist);
}
template <class T>
__attribute__((target("avx2,fma"))) void soft_histogram_tile_avx2(const double* x, std::size_t cnt,
                                                                  const double* centres,
                                                                  double lambda1, double lambda2,
                                                                  tile_workspace<T>& ws,
                                                                  double* hist) {
  soft_histogram_tile_impl<32>(x, cnt, centres, lambda1, lambda2, ws, hist);
}
template <class T>
__attribute__((target("avx512f,fma"))) void soft_histogram_tile_backward_avx512(
    const double* x, std::size_t cnt, const double* centres, double lambda1, double lambda2,
    const double* grad_hist, tile_workspace<T>& ws, double* grad_x, double* grad_centres) {
  soft_histogram_tile_backward_impl<64>(x, cnt, centres, lambda1, lambda2, grad_hist, ws, grad_x,
                                        grad_centres);
}
template <class T>
__attribute__((target("avx2,fma"))) void soft_histogram_tile_backward_avx2(
    const double* x, std::size_t cnt, const double* centres, double lambda1, double lambda2,
    const double* grad_hist, tile_workspace<T>& ws, double* grad_x, double* grad_centres) {
  soft_histogram_tile_backward_impl<32>(x, cnt, centres, lambda1, lambda2, grad_hist, ws, grad_x,
                                        grad_centres);
}
#endif

/// Forward: hist[j] += Σ_t p_jt over samples x[0, cnt), 0 < cnt ≤ tile_size (unnormalised;
/// the caller divides by n).
template <class T>
inline void soft_histogram_tile(const double* x, std::size_t cnt, const double* centres,
                                double lambda1, double lambda2, tile_workspace<T>& ws,
                                double* hist) {
#if defined(SEDLOSS_VEXP_DISPATCH)
  switch (vexp_kernel::level()) {
    case 2:
      return soft_histogram_tile_avx512(x, cnt, centres, lambda1, lambda2, ws, hist);
    case 1:
      return soft_histogram_tile_avx2(x, cnt, centres, lambda1, lambda2, ws, hist);
    default:
      break;
  }
#endif
  soft_histogram_tile_impl<native_vector_bytes>(x, cnt, centres, lambda1, lambda2, ws, hist);
}

/// Backward of soft_histogram_tile (see soft_histogram_tile_backward_impl).
template <class T>
inline void soft_histogram_tile_backward(const double* x, std::size_t cnt, const double* centres,
                                         double lambda1, double lambda2, const double* grad_hist,
                                         tile_workspace<T>& ws, double* grad_x,
                                         double* grad_centres) {
#if defined(SEDLOSS_VEXP_DISPATCH)
  switch (vexp_kernel::level()) {
    case 2:
      return soft_histogram_tile_backward_avx512(x, cnt, centres, lambda1, lambda2, grad_hist, ws,
                                                 grad_x, grad_centres);
    case 1:
      return soft_histogram_tile_backward_avx2(x, cnt, centres, lambda1, lambda2, grad_hist, ws,
                                               grad_x, grad_centres);
    default:
      break;
  }
#endif
  soft_histogram_tile_backward_impl<native_vector_bytes>(x, cnt, centres, lambda1, lambda2,
                                                         grad_hist, ws, grad_x, grad_centres);
}

/// σ_t = exp(s_t) through vexp and 1/σ_t by a division, in double: s = ±100 gives finite
/// values in both (their product is 1 to rounding).
inline void sigma_tile(const double* log_sigma, std::size_t cnt, double* sigma, double* inv_sigma) {
  vexp(log_sigma, sigma, cnt);
  for (std::size_t t = 0; t < cnt; ++t) inv_sigma[t] = 1.0 / sigma[t];
}

}  // namespace sedloss::detail
