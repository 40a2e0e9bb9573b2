#pragma once
/// \file sed_loss.hpp
/// The SEDNet loss per scale and over scales (paper §3.4, eq. 2–6), fused: value, breakdown and
/// analytic gradients w.r.t. predicted disparity and log σ, including the path through μ and b
/// into the bin centres. Extra memory O(m) (and a grid of at most 8192 nodes for tabulated
/// histograms); no n×m or n-sized buffer.
///
/// sed_loss_scale runs as passes over the pixels, each a deterministic block reduction
/// (detail/blocks.hpp), in the order of the data flow in docs/design.md:
///   1. error_moments_pass: valid count, Σε and the squares about a reference → μ and b, and
///      the checks of the inputs (detail/sed_loss/moments_pass.hpp);
///   plan: the bins on μ and b and which path each pass takes (detail/sed_loss/plan.hpp);
///   2. forward_pass: both soft histograms (or their deposits on the grid), the likelihood
///      sums, the inlier count; scale_loss → the loss (detail/sed_loss/forward.hpp);
///   3. backward_pass (gradients): per-pixel gradients, recomputing the histogram weights (or
///      interpolating), and Σ_i ∂L/∂C_j (detail/sed_loss/backward.hpp);
///   4. centre_path_pass (grad_pred through the centres, exact kernels): ∂L/∂ε_i += A + B(ε_i − μ)
///      and the sign of pred − gt; pass 3 applies it instead where A and B are known before it.

#include <cmath>
#include <cstddef>
#include <type_traits>
#include <utility>
#include <vector>

#include "sedloss/detail/sed_loss/moments_pass.hpp"
#include "sedloss/error.hpp"
#include "sedloss/losses/bins.hpp"
#include "sedloss/losses/inliers.hpp"
#include "sedloss/losses/kl_divergence.hpp"
#include "sedloss/losses/moments.hpp"
#include "sedloss/losses/nll.hpp"
#include "sedloss/losses/reducer.hpp"
#include "sedloss/losses/soft_auc.hpp"
#include "sedloss/losses/soft_histogram.hpp"
#include "sedloss/view.hpp"

namespace sedloss {

/// uc: SEDNet, mean_inliers(ℓ) + KL(H_ε ‖ H_σ) over all valid pixels (reference "UC");
/// kg: mean_inliers(ℓ) alone (reference "KG", L_log); smooth_l1: mean_inliers smoothL1(d̂ − d),
/// β = 1 (GwcNet baseline; log σ unused).
enum class loss_type { uc, kg, smooth_l1 };

/// How sed_loss_scale evaluates the two soft histograms and their backward.
/// - automatic: for float inputs with at least `detail::tabulation_samples_per_node` (32) valid
///   pixels per node of the grid (detail/tabulated_histogram.hpp; a few thousand nodes, up to b ≈
///   20 px at the defaults), p_j(x) and the backward's per-sample functions are tabulated in double
///   and interpolated (≤ 2e-8 relative from the exact softmax: below float's rounding; closer to
///   the double loss than the exact float kernels), and much faster at large n (no exponential per
///   sample and bin; bench/README.md). Else as exact.
/// - exact: every (sample, bin) pair by its two exponentials, in the precision of the inputs.
enum class histogram_evaluation { automatic, exact };

/// Largest error |pred − gt| of a valid pixel that sed_loss_scale accepts (2^64 ≈ 1.8e19 px):
/// beyond it Σε and Σ(ε − μ)² could overflow double and μ, b would be ∞ or NaN
/// (docs/limits.md). Far beyond any disparity; an error this large means a diverged network.
inline constexpr double sed_loss_max_error = detail::moments_max_error;

/// Defaults are the reference implementation's options. Its results are reproduced with
/// bins.float32_centres = true; without it single gradient elements differ by up to ~1e-5
/// relative (bin_options::float32_centres).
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
  /// Weight λ of an extra soft density–EPE AUC term λ·A (losses/soft_auc.hpp): 0 (default) is
  /// the published loss, unchanged bit for bit. Needs log σ and no reducer.
  double lambda_auc = 0.0;
  /// The soft AUC's points and temperature (its max_disp and threads are this struct's).
  soft_auc_options auc;
};

