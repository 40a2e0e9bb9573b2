#pragma once
/// \file ranking.hpp
/// Rankings by key without a full sort: order statistics and prefix sums, with a defined tie rule.
///
/// **Tie rule.** When the first `c` pixels by ascending key are asked for and the c-th key is
/// shared by a group of pixels that straddles the cut, every pixel of that group contributes
/// the group's mean value, weighted by the fraction of the group that falls inside the cut:
///   S(c) = Σ_{key < t} v + (c − #{key < t}) · mean_{key = t}(v),   t = the c-th smallest key.
/// S(c) is thus a function of the multiset of (key, value) pairs only: it never depends on the
/// sort or selection algorithm, nor on the input order. Without ties it is the plain prefix sum.
///
/// **Cost.** bucket_ranking ranks n pixels in three streaming passes over a histogram of the
/// key's order-preserving bit pattern, then resolves only the buckets that hold one of the
/// positions asked for: O(n) for any number of positions. The density curves, sparsification
/// curves, quantiles and keypoints of a set of pixels all read such rankings (density_curve.hpp,
/// sparsification.hpp, report.hpp); order_statistics() uses one for large inputs.

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <type_traits>
#include <vector>

#include "sedloss/error.hpp"
#include "sedloss/view.hpp"

namespace sedloss::metrics {

namespace detail {
/// Order-preserving map of a double to uint64 (−0 folded onto +0, so equal keys ⇔ equal bits).
inline std::uint64_t ordered_bits64(double x) noexcept {
  if (x == 0.0) x = 0.0;
  std::uint64_t b;
  std::memcpy(&b, &x, sizeof b);
  return (b >> 63) ? ~b : (b | (std::uint64_t{1} << 63));
}
/// The double of an ordered_bits64() pattern (+0 for a folded −0).
inline double from_ordered_bits64(std::uint64_t b) noexcept {
  b = (b >> 63) ? (b & ~(std::uint64_t{1} << 63)) : ~b;
  double x;
  std::memcpy(&x, &b, sizeof x);
  return x;
}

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
/// The keys at ascending unique `positions` of the ascending order of `key`, by
/// select_positions() on a copy.
inline std::vector<double> select_on_copy(span<const double> key,
                                          const std::vector<std::size_t>& positions) {
  std::vector<double> work(key.begin(), key.end());
  select_positions(work.data(), work.data() + work.size(), 0, positions.data(),
                   positions.data() + positions.size());
  std::vector<double> out;
  out.reserve(positions.size());
  for (std::size_t p : positions) out.push_back(work[p]);
  return out;
}

/// The buckets of the keys' order-preserving bit patterns that the rankings below use: about
/// n/4 of them (at least 4, at most 2^16, so that their sums stay in L2), shared equally by the
/// binades that hold a key (the patterns' top 12 bits: sign and exponent), each binade cut by
/// its top mantissa bits. Binades without a key get no bucket, so a key range that spans many
/// empty binades (an error of exactly 0 beside errors of 1/256 px and up) still gets fine
/// buckets where the keys are. Equal keys have equal patterns, so a tie group never spans two
/// buckets; the buckets follow the keys' order.
struct key_buckets {
  static constexpr int binade_shift = 52;
  static constexpr std::size_t binades = std::size_t{1} << 12;
  std::uint64_t lo = 0, hi = 0;  ///< the smallest and the largest pattern
  int shift = binade_shift;      ///< mantissa bits dropped inside a binade
  std::size_t count = 0;
  /// The binades with a key are consecutive (continuous keys): then a bucket is plain
  /// arithmetic on the pattern, (b − base) >> shift, without the table.
  bool consecutive = false;
  std::uint64_t base = 0;
  /// For each binade its first bucket; for one without a key the next binade's first (then the
  /// buckets before it hold exactly the keys below the binade).
  std::vector<std::uint32_t> first;

