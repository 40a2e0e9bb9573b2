#pragma once
/// \file forward.hpp
/// Pass 2 of sed_loss_scale: both soft histograms (or their deposits on the grid), the
/// likelihood sums and the inlier count, reduced; then the loss of the scale from them (paper
/// eq. 2, 4–6) and what the backward needs (forward_state). Included by losses/sed_loss.hpp
/// after the option and breakdown types.

#include <atomic>
#include <cstddef>
#include <cstdint>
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
  /// of σ's (m), Σ_inliers ℓ, Σ_valid ℓ, the inlier count.
  std::vector<double> sums;
  std::vector<std::int64_t> merged;  ///< the grid's deposits, summed over threads (tabulated)
  /// ∂KL/∂H_ε(j) and ∂KL/∂H_σ(j), set by scale_loss (0 without the KL).
  std::vector<double> grad_hist_error, grad_hist_sigma;

  double n_inliers() const noexcept { return sums[sums.size() - 1]; }
};

/// Pass 2: per tile Σ inlier·ℓ, Σ valid·ℓ, Σ inlier, and the histograms' Σ_i p_ij: by the exact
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

  const std::size_t width = 2 * m + 3;
  std::vector<double> partials(width * blocks.count, 0.0);
  for_each_block(
      blocks, in.threads, [m] { return pass_workspace<K>::make(m); },
      [&](std::size_t b, pass_workspace<K>& ws) {
        double* part = partials.data() + b * width;
        auto tile = [&](std::size_t cnt) {
          const pixel_tile& tv = ws.values;
          dispatch<tile_nll_sums_kernel>(tv, cnt, ws.value, part + 2 * m);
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

/// The loss of the scale from the reduced sums of pass 2 into `out` (nll, kl, loss, the inlier
/// count and fraction, the histograms), and the KL's gradient w.r.t. both histograms into
/// `state`. nll is the mean of ℓ over the inliers, or over all valid pixels when there is none;
/// for b = 0 both histograms are uniform, 1/m, and the KL is 0.
inline void scale_loss(const plan& p, forward_state& state, scale_breakdown& out) {
  const std::size_t m = p.m;
  const std::vector<double>& sums = state.sums;
  const double n = state.count, n_inliers = state.n_inliers();
  out.n_inliers = static_cast<std::size_t>(n_inliers);
  out.inlier_fraction = n_inliers / n;
  out.nll = p.no_inlier ? sums[2 * m + 1] / n : sums[2 * m] / n_inliers;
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
