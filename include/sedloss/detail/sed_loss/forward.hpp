#pragma once
/// \file forward.hpp
/// Pass 2 of sed_loss_scale: both soft histograms (or their deposits on the grid), the
/// likelihood sums and the inlier count, reduced; then the loss of the scale from them (paper
/// eq. 2, 4–6) and what the backward needs (forward_state). Included by losses/sed_loss.hpp
/// after the option and breakdown types.

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/fused_kernels.hpp"
#include "sedloss/detail/sed_loss/moments_pass.hpp"
#include "sedloss/detail/sed_loss/plan.hpp"
#include "sedloss/detail/sed_loss/tile_kernels.hpp"
#include "sedloss/detail/sed_loss/tiles.hpp"
#include "sedloss/detail/tabulated_histogram.hpp"
#include "sedloss/losses/kl_divergence.hpp"
#include "sedloss/losses/moments.hpp"

namespace sedloss::detail {

/// What pass 2 leaves for the loss and the backward.
struct forward_state {
  double count = 0.0;  ///< n, the valid pixels (error_moments_result::count)
  moments stats;       ///< μ and b of pass 1
  /// The reduced sums, in the order of docs/design.md: Σ_i p_ij of ε's histogram (m values),
  /// of σ's (m), then the pixel_sum statistics (the inlier count last).
  std::vector<double> sums;
  pixel_statistics_settings references;  ///< what the shifted sums are about
  std::vector<std::int64_t> merged;      ///< the grid's deposits, summed over threads (tabulated)
  /// ∂KL/∂H_ε(j) and ∂KL/∂H_σ(j), set by scale_loss (0 without the KL).
  std::vector<double> grad_hist_error, grad_hist_sigma;

