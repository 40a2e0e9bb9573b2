#pragma once
/// \file sed_loss.hpp
/// The SEDNet loss per scale and over scales (paper §3.4, SPEC "Combined loss"), fused:
/// value, breakdown and analytic gradients w.r.t. predicted disparity and log σ, including the
/// path through μ and b into the bin centres. Extra memory O(m) (and a grid of at most 8192
/// nodes for tabulated histograms); no n×m or n-sized buffer.
///
/// Passes over the pixels (each a deterministic block reduction, see detail/blocks.hpp):
///   1. per block: valid count, Σε and the squares about a reference (block_moments, one
///      sweep) → μ and b (and the finiteness checks);
///   2. both soft histograms (or their deposits on the grid), likelihood sums, inlier count
///      → loss;
///   3. (gradients) per-pixel gradients, recomputing the histogram weights (or interpolating),
///      and Σ_i ∂L/∂C_j;
///   4. (grad_pred) add the μ/b path ∂L/∂ε_i += A + B(ε_i − μ) and apply sign(pred − gt); in
///      pass 3 instead where A and B are known before it (tabulated histograms, or no gradient
///      through the centres).

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/fused_kernels.hpp"
#include "sedloss/detail/tabulated_histogram.hpp"
#include "sedloss/error.hpp"
#include "sedloss/losses/bins.hpp"
#include "sedloss/losses/inliers.hpp"
#include "sedloss/losses/kl_divergence.hpp"
#include "sedloss/losses/moments.hpp"
#include "sedloss/losses/nll.hpp"
#include "sedloss/losses/reducer.hpp"
#include "sedloss/losses/soft_histogram.hpp"
#include "sedloss/view.hpp"