  key_buckets() = default;
  /// `occupied[j]`: whether binade j holds a key.
  key_buckets(std::uint64_t lo_bits, std::uint64_t hi_bits, const std::uint8_t* occupied,
              std::size_t n)
      : lo(lo_bits), hi(hi_bits), first(binades + 1) {
    int bits = 16;
    while (bits > 2 && (std::size_t{1} << (bits + 2)) > n) --bits;
    std::size_t used = 0;
    for (std::size_t j = 0; j < binades; ++j) used += occupied[j];
    const std::size_t first_binade = lo >> binade_shift, last_binade = hi >> binade_shift;
    consecutive = used == last_binade - first_binade + 1;
    base = static_cast<std::uint64_t>(first_binade) << binade_shift;
    int per = bits;  // 2^per buckets a binade
    while (per > 0 && (used << per) > (std::size_t{1} << bits)) --per;
    shift = binade_shift - per;
    std::uint32_t next = 0;
    for (std::size_t j = 0; j < binades; ++j) {
      first[j] = next;
      next += occupied[j] ? std::uint32_t{1} << per : 0;
    }
    first[binades] = next;
    count = next;
  }
  /// Whether pattern b's binade holds a key.
  bool binade_holds_keys(std::uint64_t b) const noexcept {
    return first[(b >> binade_shift) + 1] != first[b >> binade_shift];
  }
  /// The bucket of pattern b, in a binade that holds a key.
  std::size_t of_bits(std::uint64_t b) const noexcept {
    if (consecutive) return static_cast<std::size_t>((b - base) >> shift);
    return first[b >> binade_shift] +
           static_cast<std::size_t>((b & ((std::uint64_t{1} << binade_shift) - 1)) >> shift);
  }
  std::size_t of(double key) const noexcept { return of_bits(ordered_bits64(key)); }
};
}  // namespace detail

namespace detail {
/// Whether a quarter or more of a sample of the kept keys (the first 2048) equal another key of
/// the sample: quantised values, whose tie groups fill whole buckets.
template <class Keep>
bool keys_tie_often(span<const double> key, const Keep& keep) {
  std::vector<double> sample;
  for (std::size_t i = 0; i < key.size() && sample.size() < 2048; ++i)
    if (keep(i)) sample.push_back(key[i]);
  std::sort(sample.begin(), sample.end(),
            [](double a, double b) { return ordered_bits64(a) < ordered_bits64(b); });
  std::size_t ties = 0;
  for (std::size_t i = 1; i < sample.size(); ++i)
    ties += ordered_bits64(sample[i]) == ordered_bits64(sample[i - 1]) ? 1 : 0;
  return 4 * ties >= sample.size() && !sample.empty();
}
}  // namespace detail

/// A ranking of n pixels by a key, with K values per pixel (say ε and the D1 indicator), exact at
/// positions chosen up front: every density curve, sparsification curve and quantile of a set of
/// pixels reads one such ranking instead of ranking the pixels again.
///
/// Three streaming passes over the pixels, whatever the number of positions: the range and the
/// binades of the key's bit patterns; the count, the K value sums and the smallest and largest
/// key of each bucket (detail::key_buckets); the pixels of the buckets that hold a position and
/// more than one key, gathered in pixel order. Queries then resolve inside those few buckets;
/// a bucket of one key (a tie group) answers from its count and sums. Sums are added in pixel
/// order within a bucket and in bucket order across buckets, so every answer is a function of
/// the pixels and their order only.
template <std::size_t K>
class bucket_ranking {
 public:
  using sums = std::array<double, K>;
  /// The default selection: every pixel.
  struct every_pixel {
    constexpr bool operator()(std::size_t) const noexcept { return true; }
  };