/// Statistics of one set of pixels (all valid pixels, or the inliers) for logging: what the
/// reference trainer logs per scale (its key in brackets). Means are 0 for an empty set; the
/// standard deviations are unbiased (n − 1) and 0 for fewer than two pixels, and +∞ where σ
/// overflows double. For smooth_l1 (log σ unused) the σ and log σ entries are 0.
struct pixel_set_statistics {
  std::size_t count = 0;
  double mean_nll = 0.0;        ///< mean ℓ (smooth-L1 for smooth_l1) ["loss" minus the KL]
  double mean_distance = 0.0;   ///< mean of ℓ − s: ε/σ (laplace), ε²/(2σ²) ["loss_mdist"]
  double mean_log_sigma = 0.0;  ///< mean s ["loss_logs"]
  double mean_error = 0.0;      ///< mean ε ["avg_epe"]
  double std_error = 0.0;       ///< std of ε ["std_epe"]
  double std_sigma = 0.0;       ///< std of σ = e^s ["std_s"]
};

/// What one scale contributed, for logging. Values are not multiplied by grad_scale.
/// The reference's per-scale "loss" is valid.mean_nll + kl, its "loss/inlier" inliers.mean_nll
/// + kl (= loss when some inlier exists), its "% of inliers" 100·inlier_fraction.
struct scale_breakdown {
  double loss = 0.0;  ///< nll + kl (+ lambda_auc·soft_auc)
  double nll = 0.0;   ///< likelihood (or smooth-L1) mean over inliers (or valid, see below)
  double kl = 0.0;    ///< KL(H_ε ‖ H_σ); 0 unless type == uc and some inlier exists
  double mean = 0.0;  ///< μ of ε over valid pixels
  double std = 0.0;   ///< unbiased b of ε over valid pixels
  std::size_t n_valid = 0;
  std::size_t n_inliers = 0;
  double inlier_fraction = 0.0;    ///< n_inliers / n_valid (0 when n_valid = 0)
  std::vector<double> hist_error;  ///< H_ε (m values; type uc only)
  std::vector<double> hist_sigma;  ///< H_σ (m values; type uc only)
  double soft_auc = 0.0;           ///< A of the soft-AUC term (×100), when lambda_auc ≠ 0
  pixel_set_statistics valid;      ///< over the valid pixels
  pixel_set_statistics inliers;    ///< over the inliers (count 0 when there is none)
};

}  // namespace sedloss

// The passes of sed_loss_scale (they take the options and the breakdown above).
#include "sedloss/detail/sed_loss/auc_term.hpp"
#include "sedloss/detail/sed_loss/backward.hpp"
#include "sedloss/detail/sed_loss/forward.hpp"
#include "sedloss/detail/sed_loss/moments_pass.hpp"
#include "sedloss/detail/sed_loss/plan.hpp"