namespace sedloss {

namespace detail {

// Per-pixel work of the loss: kernels for dispatch() (compiled for the widest vectors the CPU
// runs), on raw pointers, branch-free so that they vectorise.

/// The per-pixel inputs. A pixel is valid where mask ≠ 0, or (no mask) 0 < gt < max_disp,
/// tested as gt < gt_bound, the smallest Scalar ≥ max_disp (the same for every Scalar gt).
template <class Scalar>
struct pixel_inputs {
  pixel_inputs(const Scalar* p, const Scalar* g, const Scalar* s, const std::uint8_t* m,
               double max_disp)
      : pred(p), gt(g), log_sigma(s), mask(m) {
    constexpr double largest = static_cast<double>(std::numeric_limits<Scalar>::max());
    constexpr Scalar infinity = std::numeric_limits<Scalar>::infinity();
    gt_bound = max_disp > largest
                   ? infinity
                   : (max_disp < -largest ? -infinity : static_cast<Scalar>(max_disp));
    if (static_cast<double>(gt_bound) < max_disp) gt_bound = std::nextafter(gt_bound, infinity);
  }
  const Scalar* pred;
  const Scalar* gt;
  const Scalar* log_sigma;   ///< null: not used (smooth-L1)
  const std::uint8_t* mask;  ///< null: validity from gt
  Scalar gt_bound = Scalar(0);
};

/// valid[t] (1 or 0) and error[t] = |pred − gt| in double for the pixels start + t, t < len ≤ N.
template <class Scalar>
SEDLOSS_ALWAYS_INLINE void valid_errors(const pixel_inputs<Scalar>& in, std::size_t start,
                                        std::size_t len, double* __restrict valid,
                                        double* __restrict error) noexcept {
  const Scalar* __restrict pred = in.pred + start;
  const Scalar* __restrict gt = in.gt + start;
  if (in.mask != nullptr) {
    const std::uint8_t* __restrict mask = in.mask + start;
    for (std::size_t t = 0; t < len; ++t) valid[t] = mask[t] != 0 ? 1.0 : 0.0;
  } else {
    const Scalar bound = in.gt_bound;
    for (std::size_t t = 0; t < len; ++t)
      valid[t] = (gt[t] > Scalar(0)) & (gt[t] < bound) ? 1.0 : 0.0;
  }
  for (std::size_t t = 0; t < len; ++t)
    error[t] = std::fabs(static_cast<double>(pred[t]) - static_cast<double>(gt[t]));
}

/// Σ(x − K)² of a group from its Σ(x − c)² and Σ(x − c) about any c, shift = c − K:
///   Σ(x − K)² = Σ(x − c)² + 2(c − K)·Σ(x − c) + n (c − K)²,
/// exact for any c, so the rounding of c cancels (the middle term, ≈ 0, carries it).
inline double shifted_squares(double squares, double deviation, double count,
                              double shift) noexcept {
  return squares + 2.0 * shift * deviation + count * shift * shift;
}

/// Pass 1 over one block: the valid pixels' count n, Σε and, about a reference K (the mean of
/// the block's first tile with a valid pixel), Σ(ε − K) and Σ(ε − K)²; and whether every
/// pred, gt (and log σ, where used) is finite.
struct block_moments {
  double count = 0.0, sum = 0.0, reference = 0.0, shifted_sum = 0.0, shifted_squares = 0.0;
  bool finite = true;
};

/// block_moments of [begin, end), in one sweep of memory: each tile's squares are summed about
/// the tile's own mean μ_t (a second loop, over the tile in L1) and moved to K exactly
/// (shifted_squares).
struct error_moments_kernel {
  template <std::size_t Bytes, class Scalar>
  SEDLOSS_ALWAYS_INLINE static void run(const pixel_inputs<Scalar>& in, std::size_t begin,
                                        std::size_t end, block_moments& out) {
    constexpr std::size_t N = tile_size;
    double valid[N], error[N], term[N], square[N];
    bool finite = true, referenced = false;
    for (std::size_t start = begin; start < end; start += N) {
      const std::size_t len = std::min(N, end - start);
      finite = finite & all_finite(in.pred, start, start + len) &
               all_finite(in.gt, start, start + len) &
               (in.log_sigma == nullptr || all_finite(in.log_sigma, start, start + len));
      valid_errors(in, start, len, valid, error);
      const double count = sum_by_lanes(valid, len);
      if (count == 0.0) continue;
      for (std::size_t t = 0; t < len; ++t) term[t] = valid[t] * error[t];
      const double sum = sum_by_lanes(term, len), tile_mean = sum / count;
      for (std::size_t t = 0; t < len; ++t) {  // non-finite inputs throw later
        term[t] = valid[t] * (error[t] - tile_mean);
        square[t] = term[t] * term[t];
      }
      const double deviation = sum_by_lanes(term, len), squares = sum_by_lanes(square, len);
      if (!referenced) out.reference = tile_mean;
      referenced = true;
      const double shift = tile_mean - out.reference;
      out.count += count;
      out.sum += sum;
      out.shifted_sum += deviation + count * shift;
      out.shifted_squares += shifted_squares(squares, deviation, count, shift);
    }
    out.finite = finite;
  }
};

/// The first valid pixel of [begin, end) whose error |pred − gt| is not ≤ limit (end if none).
template <class Scalar>
std::size_t first_large_error(const pixel_inputs<Scalar>& in, std::size_t begin, std::size_t end,
                              double limit) noexcept {
  double valid[tile_size], error[tile_size];
  for (std::size_t start = begin; start < end; start += tile_size) {
    const std::size_t len = std::min(tile_size, end - start);
    valid_errors(in, start, len, valid, error);
    for (std::size_t t = 0; t < len; ++t)
      if (valid[t] != 0.0 && !(error[t] <= limit)) return start + t;
  }
  return end;
}

/// The power of two of grad_scale that sed_loss_scale leaves out of its passes and applies
/// where it stores the gradients: 1 for |grad_scale| in [2^-32, 2^32] (and 0), else
/// 2^ilogb(grad_scale), so that the passes run at grad_scale / it ∈ [1, 2).
inline double outer_grad_scale(double grad_scale) noexcept {
  const double magnitude = std::fabs(grad_scale);
  if (magnitude == 0.0 || (magnitude >= 0x1p-32 && magnitude <= 0x1p32)) return 1.0;
  return std::ldexp(1.0, std::ilogb(grad_scale));
}

/// A tile of pixels for the tile kernels, of one of two kinds:
/// - dense (first = its first index): a chunk of consecutive pixels, at least half of them valid,
///   weight 1 for the valid ones and 0 for the others (they add exact zeros everywhere);
/// - compacted (first = none, index = theirs): valid pixels gathered from sparser chunks.
/// Compaction may run past tile_size by less than one chunk, hence the capacity 2·tile_size.
struct pixel_tile {
  static constexpr std::size_t none = static_cast<std::size_t>(-1);
  std::size_t first = none;
  std::size_t index[2 * tile_size];
  double weight[2 * tile_size];  ///< 1 or 0
  double error[2 * tile_size];
  double log_sigma[2 * tile_size];
  double sigma[tile_size];
  double inv_sigma[tile_size];
  double inlier[tile_size];  ///< 1 or 0 (0 where weight is 0)
};

/// Adds the chunk [start, start + len) (len ≤ tile_size) to `tile`, which holds `count`
/// (< tile_size) compacted pixels: as a dense tile when the tile is empty and at least half of
/// the chunk is valid, else by compaction. The chunk is written straight behind the compacted
/// pixels and compacted in place (the write position never passes the read position).
struct gather_kernel {
  template <std::size_t Bytes, class Scalar>
  SEDLOSS_ALWAYS_INLINE static void run(const pixel_inputs<Scalar>& in, std::size_t start,
                                        std::size_t len, pixel_tile& tile, std::size_t& count) {
    const std::size_t c0 = count;
    double* valid = tile.weight + c0;  // not restrict: the compaction below rewrites them
    double* error = tile.error + c0;
    double* log_sigma = tile.log_sigma + c0;
    valid_errors(in, start, len, valid, error);
    if (in.log_sigma != nullptr) {
      const Scalar* __restrict s = in.log_sigma + start;
      for (std::size_t t = 0; t < len; ++t) log_sigma[t] = static_cast<double>(s[t]);
    } else {
      for (std::size_t t = 0; t < len; ++t) log_sigma[t] = 0.0;
    }
    const double valid_count = sum_by_lanes(valid, len);
    if (c0 == 0 && 2.0 * valid_count >= static_cast<double>(len)) {
      tile.first = start;
      count = len;
      return;
    }
    tile.first = pixel_tile::none;
    std::size_t c = c0;
    for (std::size_t t = 0; t < len; ++t) {  // branch-free compaction, c ≤ c0 + t
      const double keep = tile.weight[c0 + t], e = tile.error[c0 + t];
      const double s = tile.log_sigma[c0 + t];
      tile.index[c] = start + t;
      tile.weight[c] = 1.0;
      tile.error[c] = e;
      tile.log_sigma[c] = s;
      c += keep != 0.0 ? 1 : 0;
    }
    count = c;
  }
};

/// Per pixel of a tile: σ = e^s and 1/σ (in double: s = ±100 stays finite), the inlier flag,
/// and ℓ with its derivatives (smooth-L1 of ε, β = 1, for the GwcNet baseline).
struct tile_likelihood_kernel {
  template <std::size_t Bytes>
  SEDLOSS_ALWAYS_INLINE static void run(pixel_tile& tile, std::size_t cnt, bool smooth_l1,
                                        bool has_sigma, likelihood kind,
                                        const inlier_options& inliers, double mean, double std,
                                        double* __restrict value, double* __restrict d_error,
                                        double* __restrict d_log_sigma) {
    if (has_sigma) {
      vexp_for<Bytes>(tile.log_sigma, tile.sigma, cnt);
      for (std::size_t t = 0; t < cnt; ++t) tile.inv_sigma[t] = 1.0 / tile.sigma[t];
    }
    inlier_flags(inliers, mean, std, tile.error, cnt, tile.inlier);
    for (std::size_t t = 0; t < cnt; ++t) tile.inlier[t] *= tile.weight[t];
    if (smooth_l1) {
      for (std::size_t t = 0; t < cnt; ++t) {
        const double e = tile.error[t], quadratic = 0.5 * e * e, linear = e - 0.5;
        value[t] = e < 1.0 ? quadratic : linear;
        d_error[t] = e < 1.0 ? e : 1.0;
        d_log_sigma[t] = 0.0;
      }
    } else if (kind == likelihood::laplace) {
      nll_values<likelihood::laplace>(tile, cnt, value, d_error, d_log_sigma);
    } else {
      nll_values<likelihood::gaussian>(tile, cnt, value, d_error, d_log_sigma);
    }
  }
  /// One loop per likelihood, so that each vectorises.
  template <likelihood Kind>
  SEDLOSS_ALWAYS_INLINE static void nll_values(const pixel_tile& tile, std::size_t cnt,
                                               double* __restrict value, double* __restrict d_error,
                                               double* __restrict d_log_sigma) {
    for (std::size_t t = 0; t < cnt; ++t) {
      const nll_value v =
          nll_from_inverse_sigma(Kind, tile.error[t], tile.log_sigma[t], tile.inv_sigma[t]);
      value[t] = v.value;
      d_error[t] = v.d_error;
      d_log_sigma[t] = v.d_log_sigma;
    }
  }
};

/// Σ_t inlier·ℓ, Σ_t weight·ℓ and Σ_t inlier over a tile, added to sums[0..2] (the order of
/// the reduced statistics, docs/design.md; selects: ℓ may be ∞ where the weight is 0).
struct tile_nll_sums_kernel {
  template <std::size_t Bytes>
  SEDLOSS_ALWAYS_INLINE static void run(const pixel_tile& tile, std::size_t cnt,
                                        const double* __restrict value, double* sums) {
    double of_valid[tile_size], of_inliers[tile_size];
    for (std::size_t t = 0; t < cnt; ++t) {
      const double v = value[t];
      of_valid[t] = tile.weight[t] != 0.0 ? v : 0.0;
      of_inliers[t] = tile.inlier[t] != 0.0 ? v : 0.0;
    }
    sums[0] += sum_by_lanes(of_inliers, cnt);
    sums[1] += sum_by_lanes(of_valid, cnt);
    sums[2] += sum_by_lanes(tile.inlier, cnt);
  }
};

/// The path from ε into pred through μ and b, ∂L/∂ε_i += constant + slope·(ε_i − mean), and the
/// sign of pred − gt: applied by pass 3 when it is known before pass 3 (tabulated histograms,
/// or no gradient through the centres), else by pass 4. The result is multiplied by `scale`, the
/// power of two of grad_scale that the passes leave out (outer_grad_scale).
template <class Scalar>
struct error_to_pred {
  const Scalar* pred;
  const Scalar* gt;
  double constant, slope, mean;
  double scale = 1.0;

