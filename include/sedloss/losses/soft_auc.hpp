#pragma once
/// \file soft_auc.hpp
/// A differentiable density–EPE AUC (the paper's "AUC Est.", §4.1; metrics/density_curve.hpp)
/// with its analytic gradient: how well σ ranks the errors, as a training term.
///
/// The exact curve keeps, at density q_i = i/(P−1), the c_i = ⌊i·n/(P−1)⌋ pixels of smallest σ
/// and takes their mean error ŷ_i; AUC = 100·Σ_i (ŷ_{i−1} + ŷ_i)/(2(P−1)), ŷ_0 = 0. Here the
/// hard cut becomes a smooth weight of every pixel j at every inner point i (0 < i < P−1):
///   g_ij = Φ((t_i − s_j)/τ_i + β_i),  F_i = Σ_j g_ij,  E_i = Σ_j ε_j g_ij,  y_i = E_i / F_i,
/// with s = log σ (ranking by s is ranking by σ; the smoothing is then the same at every scale
/// of σ), Φ the quintic smooth step on [−1, 1] (Φ(x) = u³(10 − 15u + 6u²), u = (x + 1)/2,
/// clamped: 0 below −1, 1 above 1; C², so that central differences check its gradient), and,
/// from the order statistics of s (detached, no gradient):
/// - t_i halfway between the c_i-th and the (c_i+1)-th smallest s, β_i = 0; or, when these
///   are equal (a tie group of value v straddles the cut), t_i = v and Φ(β_i) = w_i =
///   (c_i − #{s < v}) / #{s = v}, the weight the library's tie rule gives every tied pixel
///   (metrics/ranking.hpp);
/// - τ_i = τ·(s_(c_i+h) − s_(c_i−1−h)), the spread of s over one density step around the cut
///   (h = max(1, ⌊n/(2(P−1))⌋), indices clamped to [0, n)); τ_i = 0 (e.g. a constant σ) is the
///   hard cut with weight w_i at the ties, and no gradient through s.
/// The last point keeps every pixel: y_{P−1} = mean ε. Points with c_i = 0 are 0, as in the
/// metric.
///
/// Limit: Φ is flat outside [−1, 1], so the soft AUC equals the exact AUC Est. as soon as no
/// pixel but a tie group lies in any window {x ∈ (−1, 1)} (for distinct keys: τ_i below half
/// the gap at every cut). Otherwise, with M_i the pixels in window i and ŷ_i the exact point,
///   |y_i − ŷ_i| ≤ M_i · max_{j∈window} |ε_j − ŷ_i| / (c_i − M_i)    (when c_i > M_i),
/// since each window pixel moves F_i by at most 1 and E_i − ŷ_i F_i by at most |ε_j − ŷ_i|;
/// the AUC then differs by at most 100/(P−1) · Σ_i |y_i − ŷ_i|.
///
/// Gradients, with a_i = 100/(P−1) (inner points) and a_{P−1} = 50/(P−1):
///   ∂A/∂ε_j = a_{P−1}/n + Σ_i a_i g_ij / F_i,
///   ∂A/∂s_j = −Σ_i a_i (ε_j − y_i)/F_i · Φ'(x_ij) / τ_i,
/// ∂A/∂pred_j = sign(pred_j − gt_j)·∂A/∂ε_j. Work O(n·P) in two passes over the pixels (plus
/// the two or three of the selection, detail/key_selection.hpp); memory O(P) besides the
/// selection's bounded histogram; no n×P buffer; block sums in block order, so the result is
/// the same for any thread count.

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/config.hpp"
#include "sedloss/detail/dispatch.hpp"
#include "sedloss/detail/fused_kernels.hpp"
#include "sedloss/detail/key_selection.hpp"
#include "sedloss/detail/sed_loss/moments_pass.hpp"
#include "sedloss/detail/sed_loss/pixels.hpp"
#include "sedloss/error.hpp"
#include "sedloss/view.hpp"