namespace sedloss {

/// Loss of one scale, ε_i = |pred_i − gt_i|, s_i = log_sigma_i, σ_i = e^{s_i}, over valid pixels
/// (mask nonzero, or 0 < gt < max_disp when `mask` is empty):
///   loss = (1/|I|) Σ_{i∈I} ℓ(ε_i, s_i) + Σ_j H_ε(j) log(H_ε(j)/H_σ(j))      (paper eq. 2, 4–6)
/// with the inlier set I of options.inliers and both histograms on the centres μ + α_j b,
/// plus options.lambda_auc times the soft AUC of the valid pixels when that is nonzero.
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
  detail::check_scale_arguments(pred, gt, log_sigma, options, grad_pred, grad_log_sigma, mask,
                                grad_scale);
  detail::check_auc_term(options);
  scale_breakdown result =
      detail::with_kernel_precision<Scalar>(options.histogram.lambda1, [&](auto precision) {
        using K = decltype(precision);  // the arithmetic of the histogram kernels
        const detail::pass_inputs<Scalar> in =
            detail::make_pass_inputs(pred, gt, log_sigma, mask, options);
        scale_breakdown out;
        // Pass 1: n, μ and b of the errors over the valid pixels; the checks of the inputs.
        const detail::error_moments_result moments =
            detail::error_moments_pass(in, sed_loss_max_error);
        out.n_valid = moments.stats.count;
        if (out.n_valid == 0) {  // loss 0, all gradients 0
          for (auto& g : grad_pred) g = Scalar(0);
          for (auto& g : grad_log_sigma) g = Scalar(0);
          return out;
        }
        out.mean = moments.stats.mean;
        out.std = moments.stats.std;
        // The bins on the centres μ + α_j b (eq. 3) and which path each pass takes.
        const detail::scale_bins<K> bins(options, moments.stats);
        detail::plan plan =
            detail::make_plan<Scalar>(options, moments, bins, !log_sigma.empty(),
                                      !grad_pred.empty(), !grad_log_sigma.empty(), grad_scale);
        const detail::likelihood_settings likelihood{!plan.uses_sigma, plan.has_sigma, options.nll,
                                                     options.inliers,  out.mean,       out.std};
        // Pass 2: both soft histograms, the likelihood sums and the inlier count; then the loss
        // (eq. 2, 4–6) and ∂KL/∂H for the backward.
        detail::forward_state forward = detail::forward_pass(in, plan, bins, likelihood, moments);
        plan.decide_backward(static_cast<std::size_t>(forward.n_inliers()));
        detail::scale_loss(plan, forward, out);
        if (!plan.want_pred && !plan.want_sigma) return out;
        // Pass 3: the per-pixel gradients and the centre gradient Σ_i ∂L/∂C_j.
        const detail::centre_sums centre =
            detail::backward_pass(in, plan, bins, likelihood, forward, grad_pred, grad_log_sigma);
        // Pass 4: the path through μ and b into pred, where pass 3 could not apply it.
        if (plan.centre_pass)
          detail::centre_path_pass(in, plan, bins, forward.stats, centre, grad_pred);
        return out;
      });
  if (options.lambda_auc != 0.0)
    detail::add_auc_term(pred, gt, log_sigma, options, grad_pred, grad_log_sigma, mask, grad_scale,
                         result);
  return result;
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
  constexpr const char* f = "sed_loss_multi_scale";
  detail::check_size(f, "weights", c.size(), "preds", k);
  detail::check_size(f, "log_sigmas", log_sigmas.size(), "preds", k,
                     /*optional=*/options.type == loss_type::smooth_l1, "scales");
  detail::check_size(f, "grad_preds", grad_preds.size(), "preds", k, /*optional=*/true, "scales");
  detail::check_size(f, "grad_log_sigmas", grad_log_sigmas.size(), "preds", k, /*optional=*/true,
                     "scales");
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

namespace detail {
/// One span per map of a container of maps.
template <class T, class Maps>
std::vector<span<T>> map_views(Maps& maps) {
  std::vector<span<T>> out;
  for (auto& map : maps) out.emplace_back(map.data(), static_cast<std::size_t>(map.size()));
  return out;
}
}  // namespace detail

/// sed_loss_multi_scale on containers of maps, e.g. std::vector<std::vector<float>> or
/// std::array<Eigen::ArrayXf, 4>: any range whose elements have data() and size(); Scalar is
/// the element type of `gt`. Optional gradient outputs: null = skip, else a container of K maps
/// (each of gt's size, or empty to skip that scale).
///   auto out = sed_loss_multi_scale(preds, gt, log_sigmas, options);   // K = 4, default c_k
template <class Maps, class Map,
          class Scalar = std::remove_const_t<
              std::remove_pointer_t<decltype(std::declval<const Map&>().data())>>,
          class GradMaps = std::vector<std::vector<Scalar>>>
multi_scale_breakdown sed_loss_multi_scale(const Maps& preds, const Map& gt, const Maps& log_sigmas,
                                           const sed_loss_options& options,
                                           span<const double> weights = {},
                                           GradMaps* grad_preds = nullptr,
                                           GradMaps* grad_log_sigmas = nullptr,
                                           mask_view mask = {}) {
  const auto p = detail::map_views<const Scalar>(preds),
             s = detail::map_views<const Scalar>(log_sigmas);
  std::vector<span<Scalar>> gp, gs;
  if (grad_preds != nullptr) gp = detail::map_views<Scalar>(*grad_preds);
  if (grad_log_sigmas != nullptr) gs = detail::map_views<Scalar>(*grad_log_sigmas);
  return sed_loss_multi_scale<Scalar>(p, span<const Scalar>(gt.data(), gt.size()), s, options,
                                      weights, gp, gs, mask);
}

}  // namespace sedloss
