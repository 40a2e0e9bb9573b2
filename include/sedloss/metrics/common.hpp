#pragma once
/// \file common.hpp
/// Options, the validity rule and the gathering of valid pixels shared by every metric.
///
/// Every metric of sedloss::metrics is defined over the *valid* pixels of an image:
/// `0 < gt < max_disp` (definitions in tools/README.md), or the nonzero entries of an explicit
/// mask_view. Inputs are span<const Scalar> with Scalar = float or double; all results are double.

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#include "sedloss/error.hpp"
#include "sedloss/metrics/calibration.hpp"
#include "sedloss/view.hpp"

namespace sedloss::metrics {

/// What the third per-pixel input of an evaluation means.
enum class uncertainty_kind {
  none,        ///< no uncertainty: only the disparity metrics and the optimal curves exist
  sigma,       ///< σ, the predicted error scale (lower = more certain)
  log_sigma,   ///< s = log σ as the network regresses it; σ = exp(s)
  confidence,  ///< a confidence (higher = more certain, e.g. LAF); no σ, so no APE/KL/Pearson
};

/// Settings shared by all metrics. Defaults reproduce the reference evaluation.
struct metric_options {
  double max_disp = 192.0;            ///< validity rule 0 < gt < max_disp (when no mask)
  int curve_points = 21;              ///< density curve points at 0, 5, ..., 100 %
  int sparsification_intervals = 50;  ///< I of Poggi et al. (2020)
  std::vector<double> bad_thresholds{1.0, 2.0, 3.0};  ///< thres-k: fraction with ε > k
  double ape_fraction = 0.95;  ///< APE median over this fraction of lowest-ε pixels
  /// Levels of the error quantiles (Middlebury A50, A90, A95, A99)
  std::vector<double> quantile_levels{0.5, 0.9, 0.95, 0.99};
  double min_valid_fraction =
      0.1;  ///< per-image averaging skips images below this (as the reference)
};

/// The validity rule of the reference: 0 < gt < max_disp (false for NaN).
// Both tests are evaluated (`&`, not `&&`): a branch on whether a pixel has ground truth
// mispredicts on sparse LiDAR maps, a comparison each does not.
inline bool is_valid_gt(double gt, double max_disp) noexcept {
  return (gt > 0.0) & (gt < max_disp);
}

/// D1 outlier (KITTI 2015): ε > 3 px **and** ε / |gt| > 5 %.
inline bool is_d1_outlier(double error, double gt) noexcept {
  return (error > 3.0) & (error > 0.05 * std::fabs(gt));
}

/// Count, mean and sum of squared deviations of a value, merged by Chan et al.'s rule; the
/// standard deviation is numpy's (biased, n in the denominator).
struct running_moments {
  double n = 0.0, mean = 0.0, m2 = 0.0;
  /// Adds a block given by its count, its shift `p` and the sums Σ(x − p), Σ(x − p)².
  void add_shifted(double count, double p, double sum, double sum_sq) {
    if (count <= 0.0) return;
    running_moments b;
    b.n = count;
    b.mean = p + sum / count;
    b.m2 = std::max(0.0, sum_sq - sum * sum / count);
    merge(b);
  }
  void merge(const running_moments& o) {
    if (o.n == 0.0) return;
    if (n == 0.0) {
      *this = o;
      return;
    }
    const double total = n + o.n, d = o.mean - mean;
    m2 += o.m2 + d * d * n * o.n / total;
    mean += d * o.n / total;
    n = total;
  }
  /// √(m2 / n) (NaN for n = 0).
  double std_biased() const {
    return n > 0.0 ? std::sqrt(m2 / n) : std::numeric_limits<double>::quiet_NaN();
  }
  double mean_or_nan() const { return n > 0.0 ? mean : std::numeric_limits<double>::quiet_NaN(); }
};

/// The valid pixels of one image (or of many, concatenated), as the exact metrics consume them.
struct sample_set {
  std::vector<double> error;  ///< ε_i = |d̂_i − d_i|
  /// 1 where pixel i is a D1 outlier (is_d1_outlier(ε_i, d_i)), else 0: all the metrics need
  /// of d_i once ε_i is known
  std::vector<std::uint8_t> outlier;
  std::vector<double> sigma;  ///< σ_i; empty unless the uncertainty is σ or log σ
  /// −confidence_i for a confidence; empty otherwise (with a σ, σ itself is the key and is
  /// stored once: read the key through ranking_key())
  std::vector<double> key;
  std::size_t n_gt = 0;  ///< pixels with gt > 0 (any ground truth), for the per-image skip rule
  running_moments signed_error;  ///< of d − d̂ (the reference's signed error) over the samples
  /// The calibration readings' sums of (ε, σ) (with a σ): added in sample order by gather(),
  /// merged by append(); a set filled by hand adds its samples itself (calibration_sums::add).
  calibration_sums calibration;

