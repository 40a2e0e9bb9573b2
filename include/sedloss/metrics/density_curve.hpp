#pragma once
/// \file density_curve.hpp
/// Density–EPE / density–D1 curves and their AUC (paper §4.1, definitions in tools/README.md).
///
/// Pixels are ranked by a key, ascending (σ for "Est.", the true error ε for "Opt.", −confidence
/// for a confidence). Point i of P (i = 0..P−1, P = 21 by default: densities 0, 5, ..., 100 %)
/// is the mean value (ε for EPE, the D1 indicator for D1) over the first c_i = ⌊i·N/(P−1)⌋
/// pixels; point 0 (and any point with c_i = 0) is 0. Ties at a cut follow the tie rule of
/// ranking.hpp (the straddling group contributes its mean), so the curve is exact and
/// independent of any sort. AUC = trapezoid rule with step 1/(P−1), ×100.

#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

#include "sedloss/metrics/ranking.hpp"

namespace sedloss::metrics {

namespace detail {
/// The cut counts c_i = ⌊i·N/(P−1)⌋ of points i = 1..P−1 (exact in integers).
inline std::vector<std::size_t> density_cuts(std::size_t n, int points) {
  SEDLOSS_CHECK(points >= 2, "density_curve: points = " << points << ", need at least 2");
  const auto steps = static_cast<std::size_t>(points - 1);
  std::vector<std::size_t> cuts;
  for (std::size_t i = 1; i <= steps; ++i) cuts.push_back(i * n / steps);
  return cuts;
}
/// The positions of the reference's keypoints (offline_report.hpp): c_i − 1 of each cut, or
/// n − 1 (the reference's index −1, the largest) for a cut c_i = 0; none for n = 0. They are
/// also every position a bucket_ranking needs to give density curves.
inline std::vector<std::size_t> keypoint_positions(std::size_t n, int points) {
  std::vector<std::size_t> positions;
  if (n == 0) return positions;
  for (std::size_t c : density_cuts(n, points)) positions.push_back(c == 0 ? n - 1 : c - 1);
  return positions;
}
/// The density curve of each of the ranking's values (positions from keypoint_positions()).
template <std::size_t K>
std::array<std::vector<double>, K> density_curves(const bucket_ranking<K>& ranking, int points) {
  const std::size_t n = ranking.size();
  std::array<std::vector<double>, K> curves;
  for (auto& curve : curves)
    curve.assign(static_cast<std::size_t>(points),
                 n == 0 ? std::numeric_limits<double>::quiet_NaN() : 0.0);
  if (n == 0) return curves;
  const std::vector<std::size_t> cuts = density_cuts(n, points);
  for (std::size_t i = 0; i < cuts.size(); ++i) {
    if (cuts[i] == 0) continue;
    const auto sums = ranking.tie_rule_sums(cuts[i]);
    for (std::size_t k = 0; k < K; ++k) curves[k][i + 1] = sums[k] / static_cast<double>(cuts[i]);
  }
  return curves;
}
}  // namespace detail

/// The density curve of `value` ranked by ascending `key` (see the file comment).
/// \param points  P ≥ 2 (21 by default)
/// \return P values; all NaN when there is no pixel.
/// \throws sedloss::invalid_argument for points < 2 or mismatched sizes.
inline std::vector<double> density_curve(span<const double> key, span<const double> value,
                                         int points = 21) {
  SEDLOSS_CHECK(points >= 2, "density_curve: points = " << points << ", need at least 2");
  sedloss::detail::check_size("density_curve", "value", value.size(), "key", key.size());
  const bucket_ranking<1> ranking(
      key, [&](std::size_t i) { return std::array<double, 1>{value[i]}; },
      detail::keypoint_positions(key.size(), points));
  return detail::density_curves(ranking, points)[0];
}

/// Area under a curve sampled at equal steps over [0, 1]: trapezoid rule, dx = 1/(size−1), ×100.
inline double curve_auc(span<const double> curve) {
  SEDLOSS_CHECK(curve.size() >= 2, "curve_auc: curve has " << curve.size() << " points, need 2");
  const double dx = 1.0 / static_cast<double>(curve.size() - 1);
  double area = 0.0;
  for (std::size_t i = 1; i < curve.size(); ++i) area += 0.5 * (curve[i - 1] + curve[i]) * dx;
  return 100.0 * area;
}

/// Closed-form optimal density–D1 AUC for an overall D1 fraction b ∈ [0, 1]:
/// ∫_{1−b}^{1} (1 − (1−b)/p) dp = b + (1 − b)·ln(1 − b), ×100 (b = 1 → 100, the limit).
/// This is what the reference reports as the "Opt." D1 AUC.
inline double optimal_d1_auc(double b) {
  SEDLOSS_CHECK(b >= 0.0 && b <= 1.0, "optimal_d1_auc: d1 = " << b << " is outside [0, 1]");
  if (b >= 1.0) return 100.0;
  return 100.0 * (b + (1.0 - b) * std::log1p(-b));
}

}  // namespace sedloss::metrics
