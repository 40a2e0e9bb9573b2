#pragma once
/// \file offline_report.hpp
/// The tables of the reference's offline report (SEDNet's post_process/generate_statistic.py,
/// which writes statistic.txt), computed exactly over a pooled set of valid pixels (definitions
/// in tools/README.md, "The reference's report"). std is numpy's (biased, n in the
/// denominator) throughout.
///
/// - Global statistic: mean and std of ε ("EPE"), σ ("S"), |ε − σ|; D1; "|EPE−S|(mid)" = the
///   median of |ε − σ| over the ⌊0.95·n⌋ pixels with the smallest ε (= metrics_report::ape_median).
///   For a confidence: the signed error d − d̂, ε, the confidence, D1. Without an uncertainty:
///   the signed error, ε, D1, and ε and D1 over the inliers.
/// - AUC statistic: per ranking (by ε: "gt_error"; by the uncertainty key) the density–EPE AUC,
///   the density–D1 AUC (closed form for gt_error) and coef = Pearson correlation of the key
///   with ε (for a confidence the key is −confidence, as the reference ranks it).
/// - keypoints statistic: for i = 1..20 the key at position c_i − 1 of the ascending order,
///   c_i = ⌊i·n/20⌋ (point 0 is 0; for c_i = 0, fewer than 20 pixels, the reference's index −1
///   picks the largest value, and so does this); the same over the inliers.
/// - S vs. Prediction: for k ∈ {1, 2, 3, 4, 8, 16, 32, 64} the fraction of pixels with ε ≤ k·σ
///   and their mean ε (from metrics_report::calibration).
/// - Precision statistic: for t ∈ {1, 3, 5, 7, 9} the pixels with |ε − μ| < t·std(ε): their
///   fraction, mean and std of ε and of σ.
/// - inliers: `soft` |ε − μ| < k·std(ε) (the reference's default, k = 3), `fixed` ε < k, or none.
/// Order statistics do not depend on how ties are broken, so every value here is a function of
/// the multiset of pixels.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

#include "sedloss/metrics/report.hpp"

namespace sedloss::metrics {

/// Which pixels are the report's inliers.
enum class inlier_rule {
  none,   ///< every valid pixel
  fixed,  ///< ε < k ("hard" in the reference)
  soft,   ///< |ε − μ| < k·std(ε) (the reference's default)
};

/// Settings of the offline report; defaults are the reference's command-line defaults.
struct offline_report_options {
  inlier_rule rule = inlier_rule::soft;                     ///< the reference's --mask soft
  double inlier_k = 3.0;                                    ///< the reference's --inliers 3
  std::vector<double> precision_thresholds{1, 3, 5, 7, 9};  ///< t of the Precision statistic
};

/// A mean and numpy's (biased) standard deviation; NaN for no value.
struct mean_std {
  double mean = std::numeric_limits<double>::quiet_NaN();
  double std = std::numeric_limits<double>::quiet_NaN();
};

/// The values of the reference's statistic.txt (see the file comment).
struct offline_report {
  uncertainty_kind kind = uncertainty_kind::none;
  std::size_t n_pixels = 0;
  offline_report_options options;
  double inlier_fraction = std::numeric_limits<double>::quiet_NaN();

  // Global statistic
  mean_std signed_error, error, uncertainty, ape;  ///< uncertainty: σ, or the confidence
  double d1 = std::numeric_limits<double>::quiet_NaN();
  double ape_median = std::numeric_limits<double>::quiet_NaN();  ///< |EPE−S|(mid)
  mean_std error_inliers;                                        ///< EPE(in), no uncertainty
  double d1_inliers = std::numeric_limits<double>::quiet_NaN();  ///< D1(in), no uncertainty

  // AUC statistic
  double auc_opt = 0, auc_d1_opt = 0, coef_opt = 0;  ///< ranked by ε (AUC(D1): closed form)
  double auc_est = 0, auc_d1_est = 0, coef_est = 0;  ///< ranked by the uncertainty key

  // keypoints statistic: 21 rows, percent 0, 5, …, 100
  std::vector<double> percent, key_error, key_uncertainty, key_error_inliers,
      key_uncertainty_inliers;

  // S vs. Prediction
  std::vector<double> multiples, within_fraction, within_epe;

