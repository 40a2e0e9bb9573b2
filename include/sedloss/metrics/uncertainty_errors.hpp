#pragma once
/// \file uncertainty_errors.hpp
/// How well σ matches ε pixel by pixel (paper §4.1, Table 1; definitions in tools/README.md):
///   APE mean   = mean |ε − σ|
///   APE median = median of |ε − σ| over the ⌊0.95·n⌋ pixels with the smallest ε
///   Pearson r  = Σ(ε−ε̄)(σ−σ̄) / √(Σ(ε−ε̄)² Σ(σ−σ̄)²)
/// Degenerate cases: no pixel → NaN; zero variance of ε or σ → Pearson NaN (as the reference).

#include <algorithm>
#include <array>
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

namespace detail {
/// The weighted median of weighted_median() over value(i), weight(i) for i < n (weight ≤ 0: not
/// taken), without a copy of the pixels: the weights are summed per bucket of the values'
/// order-preserving bit pattern (key_buckets), and only the bucket or two that hold the middle
/// positions are gathered and sorted. Three passes.
template <class Value, class Weight>
double weighted_median_of(std::size_t n, const Value& value, const Weight& weight, double c) {
  std::uint64_t lo = std::numeric_limits<std::uint64_t>::max(), hi = 0;
  std::array<std::uint8_t, key_buckets::binades> occupied{};
  double last_taken = std::numeric_limits<double>::quiet_NaN();
  for (std::size_t i = 0; i < n; ++i)
    if (weight(i) > 0.0) {
      last_taken = value(i);
      const std::uint64_t b = ordered_bits64(last_taken);
      lo = std::min(lo, b);
      hi = std::max(hi, b);
      occupied[b >> key_buckets::binade_shift] = 1;
    }
  if (lo > hi) return std::numeric_limits<double>::quiet_NaN();  // nothing taken
  const key_buckets grid(lo, hi, occupied.data(), n);
  std::vector<double> bucket_weight(grid.count, 0.0);
  for (std::size_t i = 0; i < n; ++i) {
    const double w = weight(i);
    if (w > 0.0) bucket_weight[grid.of(value(i))] += w;
  }
  // the bucket that covers a position, and the weight of the buckets before it
  const auto place = [&](double position) {
    double covered = 0.0;
    std::size_t b = 0;
    while (b + 1 < grid.count && !(position < covered + bucket_weight[b]))
      covered += bucket_weight[b++];
    return std::pair<std::size_t, double>{b, covered};
  };
  const std::array<std::pair<std::size_t, double>, 2> at = {place(0.5 * (c - 1.0)), place(0.5 * c)};
  std::array<std::vector<std::pair<double, double>>, 2> inside;
  for (std::size_t i = 0; i < n; ++i) {
    const double w = weight(i);
    if (!(w > 0.0)) continue;
    const std::size_t b = grid.of(value(i));
    for (std::size_t q = 0; q < 2; ++q)
      if (b == at[q].first) inside[q].emplace_back(value(i), w);
  }
  double sum = 0.0;
  for (std::size_t q = 0; q < 2; ++q) {
    std::sort(inside[q].begin(), inside[q].end());
    const double position = 0.5 * (c - 1.0 + static_cast<double>(q));
    double covered = at[q].second, v = inside[q].empty() ? last_taken : inside[q].back().first;
    for (const auto& [value_q, w] : inside[q]) {
      covered += w;
      if (position < covered) {
        v = value_q;
        break;
      }
    }
    sum += v;
  }
  return 0.5 * sum;
}
}  // namespace detail

/// Weighted median: the values cover consecutive intervals of their weights on [0, W);
/// the result is (Q((c−1)/2) + Q(c/2)) / 2 with Q the value covering a position and c = W.
/// With unit weights this is the ordinary median (mean of the two middle values for even c).
inline double weighted_median(const std::vector<std::pair<double, double>>& value_weight,
                              double c) {
  return detail::weighted_median_of(
      value_weight.size(), [&](std::size_t i) { return value_weight[i].first; },
      [&](std::size_t i) { return value_weight[i].second; }, c);
}

namespace detail {
/// ape_median() once the cut is known: c pixels taken, t the c-th smallest ε, `less` and `equal`
/// the pixels with ε < t and ε = t.
inline double ape_median_at(span<const double> error, span<const double> sigma, std::size_t c,
                            double t, std::size_t less, std::size_t equal) {
  const double tie_weight = static_cast<double>(c - less) / static_cast<double>(equal);
  return weighted_median_of(
      error.size(), [&](std::size_t i) { return std::fabs(error[i] - sigma[i]); },
      [&](std::size_t i) { return error[i] < t    ? 1.0
                                  : error[i] == t ? tie_weight
                                                  : 0.0; },
      static_cast<double>(c));
}
/// The number of pixels the APE median takes: the reference's int(fraction · n).
inline std::size_t ape_count(std::size_t n, double fraction) {
  SEDLOSS_CHECK(fraction > 0.0 && fraction <= 1.0,
                "ape_median: fraction = " << fraction << " is outside (0, 1]");
  return static_cast<std::size_t>(fraction * static_cast<double>(n));
}
}  // namespace detail

/// Median of |ε − σ| over the c = ⌊fraction·n⌋ pixels with the smallest ε (the reference's
/// `int(0.95 * n)`). Pixels tied in ε at the cut take part with the fractional weight
/// (c − #{ε < t}) / #{ε = t} each (tie rule of ranking.hpp). NaN when c = 0.
inline double ape_median(span<const double> error, span<const double> sigma,
                         double fraction = 0.95) {
  sedloss::detail::check_size("ape_median", "sigma", sigma.size(), "error", error.size());
  const std::size_t c = detail::ape_count(error.size(), fraction);
  if (c == 0) return std::numeric_limits<double>::quiet_NaN();
  const bucket_ranking<0> by_error(error, [](std::size_t) { return std::array<double, 0>{}; },
                                   {c - 1});
  const double t = by_error.key_at(c - 1);
  const auto cut = by_error.split_at(t);
  return detail::ape_median_at(error, sigma, c, t, cut.less, cut.equal);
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