  /// \param values     values(i) → std::array<double, K>, the values of pixel i
  /// \param positions  0-based ranks of the ascending key order to be exact at (any order,
  ///                   duplicates allowed, each < the number of pixels ranked)
  /// \param keep       keep(i): whether pixel i takes part (default: every pixel); size() and
  ///                   the positions count the pixels kept
  template <class Values, class Keep = every_pixel>
  bucket_ranking(span<const double> key, const Values& values, std::vector<std::size_t> positions,
                 const Keep& keep = {}) {
    std::sort(positions.begin(), positions.end());
    positions.erase(std::unique(positions.begin(), positions.end()), positions.end());
    std::uint64_t lo = std::numeric_limits<std::uint64_t>::max(), hi = 0;
    for (std::size_t i = 0; i < key.size(); ++i) {
      if (!keep(i)) continue;
      const std::uint64_t b = detail::ordered_bits64(key[i]);
      lo = std::min(lo, b);
      hi = std::max(hi, b);
      ++n_;
    }
    SEDLOSS_CHECK(positions.empty() || positions.back() < n_,
                  "bucket_ranking: position " << positions.back() << " >= size " << n_);
    if (n_ == 0) return;
    // Which binades hold a key: all of the range when it spans few (then every one has ≥ 2^10
    // buckets anyway), else found in a pass of its own (e.g. errors of 0 and of 1/256 px and up)
    std::array<std::uint8_t, detail::key_buckets::binades> occupied{};
    const std::size_t first_binade = lo >> detail::key_buckets::binade_shift,
                      last_binade = hi >> detail::key_buckets::binade_shift;
    if (last_binade - first_binade < 64) {
      std::fill(occupied.begin() + static_cast<std::ptrdiff_t>(first_binade),
                occupied.begin() + static_cast<std::ptrdiff_t>(last_binade + 1), std::uint8_t{1});
    } else {
      for (std::size_t i = 0; i < key.size(); ++i)
        if (keep(i))
          occupied[detail::ordered_bits64(key[i]) >> detail::key_buckets::binade_shift] = 1;
    }
    grid_ = detail::key_buckets(lo, hi, occupied.data(), n_);
    const std::size_t nb = grid_.count;
    std::vector<std::uint32_t> count(nb, 0);
    bucket_sum_.assign(nb * K, 0.0);
    // The smallest and largest pattern of each bucket, where the keys tie a lot (quantised
    // values, as a sorted sample of them shows): a bucket of one key, often a large tie group,
    // is then known without gathering its pixels. Elsewhere the two ranges would cost a third of
    // this pass for nothing.
    const bool track_ranges = detail::keys_tie_often(key, keep);
    std::vector<std::uint64_t> min_bits(track_ranges ? nb : 0, ~std::uint64_t{0}),
        max_bits(track_ranges ? nb : 0, 0);
    const auto bucket_pass = [&](auto track) {
      for (std::size_t i = 0; i < key.size(); ++i) {
        if (!keep(i)) continue;
        const std::uint64_t bits = detail::ordered_bits64(key[i]);
        const std::size_t b = grid_.of_bits(bits);
        const std::array<double, K> v = values(i);
        ++count[b];
        if constexpr (decltype(track)::value) {
          min_bits[b] = std::min(min_bits[b], bits);
          max_bits[b] = std::max(max_bits[b], bits);
        }
        if constexpr (K > 0)
          for (std::size_t k = 0; k < K; ++k) bucket_sum_[b * K + k] += v[k];
      }
    };
    if (track_ranges)
      bucket_pass(std::true_type{});
    else
      bucket_pass(std::false_type{});
    count_before_.assign(nb + 1, 0);
    sum_before_.assign((nb + 1) * K, 0.0);
    one_key_.assign(nb, 0);
    bucket_key_.resize(track_ranges ? nb : 0);
    for (std::size_t b = 0; b < nb; ++b) {
      count_before_[b + 1] = count_before_[b] + count[b];
      for (std::size_t k = 0; k < K; ++k)
        sum_before_[(b + 1) * K + k] = sum_before_[b * K + k] + bucket_sum_[b * K + k];
      if (!track_ranges) continue;
      one_key_[b] = count[b] > 0 && min_bits[b] == max_bits[b];
      bucket_key_[b] = detail::from_ordered_bits64(min_bits[b]);
    }
    // the bucket of each position, and a slot for each such bucket
    slot_of_.assign(nb, no_slot);
    std::vector<std::size_t> position_bucket(positions.size());
    for (std::size_t q = 0, b = 0; q < positions.size(); ++q) {
      while (count_before_[b + 1] <= positions[q]) ++b;
      position_bucket[q] = b;
      if (!one_key_[b] && slot_of_[b] == no_slot) {
        slot_of_[b] = static_cast<std::uint32_t>(slot_bucket_.size());
        slot_bucket_.push_back(b);
      }
    }
    slot_begin_.assign(slot_bucket_.size() + 1, 0);
    for (std::size_t s = 0; s < slot_bucket_.size(); ++s)
      slot_begin_[s + 1] = slot_begin_[s] + count[slot_bucket_[s]];
    local_key_.resize(slot_begin_.back());
    local_value_.resize(slot_begin_.back() * K);
    if (!slot_bucket_.empty()) {
      std::vector<std::size_t> fill(slot_begin_.begin(), slot_begin_.end() - 1);
      for (std::size_t i = 0; i < key.size(); ++i) {
        if (!keep(i)) continue;
        const std::uint32_t s = slot_of_[grid_.of(key[i])];
        if (s == no_slot) continue;
        const std::size_t at = fill[s]++;
        local_key_[at] = key[i];
        const std::array<double, K> v = values(i);
        for (std::size_t k = 0; k < K; ++k) local_value_[at * K + k] = v[k];
      }
    }
    // the keys at the positions, selected inside their buckets
    positions_ = positions;
    position_key_.resize(positions.size());
    for (std::size_t first = 0; first < positions.size();) {
      std::size_t last = first;
      const std::size_t b = position_bucket[first];
      while (last < positions.size() && position_bucket[last] == b) ++last;
      if (one_key_[b]) {
        std::fill(position_key_.begin() + static_cast<std::ptrdiff_t>(first),
                  position_key_.begin() + static_cast<std::ptrdiff_t>(last), bucket_key_[b]);
        first = last;
        continue;
      }
      std::vector<std::size_t> ranks;
      for (std::size_t q = first; q < last; ++q) ranks.push_back(positions[q] - count_before_[b]);
      const std::size_t s = slot_of_[b];
      const std::vector<double> keys =
          detail::select_on_copy(span<const double>(local_key_.data() + slot_begin_[s],
                                                    slot_begin_[s + 1] - slot_begin_[s]),
                                 ranks);
      std::copy(keys.begin(), keys.end(),
                position_key_.begin() + static_cast<std::ptrdiff_t>(first));
      first = last;
    }
  }