  // Precision statistic
  struct precision_row {
    double t = 0, fraction = 0;
    mean_std error, sigma;
  };
  std::vector<precision_row> precision;
};

namespace detail {
/// Mean and biased std of f(i) over the i < n with keep(i), in two passes (no copy).
template <class Keep, class F>
mean_std mean_std_where(std::size_t n, Keep keep, F f) {
  mean_std r;
  double sum = 0.0;
  std::size_t count = 0;
  for (std::size_t i = 0; i < n; ++i)
    if (keep(i)) {
      sum += f(i);
      ++count;
    }
  if (count == 0) return r;
  r.mean = sum / static_cast<double>(count);
  double ss = 0.0;
  for (std::size_t i = 0; i < n; ++i)
    if (keep(i)) ss += (f(i) - r.mean) * (f(i) - r.mean);
  r.std = std::sqrt(ss / static_cast<double>(count));
  return r;
}
inline mean_std mean_std_of(span<const double> v) {
  return mean_std_where(
      v.size(), [](std::size_t) { return true; }, [&](std::size_t i) { return v[i]; });
}
/// The reference's keypoints of v over the pixels with keep(i): 0, then the value at position
/// ⌊i·n/20⌋ − 1 of their ascending order (the largest when that count is 0).
template <class Keep = bucket_ranking<0>::every_pixel>
std::vector<double> keypoints(span<const double> v, int points, const Keep& keep = {}) {
  std::size_t n = 0;
  for (std::size_t i = 0; i < v.size(); ++i) n += keep(i) ? 1 : 0;
  std::vector<double> out(static_cast<std::size_t>(points),
                          std::numeric_limits<double>::quiet_NaN());
  if (n == 0) return out;
  const std::vector<std::size_t> positions = keypoint_positions(n, points);
  const bucket_ranking<0> ranking(
      v, [](std::size_t) { return std::array<double, 0>{}; }, positions, keep);
  out[0] = 0.0;
  for (std::size_t i = 0; i < positions.size(); ++i) out[i + 1] = ranking.key_at(positions[i]);
  return out;
}
}  // namespace detail

/// The offline report of the samples `s` whose exact metrics are `r` (= evaluate(s, …)).
/// \throws sedloss::invalid_argument for inlier_k ≤ 0 (with a rule) or a non-positive threshold.
inline offline_report compute_offline_report(const sample_set& s, const metrics_report& r,
                                             const offline_report_options& options = {},
                                             int curve_points = 21) {
  SEDLOSS_CHECK(options.rule == inlier_rule::none || options.inlier_k > 0.0,
                "offline report: inlier k = " << options.inlier_k << ", must be positive");
  for (double t : options.precision_thresholds)
    SEDLOSS_CHECK(t > 0.0, "offline report: precision threshold " << t << " must be positive");
  const double nan = std::numeric_limits<double>::quiet_NaN();
  offline_report o;
  o.kind = !s.has_key    ? uncertainty_kind::none
           : s.has_sigma ? uncertainty_kind::sigma
                         : uncertainty_kind::confidence;
  o.n_pixels = s.size();
  o.options = options;
  const std::size_t n = s.size();

  o.signed_error = {r.signed_error_mean, r.signed_error_std};
  o.d1 = r.d1;
  o.ape_median = r.ape_median;
  const bool sigma = s.has_sigma;
  const std::vector<double>& ts = options.precision_thresholds;
  const std::size_t rows = ts.size();
  const auto ape_at = [&](std::size_t i) { return std::fabs(s.error[i] - s.sigma[i]); };

  // Every mean and std below in four passes: the sums, the squared deviations, then the same
  // over the inliers and the Precision rows (which need the first two). Each sum is added in
  // pixel order, as one mean_std_where() per quantity would add it (the same values).
  double sum_e = 0.0, sum_s = 0.0, sum_a = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    sum_e += s.error[i];
    if (sigma) {
      sum_s += s.sigma[i];
      sum_a += ape_at(i);
    }
  }
  const double count = static_cast<double>(n);
  double ss_e = 0.0, ss_s = 0.0, ss_a = 0.0;
  const double mean_e = sum_e / count, mean_s = sum_s / count, mean_a = sum_a / count;
  for (std::size_t i = 0; i < n; ++i) {
    ss_e += (s.error[i] - mean_e) * (s.error[i] - mean_e);
    if (sigma) {
      ss_s += (s.sigma[i] - mean_s) * (s.sigma[i] - mean_s);
      ss_a += (ape_at(i) - mean_a) * (ape_at(i) - mean_a);
    }
  }
  if (n > 0) {
    o.error = {mean_e, std::sqrt(ss_e / count)};
    if (sigma) {
      o.uncertainty = {mean_s, std::sqrt(ss_s / count)};
      o.ape = {mean_a, std::sqrt(ss_a / count)};
    }
  }

