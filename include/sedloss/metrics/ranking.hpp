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
/// Cost of tie_rule_prefix_sums() (the density curves): O(n) in three streaming passes over a
/// bucket histogram of the key's order-preserving bit pattern; only the ≤ P buckets that hold a
/// cut are then resolved exactly. order_statistics() / sums_at_thresholds() (sparsification):
/// nth_element on shrinking ranges, O(n log P) expected, then one binary-search binning pass.

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

#include "sedloss/error.hpp"
#include "sedloss/view.hpp"

namespace sedloss::metrics {

/// Sums of `value` over the pixels strictly below and equal to each threshold.
struct threshold_sums {
  std::vector<double> thresholds;        ///< sorted ascending, unique
  std::vector<std::size_t> count_less;   ///< #{key < t_j}
  std::vector<std::size_t> count_equal;  ///< #{key = t_j}
  std::vector<double> sum_less;          ///< Σ_{key < t_j} value
  std::vector<double> sum_equal;         ///< Σ_{key = t_j} value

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
    return sum_less[j] + static_cast<double>(c - count_less[j]) *
                             (sum_equal[j] / static_cast<double>(count_equal[j]));
  }
};

namespace detail {
/// Order-preserving map of a double to uint64 (−0 folded onto +0, so equal keys ⇔ equal bits).
inline std::uint64_t ordered_bits64(double x) noexcept {
  if (x == 0.0) x = 0.0;
  std::uint64_t b;
  std::memcpy(&b, &x, sizeof b);
  return (b >> 63) ? ~b : (b | (std::uint64_t{1} << 63));
}
}  // namespace detail

namespace detail {
/// Places the order statistics of the absolute positions [pos_begin, pos_end) (ascending,
/// unique, inside [base, base + (last − first))) at their places: nth_element at the middle
/// position, then each side on its own part. O(n log P) for P positions.
inline void select_positions(double* first, double* last, std::size_t base,
                             const std::size_t* pos_begin, const std::size_t* pos_end) {
  while (pos_begin != pos_end) {
    const std::size_t* mid = pos_begin + (pos_end - pos_begin) / 2;
    double* nth = first + (*mid - base);
    std::nth_element(first, nth, last);
    select_positions(first, nth, base, pos_begin, mid);
    first = nth + 1;  // the right side, iteratively
    base = *mid + 1;
    pos_begin = mid + 1;
  }
}
}  // namespace detail

