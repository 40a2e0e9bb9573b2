#pragma once
/// \file report.hpp
/// Every metric of one image or of a pooled set of pixels in one struct, computed exactly.
/// `evaluate()` is the exact reference the dataset-scale accumulator (accumulator.hpp) is
/// tested against; `average_over_images()` gives the reference's per-image averaging.

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

#include "sedloss/metrics/calibration.hpp"
#include "sedloss/metrics/common.hpp"
#include "sedloss/metrics/density_curve.hpp"
#include "sedloss/metrics/disparity_errors.hpp"
#include "sedloss/metrics/distribution_match.hpp"
#include "sedloss/metrics/sparsification.hpp"
#include "sedloss/metrics/uncertainty_errors.hpp"

namespace sedloss::metrics {

/// All metrics of a set of valid pixels. Values that need an uncertainty (or a σ) are NaN
/// without one; every value is NaN when there is no valid pixel.
struct metrics_report {
  std::size_t n_pixels = 0;  ///< valid pixels
  std::size_t n_gt = 0;      ///< pixels with any ground truth (gt > 0)
  bool has_uncertainty = false;
  bool has_sigma = false;

  double epe = 0.0, d1 = 0.0;          ///< mean ε; D1 fraction
  std::vector<double> bad_thresholds;  ///< k of thres-k
  std::vector<double> bad;             ///< fraction with ε > k
  double rms = 0.0;                    ///< √(mean ε²) (Middlebury "rms")
  /// Error quantiles (Middlebury A50, A90, A95, A99): for level q the ⌈q·n⌉-th smallest ε
  /// (numpy's quantile method "inverted_cdf"); the histogram accumulator locates it inside one
  /// ε bucket (≤ 2^-7 relative).
  std::vector<double> quantile_levels, quantiles;

  double ape_mean = 0.0, ape_median = 0.0;  ///< mean |ε − σ|; its median over the 95 % lowest ε
  double pearson = 0.0;                     ///< correlation of ε and σ
  distribution_match kl;                    ///< KL(H_ε ‖ H_σ) and the two soft histograms

  std::vector<double> curve_opt, curve_est;  ///< density–EPE, ranked by ε / by the key
  /// The ε and the key at the density cuts, i = 1..P−1: the reference's keypoints
  /// (offline_report.hpp, detail::keypoint_positions()); empty for no pixel (the key's without
  /// an uncertainty).
  std::vector<double> keypoints_error, keypoints_key;
  std::vector<double> curve_d1_opt, curve_d1_est;  ///< density–D1, ranked by ε / by the key
  double auc_opt = 0.0, auc_est = 0.0;             ///< ×100
  double auc_d1_opt = 0.0;        ///< closed form b + (1−b) ln(1−b), ×100 (as the reference)
  double auc_d1_opt_curve = 0.0;  ///< trapezoid AUC of curve_d1_opt, ×100
  double auc_d1_est = 0.0;

  sparsification_result sparsification_epe;  ///< AUSE / AURG on EPE
  sparsification_result sparsification_d1;   ///< AUSE / AURG on D1

  /// Mean and (biased) standard deviation of the signed error d − d̂ (the reference's sign).
  double signed_error_mean = 0.0, signed_error_std = 0.0;
  /// Coverage, calibration error, Laplace NLL, normalised AUC, ε ≤ k·σ (calibration.hpp);
  /// NaN without a σ.
  calibration_result calibration;