  std::size_t size() const noexcept { return n_; }

  /// The key at 0-based ascending position p, one of the positions given.
  double key_at(std::size_t p) const { return position_key_[position_index(p)]; }

  /// The tie-rule sums S(c) (file comment) of the c smallest-key pixels, for each value;
  /// c = 0 (all zero), or c − 1 one of the positions.
  sums tie_rule_sums(std::size_t c) const {
    sums out{};
    if (c == 0) return out;
    const double t = key_at(c - 1);
    const std::size_t b = grid_.of(t);
    if (count_before_[b + 1] == c) {  // the cut ends with its bucket: no tie group straddles it
      for (std::size_t k = 0; k < K; ++k) out[k] = sum_before_[(b + 1) * K + k];
      return out;
    }
    const split in = inside(b, t);
    const std::size_t rank = c - count_before_[b] - in.less;  // taken from the tie group, ≥ 1
    for (std::size_t k = 0; k < K; ++k)
      out[k] = sum_before_[b * K + k] + in.sum_less[k] +
               static_cast<double>(rank) * (in.sum_equal[k] / static_cast<double>(in.equal));
    return out;
  }

  /// The pixels with key < t and with key = t, and their value sums.
  struct split {
    std::size_t less = 0, equal = 0;
    sums sum_less{}, sum_equal{};
    std::size_t count_at_most() const noexcept { return less + equal; }
    double sum_at_most(std::size_t k) const noexcept { return sum_less[k] + sum_equal[k]; }
  };
  /// The split at t. t lies in a bucket that holds one of the positions or no key at all (as a
  /// threshold between two neighbouring positions' keys does), or outside the keys' range.
  split split_at(double t) const {
    split out;
    if (n_ == 0) return out;
    const std::uint64_t bits = detail::ordered_bits64(t);
    if (bits < grid_.lo) return out;
    // past the top: every key below; in a binade without keys: the keys of the binades before
    const bool past = bits > grid_.hi, in_binade = !past && grid_.binade_holds_keys(bits);
    const std::size_t b = past        ? grid_.count
                          : in_binade ? grid_.of_bits(bits)
                                      : grid_.first[bits >> detail::key_buckets::binade_shift];
    out.less = count_before_[b];
    for (std::size_t k = 0; k < K; ++k) out.sum_less[k] = sum_before_[b * K + k];
    if (!in_binade || count_before_[b + 1] == count_before_[b]) return out;
    const split in = inside(b, t);
    out.less += in.less;
    out.equal = in.equal;
    for (std::size_t k = 0; k < K; ++k) {
      out.sum_less[k] += in.sum_less[k];
      out.sum_equal[k] = in.sum_equal[k];
    }
    return out;
  }

 private:
  static constexpr std::uint32_t no_slot = std::numeric_limits<std::uint32_t>::max();