/// The keys at the given ascending 0-based positions of the ascending order of `key`
/// (order statistics), by nth_element on one copy, splitting at the middle position each time
/// (O(n log P) for P positions). positions must be ascending and < key.size().
inline std::vector<double> order_statistics(span<const double> key,
                                            const std::vector<std::size_t>& positions) {
  for (std::size_t k = 0; k < positions.size(); ++k) {
    SEDLOSS_CHECK(positions[k] < key.size(),
                  "order_statistics: position " << positions[k] << " >= size " << key.size());
    SEDLOSS_CHECK(k == 0 || positions[k - 1] <= positions[k],
                  "order_statistics: positions must be ascending (position " << k << ")");
  }
  std::vector<std::size_t> unique_positions(positions);
  unique_positions.erase(std::unique(unique_positions.begin(), unique_positions.end()),
                         unique_positions.end());
  const std::size_t n = key.size();
  std::vector<double> out;
  out.reserve(positions.size());
  if (n < 16384 || unique_positions.size() * 256 > n) {  // small: select on a copy
    std::vector<double> work(key.begin(), key.end());
    detail::select_positions(work.data(), work.data() + work.size(), 0, unique_positions.data(),
                             unique_positions.data() + unique_positions.size());
    for (std::size_t p : positions) out.push_back(work[p]);
    return out;
  }
  // Large: a histogram of the order-preserving bit patterns (2^16 buckets over their range) puts
  // each position in one bucket; only those buckets' keys are gathered and selected. Three
  // streaming passes instead of log P partitions of the whole copy.
  std::uint64_t lo = std::numeric_limits<std::uint64_t>::max(), hi = 0;
  for (double k : key) {
    const std::uint64_t b = detail::ordered_bits64(k);
    lo = std::min(lo, b);
    hi = std::max(hi, b);
  }
  constexpr std::size_t buckets = std::size_t{1} << 16;
  int shift = 0;
  while (((hi - lo) >> shift) >= buckets) ++shift;
  std::vector<std::uint32_t> count(buckets, 0);
  for (double k : key) ++count[static_cast<std::size_t>((detail::ordered_bits64(k) - lo) >> shift)];
  std::vector<std::size_t> slot(buckets, buckets), slot_bucket, slot_first_rank;
  std::vector<std::size_t> bucket_of(unique_positions.size());
  std::size_t below = 0, b = 0;
  for (std::size_t q = 0; q < unique_positions.size(); ++q) {
    while (below + count[b] <= unique_positions[q]) below += count[b++];
    bucket_of[q] = b;
    if (slot[b] == buckets) {
      slot[b] = slot_bucket.size();
      slot_bucket.push_back(b);
      slot_first_rank.push_back(below);  // absolute rank of the bucket's first key
    }
  }
  std::vector<std::size_t> begin(slot_bucket.size() + 1, 0);
  for (std::size_t k = 0; k < slot_bucket.size(); ++k)
    begin[k + 1] = begin[k] + count[slot_bucket[k]];
  std::vector<double> local(begin.back());
  std::vector<std::size_t> fill(begin.begin(), begin.end() - 1);
  for (double k : key) {
    const std::size_t sl =
        slot[static_cast<std::size_t>((detail::ordered_bits64(k) - lo) >> shift)];
    if (sl != buckets) local[fill[sl]++] = k;
  }
  for (std::size_t first = 0; first < unique_positions.size();) {  // each bucket's positions
    std::size_t last = first;
    while (last < unique_positions.size() && bucket_of[last] == bucket_of[first]) ++last;
    const std::size_t sl = slot[bucket_of[first]];
    detail::select_positions(local.data() + begin[sl], local.data() + begin[sl + 1],
                             slot_first_rank[sl], unique_positions.data() + first,
                             unique_positions.data() + last);
    first = last;
  }
  for (std::size_t p : positions) {
    const std::size_t q = static_cast<std::size_t>(
        std::lower_bound(unique_positions.begin(), unique_positions.end(), p) -
        unique_positions.begin());
    const std::size_t sl = slot[bucket_of[q]];
    out.push_back(local[begin[sl] + (p - slot_first_rank[sl])]);
  }
  return out;
}

namespace detail {
/// lower_bound(thresholds, key) by a table over the key's order-preserving bit pattern: the
/// bit range of the keys cut into ≤ 2^16 buckets; a bucket that holds no threshold's pattern has
/// one answer for all its keys (thresholds and keys compare as their patterns do), the others
/// answer `unknown` (then the caller searches). Not used (everything unknown) for few keys or a
/// NaN among the keys or thresholds.
class bucket_lookup {
 public:
  static constexpr std::size_t unknown = std::numeric_limits<std::size_t>::max();

  bucket_lookup(span<const double> key, const std::vector<double>& sorted_thresholds) {
    if (key.size() < 4096 || sorted_thresholds.empty() || sorted_thresholds.size() >= marked)
      return;
    std::uint64_t lo = std::numeric_limits<std::uint64_t>::max(), hi = 0;
    bool nan = false;
    for (double x : key) {
      const std::uint64_t b = ordered_bits64(x);
      lo = std::min(lo, b);
      hi = std::max(hi, b);
      nan |= x != x;
    }
    for (double x : sorted_thresholds) nan |= x != x;
    if (nan) return;
    shift_ = 0;
    while (((hi - lo) >> shift_) >= (std::uint64_t{1} << 16)) ++shift_;
    lo_ = lo;
    const std::size_t buckets = static_cast<std::size_t>((hi - lo) >> shift_) + 1;
    table_.assign(buckets, 0);
    std::size_t below = 0;  // thresholds whose pattern is below the bucket's first pattern
    const std::size_t m = sorted_thresholds.size();
    while (below < m && ordered_bits64(sorted_thresholds[below]) < lo) ++below;
    for (std::size_t k = 0; k < buckets; ++k) {
      const std::uint64_t last =
          lo + ((static_cast<std::uint64_t>(k) << shift_) | ((std::uint64_t{1} << shift_) - 1));
      std::size_t inside = below;
      while (inside < m && ordered_bits64(sorted_thresholds[inside]) <= last) ++inside;
      table_[k] = inside == below ? static_cast<std::uint32_t>(below) : marked;
      below = inside;
    }
  }