  // the inliers, and the Precision rows: the pixels with |ε − μ| < t·std(ε)
  std::vector<char> inlier(n, 1);
  std::size_t in_count = 0, outliers_in = 0;
  double in_sum = 0.0;
  std::vector<double> bound(rows), row_sum_e(rows, 0.0), row_sum_s(rows, 0.0);
  std::vector<std::size_t> row_count(rows, 0);
  for (std::size_t k = 0; k < rows; ++k) bound[k] = ts[k] * o.error.std;
  for (std::size_t i = 0; i < n; ++i) {
    const double e = s.error[i], deviation = std::fabs(e - o.error.mean);
    if (options.rule == inlier_rule::fixed) inlier[i] = e < options.inlier_k;
    if (options.rule == inlier_rule::soft) inlier[i] = deviation < options.inlier_k * o.error.std;
    if (inlier[i]) {
      ++in_count;
      in_sum += e;
      outliers_in += s.outlier[i];
    }
    if (!sigma) continue;
    // Branch-free: an outside pixel adds +0.0, which leaves each sum as it is (the sums start
    // at +0.0 and add values ≥ 0, so none is −0.0), where a branch per row and pixel mispredicts.
    for (std::size_t k = 0; k < rows; ++k) {
      const bool inside = deviation < bound[k];
      row_count[k] += inside ? 1 : 0;
      row_sum_e[k] += inside ? e : 0.0;
      row_sum_s[k] += inside ? s.sigma[i] : 0.0;
    }
  }
  const double in_mean = in_count ? in_sum / static_cast<double>(in_count) : nan;
  std::vector<double> row_mean_e(rows, nan), row_mean_s(rows, nan), row_ss_e(rows, 0.0),
      row_ss_s(rows, 0.0);
  for (std::size_t k = 0; k < rows; ++k)
    if (row_count[k]) {
      row_mean_e[k] = row_sum_e[k] / static_cast<double>(row_count[k]);
      row_mean_s[k] = row_sum_s[k] / static_cast<double>(row_count[k]);
    }
  double in_ss = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const double e = s.error[i];
    if (inlier[i]) in_ss += (e - in_mean) * (e - in_mean);
    if (!sigma) continue;
    const double deviation = std::fabs(e - o.error.mean), sg = s.sigma[i];
    for (std::size_t k = 0; k < rows; ++k) {
      const bool inside = deviation < bound[k];
      row_ss_e[k] += inside ? (e - row_mean_e[k]) * (e - row_mean_e[k]) : 0.0;
      row_ss_s[k] += inside ? (sg - row_mean_s[k]) * (sg - row_mean_s[k]) : 0.0;
    }
  }
  o.inlier_fraction = n ? static_cast<double>(in_count) / count : nan;
  if (in_count) o.error_inliers = {in_mean, std::sqrt(in_ss / static_cast<double>(in_count))};
  o.d1_inliers =
      in_count == 0 ? nan : static_cast<double>(outliers_in) / static_cast<double>(in_count);
  const auto is_inlier = [&inlier](std::size_t i) { return inlier[i] != 0; };

  // AUC statistic
  o.auc_opt = r.auc_opt;
  o.auc_d1_opt = r.auc_d1_opt;
  o.coef_opt = o.error.std > 0.0 ? 1.0 : nan;  // Pearson(ε, ε)
  o.auc_est = r.auc_est;
  o.auc_d1_est = r.auc_d1_est;
  // Pearson(σ, ε) is r's Pearson(ε, σ), bit for bit (every product and sum commutes)
  o.coef_est = sigma ? r.pearson : s.has_key ? pearson(s.ranking_key(), s.error) : nan;

  // keypoints: over all pixels they are r's (evaluate() ranked the pixels already), unless r
  // has another number of curve points
  for (int i = 0; i < curve_points; ++i)
    o.percent.push_back(100.0 * i / static_cast<double>(curve_points - 1));
  const auto over_all = [&](const std::vector<double>& keys, span<const double> v) {
    if (keys.size() + 1 != static_cast<std::size_t>(curve_points))
      return detail::keypoints(v, curve_points);
    std::vector<double> out{0.0};
    out.insert(out.end(), keys.begin(), keys.end());
    return out;
  };
  o.key_error = over_all(r.keypoints_error, s.error);
  o.key_error_inliers = detail::keypoints(s.error, curve_points, is_inlier);
  if (s.has_key) {
    o.key_uncertainty = over_all(r.keypoints_key, s.ranking_key());
    o.key_uncertainty_inliers = detail::keypoints(s.ranking_key(), curve_points, is_inlier);
  }
  if (!s.has_key) return o;
  if (!sigma) {  // a confidence: the key is −confidence
    o.uncertainty = detail::mean_std_where(
        n, [](std::size_t) { return true; }, [&](std::size_t i) { return -s.key[i]; });
    return o;
  }
  o.multiples = r.calibration.multiples;
  o.within_fraction = r.calibration.within_fraction;
  o.within_epe = r.calibration.within_epe;
  for (std::size_t k = 0; k < rows; ++k) {
    offline_report::precision_row row;
    row.t = ts[k];
    row.fraction = n ? static_cast<double>(row_count[k]) / count : nan;
    if (row_count[k]) {
      const auto c = static_cast<double>(row_count[k]);
      row.error = {row_mean_e[k], std::sqrt(row_ss_e[k] / c)};
      row.sigma = {row_mean_s[k], std::sqrt(row_ss_s[k] / c)};
    }
    o.precision.push_back(row);
  }
  return o;
}

}  // namespace sedloss::metrics