  /// Guaranteed bounds on |reported − exact| of the AUCs (0 for exact evaluation; the
  /// histogram accumulator fills them in, see accumulator.hpp).
  double auc_opt_error_bound = 0.0, auc_est_error_bound = 0.0, auc_d1_est_error_bound = 0.0;
};

namespace detail {
/// The 0-based position ⌈q·n⌉ − 1 of error quantile level q ∈ (0, 1] among n > 0 pixels.
inline std::size_t quantile_position(double q, std::size_t n) {
  SEDLOSS_CHECK(q > 0.0 && q <= 1.0, "error quantile level " << q << " is outside (0, 1]");
  const auto c = static_cast<std::size_t>(std::ceil(q * static_cast<double>(n)));
  return std::max<std::size_t>(c, 1) - 1;
}
/// The quantiles of `levels` from a ranking by ε that holds their positions.
template <std::size_t K>
std::vector<double> error_quantiles(const bucket_ranking<K>& by_error,
                                    const std::vector<double>& levels) {
  std::vector<double> out(levels.size(), std::numeric_limits<double>::quiet_NaN());
  if (by_error.size() == 0) return out;
  for (std::size_t i = 0; i < levels.size(); ++i)
    out[i] = by_error.key_at(quantile_position(levels[i], by_error.size()));
  return out;
}
}  // namespace detail

/// The ⌈q·n⌉-th smallest error for each level q ∈ (0, 1] (NaN for no pixel).
inline std::vector<double> error_quantiles(span<const double> error,
                                           const std::vector<double>& levels) {
  std::vector<std::size_t> positions;
  for (double q : levels)
    if (!error.empty()) positions.push_back(detail::quantile_position(q, error.size()));
  const bucket_ranking<0> ranking(
      error, [](std::size_t) { return std::array<double, 0>{}; }, std::move(positions));
  return detail::error_quantiles(ranking, levels);
}

/// Exact evaluation of gathered samples (one image, or many appended).
inline metrics_report evaluate(const sample_set& s, const metric_options& options = {}) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  metrics_report r;
  r.n_pixels = s.size();
  r.n_gt = s.n_gt;
  r.has_uncertainty = s.has_key;
  r.has_sigma = s.has_sigma;
  const disparity_errors e = compute_disparity_errors(s, options.bad_thresholds);
  r.epe = e.epe;
  r.d1 = e.d1;
  r.bad_thresholds = e.thresholds;
  r.bad = e.bad;
  {
    double sq = 0.0;
    for (double x : s.error) sq += x * x;
    r.rms = s.size() ? std::sqrt(sq / static_cast<double>(s.size())) : nan;
  }

  // Every ranked metric reads one of two rankings: by ε (quantiles, Opt. curves, the EPE
  // oracle, the APE cut) and by the key (Est. curves, sparsification), each with the values ε
  // and the D1 indicator, each exact at all the positions those metrics need.
  const std::size_t n = s.size();
  const auto error_and_outlier = [&s](std::size_t i) {
    return std::array<double, 2>{s.error[i], static_cast<double>(s.outlier[i])};
  };
  const int points = options.curve_points, intervals = options.sparsification_intervals;
  const std::size_t ape_c = s.has_sigma ? detail::ape_count(n, options.ape_fraction) : 0;
  const std::vector<std::size_t> keypoints = detail::keypoint_positions(n, points);
  std::vector<std::size_t> error_positions = keypoints;  // the density cuts' too
  for (double q : options.quantile_levels)
    if (n > 0) error_positions.push_back(detail::quantile_position(q, n));
  if (s.has_key) detail::add_sparsification_positions(n, intervals, error_positions);
  if (ape_c > 0) error_positions.push_back(ape_c - 1);
  const bucket_ranking<2> by_error(s.error, error_and_outlier, std::move(error_positions));

  r.quantile_levels = options.quantile_levels;
  r.quantiles = detail::error_quantiles(by_error, options.quantile_levels);
  auto opt = detail::density_curves(by_error, points);
  r.curve_opt = std::move(opt[0]);
  r.curve_d1_opt = std::move(opt[1]);
  r.auc_opt = curve_auc(r.curve_opt);
  r.auc_d1_opt_curve = curve_auc(r.curve_d1_opt);
  r.auc_d1_opt = n == 0 ? nan : optimal_d1_auc(r.d1);
  for (std::size_t p : keypoints) r.keypoints_error.push_back(by_error.key_at(p));