  /// lower_bound's index for `x` (one of the keys), or `unknown`.
  std::size_t known(double x) const noexcept {
    if (table_.empty()) return unknown;
    const std::uint32_t v = table_[static_cast<std::size_t>((ordered_bits64(x) - lo_) >> shift_)];
    return v == marked ? unknown : v;
  }

 private:
  static constexpr std::uint32_t marked = std::numeric_limits<std::uint32_t>::max();
  std::vector<std::uint32_t> table_;
  std::uint64_t lo_ = 0;
  unsigned shift_ = 0;
};

/// sums_at_thresholds() of K value arrays ranked by one key, in one pass over the key: each
/// array's sums are added in pixel order as K separate calls would add them (the same values).
template <std::size_t K>
std::array<threshold_sums, K> sums_at_thresholds_of(span<const double> key,
                                                    const std::array<span<const double>, K>& values,
                                                    std::vector<double> thresholds) {
  for (const span<const double>& value : values)
    sedloss::detail::check_size("sums_at_thresholds", "value", value.size(), "key", key.size());
  std::sort(thresholds.begin(), thresholds.end());
  thresholds.erase(std::unique(thresholds.begin(), thresholds.end()), thresholds.end());
  const std::size_t m = thresholds.size();
  // between[j]: keys in (t_{j-1}, t_j); between[m]: keys above every threshold. Row k of the
  // sums belongs to values[k].
  std::vector<double> between_sum(K * (m + 1), 0.0), equal_sum(K * m, 0.0);
  std::vector<std::size_t> between_count(m + 1, 0), equal_count(m, 0);
  const double* const t = thresholds.data();
  const bucket_lookup lookup(key, thresholds);
  for (std::size_t i = 0; i < key.size(); ++i) {
    std::size_t j = lookup.known(key[i]);
    if (j == bucket_lookup::unknown) {
      // lower_bound without a data-dependent branch (the comparisons become conditional moves)
      j = 0;
      for (std::size_t len = m; len > 1;) {
        const std::size_t half = len / 2;
        j = t[j + half - 1] < key[i] ? j + half : j;
        len -= half;
      }
      if (m > 0 && t[j] < key[i]) ++j;
    }
    if (j < m && thresholds[j] == key[i]) {
      for (std::size_t k = 0; k < K; ++k) equal_sum[k * m + j] += values[k][i];
      ++equal_count[j];
    } else {
      for (std::size_t k = 0; k < K; ++k) between_sum[k * (m + 1) + j] += values[k][i];
      ++between_count[j];
    }
  }
  std::array<threshold_sums, K> out;
  for (std::size_t k = 0; k < K; ++k) {
    threshold_sums& r = out[k];
    r.count_less.resize(m);
    r.sum_less.resize(m);
    double running_sum = 0.0;
    std::size_t running_count = 0;
    for (std::size_t j = 0; j < m; ++j) {
      running_sum += between_sum[k * (m + 1) + j];
      running_count += between_count[j];
      r.sum_less[j] = running_sum;
      r.count_less[j] = running_count;
      running_sum += equal_sum[k * m + j];
      running_count += equal_count[j];
    }
    r.count_equal = equal_count;
    r.sum_equal.assign(equal_sum.begin() + static_cast<std::ptrdiff_t>(k * m),
                       equal_sum.begin() + static_cast<std::ptrdiff_t>((k + 1) * m));
    r.thresholds = thresholds;
  }
  return out;
}
}  // namespace detail

/// One pass over (key, value): sums below and at each threshold. `thresholds` is sorted and
/// deduplicated here.
inline threshold_sums sums_at_thresholds(span<const double> key, span<const double> value,
                                         std::vector<double> thresholds) {
  return detail::sums_at_thresholds_of<1>(key, {value}, std::move(thresholds))[0];
}

