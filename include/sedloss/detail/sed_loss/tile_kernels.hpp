#pragma once
/// \file tile_kernels.hpp
/// The per-pixel work of sed_loss_scale on a tile: the likelihood and the inlier flags, the
/// sums of pass 2, the per-pixel gradients of pass 3 and the μ/b path into pred (pass 3 or 4).
/// Kernels for dispatch() (compiled for the widest vectors the CPU runs), on raw pointers,
/// branch-free so that they vectorise.

#include <algorithm>
#include <cstddef>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/config.hpp"
#include "sedloss/detail/dispatch.hpp"
#include "sedloss/detail/fused_kernels.hpp"
#include "sedloss/detail/sed_loss/pixels.hpp"
#include "sedloss/detail/vector_math.hpp"
#include "sedloss/losses/inliers.hpp"
#include "sedloss/losses/nll.hpp"

namespace sedloss::detail {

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

/// The order of pass 2's reduced sums behind the two histograms' 2m (docs/design.md): ℓ, s and
/// the shifted moments of ε and σ over the inliers and the valid pixels, and the inlier count
/// last. error_squares are Σ(ε − μ)², sigma Σ(σ − K) and sigma_squares Σ(σ − K)², about the
/// reference K of pixel_statistics_settings.
enum pixel_sum : std::size_t {
  nll_inliers,
  nll_valid,
  log_sigma_inliers,
  log_sigma_valid,
  error_inliers,
  error_squares_inliers,
  sigma_inliers,
  sigma_squares_inliers,
  sigma_valid,
  sigma_squares_valid,
  inlier_count,
  pixel_sum_count
};

/// The references the shifted sums of tile_statistics_kernel are taken about: μ for ε, and for
/// σ K = e^{mean s} (the geometric mean of σ, inside the range of the σ), so that the variances
/// from these sums lose no more than a few digits; uses_sigma = false leaves the s and σ sums 0.
struct pixel_statistics_settings {
  double mean_error = 0.0;
  double sigma_reference = 1.0;
  bool uses_sigma = true;
};

/// The sums of pixel_sum over a tile, added to sums[0..pixel_sum_count). Selects, not
/// products: ℓ and σ may be ∞ where the weight is 0.
struct tile_statistics_kernel {
  template <std::size_t Bytes>
  SEDLOSS_ALWAYS_INLINE static void run(const pixel_tile& tile, std::size_t cnt,
                                        const double* __restrict value,
                                        const pixel_statistics_settings& settings, double* sums) {
    // No lambda here: a lambda's body would not inherit the dispatch target.
    double of_valid[tile_size], of_inliers[tile_size], squares_valid[tile_size],
        squares_inliers[tile_size];
    for (std::size_t t = 0; t < cnt; ++t) {
      const double v = value[t];
      of_valid[t] = tile.weight[t] != 0.0 ? v : 0.0;
      of_inliers[t] = tile.inlier[t] != 0.0 ? v : 0.0;
    }
    sums[nll_inliers] += sum_by_lanes(of_inliers, cnt);
    sums[nll_valid] += sum_by_lanes(of_valid, cnt);
    sums[inlier_count] += sum_by_lanes(tile.inlier, cnt);
    const double mean = settings.mean_error;
    for (std::size_t t = 0; t < cnt; ++t) {
      const double d = tile.inlier[t] != 0.0 ? tile.error[t] - mean : 0.0;
      of_inliers[t] = d;
      squares_inliers[t] = d * d;
    }
    sums[error_inliers] += sum_by_lanes(of_inliers, cnt);
    sums[error_squares_inliers] += sum_by_lanes(squares_inliers, cnt);
    if (!settings.uses_sigma) return;
    for (std::size_t t = 0; t < cnt; ++t) {
      const double v = tile.log_sigma[t];
      of_valid[t] = tile.weight[t] != 0.0 ? v : 0.0;
      of_inliers[t] = tile.inlier[t] != 0.0 ? v : 0.0;
    }
    sums[log_sigma_inliers] += sum_by_lanes(of_inliers, cnt);
    sums[log_sigma_valid] += sum_by_lanes(of_valid, cnt);
    const double reference = settings.sigma_reference;
    for (std::size_t t = 0; t < cnt; ++t) {
      const double v = tile.sigma[t] - reference;
      const double dv = tile.weight[t] != 0.0 ? v : 0.0, di = tile.inlier[t] != 0.0 ? v : 0.0;
      of_valid[t] = dv;
      of_inliers[t] = di;
      squares_valid[t] = dv * dv;
      squares_inliers[t] = di * di;
    }
    sums[sigma_inliers] += sum_by_lanes(of_inliers, cnt);
    sums[sigma_valid] += sum_by_lanes(of_valid, cnt);
    sums[sigma_squares_inliers] += sum_by_lanes(squares_inliers, cnt);
    sums[sigma_squares_valid] += sum_by_lanes(squares_valid, cnt);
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

}  // namespace sedloss::detail
