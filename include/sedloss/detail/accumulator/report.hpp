#pragma once
/// \file report.hpp
/// accumulator::report() in histogram mode: density curves, oracles and sparsification from
/// the buckets in key order, with the guaranteed error bounds (see metrics/accumulator.hpp).

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "sedloss/detail/accumulator/buckets.hpp"
#include "sedloss/detail/accumulator/ordered_bits.hpp"
#include "sedloss/metrics/accumulator.hpp"
#include "sedloss/metrics/report.hpp"

namespace sedloss::metrics {

namespace detail {

/// Density curve from buckets in key order, with the straddling bucket's bound.
struct bucket_curve {
  std::vector<double> curve;
  double auc_bound = 0.0;
};

/// `value_of(bucket)` = (sum, range) of the ranked value: ε → (Σε, max−min), D1 → (outliers, 0/1).
template <class Bucket, class ValueOf>
bucket_curve density_from_buckets(const std::vector<Bucket>& buckets, std::size_t n, int points,
                                  ValueOf value_of) {
  bucket_curve r;
  const auto steps = static_cast<std::size_t>(points - 1);
  r.curve.assign(static_cast<std::size_t>(points),
                 n == 0 ? std::numeric_limits<double>::quiet_NaN() : 0.0);
  if (n == 0) return r;
  r.curve[0] = 0.0;
  std::size_t b = 0, below = 0;  // `below` pixels in buckets [0, b)
  double sum_below = 0.0;
  for (std::size_t i = 1; i <= steps; ++i) {
    const std::size_t c = i * n / steps;
    if (c == 0) continue;
    while (below + buckets[b].count < c) {  // advance to the bucket holding the c-th pixel
      below += buckets[b].count;
      sum_below += value_of(buckets[b]).first;
      ++b;
    }
    const Bucket& cut = buckets[b];
    const auto [sum, range] = value_of(cut);
    const double r_in = static_cast<double>(c - below), nb = static_cast<double>(cut.count);
    r.curve[i] = (sum_below + r_in * sum / nb) / static_cast<double>(c);
    if (i < steps) r.auc_bound += r_in * (nb - r_in) / nb * range / static_cast<double>(c);
  }
  r.auc_bound *= 100.0 / static_cast<double>(steps);
  return r;
}

/// Tie-rule sums of the first c pixels in bucket order for every c of `counts` (ascending),
/// in one pass over the buckets.
template <class Bucket, class ValueOf>
std::vector<double> prefixes_from_buckets(const std::vector<Bucket>& buckets,
                                          const std::vector<std::size_t>& counts,
                                          ValueOf value_of) {
  std::vector<double> sums(counts.size(), 0.0);
  std::size_t b = 0, below = 0;
  double sum_below = 0.0;
  for (std::size_t k = 0; k < counts.size(); ++k) {
    const std::size_t c = counts[k];
    if (c == 0) continue;
    while (below + buckets[b].count < c) {
      below += buckets[b].count;
      sum_below += value_of(buckets[b]).first;
      ++b;
    }
    sums[k] = sum_below + static_cast<double>(c - below) * value_of(buckets[b]).first /
                              static_cast<double>(buckets[b].count);
  }
  return sums;
}

/// Number of pixels Poggi's percentile rule keeps at step t when all keys are distinct.
inline std::size_t sparsification_keep(std::size_t n, std::size_t t, std::size_t intervals) {
  const std::size_t f = (n - 1) * t / intervals;
  const bool fractional = (n - 1) * t % intervals != 0;
  return n - f - (fractional ? 1 : 0);
}

}  // namespace detail

inline metrics_report accumulator::report() const {
  if (options_.mode == accumulator_mode::exact) return evaluate(exact_, options_.metrics);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const metric_options& mo = options_.metrics;
  metrics_report r;
  r.n_pixels = count_;
  r.n_gt = n_gt_;
  r.has_uncertainty = options_.kind != uncertainty_kind::none;
  r.has_sigma = has_sigma();
  const double n = static_cast<double>(count_);
  r.bad_thresholds = mo.bad_thresholds;
  r.bad.resize(bad_counts_.size());
  if (count_ == 0) {
    r = evaluate(exact_, mo);  // the all-NaN report of no pixel
    r.n_gt = n_gt_;
    return r;
  }
  r.epe = sum_error_ / n;
  r.d1 = static_cast<double>(outliers_) / n;
  r.rms = std::sqrt(sum_sq_error_ / n);
  r.quantile_levels = mo.quantile_levels;
  for (double q : mo.quantile_levels) {  // the ⌈q·n⌉-th smallest ε, inside its bucket
    const auto c = std::max<std::size_t>(
        1, static_cast<std::size_t>(std::ceil(q * static_cast<double>(count_))));
    std::size_t below = 0, b = 0;
    while (below + by_error_[b].count < c) below += by_error_[b++].count;
    const detail::error_bucket& cut = by_error_[b];
    const double lo = cut.range[0], hi = -static_cast<double>(cut.range[1]);
    const double rank = (static_cast<double>(c - below) - 0.5) / static_cast<double>(cut.count);
    r.quantiles.push_back(cut.single_key() ? lo : lo + (hi - lo) * rank);
  }
  r.signed_error_mean = signed_.mean_or_nan();
  r.signed_error_std = signed_.std_biased();
  for (std::size_t k = 0; k < bad_counts_.size(); ++k)
    r.bad[k] = static_cast<double>(bad_counts_[k]) / n;

  const auto eps_value = [](const auto& b) {
    return std::pair<double, double>{b.sum_error, b.single_key() ? 0.0 : b.error_range()};
  };
  const auto d1_value = [](const auto& b) {
    return std::pair<double, double>{
        static_cast<double>(b.outliers),
        !b.single_key() && b.outliers > 0 && b.outliers < b.count ? 1.0 : 0.0};
  };
  const auto opt = detail::density_from_buckets(by_error_, count_, mo.curve_points, eps_value);
  const auto opt_d1 = detail::density_from_buckets(by_error_, count_, mo.curve_points, d1_value);
  r.curve_opt = opt.curve;
  r.curve_d1_opt = opt_d1.curve;
  r.auc_opt = curve_auc(r.curve_opt);
  r.auc_opt_error_bound = opt.auc_bound;
  r.auc_d1_opt_curve = curve_auc(r.curve_d1_opt);
  r.auc_d1_opt = optimal_d1_auc(r.d1);

  r.auc_est = r.auc_d1_est = r.ape_mean = r.ape_median = r.pearson = nan;
  r.sparsification_epe.ause = r.sparsification_epe.aurg = nan;
  r.sparsification_d1.ause = r.sparsification_d1.aurg = nan;
  if (!r.has_uncertainty) return r;

  const auto est = detail::density_from_buckets(by_key_, count_, mo.curve_points, eps_value);
  const auto est_d1 = detail::density_from_buckets(by_key_, count_, mo.curve_points, d1_value);
  r.curve_est = est.curve;
  r.curve_d1_est = est_d1.curve;
  r.auc_est = curve_auc(r.curve_est);
  r.auc_d1_est = curve_auc(r.curve_d1_est);
  r.auc_est_error_bound = est.auc_bound;
  r.auc_d1_est_error_bound = est_d1.auc_bound;

  // Sparsification: keep the k_t most certain pixels (k_t as the percentile rule for distinct
  // keys).
  const auto intervals = static_cast<std::size_t>(mo.sparsification_intervals);
  std::vector<std::size_t> keeps(intervals);  // ascending: t = I−1 .. 0
  for (std::size_t t = 0; t < intervals; ++t)
    keeps[intervals - 1 - t] = detail::sparsification_keep(count_, t, intervals);
  const auto curve_of = [&](const auto& buckets, auto value_of) {
    const std::vector<double> sums = detail::prefixes_from_buckets(buckets, keeps, value_of);
    std::vector<double> c(intervals + 1, 0.0);
    for (std::size_t t = 0; t < intervals; ++t)
      c[t] = sums[intervals - 1 - t] / static_cast<double>(keeps[intervals - 1 - t]);
    return c;
  };
  const auto finish = [&](sparsification_result& s, double all) {
    s.metric_all = all;
    s.ause = trapezoid_unit(s.curve) - trapezoid_unit(s.oracle);
    s.aurg = all - trapezoid_unit(s.curve);
  };
  r.sparsification_epe.curve = curve_of(by_key_, eps_value);
  r.sparsification_epe.oracle = curve_of(by_error_, eps_value);
  finish(r.sparsification_epe, r.epe);
  r.sparsification_d1.curve = curve_of(by_key_, d1_value);
  {  // the D1 oracle ranks by the 0/1 outlier indicator itself: exact from the outlier count
    std::vector<double>& o = r.sparsification_d1.oracle;
    o.assign(intervals + 1, 0.0);
    const double b = static_cast<double>(outliers_);
    for (std::size_t t = 0; t < intervals; ++t) {
      // u = −indicator ascending: outliers_ values −1, then zeros; thr = lerp(u_(f), u_(f+1))
      const std::size_t f = (count_ - 1) * t / intervals;
      const double frac =
          static_cast<double>((count_ - 1) * t % intervals) / static_cast<double>(intervals);
      const double a = f < outliers_ ? -1.0 : 0.0;
      const double bb = f + 1 < count_ ? (f + 1 < outliers_ ? -1.0 : 0.0) : a;
      const double thr = frac >= 0.5 ? bb - (bb - a) * (1.0 - frac) : a + (bb - a) * frac;
      o[t] = thr <= -1.0 ? b / n : 0.0;  // keep u ≥ thr: everyone, or only the inliers (D1 = 0)
    }
  }
  finish(r.sparsification_d1, r.d1);
  if (!r.has_sigma) return r;

  r.ape_mean = sum_ape_ / n;
  r.calibration = finish_calibration(calibration_, r.auc_est, r.epe);
  r.pearson = moments_.m2_e > 0.0 && moments_.m2_s > 0.0
                  ? moments_.c / std::sqrt(moments_.m2_e * moments_.m2_s)
                  : nan;
  {  // APE median from the (ε, |ε−σ|) grid: rows in ε order, the 95 % cut row fractionally
    const std::size_t L = detail::log_buckets;
    const auto c = static_cast<std::size_t>(mo.ape_fraction * n);
    std::vector<double> weight(L, 0.0);
    std::size_t below = 0;
    for (std::size_t row = 0; row < L && below < c; ++row) {
      std::size_t row_count = 0;
      for (std::size_t col = 0; col < L; ++col) row_count += ape_grid_[row * L + col];
      if (row_count == 0) continue;
      const double w = below + row_count <= c
                           ? 1.0
                           : static_cast<double>(c - below) / static_cast<double>(row_count);
      for (std::size_t col = 0; col < L; ++col)
        weight[col] += w * static_cast<double>(ape_grid_[row * L + col]);
      below += row_count;
    }
    const auto quantile = [&](double position) {  // linear inside the covering bucket
      double covered = 0.0;
      for (std::size_t col = 0; col < L; ++col) {
        if (weight[col] > 0.0 && position < covered + weight[col]) {
          const auto [lo, hi] = detail::log_bucket_range(static_cast<std::uint32_t>(col));
          return lo + (hi - lo) * (position - covered + 0.5) / weight[col];
        }
        covered += weight[col];
      }
      return nan;
    };
    const double cc = static_cast<double>(c);
    r.ape_median = c == 0 ? nan : 0.5 * (quantile(0.5 * (cc - 1.0)) + quantile(0.5 * cc));
  }
  {  // KL with bucket means as sample values
    std::vector<double> ev, ew, sv, sw;
    for (const detail::error_bucket& b : by_error_)
      if (b.count) {
        ev.push_back(b.sum_error / static_cast<double>(b.count));
        ew.push_back(static_cast<double>(b.count));
      }
    for (const detail::key_bucket& b : by_key_)
      if (b.count) {
        sv.push_back(b.sum_key / static_cast<double>(b.count));
        sw.push_back(static_cast<double>(b.count));
      }
    r.kl = weighted_distribution_match(ev, ew, sv, sw, options_.distribution);
  }
  return r;
}

}  // namespace sedloss::metrics