namespace sedloss {

/// Options of soft_auc.
struct soft_auc_options {
  int points = 21;           ///< P ≥ 2: densities 0, 1/(P−1), …, 1 (the metric's 21)
  double temperature = 0.5;  ///< τ ≥ 0: half-width of the smooth cut, in spreads of s per step
  double max_disp = 192.0;   ///< validity 0 < gt < max_disp when no mask is given
  int threads = 0;           ///< 0 = OpenMP default; results identical for any value
};

/// The soft AUC (×100, as metrics::curve_auc) and its curve.
struct soft_auc_result {
  double auc = 0.0;
  std::size_t count = 0;      ///< n, the valid pixels
  std::vector<double> curve;  ///< y_0 = 0, …, y_{P−1} (P values; empty when n = 0)
};

namespace detail {

/// Φ as a function of u = (x + 1)/2 ∈ [0, 1] (the quintic smooth step of the file comment);
/// Φ'(x) = 15 u²(1 − u)².
SEDLOSS_ALWAYS_INLINE double smooth_step_of_u(double u) noexcept {
  return u * u * u * (10.0 + u * (6.0 * u - 15.0));
}
/// x ∈ [−1, 1] with Φ(x) = w ∈ [0, 1], by bisection (Φ is increasing; 64 halvings reach the
/// spacing of doubles on [0, 1]).
inline double smooth_step_inverse(double w) noexcept {
  double lo = 0.0, hi = 1.0;
  for (int k = 0; k < 64; ++k) {
    const double mid = 0.5 * (lo + hi);
    (smooth_step_of_u(mid) < w ? lo : hi) = mid;
  }
  return 2.0 * (0.5 * (lo + hi)) - 1.0;
}

/// One inner point of the soft curve: the cut t, 1/τ, β (hard: τ = 0) and, after the first
/// pass, y and coef = a_i / F_i.
struct soft_cut {
  double t = 0.0, inv_tau = 0.0, beta = 0.0;
  bool hard = false;
  std::size_t point = 0;  ///< i
  double y = 0.0, coef = 0.0;
};

/// x_ij of a tile's pixels at one cut.
SEDLOSS_ALWAYS_INLINE void cut_arguments(const soft_cut& c, const double* __restrict s,
                                         std::size_t len, double* __restrict x) noexcept {
  if (c.hard) {
    for (std::size_t t = 0; t < len; ++t) x[t] = s[t] < c.t ? 1.0 : (s[t] > c.t ? -1.0 : c.beta);
  } else {
    for (std::size_t t = 0; t < len; ++t) x[t] = (c.t - s[t]) * c.inv_tau + c.beta;
  }
}

/// A tile's valid flags, errors and log σ.
template <class Scalar>
SEDLOSS_ALWAYS_INLINE void load_soft_auc_tile(const pixel_inputs<Scalar>& in, std::size_t start,
                                              std::size_t len, double* valid, double* error,
                                              double* s) noexcept {
  valid_errors(in, start, len, valid, error);
  for (std::size_t t = 0; t < len; ++t) s[t] = static_cast<double>(in.log_sigma[start + t]);
}

/// Pass 1 over [begin, end): sums[2k] += Σ g, sums[2k + 1] += Σ ε g for every cut k, and
/// sums[2K] += Σ ε (the last point).
struct soft_auc_sums_kernel {
  template <std::size_t Bytes, class Scalar>
  SEDLOSS_ALWAYS_INLINE static void run(const pixel_inputs<Scalar>& in, std::size_t begin,
                                        std::size_t end, const soft_cut* cuts, std::size_t k,
                                        double* sums) {
    constexpr std::size_t N = tile_size;
    double valid[N], error[N], s[N], x[N], g[N], ge[N];
    for (std::size_t start = begin; start < end; start += N) {
      const std::size_t len = std::min(N, end - start);
      load_soft_auc_tile(in, start, len, valid, error, s);
      for (std::size_t t = 0; t < len; ++t) ge[t] = valid[t] * error[t];
      sums[2 * k] += sum_by_lanes(ge, len);
      for (std::size_t c = 0; c < k; ++c) {
        cut_arguments(cuts[c], s, len, x);
        for (std::size_t t = 0; t < len; ++t) {
          const double u = std::min(1.0, std::max(0.0, 0.5 * x[t] + 0.5));
          g[t] = valid[t] * smooth_step_of_u(u);
          ge[t] = g[t] * error[t];
        }
        sums[2 * c] += sum_by_lanes(g, len);
        sums[2 * c + 1] += sum_by_lanes(ge, len);
      }
    }
  }
};

/// Pass 2 over [begin, end): ∂A/∂pred and ∂A/∂s (times grad_scale; added to the stored values
/// when `accumulate`), 0 where invalid; either output may be null.
struct soft_auc_gradient_kernel {
  template <std::size_t Bytes, class Scalar>
  SEDLOSS_ALWAYS_INLINE static void run(const pixel_inputs<Scalar>& in, std::size_t begin,
                                        std::size_t end, const soft_cut* cuts, std::size_t k,
                                        double last_coef, double grad_scale, bool accumulate,
                                        Scalar* grad_pred, Scalar* grad_log_sigma) {
    constexpr std::size_t N = tile_size;
    double valid[N], error[N], s[N], x[N], d_error[N], d_s[N];
    for (std::size_t start = begin; start < end; start += N) {
      const std::size_t len = std::min(N, end - start);
      load_soft_auc_tile(in, start, len, valid, error, s);
      for (std::size_t t = 0; t < len; ++t) {
        d_error[t] = last_coef;
        d_s[t] = 0.0;
      }
      for (std::size_t c = 0; c < k; ++c) {
        const soft_cut& cut = cuts[c];
        cut_arguments(cut, s, len, x);
        // ∂x/∂s = −1/τ and Φ'(x) = 15 u²(1 − u)².
        const double slope_scale = cut.hard ? 0.0 : 15.0 * cut.inv_tau * cut.coef;
        for (std::size_t t = 0; t < len; ++t) {
          const double u = std::min(1.0, std::max(0.0, 0.5 * x[t] + 0.5)), v = u * (1.0 - u);
          d_error[t] += cut.coef * smooth_step_of_u(u);
          d_s[t] -= slope_scale * (v * v) * (error[t] - cut.y);
        }
      }
      // ∂A/∂pred = sign(pred − gt)·∂A/∂ε, both times grad_scale, 0 where invalid.
      for (std::size_t t = 0; t < len; ++t) {
        const double p = static_cast<double>(in.pred[start + t]);
        const double g = static_cast<double>(in.gt[start + t]);
        const double sign = (p > g ? 1.0 : 0.0) - (p < g ? 1.0 : 0.0);
        d_error[t] = grad_scale * (valid[t] * (sign * d_error[t])) + 0.0;
        d_s[t] = grad_scale * (valid[t] * d_s[t]) + 0.0;
      }
      store(d_error, len, accumulate, grad_pred == nullptr ? nullptr : grad_pred + start);
      store(d_s, len, accumulate, grad_log_sigma == nullptr ? nullptr : grad_log_sigma + start);
    }
  }
  /// out[t] = saturate(v[t]) or saturate(out[t] + v[t]) (v is clamped in place); nothing when
  /// out is null.
  template <class Scalar>
  SEDLOSS_ALWAYS_INLINE static void store(double* __restrict v, std::size_t len, bool accumulate,
                                          Scalar* __restrict out) {
    if (out == nullptr) return;
    if (accumulate) {
      for (std::size_t t = 0; t < len; ++t)
        out[t] = saturate<Scalar>(static_cast<double>(out[t]) + v[t]);
    } else {
      saturate_into(v, len, out);
    }
  }
};

/// The order statistics the cuts of n valid pixels are made of: for every inner point i with
/// c_i > 0 (in `points`), the positions c_i − 1, c_i, c_i − 1 − h and c_i + h (clamped to
/// [0, n)) of the ascending order of s, four per point.
struct soft_cut_plan {
  std::vector<std::size_t> points;
  std::vector<std::size_t> positions;
};

inline soft_cut_plan plan_soft_cuts(std::size_t n, const soft_auc_options& o) {
  const auto steps = static_cast<std::size_t>(o.points - 1);
  const std::size_t h = std::max<std::size_t>(1, n / (2 * steps));
  soft_cut_plan plan;
  for (std::size_t i = 1; i + 1 <= steps; ++i) {  // inner points 1 … P−2
    const std::size_t c = i * n / steps;
    if (c == 0) continue;
    plan.points.push_back(i);
    plan.positions.insert(plan.positions.end(),
                          {c - 1, c, c - 1 >= h ? c - 1 - h : 0, std::min(c + h, n - 1)});
  }
  return plan;
}

/// The cuts (file comment) from the ranked keys at plan.positions, in that order.
inline std::vector<soft_cut> make_soft_cuts(std::size_t n, const soft_auc_options& o,
                                            const soft_cut_plan& plan,
                                            const std::vector<ranked_key>& keys) {
  const auto steps = static_cast<std::size_t>(o.points - 1);
  std::vector<soft_cut> cuts;
  for (std::size_t q = 0; q < plan.points.size(); ++q) {
    const ranked_key* k = keys.data() + 4 * q;
    const ranked_key &below = k[0], &above = k[1];
    const std::size_t c = plan.points[q] * n / steps;
    soft_cut cut;
    cut.point = plan.points[q];
    if (below.key < above.key) {
      cut.t = below.key + 0.5 * (above.key - below.key);
      if (!(below.key < cut.t && cut.t < above.key)) {  // adjacent doubles: cut at the lower one
        cut.t = below.key;
        cut.beta = 1.0;
      }
    } else {  // a tie group straddles the cut: its pixels get the tie rule's weight
      cut.t = below.key;
      cut.beta = smooth_step_inverse(static_cast<double>(c - below.less) /
                                     static_cast<double>(below.equal));
    }
    const double tau = o.temperature * (k[3].key - k[2].key);
    cut.inv_tau = tau > 0.0 ? 1.0 / tau : 0.0;
    cut.hard = !(tau > 0.0) || !std::isfinite(cut.inv_tau);
    cuts.push_back(cut);
  }
  return cuts;
}

/// The cuts of the valid pixels of `in`, whose count and key range `keys_range` holds.
template <class Scalar>
std::vector<soft_cut> soft_auc_cuts(const pixel_inputs<Scalar>& in, std::size_t size,
                                    const key_range& keys_range, const soft_auc_options& o) {
  const soft_cut_plan plan = plan_soft_cuts(keys_range.count, o);
  std::vector<std::size_t> sorted = plan.positions;
  std::sort(sorted.begin(), sorted.end());
  sorted.erase(std::unique(sorted.begin(), sorted.end()), sorted.end());
  const std::vector<ranked_key> selected = select_keys(in, size, keys_range, sorted);
  std::vector<ranked_key> keys;
  for (std::size_t position : plan.positions)
    keys.push_back(selected[static_cast<std::size_t>(
        std::lower_bound(sorted.begin(), sorted.end(), position) - sorted.begin())]);
  return make_soft_cuts(keys_range.count, o, plan, keys);
}

/// The soft AUC over the pixels of `in` (size of them, inputs checked by the caller) and its
/// gradients into grad_pred / grad_log_sigma (either may be null), added to them when
/// `accumulate`. Over this process's pixels only (no reducer).
template <class Scalar>
soft_auc_result soft_auc_passes(const pass_inputs<Scalar>& in, std::size_t size,
                                const soft_auc_options& o, Scalar* grad_pred,
                                Scalar* grad_log_sigma, double grad_scale, bool accumulate) {
  soft_auc_result out;
  const key_range keys_range = valid_key_range(in.pixels, size);
  const std::size_t n = keys_range.count;
  out.count = n;
  const auto steps = static_cast<std::size_t>(o.points - 1);
  const block_partition& blocks = in.blocks;
  const bool gradients = grad_pred != nullptr || grad_log_sigma != nullptr;
  if (n == 0) {  // loss 0, gradients 0
    if (gradients && !accumulate)
      for (std::size_t i = 0; i < size; ++i) {
        if (grad_pred != nullptr) grad_pred[i] = Scalar(0);
        if (grad_log_sigma != nullptr) grad_log_sigma[i] = Scalar(0);
      }
    return out;
  }
  std::vector<soft_cut> cuts = soft_auc_cuts(in.pixels, size, keys_range, o);
  const std::size_t k = cuts.size(), width = 2 * k + 1;
  std::vector<double> partials(width * blocks.count, 0.0);
  for_each_block(
      blocks, in.threads, [] { return 0; },
      [&](std::size_t b, int) {
        dispatch<soft_auc_sums_kernel>(in.pixels, blocks.begin(b), blocks.end(b), cuts.data(), k,
                                       partials.data() + b * width);
      });
  std::vector<double> sums(width);
  sum_partials(partials, blocks.count, width, sums.data());
  const double a = 100.0 / static_cast<double>(steps), count = static_cast<double>(n);
  out.curve.assign(static_cast<std::size_t>(o.points), 0.0);
  out.curve.back() = sums[2 * k] / count;
  double area = 0.5 * a * out.curve.back();
  for (std::size_t c = 0; c < k; ++c) {
    soft_cut& cut = cuts[c];
    cut.y = sums[2 * c + 1] / sums[2 * c];  // F > 0: the cut keeps a pixel at weight > 0
    cut.coef = a / sums[2 * c];
    out.curve[cut.point] = cut.y;
    area += a * cut.y;
  }
  out.auc = area;
  if (!gradients) return out;
  const double last_coef = 0.5 * a / count;
  for_each_block(
      blocks, in.threads, [] { return 0; },
      [&](std::size_t b, int) {
        dispatch<soft_auc_gradient_kernel>(in.pixels, blocks.begin(b), blocks.end(b), cuts.data(),
                                           k, last_coef, grad_scale, accumulate, grad_pred,
                                           grad_log_sigma);
      });
  return out;
}

/// \throws invalid_argument for P < 2 or a negative / non-finite τ.
inline void check_soft_auc_options(const soft_auc_options& o, const char* function) {
  SEDLOSS_CHECK(o.points >= 2,
                function << ": option 'points' is " << o.points << ", need at least 2");
  SEDLOSS_CHECK(
      std::isfinite(o.temperature) && o.temperature >= 0.0,
      function << ": option 'temperature' is " << o.temperature << ", need a finite value >= 0");
  SEDLOSS_CHECK(!std::isnan(o.max_disp), function << ": option 'max_disp' is NaN");
}

}  // namespace detail

/// The soft density–EPE AUC of the file comment over the valid pixels (mask nonzero, or
/// 0 < gt < max_disp), ε = |pred − gt|, s = log_sigma. Gradients (optional, empty = skip;
/// written for every pixel, 0 where invalid) are multiplied by grad_scale and saturated at ±max
/// of Scalar. No valid pixel → auc 0, an empty curve, all gradients 0; n = 1 → the last point
/// only (auc = 50/(P−1)·ε, as the metric).
/// \throws invalid_argument on size mismatches, NaN/Inf in pred, gt or log_sigma (first index),
/// an error above sed_loss_max_error, or bad options.
template <class Scalar>
soft_auc_result soft_auc(span<const Scalar> pred, span<const Scalar> gt,
                         span<const Scalar> log_sigma, const soft_auc_options& options = {},
                         span<Scalar> grad_pred = {}, span<Scalar> grad_log_sigma = {},
                         mask_view mask = {}, double grad_scale = 1.0) {
  constexpr const char* f = "soft_auc";
  const std::size_t size = pred.size();
  detail::check_pixel_arguments(f, pred, gt, log_sigma, grad_pred, grad_log_sigma, mask,
                                /*log_sigma_optional=*/false, grad_scale);
  detail::check_soft_auc_options(options, f);
  const detail::pass_inputs<Scalar> in{
      detail::pixel_inputs<Scalar>(pred.data(), gt.data(), log_sigma.data(),
                                   mask.empty() ? nullptr : mask.data(), options.max_disp),
      detail::partition_blocks(size), options.threads, nullptr, f};
  detail::error_moments_pass(in, detail::moments_max_error);  // the checks of the inputs
  return detail::soft_auc_passes(in, size, options, grad_pred.empty() ? nullptr : grad_pred.data(),
                                 grad_log_sigma.empty() ? nullptr : grad_log_sigma.data(),
                                 grad_scale, /*accumulate=*/false);
}

}  // namespace sedloss
