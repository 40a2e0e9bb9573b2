#pragma once
/// \file sed_loss.hpp
/// The SEDNet loss per scale and over scales (paper §3.4, SPEC "Combined loss"), fused:
/// value, breakdown and analytic gradients w.r.t. predicted disparity and log σ, including the
/// path through μ and b into the bin centres. Extra memory O(m); no n×m or n-sized buffer.
///
/// Passes over the pixels (each a deterministic block reduction, see detail/blocks.hpp):
///   1. valid count and Σε → μ (and the finiteness checks);
///   2. Σ(ε − μ)² → b;
///   3. both soft histograms, likelihood sums, inlier count → loss;
///   4. (gradients) per-pixel gradients, recomputing the histogram weights, and Σ_i ∂L/∂C_j;
///   5. (grad_pred) add the μ/b path ∂L/∂ε_i += A + B(ε_i − μ) and apply sign(pred − gt).

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/fused_kernels.hpp"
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

/// uc: SEDNet, mean_inliers(ℓ) + KL(H_ε ‖ H_σ) over all valid pixels (reference "UC");
/// kg: mean_inliers(ℓ) alone (reference "KG", L_log); smooth_l1: mean_inliers smoothL1(d̂ − d),
/// β = 1 (GwcNet baseline; log σ unused).
enum class loss_type { uc, kg, smooth_l1 };

/// Defaults reproduce the reference implementation (SPEC).
struct sed_loss_options {
  loss_type type = loss_type::uc;
  bin_options bins;                   ///< log schedule, 11 bins, α_max = 5, double centres
  soft_histogram_options histogram;   ///< λ1 = 10, λ2 = 5
  inlier_options inliers;             ///< adaptive two-sided, k = 3
  likelihood nll = likelihood::laplace;
  double max_disp = 192.0;            ///< validity 0 < gt < max_disp when no mask is given
  bool detach_centres = false;        ///< true: no gradient through μ and b into the centres
  int threads = 0;                    ///< 0 = OpenMP default; results identical for any value
  const reducer* reduce = nullptr;    ///< optional cross-process sum of the statistics
};

/// What one scale contributed, for logging. Values are not multiplied by grad_scale.
struct scale_breakdown {
  double loss = 0.0;             ///< nll + kl
  double nll = 0.0;              ///< likelihood (or smooth-L1) mean over inliers (or valid, see below)
  double kl = 0.0;               ///< KL(H_ε ‖ H_σ); 0 unless type == uc and some inlier exists
  double mean = 0.0;             ///< μ of ε over valid pixels
  double std = 0.0;              ///< unbiased b of ε over valid pixels
  std::size_t n_valid = 0;
  std::size_t n_inliers = 0;
  double inlier_fraction = 0.0;  ///< n_inliers / n_valid (0 when n_valid = 0)
  std::vector<double> hist_error;  ///< H_ε (m values; type uc only)
  std::vector<double> hist_sigma;  ///< H_σ (m values; type uc only)
};

