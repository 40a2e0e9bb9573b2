#pragma once
/// \file key_selection.hpp
/// Order statistics of the log σ of the valid pixels, with their tie counts, in memory bounded
/// independently of n: a histogram of the keys over their range [min, max] in equal steps of
/// value, refined (another histogram over a bucket's own [min, max]) while a bucket that holds
/// a wanted position is large, then the few keys of the small ones gathered and sorted. The
/// bucket of a key is a non-decreasing function of its value, so a bucket holds a contiguous
/// run of the ascending order and a tie group never spans two buckets: its size is exact.
/// Typical cost: three passes over the pixels (range, histogram, gather).

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/sed_loss/pixels.hpp"

namespace sedloss::detail {

/// The key at a position of the ascending order, and how many keys are below it and equal.
struct ranked_key {
  double key = 0.0;
  std::size_t less = 0, equal = 0;
};

/// f(log σ) for every valid pixel (pixel_inputs' rule), in index order.
template <class Scalar, class F>
void for_each_valid_key(const pixel_inputs<Scalar>& in, std::size_t size, F&& f) {
  for (std::size_t i = 0; i < size; ++i) {
    const bool valid =
        in.mask != nullptr ? in.mask[i] != 0 : (in.gt[i] > Scalar(0)) & (in.gt[i] < in.gt_bound);
    if (valid) f(static_cast<double>(in.log_sigma[i]));
  }
}

/// The valid pixels' count and the range of their keys (one pass).
struct key_range {
  std::size_t count = 0;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
};
template <class Scalar>
key_range valid_key_range(const pixel_inputs<Scalar>& in, std::size_t size) {
  key_range r;
  for_each_valid_key(in, size, [&](double s) {
    ++r.count;
    r.lo = std::min(r.lo, s);
    r.hi = std::max(r.hi, s);
  });
  return r;
}

namespace key_selection {

/// One histogram over the keys in [lo, hi]: bucket(s) = ⌊(s − lo)·buckets/(hi − lo)⌋, clamped,
/// in halves so that hi − lo cannot overflow; non-decreasing in s.
struct level {
  level() = default;
  level(double lo_, double hi_, std::size_t buckets_)
      : lo(lo_),
        buckets(buckets_),
        scale(static_cast<double>(buckets_) / (0.5 * hi_ - 0.5 * lo_)) {}
  double lo = 0.0;
  std::size_t buckets = 1;
  double scale = 1.0;  ///< buckets / ((hi − lo)/2); +∞ for a width below the doubles' range
  std::size_t bucket(double s) const noexcept {
    const double d = 0.5 * s - 0.5 * lo;
    const double x = d > 0.0 ? d * scale : 0.0;
    return x <= 0.0 ? 0 : (x >= static_cast<double>(buckets - 1) ? buckets - 1 : std::size_t(x));
  }
};

/// A set of keys: those in bucket path[k] of level k for every k; `below` keys lie under them.
struct range {
  std::vector<std::size_t> path;
  std::vector<level> levels;  ///< levels[k] splits the keys of path[0..k)
  std::size_t below = 0, count = 0;
  double lo = 0.0, hi = 0.0;  ///< the smallest and largest key of the set