  r.ape_mean = r.ape_median = r.pearson = nan;
  r.auc_est = r.auc_d1_est = nan;
  r.kl.value = nan;
  if (s.has_key) {
    std::vector<std::size_t> key_positions = keypoints;
    detail::add_sparsification_positions(n, intervals, key_positions);
    const bucket_ranking<2> by_key(s.ranking_key(), error_and_outlier, std::move(key_positions));
    for (std::size_t p : keypoints) r.keypoints_key.push_back(by_key.key_at(p));
    auto est = detail::density_curves(by_key, points);
    r.curve_est = std::move(est[0]);
    r.curve_d1_est = std::move(est[1]);
    r.auc_est = curve_auc(r.curve_est);
    r.auc_d1_est = curve_auc(r.curve_d1_est);
    auto curves = detail::sparsification_curves(by_key, intervals);
    r.sparsification_epe = detail::finish_sparsification(
        std::move(curves[0]), detail::sparsification_curves(by_error, intervals)[0],
        n ? r.epe : nan);
    r.sparsification_d1 = detail::finish_sparsification(
        std::move(curves[1]), detail::indicator_oracle(e.outliers, n, intervals), n ? r.d1 : nan);
  } else {
    r.sparsification_epe.ause = r.sparsification_epe.aurg = nan;
    r.sparsification_d1.ause = r.sparsification_d1.aurg = nan;
  }
  if (ape_c > 0) {
    const double t = by_error.key_at(ape_c - 1);
    const auto cut = by_error.split_at(t);
    r.ape_median = detail::ape_median_at(s.error, s.sigma, ape_c, t, cut.less, cut.equal);
  }
  r.signed_error_mean = s.signed_error.mean_or_nan();
  r.signed_error_std = s.signed_error.std_biased();
  if (s.has_sigma) r.calibration = finish_calibration(s.calibration, r.auc_est, r.epe);
  if (s.has_sigma) {
    r.ape_mean = ape_mean(s.error, s.sigma);
    r.pearson = pearson(s.error, s.sigma);
    r.kl = compute_distribution_match(s.error, s.sigma);
  }
  return r;
}

/// Exact evaluation of one image.
/// \param uncertainty σ, log σ or confidence per `kind` (empty for kind == none)
template <class Scalar>
metrics_report evaluate_image(span<const Scalar> pred, span<const Scalar> gt,
                              span<const Scalar> uncertainty, uncertainty_kind kind,
                              const metric_options& options = {}, mask_view mask = {}) {
  return evaluate(gather(pred, gt, uncertainty, kind, options, mask), options);
}

/// Per-image averages (the reference's training-time way).
struct image_average {
  std::size_t n_images = 0;   ///< images averaged
  std::size_t n_skipped = 0;  ///< images skipped by the valid-fraction rule
  metrics_report mean;        ///< arithmetic mean over the images of every scalar and curve point
};

namespace detail {
inline void accumulate_vector(std::vector<double>& sum, const std::vector<double>& v) {
  if (sum.size() < v.size()) sum.resize(v.size(), 0.0);
  for (std::size_t i = 0; i < v.size(); ++i) sum[i] += v[i];
}
inline void scale_vector(std::vector<double>& v, double f) {
  for (double& x : v) x *= f;
}
}  // namespace detail