  std::size_t position_index(std::size_t p) const {
    const auto it = std::lower_bound(positions_.begin(), positions_.end(), p);
    SEDLOSS_CHECK(it != positions_.end() && *it == p,
                  "bucket_ranking: position " << p << " was not asked for");
    return static_cast<std::size_t>(it - positions_.begin());
  }
  /// The split at t of bucket b's pixels alone, summed in pixel order.
  split inside(std::size_t b, double t) const {
    split r;
    if (one_key_[b]) {  // all of the bucket below t, at t, or neither
      const double key = bucket_key_[b];
      if (!(key < t) && !(key == t)) return r;
      (key < t ? r.less : r.equal) = count_before_[b + 1] - count_before_[b];
      sums& sum = key < t ? r.sum_less : r.sum_equal;
      for (std::size_t k = 0; k < K; ++k) sum[k] = bucket_sum_[b * K + k];
      return r;
    }
    const std::uint32_t s = slot_of_[b];
    SEDLOSS_CHECK(s != no_slot, "bucket_ranking: a query inside a bucket that was not gathered");
    for (std::size_t i = slot_begin_[s]; i < slot_begin_[s + 1]; ++i) {
      const double key = local_key_[i];
      if (key < t) {
        ++r.less;
        for (std::size_t k = 0; k < K; ++k) r.sum_less[k] += local_value_[i * K + k];
      } else if (key == t) {
        ++r.equal;
        for (std::size_t k = 0; k < K; ++k) r.sum_equal[k] += local_value_[i * K + k];
      }
    }
    return r;
  }

  std::size_t n_ = 0;
  detail::key_buckets grid_;
  std::vector<std::size_t> count_before_;  ///< pixels in the buckets before b
  std::vector<double> sum_before_;         ///< their value sums, [b · K + k]
  std::vector<double> bucket_sum_;         ///< bucket b's value sums, [b · K + k]
  std::vector<std::uint8_t> one_key_;      ///< whether bucket b's pixels share one key,
  std::vector<double> bucket_key_;         ///< then that key (its pixels are not gathered)
  std::vector<std::uint32_t> slot_of_;     ///< bucket → its gathered slot, or no_slot
  std::vector<std::size_t> slot_bucket_, slot_begin_;
  std::vector<double> local_key_, local_value_;  ///< the gathered pixels, [i · K + k] for values
  std::vector<std::size_t> positions_;           ///< ascending, unique
  std::vector<double> position_key_;
};

/// The keys at the given ascending 0-based positions of the ascending order of `key` (order
/// statistics): nth_element on a copy for small inputs or many positions (O(n log P) for P
/// positions), else a bucket_ranking (three passes, no copy).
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
  if (n < 16384 || unique_positions.size() * 256 > n) {
    const std::vector<double> selected = detail::select_on_copy(key, unique_positions);
    for (std::size_t p : positions)
      out.push_back(selected[static_cast<std::size_t>(
          std::lower_bound(unique_positions.begin(), unique_positions.end(), p) -
          unique_positions.begin())]);
    return out;
  }
  const bucket_ranking<0> ranking(
      key, [](std::size_t) { return std::array<double, 0>{}; }, unique_positions);
  for (std::size_t p : positions) out.push_back(ranking.key_at(p));
  return out;
}

/// Tie-rule sums S(c) (file comment) of `value` over the c smallest-`key` pixels, for each c of
/// `counts` (ascending, each ≤ n; S(0) = 0), from a bucket_ranking exact at the cuts: a cut that
/// ends exactly at a bucket boundary is a plain prefix sum of bucket sums (no tie group spans
/// two buckets); only the buckets a cut falls inside are resolved on their few pixels.
inline std::vector<double> tie_rule_prefix_sums(span<const double> key, span<const double> value,
                                                const std::vector<std::size_t>& counts) {
  sedloss::detail::check_size("tie_rule_prefix_sums", "value", value.size(), "key", key.size());
  const std::size_t n = key.size();
  std::vector<std::size_t> positions;
  for (std::size_t k = 0; k < counts.size(); ++k) {
    SEDLOSS_CHECK(counts[k] <= n && (k == 0 || counts[k - 1] <= counts[k]),
                  "tie_rule_prefix_sums: counts must be ascending and <= " << n << ", counts[" << k
                                                                           << "] = " << counts[k]);
    if (counts[k] > 0) positions.push_back(counts[k] - 1);
  }
  const bucket_ranking<1> ranking(
      key, [&](std::size_t i) { return std::array<double, 1>{value[i]}; }, positions);
  std::vector<double> out(counts.size(), 0.0);
  for (std::size_t k = 0; k < counts.size(); ++k) out[k] = ranking.tie_rule_sums(counts[k])[0];
  return out;
}

}  // namespace sedloss::metrics