  bool holds(double s) const noexcept {
    for (std::size_t k = 0; k < path.size(); ++k)
      if (levels[k].bucket(s) != path[k]) return false;
    return true;
  }
};

/// Which of `ranges` (disjoint, ordered by their keys) holds s, by the root bucket; size() if
/// none. `first_of_root[b]` is the first range under root bucket b (or none).
inline std::size_t find(const std::vector<range>& ranges,
                        const std::vector<std::size_t>& first_of_root, const level& root,
                        double s) noexcept {
  std::size_t r = first_of_root[root.bucket(s)];
  for (; r < ranges.size() && ranges[r].path[0] == root.bucket(s); ++r)
    if (ranges[r].holds(s)) return r;
  return ranges.size();
}

inline std::vector<std::size_t> index_roots(const std::vector<range>& ranges, std::size_t buckets) {
  std::vector<std::size_t> first(buckets, ranges.size());
  for (std::size_t r = ranges.size(); r-- > 0;) first[ranges[r].path[0]] = r;
  return first;
}

}  // namespace key_selection

/// The ranked keys at `positions` (ascending, each < all.count) of the valid pixels' log σ,
/// whose count and range valid_key_range gave. Memory: 2^16 counters for the first histogram,
/// 2^12 per refined bucket, at most gather_limit keys per wanted position.
template <class Scalar>
std::vector<ranked_key> select_keys(const pixel_inputs<Scalar>& in, std::size_t size,
                                    const key_range& all,
                                    const std::vector<std::size_t>& positions) {
  using key_selection::level;
  using key_selection::range;
  constexpr std::size_t gather_limit = 4096, root_buckets = std::size_t{1} << 16,
                        refine_buckets = std::size_t{1} << 12;
  std::vector<ranked_key> out(positions.size());
  if (positions.empty()) return out;
  const level root{all.lo, all.hi, root_buckets};
  // Open sets: refined by a histogram each round until their wanted positions are resolved.
  std::vector<range> open{{{}, {}, 0, all.count, all.lo, all.hi}};
  std::vector<std::size_t> open_of(positions.size(), 0);
  std::vector<bool> done(positions.size(), false);
  while (!open.empty()) {
    // A set of equal keys resolves its positions at once.
    std::vector<level> split(open.size());
    for (std::size_t r = 0; r < open.size(); ++r)
      split[r] = {open[r].lo, open[r].hi, open[r].path.empty() ? root_buckets : refine_buckets};
    for (std::size_t p = 0; p < positions.size(); ++p) {
      const range& r = open[open_of[p]];
      if (done[p] || r.lo < r.hi) continue;
      out[p] = {r.lo, r.below, r.count};
      done[p] = true;
    }
    // One histogram per open set with distinct keys.
    std::vector<std::vector<std::uint32_t>> hist(open.size());
    bool any = false;
    for (std::size_t r = 0; r < open.size(); ++r)
      if (open[r].lo < open[r].hi) {
        hist[r].assign(split[r].buckets, 0);
        any = true;
      }
    if (!any) break;
    if (open.size() == 1 && open[0].path.empty()) {  // the first round: every key
      for_each_valid_key(in, size, [&](double s) { ++hist[0][root.bucket(s)]; });
    } else {
      const std::vector<std::size_t> roots = key_selection::index_roots(open, root_buckets);
      for_each_valid_key(in, size, [&](double s) {
        const std::size_t r = key_selection::find(open, roots, root, s);
        if (r < open.size() && !hist[r].empty()) ++hist[r][split[r].bucket(s)];
      });
    }
    // Place every open position in its bucket: to gather when small, else to refine.
    std::vector<range> next, gather;
    std::vector<std::size_t> next_of(positions.size(), 0), gather_of(positions.size(), 0);
    std::vector<bool> gathered(positions.size(), false);
    auto slot = [](std::vector<range>& list, range&& r) {
      if (list.empty() || list.back().path != r.path) list.push_back(std::move(r));
      return list.size() - 1;
    };
    for (std::size_t p = 0; p < positions.size(); ++p) {
      if (done[p]) continue;
      const range& r = open[open_of[p]];
      const std::vector<std::uint32_t>& h = hist[open_of[p]];
      std::size_t below = r.below, j = 0;
      while (below + h[j] <= positions[p]) below += h[j++];
      range sub{r.path, r.levels, below, h[j], r.lo, r.hi};
      sub.path.push_back(j);
      sub.levels.push_back(split[open_of[p]]);
      // Small, or not split at all (keys too close for the halved arithmetic): gather.
      if (h[j] <= gather_limit || h[j] == r.count) {
        gather_of[p] = slot(gather, std::move(sub));
        gathered[p] = true;
      } else {
        next_of[p] = slot(next, std::move(sub));
      }
    }
    if (!gather.empty()) {  // the keys of the small buckets, sorted per bucket
      std::vector<std::vector<double>> keys(gather.size());
      const std::vector<std::size_t> roots = key_selection::index_roots(gather, root_buckets);
      for_each_valid_key(in, size, [&](double s) {
        const std::size_t g = key_selection::find(gather, roots, root, s);
        if (g < gather.size()) keys[g].push_back(s);
      });
      for (auto& k : keys) std::sort(k.begin(), k.end());
      for (std::size_t p = 0; p < positions.size(); ++p) {
        if (!gathered[p]) continue;
        const range& g = gather[gather_of[p]];
        const std::vector<double>& k = keys[gather_of[p]];
        const double v = k[positions[p] - g.below];
        const auto first = std::lower_bound(k.begin(), k.end(), v);
        const auto last = std::upper_bound(first, k.end(), v);
        out[p] = {v, g.below + static_cast<std::size_t>(first - k.begin()),
                  static_cast<std::size_t>(last - first)};
        done[p] = true;
      }
    }
    if (!next.empty()) {  // the range of each set to refine (one pass)
      for (range& r : next) {
        r.lo = std::numeric_limits<double>::infinity();
        r.hi = -r.lo;
      }
      const std::vector<std::size_t> roots = key_selection::index_roots(next, root_buckets);
      for_each_valid_key(in, size, [&](double s) {
        const std::size_t r = key_selection::find(next, roots, root, s);
        if (r == next.size()) return;
        next[r].lo = std::min(next[r].lo, s);
        next[r].hi = std::max(next[r].hi, s);
      });
    }
    open = std::move(next);
    open_of = std::move(next_of);
  }
  return out;
}

}  // namespace sedloss::detail
