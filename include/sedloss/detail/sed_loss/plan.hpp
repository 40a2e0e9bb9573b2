#pragma once
/// \file plan.hpp
/// What sed_loss_scale decides before its passes run: the argument checks, the inputs of the
/// passes, the bins of the call and the plan (which path each pass takes). Included by
/// losses/sed_loss.hpp after the option and breakdown types.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <type_traits>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/fused_kernels.hpp"
#include "sedloss/detail/sed_loss/moments_pass.hpp"
#include "sedloss/detail/sed_loss/pixels.hpp"
#include "sedloss/detail/tabulated_histogram.hpp"
#include "sedloss/error.hpp"
#include "sedloss/losses/bins.hpp"
#include "sedloss/losses/inliers.hpp"
#include "sedloss/losses/moments.hpp"
#include "sedloss/losses/soft_histogram.hpp"
#include "sedloss/view.hpp"

namespace sedloss::detail {

/// histogram_evaluation::automatic tabulates when n_valid ≥ this × the grid's nodes (each node
/// costs ≈ 4m double exponentials: about as much as 16–24 pixels of the exact kernels) and the
/// grid has at most tabulation_max_nodes nodes (32 bytes each per thread in pass 2, then 96: at
/// most 0.75 MiB). Neither depends on the thread count or the process, so every process of a
/// reducer takes the same path.
inline constexpr std::size_t tabulation_samples_per_node = 32;
inline constexpr std::size_t tabulation_max_nodes = 8192;

/// Largest valid count for tabulation, 2^30: a node's deposits, Σ_i |L_a(x_i)| ≤ n (|L_a| ≤ 1
/// on a cell) in units of 2^-32 (deposit_scale), fit int64.
inline constexpr double tabulation_max_count = 1073741824.0;

/// The power of two of grad_scale that sed_loss_scale leaves out of its passes and applies
/// where it stores the gradients: 1 for |grad_scale| in [2^-32, 2^32] (and 0), else
/// 2^ilogb(grad_scale), so that the passes run at grad_scale / it ∈ [1, 2).
inline double outer_grad_scale(double grad_scale) noexcept {
  const double magnitude = std::fabs(grad_scale);
  if (magnitude == 0.0 || (magnitude >= 0x1p-32 && magnitude <= 0x1p32)) return 1.0;
  return std::ldexp(1.0, std::ilogb(grad_scale));
}

/// The checks of sed_loss_scale's arguments (see there), in the order of its documentation.
template <class Scalar>
void check_scale_arguments(span<const Scalar> pred, span<const Scalar> gt,
                           span<const Scalar> log_sigma, const sed_loss_options& options,
                           span<Scalar> grad_pred, span<Scalar> grad_log_sigma, mask_view mask,
                           double grad_scale) {
  const bool uses_sigma = options.type != loss_type::smooth_l1;
  check_pixel_arguments("sed_loss_scale", pred, gt, log_sigma, grad_pred, grad_log_sigma, mask,
                        /*log_sigma_optional=*/!uses_sigma, grad_scale);
  check_bin_options(options.bins);
  check_soft_histogram_options(options.histogram);
  check_soft_histogram_range<Scalar>(options.histogram, "sed_loss_scale");
  check_inlier_options(options.inliers);
  SEDLOSS_CHECK(!std::isnan(options.max_disp), "sed_loss_scale: option 'max_disp' is NaN");
}

/// The inputs of the passes: log σ only where the loss uses it, the mask's validity or gt's.
template <class Scalar>
pass_inputs<Scalar> make_pass_inputs(span<const Scalar> pred, span<const Scalar> gt,
                                     span<const Scalar> log_sigma, mask_view mask,
                                     const sed_loss_options& options) {
  const bool has_sigma = options.type != loss_type::smooth_l1 && !log_sigma.empty();
  return {pixel_inputs<Scalar>(pred.data(), gt.data(), has_sigma ? log_sigma.data() : nullptr,
                               mask.empty() ? nullptr : mask.data(), options.max_disp),
          partition_blocks(pred.size()), options.threads, options.reduce};
}

/// The bins of one call: α_j, the centres C_j = μ + α_j b (paper eq. 3) and the histogram
/// kernels on them, computing in K.
template <class K>
struct scale_bins {
  scale_bins(const sed_loss_options& options, const moments& stats)
      : m(static_cast<std::size_t>(options.bins.count)),
        lambda1(options.histogram.lambda1),
        lambda2(options.histogram.lambda2),
        alpha(bin_coefficients(options.bins)),
        centres(centres_of(alpha, stats, options.bins.float32_centres)),
        kernel(centres.data(), m, lambda1, lambda2) {}
  std::size_t m;
  double lambda1, lambda2;
  std::vector<double> alpha;
  std::vector<double> centres;
  histogram_kernel<K> kernel;

