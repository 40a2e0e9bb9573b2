#pragma once
/// \file key_selection.hpp
/// Order statistics of the log σ of the valid pixels, with their tie counts, in memory bounded
/// independently of n: a histogram of the keys' order-preserving bit patterns over their range,
/// refined (another histogram over a bucket) while a bucket that holds a wanted position is
/// large, then the few pixels of the small ones gathered and sorted. Equal keys have equal bit
/// patterns, so a tie group never spans two buckets and its size is read off exactly.

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>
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

/// Order-preserving map of a double to uint64 (−0 folded onto +0, so equal keys ⇔ equal bits),
/// and back.
inline std::uint64_t key_bits(double x) noexcept {
  if (x == 0.0) x = 0.0;
  std::uint64_t b;
  std::memcpy(&b, &x, sizeof b);
  return (b >> 63) ? ~b : (b | (std::uint64_t{1} << 63));
}
inline double key_of_bits(std::uint64_t b) noexcept {
  b = (b >> 63) ? (b & ~(std::uint64_t{1} << 63)) : ~b;
  double x;
  std::memcpy(&x, &b, sizeof x);
  return x;
}

/// f(bits of log σ) for every valid pixel, in index order.
template <class Scalar, class F>
void for_each_valid_key(const pixel_inputs<Scalar>& in, std::size_t size, F&& f) {
  double valid[tile_size], error[tile_size];
  for (std::size_t start = 0; start < size; start += tile_size) {
    const std::size_t len = std::min(tile_size, size - start);
    valid_errors(in, start, len, valid, error);
    for (std::size_t t = 0; t < len; ++t)
      if (valid[t] != 0.0) f(key_bits(static_cast<double>(in.log_sigma[start + t])));
  }
}

/// The valid pixels' count and the range of their keys' bit patterns (one pass).
struct key_range {
  std::size_t count = 0;
  std::uint64_t lo = std::numeric_limits<std::uint64_t>::max(), hi = 0;
};
template <class Scalar>
key_range valid_key_range(const pixel_inputs<Scalar>& in, std::size_t size) {
  key_range r;
  for_each_valid_key(in, size, [&](std::uint64_t b) {
    ++r.count;
    r.lo = std::min(r.lo, b);
    r.hi = std::max(r.hi, b);
  });
  return r;
}

/// The ranked keys at `positions` (ascending, each < all.count) of the valid pixels' log σ,
/// whose count and range valid_key_range gave.
/// Memory: a 2^16-bucket histogram, 2^12 buckets per open range on refinement, and at most
/// gather_limit keys per wanted position. Passes over the pixels: two when the keys spread over
/// their range (the histogram, the gather), one more per refinement.
template <class Scalar>
std::vector<ranked_key> select_keys(const pixel_inputs<Scalar>& in, std::size_t size,
                                    const key_range& all,
                                    const std::vector<std::size_t>& positions) {
  constexpr std::size_t gather_limit = 4096;
  std::vector<ranked_key> out(positions.size());
  if (positions.empty()) return out;
  struct range {  // candidate keys with bits in [lo, hi]; `below` keys lie under lo
    std::uint64_t lo, hi;
    std::size_t below, count;
  };
  std::vector<range> open{{all.lo, all.hi, 0, all.count}};
  std::vector<std::size_t> open_of(positions.size(), 0);  // the range each position is in
  std::vector<bool> done(positions.size(), false);
  int bits = 16;
  while (!open.empty()) {
    // One histogram per open range (ranges are disjoint and sorted by lo).
    const std::size_t buckets = std::size_t{1} << bits;
    std::vector<int> shift(open.size(), 0);
    for (std::size_t r = 0; r < open.size(); ++r)
      while (((open[r].hi - open[r].lo) >> shift[r]) >= buckets) ++shift[r];
    std::vector<std::uint32_t> hist(open.size() * buckets, 0);
    auto find = [](const auto& ranges, std::uint64_t b) {  // index of the range holding b
      std::size_t lo_i = 0, hi_i = ranges.size();
      while (hi_i - lo_i > 1) {
        const std::size_t mid = (lo_i + hi_i) / 2;
        (ranges[mid].lo <= b ? lo_i : hi_i) = mid;
      }
      return b >= ranges[lo_i].lo && b <= ranges[lo_i].hi ? lo_i : ranges.size();
    };
    for_each_valid_key(in, size, [&](std::uint64_t b) {
      const std::size_t r = find(open, b);
      if (r < open.size()) ++hist[r * buckets + ((b - open[r].lo) >> shift[r])];
    });
    // Place every open position in its bucket: resolved (one bit pattern), to gather, or open.
    std::vector<range> next, gather;
    std::vector<std::size_t> next_of(positions.size(), 0), gather_of(positions.size(), 0);
    std::vector<bool> gathered(positions.size(), false);
    auto slot = [](std::vector<range>& list, const range& r) {
      if (list.empty() || list.back().lo != r.lo) list.push_back(r);
      return list.size() - 1;
    };
    for (std::size_t p = 0; p < positions.size(); ++p) {
      if (done[p]) continue;
      const range& r = open[open_of[p]];
      const std::uint32_t* h = hist.data() + open_of[p] * buckets;
      std::size_t below = r.below, j = 0;
      while (below + h[j] <= positions[p]) below += h[j++];
      const std::uint64_t first = r.lo + (static_cast<std::uint64_t>(j) << shift[open_of[p]]);
      const std::uint64_t width = (std::uint64_t{1} << shift[open_of[p]]) - 1;
      const std::uint64_t last = r.hi - first <= width ? r.hi : first + width;  // no overflow
      const range sub{first, last, below, h[j]};
      if (first == last) {
        out[p] = {key_of_bits(first), below, h[j]};
        done[p] = true;
      } else if (h[j] <= gather_limit) {
        gather_of[p] = slot(gather, sub);
        gathered[p] = true;
      } else {
        next_of[p] = slot(next, sub);
      }
    }
    if (!gather.empty()) {  // the pixels of the small buckets, sorted per bucket
      std::vector<std::vector<std::uint64_t>> keys(gather.size());
      for_each_valid_key(in, size, [&](std::uint64_t b) {
        const std::size_t g = find(gather, b);
        if (g < gather.size()) keys[g].push_back(b);
      });
      for (auto& k : keys) std::sort(k.begin(), k.end());
      for (std::size_t p = 0; p < positions.size(); ++p) {
        if (!gathered[p]) continue;
        const range& g = gather[gather_of[p]];
        const std::vector<std::uint64_t>& k = keys[gather_of[p]];
        const std::uint64_t b = k[positions[p] - g.below];
        const auto first = std::lower_bound(k.begin(), k.end(), b);
        const auto last = std::upper_bound(first, k.end(), b);
        out[p] = {key_of_bits(b), g.below + static_cast<std::size_t>(first - k.begin()),
                  static_cast<std::size_t>(last - first)};
        done[p] = true;
      }
    }
    open = std::move(next);
    open_of = std::move(next_of);
    bits = 12;
  }
  return out;
}

}  // namespace sedloss::detail
