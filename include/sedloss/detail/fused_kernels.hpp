#pragma once
/// \file fused_kernels.hpp
/// Tile kernels of the soft histogram (paper eq. 4–5) and its backward: up to `tile_size`
/// samples at a time, one vector of samples against all m bins in registers, in a per-thread
/// workspace of O(m) vectors — never an n×m buffer.
///
/// Formulation (base 2, so that no exponential needs a range reduction by ln 2):
///   u_jt = (C_j − x_t)·q with q = √(log2 e / λ2):  exp(−(C_j − x_t)²/λ2) = 2^{−u²}
///   w_jt = λ1·2^{−u²},  e_jt = 2^{(w_jt − λ1)·log2 e} = exp(w_jt − λ1),  p_jt = e_jt / Σ_k e_kt.
/// The softmax is shifted by the constant λ1 (exact: w ≤ λ1) whenever 0 ≤ λ1·log2 e ≤ −floor,
/// else by each sample's maximum. The exponent −u² is floored at exp2_floor (2^{−125} for
/// float): below, 2^{−u²} would leave the normal range; the floored value (< 1e-37) changes no
/// output.
///
/// Precision: all per-(sample, bin) arithmetic is in T, the Scalar type of the inputs (float for
/// float32 networks: the exponentials dominate and a float exp costs a quarter of a double
/// one). What float would lose is kept: the scaled centres C_j·q and samples x_t·q are split
/// into T parts hi + lo, so u is the difference of the double values rounded about once
/// (the centres are large numbers close to the samples); every sum over samples is
/// accumulated per tile in T over ≤ 16 terms per lane and then in double. The backward's
/// g_j − Σ_k p_kt g_k, which cancels, is formed from g centred on its mean (the softmax makes it
/// invariant to a constant shift). T = double is the reference path (≤ 1e-12 from the oracle).

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstring>
#include <type_traits>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/config.hpp"
#include "sedloss/detail/dispatch.hpp"
#include "sedloss/detail/vector_math.hpp"