  bool has_key = false;    ///< an uncertainty was given (key holds one entry per sample)
  bool has_sigma = false;  ///< that uncertainty is a σ (sigma holds one entry per sample)

  std::size_t size() const noexcept { return error.size(); }
  /// The sort key, ascending = most certain first: σ, or −confidence; empty without an
  /// uncertainty.
  span<const double> ranking_key() const noexcept {
    return has_sigma ? span<const double>(sigma) : span<const double>(key);
  }

  /// Appends the samples of `other` (pooling over images); both must carry the same inputs.
  void append(const sample_set& other) {
    SEDLOSS_CHECK(error.empty() || other.error.empty() ||
                      (has_key == other.has_key && has_sigma == other.has_sigma),
                  "sample_set::append: one set has an uncertainty (or a sigma), the other has not");
    error.insert(error.end(), other.error.begin(), other.error.end());
    outlier.insert(outlier.end(), other.outlier.begin(), other.outlier.end());
    sigma.insert(sigma.end(), other.sigma.begin(), other.sigma.end());
    key.insert(key.end(), other.key.begin(), other.key.end());
    n_gt += other.n_gt;
    signed_error.merge(other.signed_error);
    calibration.merge(other.calibration);
    has_key = has_key || other.has_key;
    has_sigma = has_sigma || other.has_sigma;
  }
};

namespace detail {
/// σ (or the key) from the user's uncertainty input; exp in the input precision, as the
/// reference does (float32 torch.exp). Throws on NaN and on a negative σ.
template <class Scalar>
inline double checked_uncertainty(Scalar u, uncertainty_kind kind, std::size_t index) {
  if (std::isnan(u) || (kind == uncertainty_kind::sigma && u < Scalar(0))) {
    SEDLOSS_CHECK(!std::isnan(u), "metrics: uncertainty at pixel " << index << " is NaN");
    SEDLOSS_CHECK(false, "metrics: sigma at pixel " << index << " is negative (" << u << ")");
  }
  return static_cast<double>(kind == uncertainty_kind::log_sigma ? std::exp(u) : u);
}
}  // namespace detail

/// Collects the valid pixels of one image.
/// \param pred         predicted disparity d̂, n pixels
/// \param gt           ground truth d, n pixels
/// \param uncertainty  σ, log σ or confidence (n pixels) per `kind`; empty when kind == none
/// \param mask         optional; nonzero = valid. Empty: the rule 0 < gt < max_disp.
/// \throws sedloss::invalid_argument on size mismatch, or a NaN prediction / uncertainty
///         (or a negative σ) at a valid pixel, naming the pixel index.
template <class Scalar>
sample_set gather(span<const Scalar> pred, span<const Scalar> gt, span<const Scalar> uncertainty,
                  uncertainty_kind kind, const metric_options& options = {}, mask_view mask = {}) {
  const std::size_t n = gt.size();
  sedloss::detail::check_size("metrics", "pred", pred.size(), "gt", n);
  sedloss::detail::check_size("metrics", "mask", mask.size(), "gt", n, /*optional=*/true);
  SEDLOSS_CHECK((kind == uncertainty_kind::none) == uncertainty.empty(),
                "metrics: uncertainty has " << uncertainty.size()
                                            << " elements but the uncertainty kind is "
                                            << (kind == uncertainty_kind::none ? "none" : "given"));
  sedloss::detail::check_size("metrics", "uncertainty", uncertainty.size(), "gt", n,
                              /*optional=*/true);
  const bool has_key = kind != uncertainty_kind::none;
  const bool has_sigma = kind == uncertainty_kind::sigma || kind == uncertainty_kind::log_sigma;
  sample_set s;
  s.has_key = has_key;
  s.has_sigma = has_sigma;
  const double max_disp = options.max_disp;
  const bool masked = !mask.empty();
  const auto is_valid = [&, max_disp, masked](std::size_t i) {
    return masked ? mask[i] != 0 : is_valid_gt(static_cast<double>(gt[i]), max_disp);
  };
  // Pass 1 (it vectorises): the valid count, so that the vectors are allocated once, and the
  // count of pixels with any ground truth.
  std::size_t count = 0;
  for (std::size_t i = 0; i < n; ++i) {
    count += is_valid(i) ? 1 : 0;
    s.n_gt += gt[i] > Scalar(0) ? 1 : 0;
  }
  std::size_t first = 0;
  while (count > 0 && !is_valid(first)) ++first;
  s.error.resize(count);
  s.outlier.resize(count);
  if (has_sigma) s.sigma.resize(count);
  const bool confidence = kind == uncertainty_kind::confidence;
  if (confidence) s.key.resize(count);
  const double shift = count ? static_cast<double>(gt[first] - pred[first]) : 0.0;  // d − d̂
  double sum = 0.0, sum_sq = 0.0;
  bool bad = false;
  // Pass 2, a block of pixels at a time: the indices of its valid pixels (every pixel writes
  // its index at the next free slot, which advances by its validity: no data-dependent branch),
  // then the samples of those alone. A NaN (or a negative σ) only sets a flag here.
  constexpr std::size_t block = 2048;
  std::uint32_t valid_index[block];
  std::size_t m = 0;
  for (std::size_t start = 0; start < n; start += block) {
    const std::uint32_t len = static_cast<std::uint32_t>(std::min(block, n - start));
    std::size_t valid = 0;
    for (std::uint32_t j = 0; j < len; ++j) {
      valid_index[valid] = j;
      valid += is_valid(start + j) ? 1 : 0;
    }
    for (std::size_t q = 0; q < valid; ++q, ++m) {
      const std::size_t i = start + valid_index[q];
      const double g = static_cast<double>(gt[i]), p = static_cast<double>(pred[i]);
      bad |= std::isnan(p) || std::isnan(g);
      // ε and d − d̂ in the input precision, as the reference computes them (float32)
      const double e = static_cast<double>(std::fabs(pred[i] - gt[i]));
      s.error[m] = e;
      s.outlier[m] = is_d1_outlier(e, g) ? 1 : 0;
      const double d = static_cast<double>(gt[i] - pred[i]) - shift;
      sum += d;
      sum_sq += d * d;
      if (has_key) {
        const Scalar u = uncertainty[i];
        bad |= std::isnan(u) || (kind == uncertainty_kind::sigma && u < Scalar(0));
        double v = static_cast<double>(u);
        if (kind == uncertainty_kind::log_sigma) v = static_cast<double>(std::exp(u));
        if (confidence)
          s.key[m] = -v;
        else
          s.sigma[m] = v;
      }
    }
  }
  if (bad) {  // rare: the first offending pixel, named
    for (std::size_t i = 0; i < n; ++i) {
      if (!is_valid(i)) continue;
      SEDLOSS_CHECK(
          !std::isnan(static_cast<double>(pred[i])) && !std::isnan(static_cast<double>(gt[i])),
          "metrics: prediction or ground truth at valid pixel " << i << " is NaN");
      if (has_key) (void)detail::checked_uncertainty(uncertainty[i], kind, i);
    }
  }
  s.signed_error.add_shifted(static_cast<double>(s.size()), shift, sum, sum_sq);
  if (has_sigma)
    for (std::size_t i = 0; i < s.size(); ++i) s.calibration.add(s.error[i], s.sigma[i]);
  return s;
}

}  // namespace sedloss::metrics
