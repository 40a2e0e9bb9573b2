#pragma once
/// \file sparsification.hpp
/// Sparsification curves, AUSE and AURG (Poggi et al., CVPR 2020, "On the uncertainty of
/// self-supervised monocular depth estimation"; definitions in tools/README.md).
///
/// With I intervals, for t = 0..I−1 the most uncertain fraction t/I is removed: with u = −key,
/// thr_t = percentile(u, 100·t/I) (linear interpolation, as numpy.percentile) and the pixels with
/// u ≥ thr_t are kept; the metric (mean of `value`) over them is point t; point I ("all removed")
/// is 0. x runs 0, 1/I, ..., 1. The oracle curve ranks by the per-pixel metric itself (ε for EPE,
/// the D1 indicator for D1). Thresholding keeps every pixel tied at thr_t, so the curve does not
/// depend on any sort either.
///   AUSE = trapz(sparsification) − trapz(oracle),   AURG = metric(all) − trapz(sparsification)
/// (trapz over x ∈ [0, 1], not ×100). The density–EPE AUC reads the same ranking from the other
/// end.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

#include "sedloss/metrics/density_curve.hpp"
#include "sedloss/metrics/ranking.hpp"

namespace sedloss::metrics {

namespace detail {
/// sparsification_curve() of K value arrays ranked by one key: the key's percentile thresholds
/// and its pass of sums_at_thresholds() once for all of them (the same curves).
template <std::size_t K>
std::array<std::vector<double>, K> sparsification_curves(
    span<const double> key, const std::array<span<const double>, K>& values, int intervals) {
  SEDLOSS_CHECK(intervals >= 1, "sparsification_curve: intervals = " << intervals << ", need >= 1");
  for (const span<const double>& value : values)
    sedloss::detail::check_size("sparsification_curve", "value", value.size(), "key", key.size());
  const std::size_t n = key.size();
  const auto m = static_cast<std::size_t>(intervals);
  std::array<std::vector<double>, K> curves;
  for (auto& curve : curves) curve.assign(m + 1, std::numeric_limits<double>::quiet_NaN());
  if (n == 0) return curves;
  // Percentile positions in the ascending order of u = −key: h = (n−1)·t/I = f + r/I (integers).
  // u_(f) = −key_(n−1−f): collect the needed order statistics of key, ascending.
  std::vector<std::size_t> lower(m), unique_positions;
  for (std::size_t t = 0; t < m; ++t) {
    lower[t] = (n - 1) * t / m;
    unique_positions.push_back(n - 1 - lower[t]);
    if (lower[t] + 1 < n) unique_positions.push_back(n - 2 - lower[t]);
  }
  std::sort(unique_positions.begin(), unique_positions.end());
  unique_positions.erase(std::unique(unique_positions.begin(), unique_positions.end()),
                         unique_positions.end());
  const std::vector<double> stats = order_statistics(key, unique_positions);
  const auto key_at = [&](std::size_t p) {
    return stats[static_cast<std::size_t>(
        std::lower_bound(unique_positions.begin(), unique_positions.end(), p) -
        unique_positions.begin())];
  };
  std::vector<double> keep_at_most(m);  // keep key ≤ −thr_t
  for (std::size_t t = 0; t < m; ++t) {
    const std::size_t f = lower[t];
    const double frac = static_cast<double>((n - 1) * t % m) / static_cast<double>(m);
    const double a = -key_at(n - 1 - f);
    const double b = f + 1 < n ? -key_at(n - 2 - f) : a;
    // numpy's lerp: a + (b−a)·frac, computed from b when frac ≥ 0.5 (monotone, exact at ends)
    const double thr = frac >= 0.5 ? b - (b - a) * (1.0 - frac) : a + (b - a) * frac;
    keep_at_most[t] = -thr;
  }
  const std::array<threshold_sums, K> sums = sums_at_thresholds_of<K>(key, values, keep_at_most);
  for (std::size_t k = 0; k < K; ++k) {
    curves[k][m] = 0.0;
    for (std::size_t t = 0; t < m; ++t) {
      const std::size_t j = sums[k].index_of(keep_at_most[t]);
      curves[k][t] = sums[k].sum_at_most(j) / static_cast<double>(sums[k].count_at_most(j));
    }
  }
  return curves;
}
}  // namespace detail

/// The sparsification curve of `value` when the pixels with the largest `key` are removed first.
/// \return I + 1 points (the last is 0); all NaN when there is no pixel.
inline std::vector<double> sparsification_curve(span<const double> key, span<const double> value,
                                                int intervals = 50) {
  return detail::sparsification_curves<1>(key, {value}, intervals)[0];
}

/// ∫_0^1 of a curve sampled at equal steps (trapezoid rule, not scaled).
inline double trapezoid_unit(span<const double> curve) { return curve_auc(curve) / 100.0; }

/// Sparsification and oracle curves with AUSE and AURG for one metric.
struct sparsification_result {
  std::vector<double> curve;   ///< removing by the estimated uncertainty
  std::vector<double> oracle;  ///< removing by the true per-pixel metric
  double metric_all = 0.0;     ///< mean value over all pixels (the random curve's level)
  double ause = 0.0;           ///< trapz(curve) − trapz(oracle)
  double aurg = 0.0;           ///< metric_all − trapz(curve)
};

namespace detail {
inline bool is_indicator(span<const double> v) {
  bool binary = true;
  for (double x : v) binary &= (x == 0.0) | (x == 1.0);
  return binary;
}
/// sparsification_curve(v, v) of a 0/1 vector from its count of ones alone (the same value):
/// the percentile threshold of u = −v either keeps every pixel (mean = ones / n) or only the
/// zeros (mean 0).
inline std::vector<double> indicator_oracle(span<const double> v, int intervals) {
  SEDLOSS_CHECK(intervals >= 1, "sparsification_curve: intervals = " << intervals << ", need >= 1");
  const std::size_t n = v.size(), m = static_cast<std::size_t>(intervals);
  std::vector<double> curve(m + 1, std::numeric_limits<double>::quiet_NaN());
  if (n == 0) return curve;
  std::size_t ones = 0;
  for (double x : v) ones += x == 1.0 ? 1 : 0;
  curve[m] = 0.0;
  for (std::size_t t = 0; t < m; ++t) {
    // u ascending: `ones` values −1, then zeros; thr = lerp(u_(f), u_(f+1)) as numpy
    const std::size_t f = (n - 1) * t / m;
    const double frac = static_cast<double>((n - 1) * t % m) / static_cast<double>(m);
    const double a = f < ones ? -1.0 : 0.0;
    const double b = f + 1 < n ? (f + 1 < ones ? -1.0 : 0.0) : a;
    const double thr = frac >= 0.5 ? b - (b - a) * (1.0 - frac) : a + (b - a) * frac;
    curve[t] = thr <= -1.0 ? static_cast<double>(ones) / static_cast<double>(n) : 0.0;
  }
  return curve;
}
}  // namespace detail

namespace detail {
/// The oracle, the mean and AUSE / AURG of `value` around its sparsification `curve`.
inline sparsification_result finish_sparsification(std::vector<double> curve,
                                                   span<const double> value, int intervals) {
  sparsification_result r;
  r.curve = std::move(curve);
  r.oracle = detail::is_indicator(value) ? detail::indicator_oracle(value, intervals)
                                         : sparsification_curve(value, value, intervals);
  if (value.empty()) {
    r.metric_all = r.ause = r.aurg = std::numeric_limits<double>::quiet_NaN();
    return r;
  }
  double sum = 0.0;
  for (double v : value) sum += v;
  r.metric_all = sum / static_cast<double>(value.size());
  r.ause = trapezoid_unit(r.curve) - trapezoid_unit(r.oracle);
  r.aurg = r.metric_all - trapezoid_unit(r.curve);
  return r;
}
}  // namespace detail

/// \param key     uncertainty, ascending = most certain (σ, or −confidence)
/// \param value   per-pixel metric (ε, or the D1 indicator), also the oracle's ranking
inline sparsification_result sparsification(span<const double> key, span<const double> value,
                                            int intervals = 50) {
  return detail::finish_sparsification(sparsification_curve(key, value, intervals), value,
                                       intervals);
}

/// sparsification(key, a) and sparsification(key, b) (the EPE and the D1 indicator) with the
/// key's thresholds and sums found in one pass (the same results).
inline std::array<sparsification_result, 2> sparsification_pair(span<const double> key,
                                                                span<const double> a,
                                                                span<const double> b,
                                                                int intervals = 50) {
  std::array<std::vector<double>, 2> curves =
      detail::sparsification_curves<2>(key, {a, b}, intervals);
  return {detail::finish_sparsification(std::move(curves[0]), a, intervals),
          detail::finish_sparsification(std::move(curves[1]), b, intervals)};
}

}  // namespace sedloss::metrics
