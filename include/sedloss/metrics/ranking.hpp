#pragma once
/// \file ranking.hpp
/// Order statistics and prefix sums by key without a full sort, with a defined tie rule.
///
/// **Tie rule.** When the first `c` pixels by ascending key are asked for and the c-th key is
/// shared by a group of pixels that straddles the cut, every pixel of that group contributes
/// the group's mean value, weighted by the fraction of the group that falls inside the cut:
///   S(c) = Σ_{key < t} v + (c − #{key < t}) · mean_{key = t}(v),   t = the c-th smallest key.
/// S(c) is thus a function of the multiset of (key, value) pairs only: it never depends on the
/// sort or selection algorithm, nor on the input order. Without ties it is the plain prefix sum.
///
/// Cost: one multi-selection (nth_element on shrinking ranges, O(n log P) expected) for the P
/// cut keys, then one pass that bins every pixel between the P cut keys (binary search).

#include <algorithm>
#include <cstddef>
#include <vector>

#include "sedloss/error.hpp"
#include "sedloss/view.hpp"

namespace sedloss::metrics {

/// Sums of `value` over the pixels strictly below and equal to each threshold.
struct threshold_sums {
  std::vector<double> thresholds;         ///< sorted ascending, unique
  std::vector<std::size_t> count_less;    ///< #{key < t_j}
  std::vector<std::size_t> count_equal;   ///< #{key = t_j}
  std::vector<double> sum_less;           ///< Σ_{key < t_j} value
  std::vector<double> sum_equal;          ///< Σ_{key = t_j} value

  /// Index of threshold `t` (which must be one of `thresholds`).
  std::size_t index_of(double t) const {
    const auto it = std::lower_bound(thresholds.begin(), thresholds.end(), t);
    SEDLOSS_ASSERT(it != thresholds.end() && *it == t);
    return static_cast<std::size_t>(it - thresholds.begin());
  }
  /// Σ value over the pixels with key ≤ t_j.
  double sum_at_most(std::size_t j) const { return sum_less[j] + sum_equal[j]; }
  std::size_t count_at_most(std::size_t j) const { return count_less[j] + count_equal[j]; }
  /// Tie-rule sum of the `c` smallest-key pixels when t_j is the c-th smallest key.
  double tie_rule_sum(std::size_t j, std::size_t c) const {
    SEDLOSS_ASSERT(c > count_less[j] && c <= count_less[j] + count_equal[j]);
    return sum_less[j] +
           static_cast<double>(c - count_less[j]) * (sum_equal[j] / static_cast<double>(count_equal[j]));
  }
};

/// The keys at the given ascending 0-based positions of the ascending order of `key`
/// (order statistics), by repeated nth_element on one copy. positions must be < key.size().
inline std::vector<double> order_statistics(span<const double> key,
                                            const std::vector<std::size_t>& positions) {
  std::vector<double> work(key.begin(), key.end());
  std::vector<double> out;
  out.reserve(positions.size());
  std::size_t lo = 0;  // everything before lo is ≤ every element from lo on
  for (std::size_t p : positions) {
    SEDLOSS_CHECK(p < work.size(), "order_statistics: position " << p << " >= size " << work.size());
    SEDLOSS_ASSERT(p >= lo || p + 1 == lo);
    if (p + 1 == lo) {  // repeated position
      out.push_back(work[p]);
      continue;
    }
    std::nth_element(work.begin() + static_cast<std::ptrdiff_t>(lo),
                     work.begin() + static_cast<std::ptrdiff_t>(p), work.end());
    out.push_back(work[p]);
    lo = p + 1;
  }
  return out;
}

/// One pass over (key, value): sums below and at each threshold. `thresholds` is sorted and
/// deduplicated here.
inline threshold_sums sums_at_thresholds(span<const double> key, span<const double> value,
                                         std::vector<double> thresholds) {
  SEDLOSS_CHECK(key.size() == value.size(), "sums_at_thresholds: key has " << key.size()
                                                << " elements, value has " << value.size());
  std::sort(thresholds.begin(), thresholds.end());
  thresholds.erase(std::unique(thresholds.begin(), thresholds.end()), thresholds.end());
  const std::size_t m = thresholds.size();
  // between[j]: keys in (t_{j-1}, t_j); between[m]: keys above every threshold.
  std::vector<double> between_sum(m + 1, 0.0), equal_sum(m, 0.0);
  std::vector<std::size_t> between_count(m + 1, 0), equal_count(m, 0);
  for (std::size_t i = 0; i < key.size(); ++i) {
    const auto j = static_cast<std::size_t>(
        std::lower_bound(thresholds.begin(), thresholds.end(), key[i]) - thresholds.begin());
    if (j < m && thresholds[j] == key[i]) {
      equal_sum[j] += value[i];
      ++equal_count[j];
    } else {
      between_sum[j] += value[i];
      ++between_count[j];
    }
  }
  threshold_sums r;
  r.count_less.resize(m);
  r.sum_less.resize(m);
  double running_sum = 0.0;
  std::size_t running_count = 0;
  for (std::size_t j = 0; j < m; ++j) {
    running_sum += between_sum[j];
    running_count += between_count[j];
    r.sum_less[j] = running_sum;
    r.count_less[j] = running_count;
    running_sum += equal_sum[j];
    running_count += equal_count[j];
  }
  r.count_equal = std::move(equal_count);
  r.sum_equal = std::move(equal_sum);
  r.thresholds = std::move(thresholds);
  return r;
}

}  // namespace sedloss::metrics