/// Loss of one scale, ε_i = |pred_i − gt_i|, s_i = log_sigma_i, σ_i = e^{s_i}, over valid pixels
/// (mask nonzero, or 0 < gt < max_disp when `mask` is empty):
///   loss = (1/|I|) Σ_{i∈I} ℓ(ε_i, s_i) + Σ_j H_ε(j) log(H_ε(j)/H_σ(j))      (paper eq. 2, 4–6)
/// with the inlier set I of options.inliers and both histograms on the centres μ + α_j b.
/// Defined degenerate cases: no valid pixel → loss 0, all gradients 0; no inlier → mean of ℓ over
/// all valid pixels and no KL; n = 1 → b = 0; b = 0 → all centres equal μ, both histograms are
/// uniform, KL = 0 and the gradient through b is 0. ∂|x|/∂x at 0 is 0.
/// Gradients (optional, empty = skip; written for every pixel, 0 where invalid) are multiplied by
/// `grad_scale` and saturated at ±max of Scalar. With options.reduce, statistics are summed over
/// processes; the returned values describe the whole batch, gradients cover the local pixels.
/// \throws invalid_argument on size mismatches, NaN/Inf in pred, gt or log_sigma (first index),
/// bad options (m < 2, α_max ≤ 0, λ2 ≤ 0, k ≤ 0). log_sigma may be empty for smooth_l1.
template <class Scalar>
scale_breakdown sed_loss_scale(span<const Scalar> pred, span<const Scalar> gt,
                               span<const Scalar> log_sigma, const sed_loss_options& options,
                               span<Scalar> grad_pred = {}, span<Scalar> grad_log_sigma = {},
                               mask_view mask = {}, double grad_scale = 1.0) {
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
  SEDLOSS_CHECK(mask.empty() || mask.size() == size,
                "sed_loss_scale: argument 'mask' has " << mask.size() << " elements, 'pred' has "
                                                       << size);
  check_bin_options(options.bins);
  check_soft_histogram_options(options.histogram);
  check_inlier_options(options.inliers);
  SEDLOSS_CHECK(!std::isnan(options.max_disp),
                "sed_loss_scale: option 'max_disp' is NaN");
  SEDLOSS_CHECK(std::isfinite(grad_scale),
                "sed_loss_scale: argument 'grad_scale' is " << grad_scale << ", need finite");

  const std::size_t m = static_cast<std::size_t>(options.bins.count);
  const bool has_sigma = uses_sigma && !log_sigma.empty();
  const double max_disp = options.max_disp;
  auto is_valid = [&](std::size_t i) {
    if (!mask.empty()) return mask[i] != 0;
    const Scalar d = gt[i];
    return d > Scalar(0) && static_cast<double>(d) < max_disp;
  };
  auto error_of = [&](std::size_t i) {
    return std::fabs(static_cast<double>(pred[i]) - static_cast<double>(gt[i]));
  };
  auto all_reduce = [&](double* data, std::size_t count) {
    if (options.reduce != nullptr) options.reduce->all_reduce_sum(data, count);
  };
  const detail::block_partition blocks = detail::partition_blocks(size);
  const int threads = options.threads;
  auto no_workspace = [] { return 0; };

  // Pass 1: count, Σε, first non-finite index of each input.
  std::vector<double> partials(2 * blocks.count);
  std::vector<std::size_t> first_bad(3 * blocks.count, size);
  detail::for_each_block(blocks, threads, no_workspace, [&](std::size_t b, int) {
    const std::size_t begin = blocks.begin(b), end = blocks.end(b);
    first_bad[3 * b] = detail::first_non_finite(pred.data(), begin, end);
    first_bad[3 * b + 1] = detail::first_non_finite(gt.data(), begin, end);
    if (has_sigma) first_bad[3 * b + 2] = detail::first_non_finite(log_sigma.data(), begin, end);
    double count = 0.0, sum = 0.0;
    for (std::size_t i = begin; i < end; ++i)
      if (is_valid(i)) {
        count += 1.0;
        sum += error_of(i);
      }
    partials[2 * b] = count;
    partials[2 * b + 1] = sum;
  });
  const char* names[3] = {"pred", "gt", "log_sigma"};
  for (std::size_t a = 0; a < 3; ++a)
    for (std::size_t b = 0; b < blocks.count; ++b)
      SEDLOSS_CHECK(first_bad[3 * b + a] == blocks.end(b) || first_bad[3 * b + a] == size,
                    "sed_loss_scale: argument '" << names[a] << "' is not finite at index "
                                                 << first_bad[3 * b + a]);
  double stage1[2];
  detail::sum_partials(partials, blocks.count, 2, stage1);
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

  // Pass 2: Σ(ε − μ)².
  detail::for_each_block(blocks, threads, no_workspace, [&](std::size_t b, int) {
    double sum = 0.0;
    for (std::size_t i = blocks.begin(b); i < blocks.end(b); ++i)
      if (is_valid(i)) {
        const double d = error_of(i) - mean;
        sum += d * d;
      }
    partials[b] = sum;
  });
  double squares;
  detail::sum_partials(partials, blocks.count, 1, &squares);
  all_reduce(&squares, 1);
  const double std_dev = out.n_valid >= 2 ? std::sqrt(squares / (n - 1.0)) : 0.0;
  out.std = std_dev;
  const moments stats{out.n_valid, mean, std_dev};

  const std::vector<double> alpha = bin_coefficients(options.bins);
  std::vector<double> centres(m);
  bin_centres(alpha, mean, std_dev, centres, options.bins.float32_centres);
  const double lambda1 = options.histogram.lambda1, lambda2 = options.histogram.lambda2;

  // Per-pixel terms on a tile of valid pixels: ε, s, σ, 1/σ, inlier flag.
  struct tile_values {
    std::size_t index[detail::tile_size];
    double error[detail::tile_size];
    double log_sigma[detail::tile_size];
    double sigma[detail::tile_size];
    double inv_sigma[detail::tile_size];
    bool inlier[detail::tile_size];
  };
  auto for_each_valid_tile = [&](std::size_t b, tile_values& tv, auto&& tile) {
    std::size_t cnt = 0;
    auto flush = [&] {
      if (has_sigma) detail::sigma_tile(tv.log_sigma, cnt, tv.sigma, tv.inv_sigma);
      tile(cnt);
      cnt = 0;
    };
    for (std::size_t i = blocks.begin(b); i < blocks.end(b); ++i) {
      if (!is_valid(i)) continue;
      const double e = error_of(i);
      tv.index[cnt] = i;
      tv.error[cnt] = e;
      tv.log_sigma[cnt] = has_sigma ? static_cast<double>(log_sigma[i]) : 0.0;
      tv.inlier[cnt] = is_inlier(options.inliers, e, mean, std_dev);
      if (++cnt == detail::tile_size) flush();
    }
    if (cnt > 0) flush();
  };
  // ℓ of one pixel (smooth-L1 of ε for the GwcNet baseline).
  auto pixel_loss = [&](const tile_values& tv, std::size_t t) {
    if (!uses_sigma) {
      const double e = tv.error[t];
      return e < 1.0 ? nll_value{0.5 * e * e, e, 0.0} : nll_value{e - 0.5, 1.0, 0.0};
    }
    return detail::nll_from_inverse_sigma(options.nll, tv.error[t], tv.log_sigma[t],
                                          tv.inv_sigma[t]);
  };
  struct pass_workspace {
    detail::tile_workspace<Scalar> tile;
    tile_values values;
  };
  auto make_workspace = [m] { return pass_workspace{detail::tile_workspace<Scalar>(m), {}}; };

  // Pass 3: histogram sums, likelihood sums, inlier count.
  const std::size_t width = 2 * m + 3;
  partials.assign(width * blocks.count, 0.0);
  detail::for_each_block(blocks, threads, make_workspace, [&](std::size_t b, pass_workspace& ws) {
    double* part = partials.data() + b * width;
    for_each_valid_tile(b, ws.values, [&](std::size_t cnt) {
      const tile_values& tv = ws.values;
      double inlier_sum = 0.0, valid_sum = 0.0, inlier_count = 0.0;
      for (std::size_t t = 0; t < cnt; ++t) {
        const double value = pixel_loss(tv, t).value;
        valid_sum += value;
        if (tv.inlier[t]) {
          inlier_sum += value;
          inlier_count += 1.0;
        }
      }
      part[2 * m] += inlier_sum;
      part[2 * m + 1] += valid_sum;
      part[2 * m + 2] += inlier_count;
      if (is_uc) {
        detail::soft_histogram_tile(tv.error, cnt, centres.data(), lambda1, lambda2, ws.tile, part);
        detail::soft_histogram_tile(tv.sigma, cnt, centres.data(), lambda1, lambda2, ws.tile,
                                    part + m);
      }
    });
  });
  std::vector<double> stage3(width);
  detail::sum_partials(partials, blocks.count, width, stage3.data());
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
    for (std::size_t j = 0; j < m; ++j) {
      out.hist_error[j] = stage3[j] / n;
      out.hist_sigma[j] = stage3[m + j] / n;
    }
    if (kl_active)
      out.kl = kl_divergence(out.hist_error, out.hist_sigma, grad_hist_error, grad_hist_sigma);
  }
  out.loss = out.nll + out.kl;

  const bool want_pred = !grad_pred.empty(), want_sigma = !grad_log_sigma.empty();
  if (!want_pred && !want_sigma) return out;

  // Pass 4: per-pixel gradients (histograms recomputed per tile) and Σ_i ∂L/∂C_j.
  const double nll_coef = grad_scale / (no_inlier ? n : n_inliers);
  const bool centre_path = kl_active && want_pred && !options.detach_centres;
  for (std::size_t j = 0; j < m; ++j) {
    grad_hist_error[j] *= grad_scale / n;  // ∂L/∂(Σ_i p_ij)
    grad_hist_sigma[j] *= grad_scale / n;
  }
  partials.assign(m * blocks.count, 0.0);
  detail::for_each_block(blocks, threads, make_workspace, [&](std::size_t b, pass_workspace& ws) {
    for (std::size_t i = blocks.begin(b); i < blocks.end(b); ++i) {
      if (want_pred) grad_pred[i] = Scalar(0);
      if (want_sigma) grad_log_sigma[i] = Scalar(0);
    }
    double* centre_part = partials.data() + b * m;
    double grad_error[detail::tile_size], grad_sigma[detail::tile_size];
    for_each_valid_tile(b, ws.values, [&](std::size_t cnt) {
      const tile_values& tv = ws.values;
      for (std::size_t t = 0; t < cnt; ++t) grad_error[t] = grad_sigma[t] = 0.0;
      if (kl_active && (want_pred || centre_path))
        detail::soft_histogram_tile_backward(tv.error, cnt, centres.data(), lambda1, lambda2,
                                             grad_hist_error.data(), ws.tile, grad_error,
                                             centre_part);
      if (kl_active && (want_sigma || centre_path))
        detail::soft_histogram_tile_backward(tv.sigma, cnt, centres.data(), lambda1, lambda2,
                                             grad_hist_sigma.data(), ws.tile, grad_sigma,
                                             centre_part);
      for (std::size_t t = 0; t < cnt; ++t) {
        double d_error = grad_error[t];
        // ∂L/∂s = ∂L/∂σ · σ; guard 0·∞ when σ overflowed.
        double d_log_sigma = grad_sigma[t] == 0.0 ? 0.0 : grad_sigma[t] * tv.sigma[t];
        if (no_inlier || tv.inlier[t]) {
          const nll_value v = pixel_loss(tv, t);
          d_error += nll_coef * v.d_error;
          d_log_sigma += nll_coef * v.d_log_sigma;
        }
        if (want_pred) grad_pred[tv.index[t]] = detail::saturate<Scalar>(d_error);
        if (want_sigma) grad_log_sigma[tv.index[t]] = detail::saturate<Scalar>(d_log_sigma);
      }
    });
  });
  if (!want_pred) return out;

  // Pass 5: the μ/b path and the sign of pred − gt.
  moments_vjp path;
  if (centre_path) {
    std::vector<double> grad_centres(m);
    detail::sum_partials(partials, blocks.count, m, grad_centres.data());
    all_reduce(grad_centres.data(), m);
    const centre_gradient g = bin_centres_backward(alpha, grad_centres);
    path = moments_vjp_coefficients(stats, g.d_loss_d_mean, g.d_loss_d_std);
  }
  detail::for_each_block(blocks, threads, no_workspace, [&](std::size_t b, int) {
    for (std::size_t i = blocks.begin(b); i < blocks.end(b); ++i) {
      if (!is_valid(i)) continue;
      const double d = static_cast<double>(pred[i]) - static_cast<double>(gt[i]);
      const double sign = d > 0.0 ? 1.0 : (d < 0.0 ? -1.0 : 0.0);
      const double d_error = static_cast<double>(grad_pred[i]) + path.constant +
                             path.slope * (std::fabs(d) - mean);
      grad_pred[i] = detail::saturate<Scalar>(sign * d_error);
    }
  });
  return out;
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
multi_scale_breakdown sed_loss_multi_scale(span<const span<const Scalar>> preds,
                                           span<const Scalar> gt,
                                           span<const span<const Scalar>> log_sigmas,
                                           const sed_loss_options& options,
                                           span<const double> weights = {},
                                           span<const span<Scalar>> grad_preds = {},
                                           span<const span<Scalar>> grad_log_sigmas = {},
                                           mask_view mask = {}) {
  const std::vector<double> defaults = default_scale_weights();
  const span<const double> c = weights.empty() ? span<const double>(defaults) : weights;
  const std::size_t k = preds.size();
  SEDLOSS_CHECK(c.size() == k, "sed_loss_multi_scale: argument 'weights' has "
                                   << c.size() << " elements, 'preds' has " << k << " scales");
  SEDLOSS_CHECK(log_sigmas.size() == k || (log_sigmas.empty() && options.type == loss_type::smooth_l1),
                "sed_loss_multi_scale: argument 'log_sigmas' has "
                    << log_sigmas.size() << " scales, 'preds' has " << k);
  SEDLOSS_CHECK(grad_preds.empty() || grad_preds.size() == k,
                "sed_loss_multi_scale: argument 'grad_preds' has "
                    << grad_preds.size() << " scales, 'preds' has " << k);
  SEDLOSS_CHECK(grad_log_sigmas.empty() || grad_log_sigmas.size() == k,
                "sed_loss_multi_scale: argument 'grad_log_sigmas' has "
                    << grad_log_sigmas.size() << " scales, 'preds' has " << k);
  for (std::size_t s = 0; s < k; ++s)
    SEDLOSS_CHECK(std::isfinite(c[s]), "sed_loss_multi_scale: argument 'weights' is "
                                           << c[s] << " at index " << s);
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