  /// The pixel_sum statistics behind the histograms' sums.
  const double* pixel_sums() const noexcept { return sums.data() + sums.size() - pixel_sum_count; }
  double n_inliers() const noexcept { return pixel_sums()[inlier_count]; }
};

/// Pass 2: per tile the pixel_sum statistics, and the histograms' Σ_i p_ij: by the exact
/// kernels, as deposits on the grid (tabulated; one slot of deposits per thread, claimed by its
/// first block, merged exactly afterwards), or, for b = 0, the uniform 1/m per pixel. Summed
/// in block order, then over processes.
template <class Scalar, class K>
forward_state forward_pass(const pass_inputs<Scalar>& in, const plan& p, const scale_bins<K>& bins,
                           const likelihood_settings& settings,
                           const error_moments_result& moments) {
  const std::size_t m = p.m;
  const block_partition& blocks = in.blocks;
  const histogram_grid& grid = p.grid;
  const histogram_kernel<K>& kernel = bins.kernel;
  // Deposits: [slot][histogram][node], one slot per thread.
  const std::size_t slot_size = p.tabulated ? 2 * deposit_copies * deposit_stride(grid) : 0;
  std::vector<std::int64_t> deposits(p.tabulated ? p.slots * slot_size : 0);
  std::atomic<std::size_t> next_slot{0};

  const std::size_t width = 2 * m + pixel_sum_count;
  std::vector<double> partials(width * blocks.count, 0.0);
  // K = e^{mean s}, its exponent clamped to stay finite (the variance formula holds for any K).
  const pixel_statistics_settings references{
      moments.stats.mean, std::exp(std::clamp(moments.mean_log_sigma, -700.0, 700.0)),
      p.uses_sigma};
  for_each_block(
      blocks, in.threads, [m] { return pass_workspace<K>::make(m); },
      [&](std::size_t b, pass_workspace<K>& ws) {
        double* part = partials.data() + b * width;
        auto tile = [&](std::size_t cnt) {
          const pixel_tile& tv = ws.values;
          dispatch<tile_statistics_kernel>(tv, cnt, ws.value, references, part + 2 * m);
          if (p.tabulated) {
            if (ws.deposit_slot == nullptr)
              ws.deposit_slot = deposits.data() + next_slot++ * slot_size;
            dispatch<deposit_kernel>(grid, tv.error, tv.weight, cnt, ws.stencil, ws.deposit_slot);
            dispatch<deposit_kernel>(grid, tv.sigma, tv.weight, cnt, ws.stencil,
                                     ws.deposit_slot + slot_size / 2);
          } else if (p.histograms) {
            soft_histogram_tile(kernel, tv.error, tv.weight, cnt, ws.tile, part);
            soft_histogram_tile(kernel, tv.sigma, tv.weight, cnt, ws.tile, part + m);
          } else if (p.is_uc) {  // b = 0: every softmax is 1/m (the same sums the ATen path
                                 // reduces)
            double valid = 0.0;
            for (std::size_t t = 0; t < cnt; ++t) valid += tv.weight[t];
            for (std::size_t j = 0; j < 2 * m; ++j) part[j] += valid / static_cast<double>(m);
          }
        };
        for_each_tile(in, settings, b, ws, tile, [](std::size_t, std::size_t) {});
      });
  forward_state state;
  state.count = moments.count;
  state.stats = moments.stats;
  state.references = references;
  state.sums.resize(width);
  sum_partials(partials, blocks.count, width, state.sums.data());
  if (p.tabulated) {
    merge_deposits(deposits, next_slot, grid, state.merged);
    std::vector<std::int64_t>().swap(deposits);  // the per-thread copies are no longer needed
    deposited_histograms(grid, bins.centres.data(), m, bins.lambda1, bins.lambda2,
                         state.merged.data(), state.sums.data());
  }
  in.all_reduce(state.sums.data(), width);
  return state;
}

/// The unbiased standard deviation from the sums of (x − K) and (x − K)² about any K
/// (0 for n < 2; +∞ when the squares overflowed).
inline double std_from_shifted_sums(double count, double deviation, double squares) noexcept {
  if (count < 2.0) return 0.0;
  if (!std::isfinite(squares)) return std::numeric_limits<double>::infinity();
  return std::sqrt(std::max(0.0, squares - deviation * deviation / count) / (count - 1.0));
}

/// The logged statistics of the valid pixels and of the inliers (out.valid, out.inliers) from
/// the pixel_sum statistics `sums` about `ref`, and n, μ and b of the valid pixels' errors.
/// Shared with the adapter's ATen path, which reduces the same sums.
inline void pixel_statistics(double n, const moments& stats, const double* sums,
                             const pixel_statistics_settings& ref, scale_breakdown& out) {
  auto fill = [&](pixel_set_statistics& set, double count, pixel_sum nll, pixel_sum log_sigma,
                  pixel_sum sigma, pixel_sum sigma_squares) {
    set.count = static_cast<std::size_t>(count);
    if (count == 0.0) return;
    set.mean_nll = sums[nll] / count;
    if (!ref.uses_sigma) return;
    set.mean_log_sigma = sums[log_sigma] / count;
    set.mean_distance = set.mean_nll - set.mean_log_sigma;
    set.std_sigma = std_from_shifted_sums(count, sums[sigma], sums[sigma_squares]);
  };
  const double n_inliers = sums[inlier_count];
  fill(out.valid, n, nll_valid, log_sigma_valid, sigma_valid, sigma_squares_valid);
  out.valid.mean_error = stats.mean;
  out.valid.std_error = stats.std;
  fill(out.inliers, n_inliers, nll_inliers, log_sigma_inliers, sigma_inliers,
       sigma_squares_inliers);
  if (n_inliers > 0.0) {
    out.inliers.mean_error = ref.mean_error + sums[error_inliers] / n_inliers;
    out.inliers.std_error =
        std_from_shifted_sums(n_inliers, sums[error_inliers], sums[error_squares_inliers]);
  }
}

/// The loss of the scale from the reduced sums of pass 2 into `out` (nll, kl, loss, the inlier
/// count and fraction, the histograms, the pixel statistics), and the KL's gradient w.r.t. both
/// histograms into `state`. nll is the mean of ℓ over the inliers, or over all valid pixels
/// when there is none; for b = 0 both histograms are uniform, 1/m, and the KL is 0.
inline void scale_loss(const plan& p, forward_state& state, scale_breakdown& out) {
  const std::size_t m = p.m;
  const std::vector<double>& sums = state.sums;
  const double n = state.count, n_inliers = state.n_inliers();
  out.n_inliers = static_cast<std::size_t>(n_inliers);
  out.inlier_fraction = n_inliers / n;
  pixel_statistics(n, state.stats, state.pixel_sums(), state.references, out);
  out.nll = p.no_inlier ? out.valid.mean_nll : out.inliers.mean_nll;
  state.grad_hist_error.assign(m, 0.0);
  state.grad_hist_sigma.assign(m, 0.0);
  if (p.is_uc) {
    out.hist_error.resize(m);
    out.hist_sigma.resize(m);
    for (std::size_t j = 0; j < m; ++j) {
      out.hist_error[j] = p.histograms ? sums[j] / n : 1.0 / static_cast<double>(m);
      out.hist_sigma[j] = p.histograms ? sums[m + j] / n : 1.0 / static_cast<double>(m);
    }
    // The KL and its gradient vanish identically when b = 0 (uniform histograms): left 0.
    if (p.kl_active)
      out.kl = kl_divergence(out.hist_error, out.hist_sigma, state.grad_hist_error,
                             state.grad_hist_sigma);
  }
  out.loss = out.nll + out.kl;
}

}  // namespace sedloss::detail