namespace sedloss::detail {

/// One vector of `Bytes` bytes of T, or one scalar for Bytes = 0 (compilers without vector
/// extensions). Only what the kernels need: the type, its width, 2^v (v ≤ 0) and 2^{−v} (v ≥ 0).
template <class T, std::size_t Bytes>
struct simd;

template <class T>
struct simd<T, 0> {
  using real = T;
  static constexpr std::size_t lanes = 1;
  template <std::size_t N>
  static void exp2(real (&v)[N]) noexcept {
    for (auto& x : v) x = std::exp2(x);
  }
  template <std::size_t N>
  static void exp2_negated(real (&v)[N]) noexcept {
    for (auto& x : v) x = std::exp2(-x);
  }
  static void clamp_nonnegative(real& a, const real& b) noexcept { a = a < b ? a : b; }
};

#if defined(SEDLOSS_VECTOR_EXTENSIONS)
template <class T, std::size_t Bytes>
struct simd {
  using real = typename vexp_kernel::vector_types<T, Bytes>::real;
  static constexpr std::size_t lanes = Bytes / sizeof(T);
  template <std::size_t N>
  SEDLOSS_ALWAYS_INLINE static void exp2(real (&v)[N]) noexcept {
    vexp_kernel::exp2_nonpositive_vectors<T, Bytes, N>(v);
  }
  template <std::size_t N>
  SEDLOSS_ALWAYS_INLINE static void exp2_negated(real (&v)[N]) noexcept {
    vexp_kernel::exp2_nonpositive_vectors<T, Bytes, N, true>(v);
  }
  /// a = min(a, b) for a, b ∈ [+0, +∞]: their bit patterns order as unsigned integers, and an
  /// integer min is one instruction (GCC turns a floating a < b ? a : b into compare + blend).
  SEDLOSS_ALWAYS_INLINE static void clamp_nonnegative(real& a, const real& b) noexcept {
    using bits = typename vexp_kernel::vector_types<T, Bytes>::bits;
    bits x, y;
    std::memcpy(&x, &a, sizeof x);
    std::memcpy(&y, &b, sizeof y);
    x = x < y ? x : y;
    std::memcpy(&a, &x, sizeof a);
  }
};
#endif

/// Most lanes of T any dispatched instruction set uses (AVX-512): sizes the workspace.
template <class T>
inline constexpr std::size_t max_lanes = 64 / sizeof(T);

// Every tile has tile_size sample slots; slots past the tile's count are padding: a copy of
// its first sample with weight 0, so they add exact zeros to every sum.

/// Scaled centres C_j·q and samples x_t·q are clamped to ±this: σ = e^s that overflowed T (or
/// double) stays finite, and so do C_j·q and x_t·q in float for a tiny λ2 (q = √(log2 e/λ2)), so
/// that hi + lo never forms ∞ − ∞. Clamped values are ≥ 1e30 kernel widths from 0.
inline constexpr double scaled_clamp = 1e30;

/// C_j·q or x_t·q clamped to ±scaled_clamp (selects: vectorises).
SEDLOSS_ALWAYS_INLINE double clamp_scaled(double v) noexcept {
  v = v < -scaled_clamp ? -scaled_clamp : v;
  return v > scaled_clamp ? scaled_clamp : v;
}

/// Largest |λ1| at which float inputs use float histogram kernels. The bins far from a sample
/// weigh e^{−|λ1|} next to 1, and float keeps fewer of the gradients' digits as |λ1| grows: the
/// error relative to the largest gradient, against double, is 3e-7 at |λ1| = 10, 1.3e-6 at 20,
/// 2e-4 at 50 and 0.1 at 86; beyond 86, e^{−|λ1|} leaves float's exponent range. Above this
/// bound the kernels compute in double (with_kernel_precision).
inline constexpr double float_kernel_max_lambda1 = 20.0;

/// Calls body(K{}) with K the arithmetic type of the histogram kernels for inputs of type
/// Scalar: Scalar, except double for float inputs with |λ1| > float_kernel_max_lambda1.
template <class Scalar, class Body>
decltype(auto) with_kernel_precision(double lambda1, Body&& body) {
  if constexpr (std::is_same_v<Scalar, float>) {
    if (!(std::fabs(lambda1) <= float_kernel_max_lambda1)) return body(double{});
  }
  return body(Scalar{});
}

/// log2 e in double: e^x = 2^{x·log2 e}, the base of the kernels' exponentials.
inline constexpr double log2_e = exp_constants<double>::log2e;

/// Per-call constants of the kernels (bin geometry, λ1, λ2), computed once from double inputs.
template <class T>
struct histogram_kernel {
  histogram_kernel(const double* centres, std::size_t bins, double lambda1, double lambda2)
      : m(bins),
        scale(std::sqrt(log2_e / lambda2)),
        centre_hi(bins),
        centre_lo(bins),
        softmax_scale(static_cast<T>(lambda1 * log2_e)),
        // in T's floor: the shifted exponents (w − λ1)·log2 e ≥ −λ1·log2 e must stay in the
        // domain of exp2_nonpositive (λ1 ≤ 86 for float, ≤ 707 for double)
        constant_shift(lambda1 >= 0.0 && lambda1 * log2_e <= -exp2_floor<T>),
        slope(static_cast<T>(2.0 * lambda1 / (lambda2 * scale))) {
    double largest = 1.0;
    for (std::size_t j = 0; j < m; ++j)
      largest = std::max(largest, std::fabs(clamp_scaled(centres[j] * scale)));
    const int e = std::ilogb(largest) + 1;  // every |C_j q| < 2^e
    grid = std::ldexp(1.0, e - 12);
    inv_grid = std::ldexp(1.0, 12 - e);
    grid_range = std::ldexp(1.0, e + 11);
    for (std::size_t j = 0; j < m; ++j)
      split(clamp_scaled(centres[j] * scale), centre_hi[j], centre_lo[j]);
    if (constant_shift) {
      base = static_cast<T>(std::exp2(-static_cast<double>(softmax_scale)));
      base_total = static_cast<T>(static_cast<double>(m) * static_cast<double>(base));
    }
  }
  /// v = hi + lo in T. For float, hi is v rounded to a multiple of `grid` when |v| < grid_range:
  /// then hi_centre − hi_sample is exact (both are multiples of grid below 2^24·grid), and
  /// u = (hi_c − hi_s) + (lo_c − lo_s) is u correctly rounded but for a few units of
  /// 2^-24·grid. (Rounding both to nearest float instead leaves a bias of ≈ 4e-8 in H that
  /// sums over millions of samples.) Farther samples are far from every bin (|u| > |v|/2):
  /// nearest-float rounding is as good there.
  /// Branch-free (a select of precomputed values), so that loops over it vectorise.
  SEDLOSS_ALWAYS_INLINE void split(double v, T& hi, T& lo) const noexcept {
    if constexpr (sizeof(T) < sizeof(double)) {
      const double on_grid = std::nearbyint(v * inv_grid) * grid;
      hi = static_cast<T>(std::fabs(v) < grid_range ? on_grid : v);
      lo = static_cast<T>(v - static_cast<double>(hi));
    } else {
      hi = v;
      lo = T(0);
    }
  }
  double grid = 1.0;  ///< a power of two
  double inv_grid = 1.0;
  double grid_range = 0.0;
  std::size_t m;
  double scale;              ///< q = √(log2 e / λ2)
  std::vector<T> centre_hi;  ///< C_j·q rounded to T
  std::vector<T> centre_lo;  ///< C_j·q − centre_hi (0 for double)
  T softmax_scale;           ///< λ1·log2 e: w in base-2 units
  bool constant_shift;       ///< softmax shifted by λ1 (else by each sample's maximum)
  T slope;                   ///< 2λ1/(λ2 q): ∂w/∂x = slope · 2^{−u²} · u
  /// Constant shift: Σ_j e_j is summed as m·base + Σ_j (e_j − base) with base = e^{−λ1}, the
  /// value of every bin far from the sample. Summing the e_j themselves in T rounds the same
  /// way for every sample that is far from all bins but one, a bias of ≈ 5e-8 in every H_j.
  T base = T(0);
  T base_total = T(0);
};

/// g_j − mean_k g_k in T (see the file comment).
template <class T>
std::vector<T> centred_gradient(const double* grad_hist, std::size_t m) {
  double mean = 0.0;
  for (std::size_t j = 0; j < m; ++j) mean += grad_hist[j];
  mean /= static_cast<double>(m);
  std::vector<T> g(m);
  for (std::size_t j = 0; j < m; ++j) g[j] = static_cast<T>(grad_hist[j] - mean);
  return g;
}

/// A power of two u to divide the upstream gradient ∂L/∂(Σ_t p_jt) by before the backward kernels
/// (their results are multiplied by u in double): 1 while max_j |g_j|·max(1, |slope|) ≤ 2^64, so
/// that no intermediate of the float kernels (≤ m·|g|·slope) nor of the float gradient tables
/// overflows, else the power that brings that bound to about 2^64. Scaling by a power of two
/// commutes with rounding: results change only where they would have overflowed.
inline double histogram_gradient_unit(const double* g, std::size_t count, double slope) noexcept {
  double largest = 0.0;
  for (std::size_t j = 0; j < count; ++j) largest = std::max(largest, std::fabs(g[j]));
  const double steepness = std::max(1.0, std::fabs(slope));
  if (!(largest * steepness > 0x1p64) || !std::isfinite(largest) || !std::isfinite(steepness))
    return 1.0;
  return std::ldexp(1.0, std::ilogb(largest) + std::ilogb(steepness) - 63);
}

/// Vectors of samples processed together: independent dependency chains through the two
/// exponentials of every bin (one chain is ≈ 35 operations long, too long for the out-of-order
/// window alone). 8 where there are 32 vector registers (AVX-512: measured 1.3× faster than 4;
/// 16 spills and is slower), else 2.
template <std::size_t Bytes>
inline constexpr std::size_t group_vectors = Bytes >= 64 ? 8 : (Bytes > 0 ? 2 : 1);

/// Most samples of one group for any dispatched instruction set: sizes the workspace.
template <class T>
inline constexpr std::size_t max_group_samples = 8 * max_lanes<T>;
static_assert(tile_size % max_group_samples<float> == 0, "tile size: a multiple of 128");

/// Scratch of one thread: O(m) groups of vectors.
template <class T = double>
struct tile_workspace {
  explicit tile_workspace(std::size_t bins)
      : numerators(bins * max_group_samples<T>),
        slopes(bins * max_group_samples<T>),
        sums(bins * max_group_samples<T>) {}
  std::vector<T> numerators;  ///< e_j of one group of samples (w_j before the shift)
  std::vector<T> slopes;      ///< 2^{−u²}·u of one group of samples (backward)
  std::vector<T> sums;        ///< per-bin lane sums over the tile (Σ p or Σ ∂L/∂C)
  double x[tile_size];        ///< the samples, padded
  T hi[tile_size];            ///< x_t·q split into T parts (histogram_kernel::split)
  T lo[tile_size];
  T weight[tile_size];  ///< 1, or 0 for padding
  T grad[tile_size];    ///< ∂L/∂x_t (backward)
};

template <class T, class V>
SEDLOSS_ALWAYS_INLINE void load(V& v, const T* p) noexcept {
  std::memcpy(&v, p, sizeof v);
}
template <class T, class V>
SEDLOSS_ALWAYS_INLINE void store(T* p, const V& v) noexcept {
  std::memcpy(p, &v, sizeof v);
}

/// Σ x[0, n) in a fixed order that vectorises: element t goes to lane t mod 16 of 16 partial
/// sums (two 512-bit vectors, four 256-bit ones, or scalars), which are added pairwise at the
/// end. The order depends on n only, so a tile's sum is the same at any vector width and for
/// any thread count, and the adds do not wait on one another as one running sum's do.
SEDLOSS_ALWAYS_INLINE double sum_by_lanes(const double* x, std::size_t n) noexcept {
  constexpr std::size_t L = 16;
  double lane[L] = {};
  std::size_t t = 0;
  for (; t + L <= n; t += L)
    for (std::size_t l = 0; l < L; ++l) lane[l] += x[t + l];
  for (std::size_t l = 0; t < n; ++t, ++l) lane[l] += x[t];
  for (std::size_t width = L / 2; width > 0; width /= 2)
    for (std::size_t l = 0; l < width; ++l) lane[l] += lane[l + width];
  return lane[0];
}

/// Σ of p[0, count) in double, in order.
template <class T>
SEDLOSS_ALWAYS_INLINE double sum_in_order(const T* p, std::size_t count) noexcept {
  double sum = 0.0;
  for (std::size_t l = 0; l < count; ++l) sum += static_cast<double>(p[l]);
  return sum;
}

/// ws.hi/lo/weight for samples x[0, cnt), 0 < cnt ≤ tile_size, with weight[t] ∈ {0, 1} (null:
/// all 1), x·q clamped (clamp_scaled).
template <class T>
SEDLOSS_ALWAYS_INLINE void split_samples(const histogram_kernel<T>& kernel, const double* x,
                                         const double* weight, std::size_t cnt,
                                         tile_workspace<T>& ws) noexcept {
  for (std::size_t t = 0; t < cnt; ++t) ws.x[t] = x[t];
  for (std::size_t t = cnt; t < tile_size; ++t) ws.x[t] = x[0];
  for (std::size_t t = 0; t < tile_size; ++t) {  // branch-free: vectorises
    kernel.split(clamp_scaled(ws.x[t] * kernel.scale), ws.hi[t], ws.lo[t]);
    ws.weight[t] = t < cnt ? T(1) : T(0);
  }
  if (weight != nullptr)
    for (std::size_t t = 0; t < cnt; ++t) ws.weight[t] = static_cast<T>(weight[t]);
}

/// For one group of V vectors of samples starting at slot t: e_j (into ws.numerators, layout
/// (j·V + v)·lanes), 2^{−u²}·u (into ws.slopes, backward only), Σ_j e_j and Σ_j e_j g_j
/// (backward only) per vector.
template <std::size_t Bytes, class T, bool Backward, bool ConstantShift>
SEDLOSS_ALWAYS_INLINE void softmax_numerators(
    const histogram_kernel<T>& kernel, const T* grad, T grad_sum, std::size_t t,
    tile_workspace<T>& ws, typename simd<T, Bytes>::real (&sum)[group_vectors<Bytes>],
    typename simd<T, Bytes>::real (&weighted)[group_vectors<Bytes>]) noexcept {
  using S = simd<T, Bytes>;
  using real = typename S::real;
  constexpr std::size_t w = S::lanes, V = group_vectors<Bytes>;
  constexpr bool split = sizeof(T) < sizeof(double);
  const std::size_t m = kernel.m;
  real hi[V], lo[V], shift[V];
#pragma GCC unroll 8
  for (std::size_t v = 0; v < V; ++v) {
    load(hi[v], ws.hi + t + v * w);
    load(lo[v], ws.lo + t + v * w);
    sum[v] = weighted[v] = shift[v] = real{};
  }
  const real floor = real{} + exp2_floor<T>;
  const real limit2 = -floor;  // u² beyond: the kernel weight is floored
  const real scale = real{} + kernel.softmax_scale;
  T* num = ws.numerators.data();
  T* slopes = ws.slopes.data();
  for (std::size_t j = 0; j < m; ++j) {
    const T centre_hi = kernel.centre_hi[j], centre_lo = kernel.centre_lo[j];
    const T g = Backward ? grad[j] : T(0);
    real u[V], uu[V], k[V], e[V];
#pragma GCC unroll 8
    for (std::size_t v = 0; v < V; ++v) {
      u[v] = centre_hi - hi[v];
      if constexpr (split) u[v] += centre_lo - lo[v];
      uu[v] = u[v] * u[v];  // may be +∞ for samples clamped at ±1e30
      k[v] = uu[v];
      S::clamp_nonnegative(k[v], limit2);
    }
    S::exp2_negated(k);
#pragma GCC unroll 8
    for (std::size_t v = 0; v < V; ++v) {
      // A sample where the weight is floored (≥ 20 kernel widths from the bin, or infinitely
      // far) gets an exact zero slope: its true value is below 1e-36.
      if constexpr (Backward)
        store(slopes + (j * V + v) * w, uu[v] < limit2 ? real(k[v] * u[v]) : real{});
      e[v] = k[v] * scale;  // w_j in base-2 units
      if constexpr (ConstantShift) e[v] -= scale;
    }
    if constexpr (ConstantShift) {
      S::exp2(e);
#pragma GCC unroll 8
      for (std::size_t v = 0; v < V; ++v) {
        const real excess = e[v] - kernel.base;
        sum[v] += excess;
        if constexpr (Backward) weighted[v] += excess * g;
      }
    } else {
#pragma GCC unroll 8
      for (std::size_t v = 0; v < V; ++v)
        shift[v] = j == 0 ? e[v] : (e[v] > shift[v] ? e[v] : shift[v]);
    }
#pragma GCC unroll 8
    for (std::size_t v = 0; v < V; ++v) store(num + (j * V + v) * w, e[v]);
  }
  if constexpr (ConstantShift) {
#pragma GCC unroll 8
    for (std::size_t v = 0; v < V; ++v) {
      sum[v] += kernel.base_total;
      if constexpr (Backward) weighted[v] += kernel.base * grad_sum;
    }
    return;
  }
  for (std::size_t j = 0; j < m; ++j) {
    const T g = Backward ? grad[j] : T(0);
    real e[V];
#pragma GCC unroll 8
    for (std::size_t v = 0; v < V; ++v) {
      load(e[v], num + (j * V + v) * w);
      e[v] -= shift[v];
      e[v] = e[v] < floor ? floor : e[v];  // the maximum's term is 1: this changes no sum
    }
    S::exp2(e);
#pragma GCC unroll 8
    for (std::size_t v = 0; v < V; ++v) {
      sum[v] += e[v];
      if constexpr (Backward) weighted[v] += e[v] * g;
      store(num + (j * V + v) * w, e[v]);
    }
  }
}

/// Forward body: hist[j] += Σ_t weight_t p_jt over samples x[0, cnt).
template <std::size_t Bytes, bool ConstantShift, class T>
SEDLOSS_ALWAYS_INLINE void soft_histogram_tile_impl(const histogram_kernel<T>& kernel,
                                                    const double* x, const double* weight,
                                                    std::size_t cnt, tile_workspace<T>& ws,
                                                    double* hist) {
  using S = simd<T, Bytes>;
  using real = typename S::real;
  constexpr std::size_t w = S::lanes, V = group_vectors<Bytes>;
  const std::size_t m = kernel.m;
  split_samples(kernel, x, weight, cnt, ws);
  const T* num = ws.numerators.data();
  T* sums = ws.sums.data();
  std::fill(sums, sums + m * w, T(0));
  for (std::size_t t = 0; t < cnt; t += V * w) {
    real sum[V], unused[V], inv[V];
    softmax_numerators<Bytes, T, false, ConstantShift>(kernel, nullptr, T(0), t, ws, sum, unused);
#pragma GCC unroll 8
    for (std::size_t v = 0; v < V; ++v) {
      load(inv[v], ws.weight + t + v * w);
      inv[v] /= sum[v];
    }
    for (std::size_t j = 0; j < m; ++j) {
      real acc;
      load(acc, sums + j * w);
#pragma GCC unroll 8
      for (std::size_t v = 0; v < V; ++v) {
        real e;
        load(e, num + (j * V + v) * w);
        acc += e * inv[v];
      }
      store(sums + j * w, acc);
    }
  }
  for (std::size_t j = 0; j < m; ++j) hist[j] += sum_in_order(sums + j * w, w);
}

/// Backward body, from grad = centred ∂L/∂(Σ_t p_jt) (centred_gradient):
///   ∂L/∂w_jt = p_jt (g_j − Σ_k p_kt g_k),  ∂w_jt/∂x_t = λ1·2(C_j − x_t)/λ2 · e^{−(C_j−x_t)²/λ2}
///   = −∂w_jt/∂C_j, each sample weighted by weight_t. Writes grad_x[t] (cnt values; 0 where
/// weight_t = 0) and adds into grad_centres[j] (m values).
template <std::size_t Bytes, bool ConstantShift, class T>
SEDLOSS_ALWAYS_INLINE void soft_histogram_tile_backward_impl(const histogram_kernel<T>& kernel,
                                                             const T* grad, const double* x,
                                                             const double* weight, std::size_t cnt,
                                                             tile_workspace<T>& ws, double* grad_x,
                                                             double* grad_centres) {
  using S = simd<T, Bytes>;
  using real = typename S::real;
  constexpr std::size_t w = S::lanes, V = group_vectors<Bytes>;
  const std::size_t m = kernel.m;
  split_samples(kernel, x, weight, cnt, ws);
  const T* num = ws.numerators.data();
  const T* slopes = ws.slopes.data();
  T grad_sum = T(0);  // ≈ 0: g is centred
  for (std::size_t j = 0; j < m; ++j) grad_sum += grad[j];
  T* sums = ws.sums.data();
  std::fill(sums, sums + m * w, T(0));
  for (std::size_t t = 0; t < cnt; t += V * w) {
    real sum[V], weighted[V], offset[V], factor[V], gx[V];
    softmax_numerators<Bytes, T, true, ConstantShift>(kernel, grad, grad_sum, t, ws, sum, weighted);
#pragma GCC unroll 8
    for (std::size_t v = 0; v < V; ++v) {
      real inv;
      load(inv, ws.weight + t + v * w);
      inv /= sum[v];
      factor[v] = inv * kernel.slope;
      offset[v] = -(weighted[v] * inv) * factor[v];
      gx[v] = real{};
    }
    for (std::size_t j = 0; j < m; ++j) {
      const T g = grad[j];
      real acc;
      load(acc, sums + j * w);
#pragma GCC unroll 8
      for (std::size_t v = 0; v < V; ++v) {
        real e, slope;
        load(e, num + (j * V + v) * w);
        load(slope, slopes + (j * V + v) * w);
        // (g_j − Σ_k p_k g_k)·factor as one fused multiply-add (absolute error ≤ an ulp of
        // the larger term, as the subtraction first would be).
        const real term = (e * slope) * (g * factor[v] + offset[v]);
        gx[v] += term;
        acc += term;
      }
      store(sums + j * w, acc);
    }
#pragma GCC unroll 8
    for (std::size_t v = 0; v < V; ++v) store(ws.grad + t + v * w, gx[v]);
  }
  for (std::size_t t = 0; t < cnt; ++t) grad_x[t] = static_cast<double>(ws.grad[t]);
  for (std::size_t j = 0; j < m; ++j) grad_centres[j] -= sum_in_order(sums + j * w, w);
}

/// The two tile kernels for dispatch(), each with the softmax shift chosen once per tile.
struct soft_histogram_forward_kernel {
  template <std::size_t Bytes, class T>
  SEDLOSS_ALWAYS_INLINE static void run(const histogram_kernel<T>& kernel, const double* x,
                                        const double* weight, std::size_t cnt,
                                        tile_workspace<T>& ws, double* hist) {
    if (kernel.constant_shift)
      soft_histogram_tile_impl<Bytes, true>(kernel, x, weight, cnt, ws, hist);
    else
      soft_histogram_tile_impl<Bytes, false>(kernel, x, weight, cnt, ws, hist);
  }
};
struct soft_histogram_backward_kernel {
  template <std::size_t Bytes, class T>
  SEDLOSS_ALWAYS_INLINE static void run(const histogram_kernel<T>& kernel, const T* grad,
                                        const double* x, const double* weight, std::size_t cnt,
                                        tile_workspace<T>& ws, double* grad_x,
                                        double* grad_centres) {
    if (kernel.constant_shift)
      soft_histogram_tile_backward_impl<Bytes, true>(kernel, grad, x, weight, cnt, ws, grad_x,
                                                     grad_centres);
    else
      soft_histogram_tile_backward_impl<Bytes, false>(kernel, grad, x, weight, cnt, ws, grad_x,
                                                      grad_centres);
  }
};

/// Forward: hist[j] += Σ_t weight_t p_jt over samples x[0, cnt), 0 < cnt ≤ tile_size, weight_t
/// ∈ {0, 1} (null: all 1). Unnormalised: the caller divides by n.
template <class T>
inline void soft_histogram_tile(const histogram_kernel<T>& kernel, const double* x,
                                const double* weight, std::size_t cnt, tile_workspace<T>& ws,
                                double* hist) {
  dispatch<soft_histogram_forward_kernel>(kernel, x, weight, cnt, ws, hist);
}

/// Backward of soft_histogram_tile (see soft_histogram_tile_backward_impl); `grad` from
/// centred_gradient.
template <class T>
inline void soft_histogram_tile_backward(const histogram_kernel<T>& kernel, const T* grad,
                                         const double* x, const double* weight, std::size_t cnt,
                                         tile_workspace<T>& ws, double* grad_x,
                                         double* grad_centres) {
  dispatch<soft_histogram_backward_kernel>(kernel, grad, x, weight, cnt, ws, grad_x, grad_centres);
}

}  // namespace sedloss::detail