  SEDLOSS_ALWAYS_INLINE static double sign(Scalar p, Scalar g) noexcept {
    return (p > g ? 1.0 : 0.0) - (p < g ? 1.0 : 0.0);
  }
  /// ∂L/∂pred from ∂L/∂ε = grad, valid ∈ {0, 1}. valid·(…) + 0 rather than a select (GCC with
  /// -ftrapping-math sinks the arithmetic into a branch and does not vectorise); invalid pixels
  /// get an exact +0 (grad is finite; the scale multiplies that 0, never 0·∞). scale = 1 leaves
  /// every bit as it is; a larger one may overflow to ±∞, which the store saturates.
  SEDLOSS_ALWAYS_INLINE double operator()(double grad, double error, double sign,
                                          double valid) const noexcept {
    return scale * (valid * (sign * (grad + constant + slope * (error - mean)))) + 0.0;
  }
};

/// The per-pixel gradients of a tile: grad_error += coef·∂ℓ/∂ε and grad_sigma (∂L/∂σ from the
/// histogram) becomes ∂L/∂s = ∂L/∂σ·σ + coef·∂ℓ/∂s, where selected[t] ≠ 0 (the pixels that
/// take part in ℓ); 0·∞ guarded where σ overflowed. With `path` (else null) grad_error then
/// becomes ∂L/∂pred, as pred_gradient_kernel computes it. grad_sigma is multiplied by
/// sigma_scale (as path multiplies grad_error). Then both are stored, saturated, into
/// grad_pred and grad_log_sigma (each may be null): contiguously for a dense tile (0 where
/// invalid), else to the tile's pixel indices.
struct tile_gradient_kernel {
  template <std::size_t Bytes, class Scalar>
  SEDLOSS_ALWAYS_INLINE static void run(const pixel_tile& tile, std::size_t cnt,
                                        const double* __restrict selected, double coef,
                                        const double* __restrict d_error,
                                        const double* __restrict d_log_sigma,
                                        double* __restrict grad_error,
                                        double* __restrict grad_sigma,
                                        const error_to_pred<Scalar>* path, double sigma_scale,
                                        Scalar* grad_pred, Scalar* grad_log_sigma) {
    for (std::size_t t = 0; t < cnt; ++t) {
      const double e = coef * d_error[t], s = coef * d_log_sigma[t];
      const double through_sigma = grad_sigma[t] * tile.sigma[t];
      const bool in = selected[t] != 0.0;
      grad_error[t] += in ? e : 0.0;
      grad_sigma[t] = (grad_sigma[t] == 0.0 ? 0.0 : through_sigma) + (in ? s : 0.0);
    }
    if (sigma_scale != 1.0)  // may overflow to ±∞: saturated below
      for (std::size_t t = 0; t < cnt; ++t) grad_sigma[t] *= sigma_scale;
    if (path != nullptr) {
      double sign[tile_size];
      if (tile.first != pixel_tile::none) {
        const Scalar* __restrict pred = path->pred + tile.first;
        const Scalar* __restrict gt = path->gt + tile.first;
        for (std::size_t t = 0; t < cnt; ++t) sign[t] = path->sign(pred[t], gt[t]);
      } else {
        for (std::size_t t = 0; t < cnt; ++t)
          sign[t] = path->sign(path->pred[tile.index[t]], path->gt[tile.index[t]]);
      }
      const error_to_pred<Scalar> to_pred = *path;
      for (std::size_t t = 0; t < cnt; ++t)
        grad_error[t] = to_pred(grad_error[t], tile.error[t], sign[t], tile.weight[t]);
    }
    if (tile.first != pixel_tile::none) {
      if (grad_pred != nullptr) saturate_into(grad_error, cnt, grad_pred + tile.first);
      if (grad_log_sigma != nullptr) saturate_into(grad_sigma, cnt, grad_log_sigma + tile.first);
      return;
    }
    if (grad_pred != nullptr)
      for (std::size_t t = 0; t < cnt; ++t)
        grad_pred[tile.index[t]] = saturate<Scalar>(grad_error[t]);
    if (grad_log_sigma != nullptr)
      for (std::size_t t = 0; t < cnt; ++t)
        grad_log_sigma[tile.index[t]] = saturate<Scalar>(grad_sigma[t]);
  }
};

/// Pass 4: grad = saturate(path(grad)) on [begin, end) (error_to_pred; 0 where invalid).
struct pred_gradient_kernel {
  template <std::size_t Bytes, class Scalar>
  SEDLOSS_ALWAYS_INLINE static void run(const pixel_inputs<Scalar>& in, std::size_t begin,
                                        std::size_t end, const error_to_pred<Scalar>& path,
                                        Scalar* grad_pred) {
    constexpr std::size_t N = tile_size;
    double valid[N], error[N];
    for (std::size_t start = begin; start < end; start += N) {
      const std::size_t len = std::min(N, end - start);
      valid_errors(in, start, len, valid, error);
      const Scalar* __restrict pred = in.pred + start;
      const Scalar* __restrict gt = in.gt + start;
      Scalar* __restrict grad = grad_pred + start;
      double value[N];
      for (std::size_t t = 0; t < len; ++t)
        value[t] =
            path(static_cast<double>(grad[t]), error[t], path.sign(pred[t], gt[t]), valid[t]);
      saturate_into(value, len, grad);
    }
  }
};

}  // namespace detail

/// uc: SEDNet, mean_inliers(ℓ) + KL(H_ε ‖ H_σ) over all valid pixels (reference "UC");
/// kg: mean_inliers(ℓ) alone (reference "KG", L_log); smooth_l1: mean_inliers smoothL1(d̂ − d),
/// β = 1 (GwcNet baseline; log σ unused).
enum class loss_type { uc, kg, smooth_l1 };

/// How sed_loss_scale evaluates the two soft histograms and their backward.
/// - automatic: for float inputs with at least `tabulation_samples_per_node` valid pixels per
///   node of the grid (detail/tabulated_histogram.hpp; a few thousand nodes, up to b ≈ 20 px at
///   the defaults), p_j(x) and the backward's per-sample functions are tabulated in double and
///   interpolated (≤ 2e-8 relative from the exact softmax: below float's rounding; closer to the
///   double loss than the exact float kernels), and much faster at large n (no exponential per
///   sample and bin; bench/README.md). Else as exact.
/// - exact: every (sample, bin) pair by its two exponentials, in the precision of the inputs.
enum class histogram_evaluation { automatic, exact };

/// automatic evaluation tabulates when n_valid ≥ this × the grid's nodes (each node costs ≈ 4m
/// double exponentials: about as much as 16–24 pixels of the exact kernels, measured) and the grid
/// has at most tabulation_max_nodes nodes (32 bytes each per thread in pass 2, then 96: at most
/// 0.75 MiB). Neither depends on the thread count or the process, so every process of a reducer
/// takes the same path.
inline constexpr std::size_t tabulation_samples_per_node = 32;
inline constexpr std::size_t tabulation_max_nodes = 8192;

/// Largest error |pred − gt| of a valid pixel that sed_loss_scale accepts (2^64 ≈ 1.8e19 px):
/// beyond it Σε and Σ(ε − μ)² could overflow double and μ, b would be ∞ or NaN
/// (docs/limits.md). Far beyond any disparity; an error this large means a diverged network.
inline constexpr double sed_loss_max_error = 0x1p64;

/// Defaults reproduce the reference implementation (SPEC).
struct sed_loss_options {
  loss_type type = loss_type::uc;
  bin_options bins;                  ///< log schedule, 11 bins, α_max = 5, double centres
  soft_histogram_options histogram;  ///< λ1 = 10, λ2 = 5
  inlier_options inliers;            ///< adaptive two-sided, k = 3
  likelihood nll = likelihood::laplace;
  double max_disp = 192.0;          ///< validity 0 < gt < max_disp when no mask is given
  bool detach_centres = false;      ///< true: no gradient through μ and b into the centres
  int threads = 0;                  ///< 0 = OpenMP default; results identical for any value
  const reducer* reduce = nullptr;  ///< optional cross-process sum of the statistics
  histogram_evaluation evaluation = histogram_evaluation::automatic;
};

/// What one scale contributed, for logging. Values are not multiplied by grad_scale.
struct scale_breakdown {
  double loss = 0.0;  ///< nll + kl
  double nll = 0.0;   ///< likelihood (or smooth-L1) mean over inliers (or valid, see below)
  double kl = 0.0;    ///< KL(H_ε ‖ H_σ); 0 unless type == uc and some inlier exists
  double mean = 0.0;  ///< μ of ε over valid pixels
  double std = 0.0;   ///< unbiased b of ε over valid pixels
  std::size_t n_valid = 0;
  std::size_t n_inliers = 0;
  double inlier_fraction = 0.0;    ///< n_inliers / n_valid (0 when n_valid = 0)
  std::vector<double> hist_error;  ///< H_ε (m values; type uc only)
  std::vector<double> hist_sigma;  ///< H_σ (m values; type uc only)
};

namespace detail {

/// sed_loss_scale with the histogram kernels computing in K (with_kernel_precision).
template <class Scalar, class K>
scale_breakdown sed_loss_scale_in(span<const Scalar> pred, span<const Scalar> gt,
                                  span<const Scalar> log_sigma, const sed_loss_options& options,
                                  span<Scalar> grad_pred, span<Scalar> grad_log_sigma,
                                  mask_view mask, double grad_scale) {
  const std::size_t size = pred.size();
  const bool uses_sigma = options.type != loss_type::smooth_l1;
  const bool is_uc = options.type == loss_type::uc;
  SEDLOSS_CHECK(gt.size() == size, "sed_loss_scale: argument 'gt' has "
                                       << gt.size() << " elements, 'pred' has " << size);
  SEDLOSS_CHECK(log_sigma.size() == size || (!uses_sigma && log_sigma.empty()),
                "sed_loss_scale: argument 'log_sigma' has " << log_sigma.size()
                                                            << " elements, 'pred' has " << size);
  SEDLOSS_CHECK(grad_pred.empty() || grad_pred.size() == size,
                "sed_loss_scale: argument 'grad_pred' has " << grad_pred.size()
                                                            << " elements, 'pred' has " << size);
  SEDLOSS_CHECK(grad_log_sigma.empty() || grad_log_sigma.size() == size,
                "sed_loss_scale: argument 'grad_log_sigma' has "
                    << grad_log_sigma.size() << " elements, 'pred' has " << size);
  SEDLOSS_CHECK(mask.empty() || mask.size() == size, "sed_loss_scale: argument 'mask' has "
                                                         << mask.size() << " elements, 'pred' has "
                                                         << size);
  check_bin_options(options.bins);
  check_soft_histogram_options(options.histogram);
  check_soft_histogram_range<Scalar>(options.histogram, "sed_loss_scale");
  check_inlier_options(options.inliers);
  SEDLOSS_CHECK(!std::isnan(options.max_disp), "sed_loss_scale: option 'max_disp' is NaN");
  SEDLOSS_CHECK(std::isfinite(grad_scale),
                "sed_loss_scale: argument 'grad_scale' is " << grad_scale << ", need finite");
  // grad_scale = inner · outer: the passes run at inner and the stores apply outer (a power of
  // two; error_to_pred::scale, tile_gradient_kernel's sigma_scale), where a huge grad_scale
  // saturates instead of overflowing inside the kernels. Scaling by a power of two commutes
  // with rounding, and outer = 1 for |grad_scale| in [2^-32, 2^32].
  const double outer = detail::outer_grad_scale(grad_scale), inner = grad_scale / outer;

  const std::size_t m = static_cast<std::size_t>(options.bins.count);
  const bool has_sigma = uses_sigma && !log_sigma.empty();
  const double max_disp = options.max_disp;
  constexpr std::size_t N = detail::tile_size;
  const detail::pixel_inputs<Scalar> inputs(pred.data(), gt.data(),
                                            has_sigma ? log_sigma.data() : nullptr,
                                            mask.empty() ? nullptr : mask.data(), max_disp);
  auto all_reduce = [&](double* data, std::size_t count) {
    if (options.reduce != nullptr) options.reduce->all_reduce_sum(data, count);
  };
  const detail::block_partition blocks = detail::partition_blocks(size);
  const int threads = options.threads;
  auto no_workspace = [] { return 0; };

  // Pass 1: per block the count, Σε and the squares about a reference (block_moments), and
  // the finiteness of each input (the first bad index is searched only on failure).
  std::vector<detail::block_moments> block_stats(blocks.count);
  detail::for_each_block(blocks, threads, no_workspace, [&](std::size_t b, int) {
    detail::dispatch<detail::error_moments_kernel>(inputs, blocks.begin(b), blocks.end(b),
                                                   block_stats[b]);
  });
  const span<const Scalar> arrays[3] = {pred, gt, log_sigma};
  const char* names[3] = {"pred", "gt", "log_sigma"};
  for (std::size_t b = 0; b < blocks.count; ++b) {
    if (block_stats[b].finite) continue;
    for (std::size_t a = 0; a < (has_sigma ? 3u : 2u); ++a) {
      const std::size_t bad =
          detail::first_non_finite(arrays[a].data(), blocks.begin(b), blocks.end(b));
      SEDLOSS_CHECK(bad == blocks.end(b),
                    "sed_loss_scale: argument '" << names[a] << "' is not finite at index " << bad);
    }
  }
  // Errors are ≥ 0: a block whose Σε is within the limit holds no error beyond it.
  for (std::size_t b = 0; b < blocks.count; ++b) {
    if (block_stats[b].sum <= sed_loss_max_error) continue;
    const std::size_t bad =
        detail::first_large_error(inputs, blocks.begin(b), blocks.end(b), sed_loss_max_error);
    SEDLOSS_CHECK(bad == blocks.end(b),
                  "sed_loss_scale: argument 'pred' is "
                      << pred[bad] << " at index " << bad << " where 'gt' is " << gt[bad]
                      << ": the error |pred - gt| exceeds the limit " << sed_loss_max_error
                      << " of the moments (docs/limits.md)");
  }
  double stage1[2] = {0.0, 0.0};
  for (const detail::block_moments& stats_b : block_stats) {
    stage1[0] += stats_b.count;
    stage1[1] += stats_b.sum;
  }
  all_reduce(stage1, 2);

  scale_breakdown out;
  const double n = stage1[0];
  out.n_valid = static_cast<std::size_t>(n);
  if (out.n_valid == 0) {
    for (auto& g : grad_pred) g = Scalar(0);
    for (auto& g : grad_log_sigma) g = Scalar(0);
    return out;
  }
  const double mean = stage1[1] / n;
  out.mean = mean;

  // Σ(ε − μ)², the blocks' squares moved from K_b to μ (shifted_squares), in block order.
  double squares = 0.0;
  for (const detail::block_moments& stats_b : block_stats)
    if (stats_b.count > 0.0)
      squares += detail::shifted_squares(stats_b.shifted_squares, stats_b.shifted_sum,
                                         stats_b.count, stats_b.reference - mean);
  all_reduce(&squares, 1);
  const double std_dev = out.n_valid >= 2 ? std::sqrt(squares / (n - 1.0)) : 0.0;
  out.std = std_dev;
  const moments stats{out.n_valid, mean, std_dev};

  const std::vector<double> alpha = bin_coefficients(options.bins);
  std::vector<double> centres(m);
  bin_centres(alpha, mean, std_dev, centres, options.bins.float32_centres);
  const double lambda1 = options.histogram.lambda1, lambda2 = options.histogram.lambda2;
  const detail::histogram_kernel<K> kernel(centres.data(), m, lambda1, lambda2);
  const bool histograms = is_uc && std_dev > 0.0;  // b = 0: uniform by definition (below)
  // Float inputs on many pixels: the histograms go through a grid (detail/tabulated_histogram.hpp).
  // Deposits: [slot][histogram][node], one slot per thread, claimed by its first block.
  detail::histogram_grid grid;  // cells > 0: tabulated
  const std::size_t slots = static_cast<std::size_t>(detail::thread_count(threads));
  if (std::is_same_v<Scalar, float> && histograms &&
      options.evaluation == histogram_evaluation::automatic && n < 1073741824.0) {
    // (n < 2^30: a node's deposits, Σ_i |L_a(x_i)| ≤ n (|L_a| ≤ 1 on a cell) in units of 2^-32,
    // fit int64)
    grid = detail::make_histogram_grid(centres.data(), m, lambda1, lambda2, tabulation_max_nodes);
    if (n < static_cast<double>(tabulation_samples_per_node * grid.nodes())) grid = {};
  }
  const bool tabulated = grid.cells > 0;
  const std::size_t nodes = tabulated ? grid.nodes() : 0;
  const std::size_t slot_size =
      tabulated ? 2 * detail::deposit_copies * detail::deposit_stride(grid) : 0;
  std::vector<std::int64_t> deposits(tabulated ? slots * slot_size : 0), merged;
  std::atomic<std::size_t> next_slot{0};

  // Tiles of pixels (see detail::pixel_tile) with their ε, s, σ, 1/σ, inlier flags and ℓ;
  // tile(cnt) is called for each, cnt ≤ N, and compacted(start, len) for each chunk of pixels
  // that went into compacted tiles (only its valid pixels will be seen).
  constexpr std::size_t none = detail::pixel_tile::none;
  struct pass_workspace {
    detail::tile_workspace<K> tile;
    detail::stencil_workspace stencil;
    std::int64_t* deposit_slot;  ///< this thread's deposits (pass 2, tabulated)
    detail::pixel_tile values;
    double value[N], d_error[N], d_log_sigma[N], grad_error[N], grad_sigma[N];
  };
  auto make_workspace = [m] {
    return pass_workspace{detail::tile_workspace<K>(m), {}, nullptr, {}, {}, {}, {}, {}, {}};
  };
  auto for_each_tile = [&](std::size_t b, pass_workspace& ws, auto&& tile, auto&& compacted) {
    detail::pixel_tile& tv = ws.values;
    auto flush = [&](std::size_t cnt) {
      detail::dispatch<detail::tile_likelihood_kernel>(tv, cnt, !uses_sigma, has_sigma, options.nll,
                                                       options.inliers, mean, std_dev, ws.value,
                                                       ws.d_error, ws.d_log_sigma);
      tile(cnt);
    };
    std::size_t cnt = 0;
    for (std::size_t start = blocks.begin(b); start < blocks.end(b); start += N) {
      const std::size_t len = std::min(N, blocks.end(b) - start);
      detail::dispatch<detail::gather_kernel>(inputs, start, len, tv, cnt);
      if (tv.first != none) {  // a dense tile
        flush(cnt);
        cnt = 0;
        continue;
      }
      compacted(start, len);
      if (cnt < N) continue;
      flush(N);
      cnt -= N;  // move the overflow of a compaction to the front
      std::copy(tv.index + N, tv.index + N + cnt, tv.index);
      std::copy(tv.error + N, tv.error + N + cnt, tv.error);
      std::copy(tv.log_sigma + N, tv.log_sigma + N + cnt, tv.log_sigma);
    }
    if (cnt > 0) flush(cnt);
  };

  // Pass 2: histogram sums, likelihood sums, inlier count.
  const std::size_t width = 2 * m + 3;
  std::vector<double> partials(width * blocks.count, 0.0);
  detail::for_each_block(blocks, threads, make_workspace, [&](std::size_t b, pass_workspace& ws) {
    double* part = partials.data() + b * width;
    auto tile = [&](std::size_t cnt) {
      const detail::pixel_tile& tv = ws.values;
      detail::dispatch<detail::tile_nll_sums_kernel>(tv, cnt, ws.value, part + 2 * m);
      if (tabulated) {
        if (ws.deposit_slot == nullptr) ws.deposit_slot = deposits.data() + next_slot++ * slot_size;
        detail::dispatch<detail::deposit_kernel>(grid, tv.error, tv.weight, cnt, ws.stencil,
                                                 ws.deposit_slot);
        detail::dispatch<detail::deposit_kernel>(grid, tv.sigma, tv.weight, cnt, ws.stencil,
                                                 ws.deposit_slot + slot_size / 2);
      } else if (histograms) {
        detail::soft_histogram_tile(kernel, tv.error, tv.weight, cnt, ws.tile, part);
        detail::soft_histogram_tile(kernel, tv.sigma, tv.weight, cnt, ws.tile, part + m);
      } else if (is_uc) {  // b = 0: every softmax is 1/m (the same sums the ATen path reduces)
        double valid = 0.0;
        for (std::size_t t = 0; t < cnt; ++t) valid += tv.weight[t];
        for (std::size_t j = 0; j < 2 * m; ++j) part[j] += valid / static_cast<double>(m);
      }
    };
    for_each_tile(b, ws, tile, [](std::size_t, std::size_t) {});
  });
  std::vector<double> stage3(width);
  detail::sum_partials(partials, blocks.count, width, stage3.data());
  if (tabulated) {
    detail::merge_deposits(deposits, next_slot, grid, merged);
    std::vector<std::int64_t>().swap(deposits);  // the per-thread copies are no longer needed
    detail::deposited_histograms(grid, centres.data(), m, lambda1, lambda2, merged.data(),
                                 stage3.data());
  }
  all_reduce(stage3.data(), width);

  const double n_inliers = stage3[2 * m + 2];
  out.n_inliers = static_cast<std::size_t>(n_inliers);
  out.inlier_fraction = n_inliers / n;
  const bool no_inlier = out.n_inliers == 0;
  out.nll = no_inlier ? stage3[2 * m + 1] / n : stage3[2 * m] / n_inliers;
  std::vector<double> grad_hist_error(m, 0.0), grad_hist_sigma(m, 0.0);
  // KL and its gradient vanish identically when b = 0 (uniform histograms); set them exactly.
  const bool kl_active = is_uc && !no_inlier && std_dev > 0.0;
  if (is_uc) {
    out.hist_error.resize(m);
    out.hist_sigma.resize(m);
    // b = 0: every centre is μ, so every sample's softmax is exactly 1/m.
    for (std::size_t j = 0; j < m; ++j) {
      out.hist_error[j] = histograms ? stage3[j] / n : 1.0 / static_cast<double>(m);
      out.hist_sigma[j] = histograms ? stage3[m + j] / n : 1.0 / static_cast<double>(m);
    }
    if (kl_active)
      out.kl = kl_divergence(out.hist_error, out.hist_sigma, grad_hist_error, grad_hist_sigma);
  }
  out.loss = out.nll + out.kl;

  const bool want_pred = !grad_pred.empty(), want_sigma = !grad_log_sigma.empty();
  if (!want_pred && !want_sigma) return out;

  // Pass 3: per-pixel gradients (histograms recomputed per tile) and Σ_i ∂L/∂C_j.
  const double nll_coef = inner / (no_inlier ? n : n_inliers);
  const bool centre_path = kl_active && want_pred && !options.detach_centres;
  for (std::size_t j = 0; j < m; ++j) {
    grad_hist_error[j] *= inner / n;  // ∂L/∂(Σ_i p_ij)
    grad_hist_sigma[j] *= inner / n;
  }
  // The histogram backward runs on ∂L/∂(Σ_i p_ij) / unit and its results are multiplied by
  // unit in double (histogram_gradient_unit: 1 unless the float kernels would overflow).
  const double kernel_slope = static_cast<double>(kernel.slope);
  const double unit =
      std::max(detail::histogram_gradient_unit(grad_hist_error.data(), m, kernel_slope),
               detail::histogram_gradient_unit(grad_hist_sigma.data(), m, kernel_slope));
  if (unit != 1.0)
    for (std::size_t j = 0; j < m; ++j) {
      grad_hist_error[j] /= unit;
      grad_hist_sigma[j] /= unit;
    }
  const std::vector<K> centred_error = detail::centred_gradient<K>(grad_hist_error.data(), m);
  const std::vector<K> centred_sigma = detail::centred_gradient<K>(grad_hist_sigma.data(), m);
  const bool error_backward = kl_active && (want_pred || centre_path);
  const bool sigma_backward = kl_active && (want_sigma || centre_path);
  std::vector<float> gradient_tables;  // tabulated: F̃ per cell of ε's histogram, then of σ's
  centre_gradient tabulated_centres;
  if (tabulated && kl_active) {
    std::vector<double> grad_hists(grad_hist_error);
    grad_hists.insert(grad_hists.end(), grad_hist_sigma.begin(), grad_hist_sigma.end());
    detail::gradient_tables(grid, centres.data(), m, lambda1, lambda2, alpha.data(),
                            grad_hists.data(), merged.data(), gradient_tables,
                            tabulated_centres.d_loss_d_mean, tabulated_centres.d_loss_d_std);
    tabulated_centres.d_loss_d_mean *= unit;
    tabulated_centres.d_loss_d_std *= unit;
  }
  // The μ/b path: known now unless it goes through the centre gradient of the exact kernels,
  // which pass 3 sums.
  moments_vjp path;
  const bool path_in_pass3 = want_pred && (tabulated || !centre_path);
  if (path_in_pass3 && centre_path) {
    double sums[2] = {tabulated_centres.d_loss_d_mean, tabulated_centres.d_loss_d_std};
    all_reduce(sums, 2);
    path = moments_vjp_coefficients(stats, sums[0], sums[1]);
  }
  detail::error_to_pred<Scalar> to_pred{pred.data(), gt.data(), path.constant, path.slope, mean};
  to_pred.scale = outer;
  partials.assign(m * blocks.count, 0.0);
  detail::for_each_block(blocks, threads, make_workspace, [&](std::size_t b, pass_workspace& ws) {
    double* centre_part = partials.data() + b * m;
    auto tile = [&](std::size_t cnt) {
      const detail::pixel_tile& tv = ws.values;
      double* grad_error = ws.grad_error;
      double* grad_sigma = ws.grad_sigma;
      if (error_backward && tabulated)
        detail::dispatch<detail::interpolate_kernel>(grid, gradient_tables.data(), tv.error,
                                                     tv.weight, cnt, ws.stencil, grad_error);
      else if (error_backward)  // writes all cnt values
        detail::soft_histogram_tile_backward(kernel, centred_error.data(), tv.error, tv.weight, cnt,
                                             ws.tile, grad_error, centre_part);
      else
        std::fill_n(grad_error, cnt, 0.0);
      if (sigma_backward && tabulated)
        detail::dispatch<detail::interpolate_kernel>(
            grid, gradient_tables.data() + detail::table_row * nodes, tv.sigma, tv.weight, cnt,
            ws.stencil, grad_sigma);
      else if (sigma_backward)
        detail::soft_histogram_tile_backward(kernel, centred_sigma.data(), tv.sigma, tv.weight, cnt,
                                             ws.tile, grad_sigma, centre_part);
      else
        std::fill_n(grad_sigma, cnt, 0.0);
      if (unit != 1.0)
        for (std::size_t t = 0; t < cnt; ++t) {
          grad_error[t] *= unit;
          grad_sigma[t] *= unit;
        }
      detail::dispatch<detail::tile_gradient_kernel>(
          tv, cnt, no_inlier ? tv.weight : tv.inlier, nll_coef, ws.d_error, ws.d_log_sigma,
          grad_error, grad_sigma, path_in_pass3 ? &to_pred : nullptr, outer,
          want_pred ? grad_pred.data() : nullptr, want_sigma ? grad_log_sigma.data() : nullptr);
    };
    // Dense tiles store every pixel (0 where invalid); a compacted chunk's invalid pixels are
    // zeroed here, before its valid ones are stored by a later tile.
    auto compacted = [&](std::size_t start, std::size_t len) {
      if (want_pred) std::fill_n(grad_pred.data() + start, len, Scalar(0));
      if (want_sigma) std::fill_n(grad_log_sigma.data() + start, len, Scalar(0));
    };
    for_each_tile(b, ws, tile, compacted);
  });
  if (!want_pred || path_in_pass3) return out;

  // Pass 4 (exact kernels with the centre path): the μ/b path and the sign of pred − gt
  // (invalid pixels keep their 0).
  std::vector<double> grad_centres(m);
  detail::sum_partials(partials, blocks.count, m, grad_centres.data());
  for (double& c : grad_centres) c *= unit;
  all_reduce(grad_centres.data(), m);
  const centre_gradient g = bin_centres_backward(alpha, grad_centres);
  path = moments_vjp_coefficients(stats, g.d_loss_d_mean, g.d_loss_d_std);
  to_pred.constant = path.constant;
  to_pred.slope = path.slope;
  detail::for_each_block(blocks, threads, no_workspace, [&](std::size_t b, int) {
    detail::dispatch<detail::pred_gradient_kernel>(inputs, blocks.begin(b), blocks.end(b), to_pred,
                                                   grad_pred.data());
  });
  return out;
}

}  // namespace detail

/// Loss of one scale, ε_i = |pred_i − gt_i|, s_i = log_sigma_i, σ_i = e^{s_i}, over valid pixels
/// (mask nonzero, or 0 < gt < max_disp when `mask` is empty):
///   loss = (1/|I|) Σ_{i∈I} ℓ(ε_i, s_i) + Σ_j H_ε(j) log(H_ε(j)/H_σ(j))      (paper eq. 2, 4–6)
/// with the inlier set I of options.inliers and both histograms on the centres μ + α_j b.
/// Defined degenerate cases: no valid pixel → loss 0, all gradients 0; no inlier → mean of ℓ over
/// all valid pixels and no KL; n = 1 → b = 0; b = 0 → all centres equal μ, both histograms are
/// uniform, KL = 0 and the gradient through b is 0. ∂|x|/∂x at 0 is 0.
/// Gradients (optional, empty = skip; written for every pixel, 0 where invalid) are multiplied by
/// `grad_scale` (any finite value) and saturated at ±max of Scalar. With options.reduce,
/// statistics are summed over processes; the returned values describe the whole batch,
/// gradients cover the local pixels. Float inputs with |λ1| > detail::float_kernel_max_lambda1
/// (20) use double histogram kernels (detail::with_kernel_precision).
/// \throws invalid_argument on size mismatches, NaN/Inf in pred, gt or log_sigma (first index),
/// an error |pred − gt| above sed_loss_max_error (first index), bad options (m < 2, α_max ≤ 0,
/// λ2 ≤ 0, k ≤ 0, λ1 or λ2 outside the range of Scalar: check_soft_histogram_range).
/// log_sigma may be empty for smooth_l1.
template <class Scalar>
scale_breakdown sed_loss_scale(span<const Scalar> pred, span<const Scalar> gt,
                               span<const Scalar> log_sigma, const sed_loss_options& options,
                               span<Scalar> grad_pred = {}, span<Scalar> grad_log_sigma = {},
                               mask_view mask = {}, double grad_scale = 1.0) {
  return detail::with_kernel_precision<Scalar>(options.histogram.lambda1, [&](auto precision) {
    return detail::sed_loss_scale_in<Scalar, decltype(precision)>(
        pred, gt, log_sigma, options, grad_pred, grad_log_sigma, mask, grad_scale);
  });
}

/// Per-scale weights of the reference for K = 4 scales, coarsest first: {0.5, 0.5, 0.7, 1.0}.
inline std::vector<double> default_scale_weights() { return {0.5, 0.5, 0.7, 1.0}; }

/// Total over scales and the per-scale breakdowns.
struct multi_scale_breakdown {
  double total = 0.0;
  std::vector<scale_breakdown> scales;
};

/// L = Σ_k c_k · loss_k (paper §3.4) for K scales sharing `gt` and `mask` (each scale already
/// upsampled to full resolution). `weights` empty = default_scale_weights() (then K must be 4).
/// grad_preds / grad_log_sigmas: empty = skip, else K spans (each may be empty); scale k's
/// gradients are multiplied by c_k. log_sigmas may be empty for smooth_l1.
template <class Scalar>
multi_scale_breakdown sed_loss_multi_scale(
    span<const span<const Scalar>> preds, span<const Scalar> gt,
    span<const span<const Scalar>> log_sigmas, const sed_loss_options& options,
    span<const double> weights = {}, span<const span<Scalar>> grad_preds = {},
    span<const span<Scalar>> grad_log_sigmas = {}, mask_view mask = {}) {
  const std::vector<double> defaults = default_scale_weights();
  const span<const double> c = weights.empty() ? span<const double>(defaults) : weights;
  const std::size_t k = preds.size();
  SEDLOSS_CHECK(c.size() == k, "sed_loss_multi_scale: argument 'weights' has "
                                   << c.size() << " elements, 'preds' has " << k << " scales");
  SEDLOSS_CHECK(
      log_sigmas.size() == k || (log_sigmas.empty() && options.type == loss_type::smooth_l1),
      "sed_loss_multi_scale: argument 'log_sigmas' has " << log_sigmas.size()
                                                         << " scales, 'preds' has " << k);
  SEDLOSS_CHECK(grad_preds.empty() || grad_preds.size() == k,
                "sed_loss_multi_scale: argument 'grad_preds' has " << grad_preds.size()
                                                                   << " scales, 'preds' has " << k);
  SEDLOSS_CHECK(grad_log_sigmas.empty() || grad_log_sigmas.size() == k,
                "sed_loss_multi_scale: argument 'grad_log_sigmas' has "
                    << grad_log_sigmas.size() << " scales, 'preds' has " << k);
  for (std::size_t s = 0; s < k; ++s)
    SEDLOSS_CHECK(std::isfinite(c[s]),
                  "sed_loss_multi_scale: argument 'weights' is " << c[s] << " at index " << s);
  multi_scale_breakdown out;
  out.scales.reserve(k);
  for (std::size_t s = 0; s < k; ++s) {
    out.scales.push_back(sed_loss_scale<Scalar>(
        preds[s], gt, log_sigmas.empty() ? span<const Scalar>() : log_sigmas[s], options,
        grad_preds.empty() ? span<Scalar>() : grad_preds[s],
        grad_log_sigmas.empty() ? span<Scalar>() : grad_log_sigmas[s], mask, c[s]));
    out.total += c[s] * out.scales.back().loss;
  }
  return out;
}

}  // namespace sedloss
