#pragma once
/// \file uncertainty_errors.hpp
/// How well σ matches ε pixel by pixel (paper §4.1, Table 1; definitions in tools/README.md):
///   APE mean   = mean |ε − σ|
///   APE median = median of |ε − σ| over the ⌊0.95·n⌋ pixels with the smallest ε
///   Pearson r  = Σ(ε−ε̄)(σ−σ̄) / √(Σ(ε−ε̄)² Σ(σ−σ̄)²)
/// Degenerate cases: no pixel → NaN; zero variance of ε or σ → Pearson NaN (as the reference).

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <utility>
#include <vector>

#include "sedloss/metrics/ranking.hpp"

namespace sedloss::metrics {

/// mean |ε − σ| (NaN for no pixel).
inline double ape_mean(span<const double> error, span<const double> sigma) {
  sedloss::detail::check_size("ape_mean", "sigma", sigma.size(), "error", error.size());
  if (error.empty()) return std::numeric_limits<double>::quiet_NaN();
  double sum = 0.0;
  for (std::size_t i = 0; i < error.size(); ++i) sum += std::fabs(error[i] - sigma[i]);
  return sum / static_cast<double>(error.size());
}

/// Weighted median: the values cover consecutive intervals of their weights on [0, W);
/// the result is (Q((c−1)/2) + Q(c/2)) / 2 with Q the value covering a position and c = W.
/// With unit weights this is the ordinary median (mean of the two middle values for even c).
inline double weighted_median(std::vector<std::pair<double, double>> value_weight, double c) {
  if (value_weight.size() >= 16384) {
    // Large: weights summed per bucket of the values' order-preserving bit pattern (2^16
    // buckets over their range); only the bucket holding a position is sorted.
    std::uint64_t lo = std::numeric_limits<std::uint64_t>::max(), hi = 0;
    for (const auto& vw : value_weight) {
      const std::uint64_t b = detail::ordered_bits64(vw.first);
      lo = std::min(lo, b);
      hi = std::max(hi, b);
    }
    constexpr std::size_t buckets = std::size_t{1} << 16;
    int shift = 0;
    while (((hi - lo) >> shift) >= buckets) ++shift;
    const auto bucket_of = [&](double v) {
      return static_cast<std::size_t>((detail::ordered_bits64(v) - lo) >> shift);
    };
    std::vector<double> weight(buckets, 0.0);
    for (const auto& vw : value_weight) weight[bucket_of(vw.first)] += vw.second;
    const auto quantile = [&](double position) {
      double covered = 0.0;
      std::size_t b = 0;
      while (b + 1 < buckets && !(position < covered + weight[b])) covered += weight[b++];
      std::vector<std::pair<double, double>> inside;
      for (const auto& vw : value_weight)
        if (bucket_of(vw.first) == b) inside.push_back(vw);
      std::sort(inside.begin(), inside.end());
      for (const auto& [v, w] : inside) {
        covered += w;
        if (position < covered) return v;
      }
      return inside.empty() ? value_weight.back().first : inside.back().first;  // rounding
    };
    return 0.5 * (quantile(0.5 * (c - 1.0)) + quantile(0.5 * c));
  }
  std::sort(value_weight.begin(), value_weight.end());
  const auto quantile = [&](double position) {
    double covered = 0.0;
    for (const auto& [v, w] : value_weight) {
      covered += w;
      if (position < covered) return v;
    }
    return value_weight.back().first;  // position at the very end (rounding)
  };
  return 0.5 * (quantile(0.5 * (c - 1.0)) + quantile(0.5 * c));
}

/// Median of |ε − σ| over the c = ⌊fraction·n⌋ pixels with the smallest ε (the reference's
/// `int(0.95 * n)`). Pixels tied in ε at the cut take part with the fractional weight
/// (c − #{ε < t}) / #{ε = t} each (tie rule of ranking.hpp). NaN when c = 0.
inline double ape_median(span<const double> error, span<const double> sigma,
                         double fraction = 0.95) {
  sedloss::detail::check_size("ape_median", "sigma", sigma.size(), "error", error.size());
  SEDLOSS_CHECK(fraction > 0.0 && fraction <= 1.0,
                "ape_median: fraction = " << fraction << " is outside (0, 1]");
  const auto c = static_cast<std::size_t>(fraction * static_cast<double>(error.size()));
  if (c == 0) return std::numeric_limits<double>::quiet_NaN();
  const double t = order_statistics(error, {c - 1})[0];
  std::size_t less = 0, equal = 0;
  for (double e : error) {
    less += e < t ? 1 : 0;
    equal += e == t ? 1 : 0;
  }
  if (c - less == equal) {  // the cut ends with its tie group: c unit weights, a plain median
    std::vector<double> kept;
    kept.reserve(c);
    for (std::size_t i = 0; i < error.size(); ++i)
      if (error[i] <= t) kept.push_back(std::fabs(error[i] - sigma[i]));
    const std::vector<double> mid = order_statistics(kept, {(c - 1) / 2, c / 2});
    return 0.5 * (mid[0] + mid[1]);
  }
  const double tie_weight = static_cast<double>(c - less) / static_cast<double>(equal);
  std::vector<std::pair<double, double>> kept;
  kept.reserve(c + equal);
  for (std::size_t i = 0; i < error.size(); ++i) {
    if (error[i] < t)
      kept.emplace_back(std::fabs(error[i] - sigma[i]), 1.0);
    else if (error[i] == t)
      kept.emplace_back(std::fabs(error[i] - sigma[i]), tie_weight);
  }
  return weighted_median(std::move(kept), static_cast<double>(c));
}

/// Pearson correlation of ε and σ (two passes; NaN for n < 2 or zero variance).
inline double pearson(span<const double> x, span<const double> y) {
  sedloss::detail::check_size("pearson", "y", y.size(), "x", x.size());
  const double nan = std::numeric_limits<double>::quiet_NaN();
  if (x.size() < 2) return nan;
  double mx = 0.0, my = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    mx += x[i];
    my += y[i];
  }
  mx /= static_cast<double>(x.size());
  my /= static_cast<double>(y.size());
  double sxy = 0.0, sxx = 0.0, syy = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    sxy += (x[i] - mx) * (y[i] - my);
    sxx += (x[i] - mx) * (x[i] - mx);
    syy += (y[i] - my) * (y[i] - my);
  }
  if (!(sxx > 0.0) || !(syy > 0.0)) return nan;
  return sxy / std::sqrt(sxx * syy);
}

}  // namespace sedloss::metrics