/// Averages per-image reports. An image whose valid pixel count is below
/// `min_valid_fraction` × its ground-truth pixel count (or zero) is skipped (definitions in
/// tools/README.md). The pixel counts of the result are totals over the averaged images.
inline image_average average_over_images(span<const metrics_report> reports,
                                         double min_valid_fraction = 0.1) {
  image_average a;
  metrics_report& m = a.mean;
  m.epe = m.d1 = 0.0;
  double* scalars_sum[] = {&m.epe,
                           &m.d1,
                           &m.ape_mean,
                           &m.ape_median,
                           &m.pearson,
                           &m.kl.value,
                           &m.auc_opt,
                           &m.auc_est,
                           &m.auc_d1_opt,
                           &m.auc_d1_opt_curve,
                           &m.auc_d1_est,
                           &m.sparsification_epe.ause,
                           &m.sparsification_epe.aurg,
                           &m.sparsification_epe.metric_all,
                           &m.sparsification_d1.ause,
                           &m.sparsification_d1.aurg,
                           &m.sparsification_d1.metric_all,
                           &m.rms,
                           &m.signed_error_mean,
                           &m.signed_error_std,
                           &m.calibration.calibration_error,
                           &m.calibration.nll,
                           &m.calibration.normalised_auc};
  for (double* p : scalars_sum) *p = 0.0;
  for (const metrics_report& r : reports) {
    if (r.n_pixels == 0 ||
        static_cast<double>(r.n_pixels) < min_valid_fraction * static_cast<double>(r.n_gt)) {
      ++a.n_skipped;
      continue;
    }
    ++a.n_images;
    m.n_pixels += r.n_pixels;
    m.n_gt += r.n_gt;
    m.has_uncertainty = r.has_uncertainty;
    m.has_sigma = r.has_sigma;
    m.bad_thresholds = r.bad_thresholds;
    const double values[] = {r.epe,
                             r.d1,
                             r.ape_mean,
                             r.ape_median,
                             r.pearson,
                             r.kl.value,
                             r.auc_opt,
                             r.auc_est,
                             r.auc_d1_opt,
                             r.auc_d1_opt_curve,
                             r.auc_d1_est,
                             r.sparsification_epe.ause,
                             r.sparsification_epe.aurg,
                             r.sparsification_epe.metric_all,
                             r.sparsification_d1.ause,
                             r.sparsification_d1.aurg,
                             r.sparsification_d1.metric_all,
                             r.rms,
                             r.signed_error_mean,
                             r.signed_error_std,
                             r.calibration.calibration_error,
                             r.calibration.nll,
                             r.calibration.normalised_auc};
    for (std::size_t i = 0; i < std::size(values); ++i) *scalars_sum[i] += values[i];
    detail::accumulate_vector(m.bad, r.bad);
    detail::accumulate_vector(m.curve_opt, r.curve_opt);
    detail::accumulate_vector(m.curve_est, r.curve_est);
    detail::accumulate_vector(m.curve_d1_opt, r.curve_d1_opt);
    detail::accumulate_vector(m.curve_d1_est, r.curve_d1_est);
    detail::accumulate_vector(m.sparsification_epe.curve, r.sparsification_epe.curve);
    detail::accumulate_vector(m.sparsification_epe.oracle, r.sparsification_epe.oracle);
    detail::accumulate_vector(m.sparsification_d1.curve, r.sparsification_d1.curve);
    detail::accumulate_vector(m.sparsification_d1.oracle, r.sparsification_d1.oracle);
    detail::accumulate_vector(m.quantiles, r.quantiles);
    m.quantile_levels = r.quantile_levels;
    detail::accumulate_vector(m.calibration.coverage, r.calibration.coverage);
    detail::accumulate_vector(m.calibration.within_fraction, r.calibration.within_fraction);
    detail::accumulate_vector(m.calibration.within_epe, r.calibration.within_epe);
    m.calibration.levels = r.calibration.levels;
    m.calibration.multiples = r.calibration.multiples;
  }
  const double f = a.n_images > 0 ? 1.0 / static_cast<double>(a.n_images)
                                  : std::numeric_limits<double>::quiet_NaN();
  for (double* p : scalars_sum) *p *= f;
  for (auto* v :
       {&m.bad, &m.curve_opt, &m.curve_est, &m.curve_d1_opt, &m.curve_d1_est,
        &m.sparsification_epe.curve, &m.sparsification_epe.oracle, &m.sparsification_d1.curve,
        &m.sparsification_d1.oracle, &m.quantiles, &m.calibration.coverage,
        &m.calibration.within_fraction, &m.calibration.within_epe})
    detail::scale_vector(*v, f);
  return a;
}

}  // namespace sedloss::metrics
