#pragma once
/// \file backward.hpp
/// Passes 3 and 4 of sed_loss_scale. Pass 3: the per-pixel gradients, recomputing the
/// histogram weights per tile (or interpolating the gradient tables), and Σ_i ∂L/∂C_j. Pass 4
/// (the centre path with the exact kernels): the path through μ and b into pred,
/// ∂L/∂ε_i += A + B(ε_i − μ), and the sign of pred − gt. Included by losses/sed_loss.hpp after
/// the option and breakdown types.

#include <algorithm>
#include <cstddef>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/fused_kernels.hpp"
#include "sedloss/detail/sed_loss/forward.hpp"
#include "sedloss/detail/sed_loss/moments_pass.hpp"
#include "sedloss/detail/sed_loss/plan.hpp"
#include "sedloss/detail/sed_loss/tile_kernels.hpp"
#include "sedloss/detail/sed_loss/tiles.hpp"
#include "sedloss/detail/tabulated_histogram.hpp"
#include "sedloss/losses/bins.hpp"
#include "sedloss/losses/moments.hpp"
#include "sedloss/view.hpp"

namespace sedloss::detail {

/// What pass 3 leaves for pass 4: per block Σ_i ∂L/∂C_j / unit (m values each) and the unit.
struct centre_sums {
  std::vector<double> partials;
  double unit = 1.0;
};

/// error_to_pred of a call, with the μ/b path A = path.constant, B = path.slope.
template <class Scalar>
error_to_pred<Scalar> make_error_to_pred(const pass_inputs<Scalar>& in, const plan& p,
                                         const moments& stats, const moments_vjp& path) {
  error_to_pred<Scalar> to_pred{in.pixels.pred, in.pixels.gt, path.constant, path.slope,
                                stats.mean};
  to_pred.scale = p.outer;
  return to_pred;
}

/// Pass 3: ∂L/∂pred (or ∂L/∂ε, where pass 4 follows) and ∂L/∂log σ for every pixel (0 where
/// invalid), and the per-block centre gradients. The histograms' upstream gradient
/// ∂L/∂(Σ_i p_ij) = grad_scale/n · ∂KL/∂H_j runs through the backward kernels divided by unit
/// (histogram_gradient_unit: 1 unless the float kernels would overflow), whose results are
/// multiplied by unit in double.
template <class Scalar, class K>
centre_sums backward_pass(const pass_inputs<Scalar>& in, const plan& p, const scale_bins<K>& bins,
                          const likelihood_settings& settings, const forward_state& forward,
                          span<Scalar> grad_pred, span<Scalar> grad_log_sigma) {
  const std::size_t m = p.m;
  const block_partition& blocks = in.blocks;
  const histogram_grid& grid = p.grid;
  const histogram_kernel<K>& kernel = bins.kernel;
  const double n = forward.count, n_inliers = forward.n_inliers(), inner = p.inner;
  const double nll_coef = inner / (p.no_inlier ? n : n_inliers);
  std::vector<double> grad_hist_error(forward.grad_hist_error);
  std::vector<double> grad_hist_sigma(forward.grad_hist_sigma);
  for (std::size_t j = 0; j < m; ++j) {
    grad_hist_error[j] *= inner / n;  // ∂L/∂(Σ_i p_ij)
    grad_hist_sigma[j] *= inner / n;
  }
  const double kernel_slope = static_cast<double>(kernel.slope);
  const double unit = std::max(histogram_gradient_unit(grad_hist_error.data(), m, kernel_slope),
                               histogram_gradient_unit(grad_hist_sigma.data(), m, kernel_slope));
  if (unit != 1.0)
    for (std::size_t j = 0; j < m; ++j) {
      grad_hist_error[j] /= unit;
      grad_hist_sigma[j] /= unit;
    }
  const std::vector<K> centred_error = centred_gradient<K>(grad_hist_error.data(), m);
  const std::vector<K> centred_sigma = centred_gradient<K>(grad_hist_sigma.data(), m);
  std::vector<float> gradient_tables;  // tabulated: F̃ per cell of ε's histogram, then of σ's
  centre_gradient tabulated_centres;
  if (p.tabulated && p.kl_active) {
    std::vector<double> grad_hists(grad_hist_error);
    grad_hists.insert(grad_hists.end(), grad_hist_sigma.begin(), grad_hist_sigma.end());
    detail::gradient_tables(grid, bins.centres.data(), m, bins.lambda1, bins.lambda2,
                            bins.alpha.data(), grad_hists.data(), forward.merged.data(),
                            gradient_tables, tabulated_centres.d_loss_d_mean,
                            tabulated_centres.d_loss_d_std);
    tabulated_centres.d_loss_d_mean *= unit;
    tabulated_centres.d_loss_d_std *= unit;
  }
  // The μ/b path, where pass 3 applies it: known now (tabulated), or 0 (no centre path).
  moments_vjp path;
  if (p.path_in_pass3 && p.centre_path) {
    double sums[2] = {tabulated_centres.d_loss_d_mean, tabulated_centres.d_loss_d_std};
    in.all_reduce(sums, 2);
    path = moments_vjp_coefficients(forward.stats, sums[0], sums[1]);
  }
  const error_to_pred<Scalar> to_pred = make_error_to_pred(in, p, forward.stats, path);
  const std::size_t nodes = p.tabulated ? grid.nodes() : 0;
  const double outer = p.outer;

  centre_sums out;
  out.unit = unit;
  out.partials.assign(m * blocks.count, 0.0);
  for_each_block(
      blocks, in.threads, [m] { return pass_workspace<K>::make(m); },
      [&](std::size_t b, pass_workspace<K>& ws) {
        double* centre_part = out.partials.data() + b * m;
        auto tile = [&](std::size_t cnt) {
          const pixel_tile& tv = ws.values;
          double* grad_error = ws.grad_error;
          double* grad_sigma = ws.grad_sigma;
          if (p.error_backward && p.tabulated)
            dispatch<interpolate_kernel>(grid, gradient_tables.data(), tv.error, tv.weight, cnt,
                                         ws.stencil, grad_error);
          else if (p.error_backward)  // writes all cnt values
            soft_histogram_tile_backward(kernel, centred_error.data(), tv.error, tv.weight, cnt,
                                         ws.tile, grad_error, centre_part);
          else
            std::fill_n(grad_error, cnt, 0.0);
          if (p.sigma_backward && p.tabulated)
            dispatch<interpolate_kernel>(grid, gradient_tables.data() + table_row * nodes, tv.sigma,
                                         tv.weight, cnt, ws.stencil, grad_sigma);
          else if (p.sigma_backward)
            soft_histogram_tile_backward(kernel, centred_sigma.data(), tv.sigma, tv.weight, cnt,
                                         ws.tile, grad_sigma, centre_part);
          else
            std::fill_n(grad_sigma, cnt, 0.0);
          if (unit != 1.0)
            for (std::size_t t = 0; t < cnt; ++t) {
              grad_error[t] *= unit;
              grad_sigma[t] *= unit;
            }
          dispatch<tile_gradient_kernel>(tv, cnt, p.no_inlier ? tv.weight : tv.inlier, nll_coef,
                                         ws.d_error, ws.d_log_sigma, grad_error, grad_sigma,
                                         p.path_in_pass3 ? &to_pred : nullptr, outer,
                                         p.want_pred ? grad_pred.data() : nullptr,
                                         p.want_sigma ? grad_log_sigma.data() : nullptr);
        };
        // Dense tiles store every pixel (0 where invalid); a compacted chunk's invalid pixels
        // are zeroed here, before its valid ones are stored by a later tile.
        auto compacted = [&](std::size_t start, std::size_t len) {
          if (p.want_pred) std::fill_n(grad_pred.data() + start, len, Scalar(0));
          if (p.want_sigma) std::fill_n(grad_log_sigma.data() + start, len, Scalar(0));
        };
        for_each_tile(in, settings, b, ws, tile, compacted);
      });
  return out;
}

/// Pass 4: Σ_j ∂L/∂C_j from pass 3's per-block sums (in block order, then over processes),
/// through the centres into μ and b (bin_centres_backward, moments_vjp_coefficients), added to
/// every valid pixel's ∂L/∂ε, which becomes ∂L/∂pred (invalid pixels keep their 0).
template <class Scalar, class K>
void centre_path_pass(const pass_inputs<Scalar>& in, const plan& p, const scale_bins<K>& bins,
                      const moments& stats, const centre_sums& sums, span<Scalar> grad_pred) {
  const block_partition& blocks = in.blocks;
  std::vector<double> grad_centres(p.m);
  sum_partials(sums.partials, blocks.count, p.m, grad_centres.data());
  for (double& c : grad_centres) c *= sums.unit;
  in.all_reduce(grad_centres.data(), p.m);
  const centre_gradient g = bin_centres_backward(bins.alpha, grad_centres);
  const moments_vjp path = moments_vjp_coefficients(stats, g.d_loss_d_mean, g.d_loss_d_std);
  const error_to_pred<Scalar> to_pred = make_error_to_pred(in, p, stats, path);
  for_each_block(
      blocks, in.threads, [] { return 0; },
      [&](std::size_t b, int) {
        dispatch<pred_gradient_kernel>(in.pixels, blocks.begin(b), blocks.end(b), to_pred,
                                       grad_pred.data());
      });
}

}  // namespace sedloss::detail