 private:
  static std::vector<double> centres_of(const std::vector<double>& alpha, const moments& stats,
                                        bool float32_centres) {
    std::vector<double> c(alpha.size());
    bin_centres(alpha, stats.mean, stats.std, c, float32_centres);
    return c;
  }
};

/// Which path each pass of sed_loss_scale takes, decided once: make_plan from the options, the
/// arguments and the moments of pass 1; decide_backward from the reduced sums of pass 2.
///
///   flag            true when                                                    decided by
///   histograms      uc and b > 0 (else both histograms are uniform, 1/m)         make_plan
///   tabulated       histograms, float inputs, evaluation automatic, n < 2^30,    make_plan
///                   a grid of ≤ tabulation_max_nodes nodes and
///                   n ≥ tabulation_samples_per_node × nodes (tabulated_histogram.hpp)
///   kl_active       histograms and some inlier: the KL and its gradient          decide_backward
///   centre_path     kl_active, grad_pred wanted, centres not detached            decide_backward
///   path_in_pass3   grad_pred wanted, and tabulated or no centre_path: the μ/b   decide_backward
///                   path is known before pass 3, which applies it
///   centre_pass     grad_pred wanted and not path_in_pass3 (centre_path with     decide_backward
///                   the exact kernels): pass 4 applies the μ/b path
///
/// Pass 3 runs when any gradient is wanted; it runs the histogram backward of ε where
/// kl_active and grad_pred is wanted (error_backward), that of σ where kl_active and
/// grad_log_sigma is wanted or centre_path (sigma_backward).
struct plan {
  // From the options and the arguments.
  std::size_t m = 0;       ///< bins
  bool uses_sigma = true;  ///< not smooth-L1
  bool has_sigma = true;   ///< uses σ and log σ was given
  bool is_uc = true;       ///< the loss has a KL term
  bool detach_centres = false;
  bool want_pred = false;   ///< grad_pred is wanted
  bool want_sigma = false;  ///< grad_log_sigma is wanted
  double inner = 1.0;       ///< grad_scale / outer: the scale the passes run at
  double outer = 1.0;       ///< outer_grad_scale(grad_scale), applied by the stores
  // From the moments.
  bool histograms = false;
  histogram_grid grid;  ///< cells > 0: tabulated
  bool tabulated = false;
  std::size_t slots = 0;  ///< threads: deposit slots of pass 2 (tabulated)
  // From the reduced sums of pass 2.
  bool no_inlier = false;  ///< ℓ is averaged over all valid pixels instead
  bool kl_active = false;
  bool centre_path = false;
  bool path_in_pass3 = false;
  bool centre_pass = false;
  bool error_backward = false;
  bool sigma_backward = false;

  /// The flags that depend on the inlier count of pass 2.
  void decide_backward(std::size_t n_inliers) noexcept {
    no_inlier = n_inliers == 0;
    kl_active = histograms && !no_inlier;
    centre_path = kl_active && want_pred && !detach_centres;
    path_in_pass3 = want_pred && (tabulated || !centre_path);
    centre_pass = want_pred && !path_in_pass3;
    error_backward = kl_active && (want_pred || centre_path);
    sigma_backward = kl_active && (want_sigma || centre_path);
  }
};

/// The plan's flags that are known before pass 2 (and the grid of the tabulated path).
template <class Scalar, class K>
plan make_plan(const sed_loss_options& options, const error_moments_result& moments,
               const scale_bins<K>& bins, bool has_log_sigma, bool want_pred, bool want_sigma,
               double grad_scale) {
  plan p;
  p.m = bins.m;
  p.uses_sigma = options.type != loss_type::smooth_l1;
  p.has_sigma = p.uses_sigma && has_log_sigma;
  p.is_uc = options.type == loss_type::uc;
  p.detach_centres = options.detach_centres;
  p.want_pred = want_pred;
  p.want_sigma = want_sigma;
  // grad_scale = inner · outer: the passes run at inner and the stores apply outer (a power of
  // two; error_to_pred::scale, tile_gradient_kernel's sigma_scale), where a huge grad_scale
  // saturates instead of overflowing inside the kernels. Scaling by a power of two commutes
  // with rounding, and outer = 1 for |grad_scale| in [2^-32, 2^32].
  p.outer = outer_grad_scale(grad_scale);
  p.inner = grad_scale / p.outer;
  p.histograms = p.is_uc && moments.stats.std > 0.0;  // b = 0: uniform by definition
  p.slots = static_cast<std::size_t>(thread_count(options.threads));
  if (std::is_same_v<Scalar, float> && p.histograms &&
      options.evaluation == histogram_evaluation::automatic &&
      moments.count < tabulation_max_count) {
    p.grid = make_histogram_grid(bins.centres.data(), bins.m, bins.lambda1, bins.lambda2,
                                 tabulation_max_nodes);
    if (moments.count < static_cast<double>(tabulation_samples_per_node * p.grid.nodes()))
      p.grid = {};
  }
  p.tabulated = p.grid.cells > 0;
  return p;
}

}  // namespace sedloss::detail