/// Tie-rule sums S(c) (file comment) of `value` over the c smallest-`key` pixels, for each c of
/// `counts` (ascending, each ≤ n; S(0) = 0).
///
/// Why buckets: equal keys have equal bit patterns, so a tie group never spans two buckets of
/// the bit pattern; a cut that ends exactly at a bucket boundary is then a plain prefix sum of
/// bucket sums, and only the buckets that a cut falls inside are gathered and resolved with the
/// exact selection (order_statistics + sums_at_thresholds) on their few pixels.
/// Pass 1: range of the bit patterns; pass 2: count and Σ value per bucket (2^16 buckets
/// spanning that range); pass 3: gather the pixels of the cut buckets.
inline std::vector<double> tie_rule_prefix_sums(span<const double> key, span<const double> value,
                                                const std::vector<std::size_t>& counts) {
  sedloss::detail::check_size("tie_rule_prefix_sums", "value", value.size(), "key", key.size());
  const std::size_t n = key.size();
  for (std::size_t k = 0; k < counts.size(); ++k)
    SEDLOSS_CHECK(counts[k] <= n && (k == 0 || counts[k - 1] <= counts[k]),
                  "tie_rule_prefix_sums: counts must be ascending and <= " << n << ", counts[" << k
                                                                           << "] = " << counts[k]);
  std::vector<double> out(counts.size(), 0.0);
  if (n == 0) return out;
  std::uint64_t lo = std::numeric_limits<std::uint64_t>::max(), hi = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint64_t b = detail::ordered_bits64(key[i]);
    lo = std::min(lo, b);
    hi = std::max(hi, b);
  }
  int bits = 16;  // ≈ n/4 buckets for small n, at most 2^16 (fits in L2)
  while (bits > 2 && (std::size_t{1} << (bits + 2)) > n) --bits;
  const std::size_t buckets = std::size_t{1} << bits;
  int shift = 0;
  while (((hi - lo) >> shift) >= buckets) ++shift;
  std::vector<std::size_t> bucket_count(buckets, 0);
  std::vector<double> bucket_sum(buckets, 0.0);
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t j = static_cast<std::size_t>((detail::ordered_bits64(key[i]) - lo) >> shift);
    ++bucket_count[j];
    bucket_sum[j] += value[i];
  }
  // Place every cut: the bucket it ends in, and what lies in the buckets before that one.
  struct open_cut {
    std::size_t index, bucket, rank;  // rank: 1..count−1 within the bucket
    double before_sum;
  };
  std::vector<open_cut> open;
  std::vector<std::size_t> slot(buckets, buckets);  // cut buckets → 0, 1, ... (else `buckets`)
  std::vector<std::size_t> slot_bucket;
  std::size_t before_count = 0, b = 0;
  double before_sum = 0.0;
  for (std::size_t k = 0; k < counts.size(); ++k) {
    const std::size_t c = counts[k];
    if (c == 0) continue;
    while (before_count + bucket_count[b] < c) {
      before_count += bucket_count[b];
      before_sum += bucket_sum[b];
      ++b;
    }
    if (before_count + bucket_count[b] == c) {  // ends with the bucket: no tie group straddles it
      out[k] = before_sum + bucket_sum[b];
      continue;
    }
    if (slot[b] == buckets) {
      slot[b] = slot_bucket.size();
      slot_bucket.push_back(b);
    }
    open.push_back({k, b, c - before_count, before_sum});
  }
  if (open.empty()) return out;
  // Gather the pixels of the cut buckets, grouped by bucket.
  std::vector<std::size_t> begin(slot_bucket.size() + 1, 0);
  for (std::size_t s = 0; s < slot_bucket.size(); ++s)
    begin[s + 1] = begin[s] + bucket_count[slot_bucket[s]];
  std::vector<double> local_key(begin.back()), local_value(begin.back());
  std::vector<std::size_t> fill(begin.begin(), begin.end() - 1);
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t s =
        slot[static_cast<std::size_t>((detail::ordered_bits64(key[i]) - lo) >> shift)];
    if (s == buckets) continue;
    local_key[fill[s]] = key[i];
    local_value[fill[s]++] = value[i];
  }
  // Resolve each cut bucket exactly, all its cuts at once.
  for (std::size_t first = 0; first < open.size();) {
    std::size_t last = first;
    while (last < open.size() && open[last].bucket == open[first].bucket) ++last;
    const std::size_t s = slot[open[first].bucket];
    const span<const double> k_s(local_key.data() + begin[s], begin[s + 1] - begin[s]);
    const span<const double> v_s(local_value.data() + begin[s], begin[s + 1] - begin[s]);
    std::vector<std::size_t> positions;
    for (std::size_t q = first; q < last; ++q) positions.push_back(open[q].rank - 1);
    const std::vector<double> cut_keys = order_statistics(k_s, positions);
    const threshold_sums sums = sums_at_thresholds(k_s, v_s, cut_keys);
    for (std::size_t q = first; q < last; ++q)
      out[open[q].index] =
          open[q].before_sum + sums.tie_rule_sum(sums.index_of(cut_keys[q - first]), open[q].rank);
    first = last;
  }
  return out;
}

}  // namespace sedloss::metrics
