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
/// The step t = 0..I−1 of the percentile rule: h = (n−1)·t/I = lower + frac (numpy's index).
struct percentile_step {
  std::size_t lower;
  double frac;
};
inline percentile_step sparsification_step(std::size_t n, std::size_t t, std::size_t intervals) {
  return {(n - 1) * t / intervals,
          static_cast<double>((n - 1) * t % intervals) / static_cast<double>(intervals)};
}
/// numpy's lerp a + (b−a)·frac, computed from b when frac ≥ 0.5 (monotone, exact at the ends).
inline double numpy_lerp(double a, double b, double frac) {
  return frac >= 0.5 ? b - (b - a) * (1.0 - frac) : a + (b - a) * frac;
}
inline void check_intervals(int intervals) {
  SEDLOSS_CHECK(intervals >= 1, "sparsification_curve: intervals = " << intervals << ", need >= 1");
}
/// The positions a bucket_ranking needs to give sparsification curves: u = −key, so
/// u_(f) = −key_(n−1−f), for the two neighbours f and f + 1 of every step.
inline void add_sparsification_positions(std::size_t n, int intervals,
                                         std::vector<std::size_t>& positions) {
  check_intervals(intervals);
  const auto m = static_cast<std::size_t>(intervals);
  for (std::size_t t = 0; n > 0 && t < m; ++t) {
    const std::size_t f = sparsification_step(n, t, m).lower;
    positions.push_back(n - 1 - f);
    if (f + 1 < n) positions.push_back(n - 2 - f);
  }
}
/// The sparsification curve of each of the ranking's values (positions from
/// add_sparsification_positions()): point t keeps the pixels with u ≥ thr_t, i.e. key ≤ −thr_t.
template <std::size_t K>
std::array<std::vector<double>, K> sparsification_curves(const bucket_ranking<K>& ranking,
                                                         int intervals) {
  check_intervals(intervals);
  const std::size_t n = ranking.size();
  const auto m = static_cast<std::size_t>(intervals);
  std::array<std::vector<double>, K> curves;
  for (auto& curve : curves) curve.assign(m + 1, std::numeric_limits<double>::quiet_NaN());
  if (n == 0) return curves;
  for (std::size_t t = 0; t < m; ++t) {
    const percentile_step h = sparsification_step(n, t, m);
    const double a = -ranking.key_at(n - 1 - h.lower);
    const double b = h.lower + 1 < n ? -ranking.key_at(n - 2 - h.lower) : a;
    const auto kept = ranking.split_at(-numpy_lerp(a, b, h.frac));
    for (std::size_t k = 0; k < K; ++k)
      curves[k][t] = kept.sum_at_most(k) / static_cast<double>(kept.count_at_most());
  }
  for (auto& curve : curves) curve[m] = 0.0;
  return curves;
}
}  // namespace detail

/// The sparsification curve of `value` when the pixels with the largest `key` are removed first.
/// \return I + 1 points (the last is 0); all NaN when there is no pixel.
inline std::vector<double> sparsification_curve(span<const double> key, span<const double> value,
                                                int intervals = 50) {
  sedloss::detail::check_size("sparsification_curve", "value", value.size(), "key", key.size());
  std::vector<std::size_t> positions;
  detail::add_sparsification_positions(key.size(), intervals, positions);
  const bucket_ranking<1> ranking(
      key, [&](std::size_t i) { return std::array<double, 1>{value[i]}; }, std::move(positions));
  return detail::sparsification_curves(ranking, intervals)[0];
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
/// sparsification_curve(v, v) of a 0/1 vector of n values from its count of ones alone (the
/// same value): the percentile threshold of u = −v either keeps every pixel (mean = ones / n) or
/// only the zeros (mean 0).
inline std::vector<double> indicator_oracle(std::size_t ones, std::size_t n, int intervals) {
  check_intervals(intervals);
  const auto m = static_cast<std::size_t>(intervals);
  std::vector<double> curve(m + 1, std::numeric_limits<double>::quiet_NaN());
  if (n == 0) return curve;
  curve[m] = 0.0;
  for (std::size_t t = 0; t < m; ++t) {
    // u ascending: `ones` values −1, then zeros
    const percentile_step h = sparsification_step(n, t, m);
    const double a = h.lower < ones ? -1.0 : 0.0;
    const double b = h.lower + 1 < n ? (h.lower + 1 < ones ? -1.0 : 0.0) : a;
    curve[t] =
        numpy_lerp(a, b, h.frac) <= -1.0 ? static_cast<double>(ones) / static_cast<double>(n) : 0.0;
  }
  return curve;
}

/// The result of a sparsification `curve`, its `oracle` and the mean over all pixels
/// (NaN for no pixel): AUSE and AURG.
inline sparsification_result finish_sparsification(std::vector<double> curve,
                                                   std::vector<double> oracle, double metric_all) {
  sparsification_result r;
  r.curve = std::move(curve);
  r.oracle = std::move(oracle);
  r.metric_all = metric_all;
  if (std::isnan(metric_all)) {
    r.ause = r.aurg = metric_all;
    return r;
  }
  r.ause = trapezoid_unit(r.curve) - trapezoid_unit(r.oracle);
  r.aurg = r.metric_all - trapezoid_unit(r.curve);
  return r;
}

/// The oracle of `value` (ranked by itself; from the count of ones for a 0/1 indicator) and its
/// mean, with AUSE / AURG around `curve`.
inline sparsification_result finish_sparsification(std::vector<double> curve,
                                                   span<const double> value, int intervals) {
  double sum = 0.0, ones = 0.0;
  for (double v : value) {
    sum += v;
    ones += v == 1.0 ? 1.0 : 0.0;
  }
  std::vector<double> oracle =
      is_indicator(value)
          ? indicator_oracle(static_cast<std::size_t>(ones), value.size(), intervals)
          : sparsification_curve(value, value, intervals);
  return finish_sparsification(std::move(curve), std::move(oracle),
                               value.empty() ? std::numeric_limits<double>::quiet_NaN()
                                             : sum / static_cast<double>(value.size()));
}
}  // namespace detail

/// \param key     uncertainty, ascending = most certain (σ, or −confidence)
/// \param value   per-pixel metric (ε, or the D1 indicator), also the oracle's ranking
inline sparsification_result sparsification(span<const double> key, span<const double> value,
                                            int intervals = 50) {
  return detail::finish_sparsification(sparsification_curve(key, value, intervals), value,
                                       intervals);
}

/// sparsification(key, a) and sparsification(key, b) (the EPE and the D1 indicator) from one
/// ranking by the key (the same results).
inline std::array<sparsification_result, 2> sparsification_pair(span<const double> key,
                                                                span<const double> a,
                                                                span<const double> b,
                                                                int intervals = 50) {
  sedloss::detail::check_size("sparsification_curve", "value", a.size(), "key", key.size());
  sedloss::detail::check_size("sparsification_curve", "value", b.size(), "key", key.size());
  std::vector<std::size_t> positions;
  detail::add_sparsification_positions(key.size(), intervals, positions);
  const bucket_ranking<2> ranking(
      key,
      [&](std::size_t i) {
        return std::array<double, 2>{a[i], b[i]};
      },
      std::move(positions));
  std::array<std::vector<double>, 2> curves = detail::sparsification_curves(ranking, intervals);
  return {detail::finish_sparsification(std::move(curves[0]), a, intervals),
          detail::finish_sparsification(std::move(curves[1]), b, intervals)};
}

}  // namespace sedloss::metrics
