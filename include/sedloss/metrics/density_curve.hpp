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

#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

#include "sedloss/metrics/ranking.hpp"

namespace sedloss::metrics {

/// The density curve of `value` ranked by ascending `key` (see the file comment).
/// \param points  P ≥ 2 (21 by default)
/// \return P values; all NaN when there is no pixel.
/// \throws sedloss::invalid_argument for points < 2 or mismatched sizes.
inline std::vector<double> density_curve(span<const double> key, span<const double> value,
                                         int points = 21) {
  SEDLOSS_CHECK(points >= 2, "density_curve: points = " << points << ", need at least 2");
  sedloss::detail::check_size("density_curve", "value", value.size(), "key", key.size());
  const std::size_t n = key.size();
  const auto steps = static_cast<std::size_t>(points - 1);
  std::vector<double> curve(static_cast<std::size_t>(points),
                            n == 0 ? std::numeric_limits<double>::quiet_NaN() : 0.0);
  if (n == 0) return curve;
  curve[0] = 0.0;
  std::vector<std::size_t> cuts;
  for (std::size_t i = 1; i <= steps; ++i) cuts.push_back(i * n / steps);  // ⌊i·N/(P−1)⌋, exact
  const std::vector<double> sums = tie_rule_prefix_sums(key, value, cuts);
  for (std::size_t i = 1; i <= steps; ++i)
    if (cuts[i - 1] > 0) curve[i] = sums[i - 1] / static_cast<double>(cuts[i - 1]);
  return curve;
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
