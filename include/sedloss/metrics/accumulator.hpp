#pragma once
/// \file accumulator.hpp
/// Dataset-scale evaluation: images are added one at a time, two accumulators merge, the state
/// serialises to bytes, and report() yields every metric of report.hpp for all pixels pooled.
///
/// **Modes.**
/// - `exact`: stores the valid pixels (32 bytes each); report() = evaluate() of all of them.
/// - `histogram` (default): memory bounded independently of the pixel count (≈ 7.2 MB with the
///   default 16 key bits). Exact running sums give n, EPE, D1, thres-k, APE mean and Pearson.
///   Two histograms keyed on the order-preserving bit pattern of the float key (the top
///   `key_bits` bits; 2^16 buckets: 2^-7 relative width) hold per bucket the count, the D1
///   outliers, Σε and the min/max of ε: one ranked by ε (Opt. curves, oracles, H_ε; 32-byte
///   buckets, ε is the key), one by the uncertainty key (Est. curves, sparsification, H_σ;
///   48-byte buckets, with Σkey and the min/max key as well). Min/max are stored as floats
///   rounded outwards: exact for float input, a slightly wider range for double input, so the
///   bounds below hold for both. Within a bucket, pixels are treated as tied (the tie rule of
///   ranking.hpp), which is exact when a bucket holds one key value. A 2-D histogram of
///   (ε, |ε−σ|) at 1/16-octave resolution on [2^-16, 2^16) gives the APE median.
///
/// **Adding** (histogram mode) runs over chunks of 512 pixels in two passes: a branch-free one
/// that vectorises (validity, ε, the D1 flag, the counts, the bucket indices, one NaN flag per
/// chunk; on x86-64 compiled for AVX2 and AVX-512 as well and picked at run time, with the same
/// bits), then the bucket updates and the double sums over the chunk's valid pixels, in pixel
/// order. The result depends on the pixels and their order only.
///
/// **Error bounds (histogram mode).** The only approximation in a density curve is the bucket
/// that straddles a cut: taking r of its n_b pixels by their mean instead of the r with the
/// smallest keys changes the cut's sum by at most r(n_b − r)/n_b · (max ε − min ε of the bucket)
/// (1 instead of the ε range for D1), and by nothing when the bucket holds a single key value
/// (then it is exactly the tie group of the exact rule). report() adds these up into guaranteed
/// bounds
///   auc_*_error_bound = 100 · Σ_{interior points i} bound_i / (c_i (P − 1))
/// on |AUC − exact AUC| (reported in metrics_report). Sparsification points use the same rule
/// (their AUSE/AURG deviate by at most the analogous amount). The APE median is located within
/// one 1/16-octave bucket of |ε − σ| (≤ 6.25 % relative) plus the effect of the ε row at the 95 %
/// cut; the KL score uses bucket means as sample values (kernel width √λ2 ≈ 2.2 ≫ bucket width).
///
/// merge() is associative and commutative up to floating-point summation order; serialize()
/// writes a versioned little-endian-native byte string that deserialize() validates fully.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>
#include <string>
#include <type_traits>
#include <vector>

#include "sedloss/metrics/report.hpp"

// The first pass of add() is compiled for AVX2 and AVX-512 too on x86-64 with GCC/Clang (unless
// the flags enable AVX-512 already) and runs so when the CPU has them; see first_pass().
#if (defined(__GNUC__) || defined(__clang__)) && defined(__x86_64__) && !defined(__AVX512F__)
#define SEDLOSS_ACCUMULATOR_DISPATCH 1
#endif
#if defined(__GNUC__) || defined(__clang__)
#define SEDLOSS_ACCUMULATOR_INLINE __attribute__((always_inline)) inline
#else
#define SEDLOSS_ACCUMULATOR_INLINE inline
#endif

namespace sedloss::metrics {

enum class accumulator_mode { histogram, exact };

/// Settings; two accumulators merge only when their settings are equal.
struct accumulator_options {
  accumulator_mode mode = accumulator_mode::histogram;
  uncertainty_kind kind = uncertainty_kind::sigma;  ///< meaning of add()'s third input
  metric_options metrics;
  distribution_match_options distribution;
  int key_bits = 16;  ///< histogram resolution: 2^key_bits buckets per ranking (8..20)
};

namespace detail {

/// Order-preserving map of a float to uint32 (−0 folded onto +0; NaN rejected earlier).
inline std::uint32_t ordered_bits(float f) noexcept {
  if (f == 0.0f) f = 0.0f;
  std::uint32_t b;
  std::memcpy(&b, &f, sizeof b);
  return (b & 0x80000000u) ? ~b : (b | 0x80000000u);
}
/// ordered_bits() of an f ≥ +0 (ε = |d̂ − d|): the sign bit set.
inline std::uint32_t ordered_bits_of_magnitude(float f) noexcept {
  std::uint32_t b;
  std::memcpy(&b, &f, sizeof b);
  return b | 0x80000000u;
}
inline float from_ordered_bits(std::uint32_t u) noexcept {
  const std::uint32_t b = (u & 0x80000000u) ? (u & 0x7fffffffu) : ~u;
  float f;
  std::memcpy(&f, &b, sizeof f);
  return f;
}

/// Float bounds of a value: the largest float ≤ x and the smallest float ≥ x (both x for a
/// float; NaN for NaN). A float v compares with a double x as v > x ⇔ v > float_below(x) and
/// v < x ⇔ v < float_above(x), and [float_below, float_above] of a double ε range contains it.
inline float float_below(double x) noexcept {
  constexpr double top = std::numeric_limits<float>::max(),
                   inf = std::numeric_limits<double>::infinity();
  if (x > top)
    return x == inf ? std::numeric_limits<float>::infinity() : std::numeric_limits<float>::max();
  if (x < -top) return -std::numeric_limits<float>::infinity();
  float f = static_cast<float>(x);
  if (static_cast<double>(f) > x) f = std::nextafter(f, -std::numeric_limits<float>::infinity());
  return f;
}
inline float float_above(double x) noexcept { return -float_below(-x); }
inline float float_below(float x) noexcept { return x; }
inline float float_above(float x) noexcept { return x; }
/// x as a bound in precision T: v > x ⇔ v > bound_below<T>(x), v < x ⇔ v < bound_above<T>(x).
template <class T>
T bound_below(double x) noexcept {
  if constexpr (std::is_same_v<T, float>)
    return float_below(x);
  else
    return x;
}
template <class T>
T bound_above(double x) noexcept {
  if constexpr (std::is_same_v<T, float>)
    return float_above(x);
  else
    return x;
}

/// Pixels per chunk of accumulator::add(): its scratch (≈ 30 KiB for float) stays in L1.
constexpr std::size_t add_chunk = 512;

/// Per-pixel results of add()'s first pass over one chunk, laid out for the bucket updates:
/// `range` and `value` are added to a bucket with one vector min / add each.
template <class T>
struct add_scratch {
  float range[add_chunk][4];   ///< {ε, −ε, key, −key} as floats rounded outwards
  double value[add_chunk][2];  ///< {ε, key}
  std::uint32_t error_bin[add_chunk], key_bin[add_chunk], ape_cell[add_chunk];
  std::uint32_t valid[add_chunk], outlier[add_chunk];
  std::uint32_t selected[add_chunk];  ///< chunk positions of the valid pixels
  T sigma[add_chunk];                 ///< exp(log σ) (kind log_sigma only)
};

/// Bucket of the ranking by ε (32 bytes). The ranked key is ε itself, so its key range is the ε
/// range. `range` = {min ε, −max ε} as floats rounded outwards (exact for float input): one
/// two-lane min updates both ends.
struct error_bucket {
  std::uint64_t count = 0;
  std::uint64_t outliers = 0;
  double sum_error = 0.0;
  float range[2] = {std::numeric_limits<float>::infinity(), std::numeric_limits<float>::infinity()};

  double error_range() const noexcept { return -static_cast<double>(range[1]) - range[0]; }
  /// A bucket of one key value is an exact tie group: no approximation at all.
  bool single_key() const noexcept { return range[0] == -range[1]; }
  void merge(const error_bucket& o) noexcept {
    count += o.count;
    outliers += o.outliers;
    sum_error += o.sum_error;
    for (int k = 0; k < 2; ++k) range[k] = std::min(range[k], o.range[k]);
  }
  bool valid() const noexcept {  // for deserialize()
    return count > 0 && outliers <= count && range[0] <= -range[1];
  }
};

/// Bucket of the ranking by the uncertainty key (48 bytes). `range` = {min ε, −max ε, min key,
/// −max key} as floats rounded outwards (exact for float input): one four-lane min.
struct key_bucket {
  std::uint64_t count = 0;
  std::uint64_t outliers = 0;
  double sum_error = 0.0;
  double sum_key = 0.0;
  float range[4] = {std::numeric_limits<float>::infinity(), std::numeric_limits<float>::infinity(),
                    std::numeric_limits<float>::infinity(), std::numeric_limits<float>::infinity()};

  double error_range() const noexcept { return -static_cast<double>(range[1]) - range[0]; }
  bool single_key() const noexcept { return range[2] == -range[3]; }
  void merge(const key_bucket& o) noexcept {
    count += o.count;
    outliers += o.outliers;
    sum_error += o.sum_error;
    sum_key += o.sum_key;
    for (int k = 0; k < 4; ++k) range[k] = std::min(range[k], o.range[k]);
  }
  bool valid() const noexcept {
    return count > 0 && outliers <= count && range[0] <= -range[1] && range[2] <= -range[3];
  }
};
static_assert(sizeof(error_bucket) == 32 && sizeof(key_bucket) == 48,
              "buckets are serialised as bytes");

/// Log-spaced bucket index of x ≥ 0 on [2^-16, 2^16) with 16 buckets per octave; 0 below,
/// log_buckets − 1 above.
constexpr int log_sub_bits = 4;
constexpr std::uint32_t log_buckets = 32u * (1u << log_sub_bits) + 2u;
inline std::uint32_t log_bucket(float f) noexcept {
  std::uint32_t b;
  std::memcpy(&b, &f, sizeof b);
  constexpr std::uint32_t base = (127u - 16u) << log_sub_bits;  // 2^-16
  const std::uint32_t inside = (b >> (23 - log_sub_bits)) - base + 1u;
  // selects, not branches: this runs in the vectorised pass of add()
  return f >= 65536.0f             ? log_buckets - 1
         : f >= 1.52587890625e-05f ? inside
                                   : 0u;  // < 2^-16, NaN: 0
}
inline std::uint32_t log_bucket(double x) noexcept { return log_bucket(static_cast<float>(x)); }
/// [lower, upper) value range of a log bucket.
inline std::pair<double, double> log_bucket_range(std::uint32_t i) noexcept {
  if (i == 0) return {0.0, std::ldexp(1.0, -16)};
  if (i >= log_buckets - 1) return {65536.0, 65536.0};
  const std::uint32_t k = i - 1;
  const int octave = static_cast<int>(k >> log_sub_bits) - 16;
  const double sub = static_cast<double>(k & ((1u << log_sub_bits) - 1u));
  const double step = 1.0 / static_cast<double>(1u << log_sub_bits);
  return {std::ldexp(1.0 + sub * step, octave), std::ldexp(1.0 + (sub + 1.0) * step, octave)};
}

/// Constants of add()'s first pass, in the input precision T (see bound_below).
template <class T>
struct first_pass_settings {
  T max_disp;       ///< the validity rule gt < max_disp
  T thresholds[3];  ///< the first three thres-k (the usual 1, 2, 3 px), ∞ where there are fewer
  int shift;        ///< 32 − key_bits
};
/// Counts of one chunk.
struct first_pass_counts {
  std::uint32_t n_gt = 0, outliers = 0, bad = 0, above[3] = {0, 0, 0};
};

/// add()'s first pass over one chunk: validity, ε, the D1 flag, the bucket indices and the
/// vectors the buckets take, the counts, and one NaN / negative-σ flag for the whole chunk. No
/// branch, no floating-point sum and no multiply-add (nothing to contract into an FMA), so it
/// vectorises and gives the same bits at every vector width.
template <class T, uncertainty_kind Kind, bool Masked>
SEDLOSS_ACCUMULATOR_INLINE first_pass_counts first_pass(const first_pass_settings<T>& c, const T* p,
                                                        const T* g, const T* u,
                                                        const std::uint8_t* mask, std::size_t size,
                                                        add_scratch<T>& s) {
  constexpr bool with_key = Kind != uncertainty_kind::none;
  constexpr bool with_sigma =
      Kind == uncertainty_kind::sigma || Kind == uncertainty_kind::log_sigma;
  first_pass_counts r;
  std::uint32_t n_gt = 0, outliers = 0, bad = 0, above0 = 0, above1 = 0, above2 = 0;
  for (std::size_t i = 0; i < size; ++i) {
    const T pi = p[i], gi = g[i];
    const bool has_gt = gi > T(0);
    bool valid;
    if constexpr (Masked)
      valid = mask[i] != 0;
    else
      valid = has_gt & (gi < c.max_disp);
    const T e = std::fabs(pi - gi);
    // is_d1_outlier(), in double as there
    const bool outlier =
        valid & (e > T(3)) & (static_cast<double>(e) > 0.05 * std::fabs(static_cast<double>(gi)));
    n_gt += has_gt;
    bad |= valid & ((pi != pi) | (gi != gi));
    outliers += outlier;
    above0 += valid & (e > c.thresholds[0]);
    above1 += valid & (e > c.thresholds[1]);
    above2 += valid & (e > c.thresholds[2]);
    s.valid[i] = valid;
    s.outlier[i] = outlier;
    s.error_bin[i] = ordered_bits_of_magnitude(static_cast<float>(e)) >> c.shift;
    T key = T(0);
    if constexpr (with_key) {
      const T ui = u[i];
      bad |= valid & ((ui != ui) | (Kind == uncertainty_kind::sigma && ui < T(0)));
      key = Kind == uncertainty_kind::confidence ? -ui : ui;
      // a σ is ≥ 0 or −0 here (or the pixel is invalid, or add() throws)
      s.key_bin[i] = (Kind == uncertainty_kind::confidence
                          ? ordered_bits(static_cast<float>(key))
                          : ordered_bits_of_magnitude(static_cast<float>(key))) >>
                     c.shift;
      if constexpr (with_sigma)
        s.ape_cell[i] = log_bucket(e) * log_buckets + log_bucket(std::fabs(e - ui));
    }
    s.value[i][0] = static_cast<double>(e);
    s.value[i][1] = static_cast<double>(key);
    s.range[i][0] = float_below(e);
    s.range[i][1] = -float_above(e);
    s.range[i][2] = float_below(key);
    s.range[i][3] = -float_above(key);
  }
  r.n_gt = n_gt;
  r.outliers = outliers;
  r.bad = bad;
  r.above[0] = above0;
  r.above[1] = above1;
  r.above[2] = above2;
  return r;
}

#if defined(SEDLOSS_ACCUMULATOR_DISPATCH)
// The first pass compiled for AVX2 and AVX-512 as well; first_pass_level() picks one per
// process. (The second pass gains nothing from them: its scattered bucket updates bound it.)
template <class T, uncertainty_kind Kind, bool Masked>
__attribute__((target("avx2"))) first_pass_counts first_pass_avx2(
    const first_pass_settings<T>& c, const T* p, const T* g, const T* u, const std::uint8_t* mask,
    std::size_t size, add_scratch<T>& s) {
  return first_pass<T, Kind, Masked>(c, p, g, u, mask, size, s);
}
template <class T, uncertainty_kind Kind, bool Masked>
__attribute__((target("avx512f,avx512bw,avx512dq,avx512vl"))) first_pass_counts first_pass_avx512(
    const first_pass_settings<T>& c, const T* p, const T* g, const T* u, const std::uint8_t* mask,
    std::size_t size, add_scratch<T>& s) {
  return first_pass<T, Kind, Masked>(c, p, g, u, mask, size, s);
}
/// 2 = AVX-512 (F, BW, DQ, VL), 1 = AVX2, 0 = the compile-time baseline.
inline int first_pass_level() noexcept {
  static const int value = [] {
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
        __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl"))
      return 2;
    return __builtin_cpu_supports("avx2") ? 1 : 0;
  }();
  return value;
}
#endif

template <class T, uncertainty_kind Kind, bool Masked>
first_pass_counts first_pass_dispatch(const first_pass_settings<T>& c, const T* p, const T* g,
                                      const T* u, const std::uint8_t* mask, std::size_t size,
                                      add_scratch<T>& s) {
#if defined(SEDLOSS_ACCUMULATOR_DISPATCH)
  switch (first_pass_level()) {
    case 2:
      return first_pass_avx512<T, Kind, Masked>(c, p, g, u, mask, size, s);
    case 1:
      return first_pass_avx2<T, Kind, Masked>(c, p, g, u, mask, size, s);
    default:
      break;
  }
#endif
  return first_pass<T, Kind, Masked>(c, p, g, u, mask, size, s);
}

/// Byte writer / bounds-checked reader for serialize()/deserialize().
struct byte_writer {
  std::vector<std::uint8_t> bytes;
  template <class T>
  void put(const T& v) {
    const auto* p = reinterpret_cast<const std::uint8_t*>(&v);
    bytes.insert(bytes.end(), p, p + sizeof(T));
  }
};
struct byte_reader {
  span<const std::uint8_t> bytes;
  std::size_t at = 0;
  template <class T>
  T get(const char* what) {
    if (bytes.size() - at < sizeof(T))
      ::sedloss::detail::throw_io_error(
          std::string("accumulator::deserialize: truncated data while reading ") + what +
          " at byte " + std::to_string(at) + " of " + std::to_string(bytes.size()));
    T v;
    std::memcpy(&v, bytes.data() + at, sizeof(T));
    at += sizeof(T);
    return v;
  }
  /// Checks that `count` records of `record_size` bytes can still follow.
  void expect(std::uint64_t count, std::size_t record_size, const char* what) const {
    if (count > (bytes.size() - at) / record_size)
      ::sedloss::detail::throw_io_error(std::string("accumulator::deserialize: ") + what +
                                        " claims " + std::to_string(count) + " records but only " +
                                        std::to_string(bytes.size() - at) + " bytes remain");
  }
};

}  // namespace detail

/// Dataset-scale accumulator of every metric (see the file comment).
class accumulator {
 public:
  explicit accumulator(accumulator_options options = {}) : options_(std::move(options)) {
    SEDLOSS_CHECK(options_.key_bits >= 8 && options_.key_bits <= 20,
                  "accumulator: key_bits = " << options_.key_bits << ", need 8..20");
    SEDLOSS_CHECK(
        options_.metrics.curve_points >= 2 && options_.metrics.sparsification_intervals >= 1,
        "accumulator: curve_points must be >= 2 and sparsification_intervals >= 1");
    bad_counts_.assign(options_.metrics.bad_thresholds.size(), 0);
    exact_.has_key = options_.kind != uncertainty_kind::none;
    exact_.has_sigma = has_sigma();
    if (options_.mode == accumulator_mode::histogram) {
      const std::size_t buckets = std::size_t{1} << options_.key_bits;
      by_error_.resize(buckets);
      if (options_.kind != uncertainty_kind::none) by_key_.resize(buckets);
      if (has_sigma()) ape_grid_.assign(std::size_t{detail::log_buckets} * detail::log_buckets, 0);
    }
  }

  const accumulator_options& options() const noexcept { return options_; }
  std::size_t pixel_count() const noexcept { return count_; }

  /// Adds one image (Scalar = float or double). `uncertainty` is σ, log σ or a confidence per
  /// options().kind (empty when the kind is none); mask optional (nonzero = valid, else
  /// 0 < gt < max_disp).
  /// \throws sedloss::invalid_argument as gather(): size mismatch, NaN, negative σ (naming the
  ///   first offending pixel). Sizes are checked before anything is added; for a NaN or a
  ///   negative σ, exact mode adds nothing, histogram mode keeps the chunks of 512 pixels before
  ///   the offending pixel's chunk (a consistent state, as if the image had ended there).
  template <class Scalar>
  void add(span<const Scalar> pred, span<const Scalar> gt, span<const Scalar> uncertainty = {},
           mask_view mask = {}) {
    if (options_.mode == accumulator_mode::exact) {
      sample_set s = gather(pred, gt, uncertainty, options_.kind, options_.metrics, mask);
      add_exact_sums(s);
      exact_.append(s);
      return;
    }
    add_histogram(pred, gt, uncertainty, mask);
  }

  /// Adds the pixels of another accumulator with equal options.
  void merge(const accumulator& other);

  /// All metrics over every pixel added (histogram mode: with the error bounds filled in).
  metrics_report report() const;

  std::vector<std::uint8_t> serialize() const;
  /// \throws sedloss::io_error naming what is wrong for truncated or inconsistent bytes.
  static accumulator deserialize(span<const std::uint8_t> bytes);

 private:
  bool has_sigma() const noexcept {
    return options_.kind == uncertainty_kind::sigma || options_.kind == uncertainty_kind::log_sigma;
  }
  std::uint32_t key_bucket(double key) const noexcept {
    return detail::ordered_bits(static_cast<float>(key)) >> (32 - options_.key_bits);
  }

  /// Co-moments of (ε, σ) merged by Chan et al.'s rule.
  struct co_moments {
    double n = 0, mean_e = 0, mean_s = 0, m2_e = 0, m2_s = 0, c = 0;
    void merge(const co_moments& o) {
      if (o.n == 0) return;
      if (n == 0) {
        *this = o;
        return;
      }
      const double total = n + o.n, de = o.mean_e - mean_e, ds = o.mean_s - mean_s;
      m2_e += o.m2_e + de * de * n * o.n / total;
      m2_s += o.m2_s + ds * ds * n * o.n / total;
      c += o.c + de * ds * n * o.n / total;
      mean_e += de * o.n / total;
      mean_s += ds * o.n / total;
      n = total;
    }
  };

  void add_exact_sums(const sample_set& s);
  template <class Scalar>
  void add_histogram(span<const Scalar> pred, span<const Scalar> gt, span<const Scalar> uncertainty,
                     mask_view mask);
  template <class T, uncertainty_kind Kind, bool Masked>
  void add_chunks(const T* pred, const T* gt, const T* uncertainty, const std::uint8_t* mask,
                  std::size_t n);

  accumulator_options options_;
  // exact running sums (both modes)
  std::size_t count_ = 0, n_gt_ = 0, outliers_ = 0;
  double sum_error_ = 0.0, sum_ape_ = 0.0;
  std::vector<std::uint64_t> bad_counts_;
  co_moments moments_;
  // exact mode
  sample_set exact_;
  // histogram mode
  std::vector<detail::error_bucket> by_error_;
  std::vector<detail::key_bucket> by_key_;
  std::vector<std::uint64_t> ape_grid_;  // row = log bucket of ε, column = log bucket of |ε−σ|
};

// ------------------------------------------------------------------------------------ adding

inline void accumulator::add_exact_sums(const sample_set& s) {
  co_moments image;
  double se = 0, ss = 0, see = 0, sss = 0, ses = 0;
  const double pe = s.size() ? s.error[0] : 0.0, ps = s.has_sigma && s.size() ? s.sigma[0] : 0.0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const double e = s.error[i];
    sum_error_ += e;
    outliers_ += is_d1_outlier(e, s.gt[i]) ? 1 : 0;
    for (std::size_t k = 0; k < bad_counts_.size(); ++k)
      bad_counts_[k] += e > options_.metrics.bad_thresholds[k] ? 1 : 0;
    if (s.has_sigma) {
      const double sg = s.sigma[i];
      sum_ape_ += std::fabs(e - sg);
      const double de = e - pe, ds = sg - ps;  // shifted sums: no cancellation
      se += de;
      ss += ds;
      see += de * de;
      sss += ds * ds;
      ses += de * ds;
    }
  }
  count_ += s.size();
  n_gt_ += s.n_gt;
  if (s.has_sigma && s.size() > 0) {
    const double n = static_cast<double>(s.size());
    image.n = n;
    image.mean_e = pe + se / n;
    image.mean_s = ps + ss / n;
    image.m2_e = std::max(0.0, see - se * se / n);
    image.m2_s = std::max(0.0, sss - ss * ss / n);
    image.c = ses - se * ss / n;
    moments_.merge(image);
  }
}

template <class Scalar>
void accumulator::add_histogram(span<const Scalar> pred, span<const Scalar> gt,
                                span<const Scalar> uncertainty, mask_view mask) {
  static_assert(std::is_same_v<Scalar, float> || std::is_same_v<Scalar, double>,
                "accumulator::add: float or double input");
  const std::size_t n = gt.size();
  const uncertainty_kind kind = options_.kind;
  // the same argument checks as gather()
  SEDLOSS_CHECK(pred.size() == n,
                "accumulator::add: pred has " << pred.size() << " elements, gt has " << n);
  SEDLOSS_CHECK(mask.empty() || mask.size() == n,
                "accumulator::add: mask has " << mask.size() << " elements, gt has " << n);
  SEDLOSS_CHECK(kind == uncertainty_kind::none ? uncertainty.empty() : uncertainty.size() == n,
                "accumulator::add: uncertainty has " << uncertainty.size() << " elements, expected "
                                                     << (kind == uncertainty_kind::none ? 0 : n));
  // one instantiation per (kind, masked): no per-pixel branch on either
  const auto run = [&](auto kind_c) {
    constexpr uncertainty_kind k = decltype(kind_c)::value;
    if (mask.empty())
      add_chunks<Scalar, k, false>(pred.data(), gt.data(), uncertainty.data(), nullptr, n);
    else
      add_chunks<Scalar, k, true>(pred.data(), gt.data(), uncertainty.data(), mask.data(), n);
  };
  using K = uncertainty_kind;
  switch (kind) {
    case K::sigma:
      run(std::integral_constant<K, K::sigma>{});
      break;
    case K::log_sigma:
      run(std::integral_constant<K, K::log_sigma>{});
      break;
    case K::confidence:
      run(std::integral_constant<K, K::confidence>{});
      break;
    default:
      run(std::integral_constant<K, K::none>{});
      break;
  }
}

template <class T, uncertainty_kind Kind, bool Masked>
void accumulator::add_chunks(const T* pred, const T* gt, const T* uncertainty,
                             const std::uint8_t* mask, std::size_t n) {
  constexpr bool with_key = Kind != uncertainty_kind::none;
  constexpr bool with_sigma =
      Kind == uncertainty_kind::sigma || Kind == uncertainty_kind::log_sigma;
  constexpr std::size_t chunk = detail::add_chunk;
  const std::vector<double>& thresholds = options_.metrics.bad_thresholds;
  const std::size_t n_fixed = std::min<std::size_t>(thresholds.size(), 3);
  detail::first_pass_settings<T> settings;
  settings.max_disp = detail::bound_above<T>(options_.metrics.max_disp);
  for (std::size_t k = 0; k < 3; ++k)
    settings.thresholds[k] =
        k < n_fixed ? detail::bound_below<T>(thresholds[k]) : std::numeric_limits<T>::infinity();
  settings.shift = 32 - options_.key_bits;
  const std::unique_ptr<detail::add_scratch<T>> scratch(
      new detail::add_scratch<T>);  // uninitialised
  detail::add_scratch<T>& s = *scratch;

  for (std::size_t base = 0; base < n; base += chunk) {
    const std::size_t size = std::min(chunk, n - base);
    const T* const p = pred + base;
    const T* const g = gt + base;
    const T* u = with_key ? uncertainty + base : nullptr;  // σ, −confidence's input, or log σ
    if constexpr (Kind == uncertainty_kind::log_sigma) {
      for (std::size_t i = 0; i < size; ++i) s.sigma[i] = std::exp(u[i]);
      u = s.sigma;
    }
    const detail::first_pass_counts counts = detail::first_pass_dispatch<T, Kind, Masked>(
        settings, p, g, u, Masked ? mask + base : nullptr, size, s);
    if (counts.bad) {  // rare: find the first offending pixel, with gather()'s message
      for (std::size_t i = 0; i < size; ++i) {
        if (!s.valid[i]) continue;
        SEDLOSS_CHECK(!std::isnan(p[i]) && !std::isnan(g[i]),
                      "accumulator::add: prediction or ground truth at valid pixel " << base + i
                                                                                     << " is NaN");
        if constexpr (with_key)
          (void)detail::checked_uncertainty(uncertainty[base + i], Kind, base + i);
      }
    }
    std::size_t m = 0;  // the valid pixels, compacted without a branch
    for (std::size_t i = 0; i < size; ++i) {
      s.selected[m] = static_cast<std::uint32_t>(i);
      m += s.valid[i];
    }
    n_gt_ += counts.n_gt;
    if (m == 0) continue;

    // Pass 2: the bucket updates and the running sums in double, over the valid pixels; ε and σ
    // shifted by the chunk's first valid pixel for the co-moments.
    const std::size_t first = s.selected[0];
    const double pe = s.value[first][0], ps = s.value[first][1];
    double sum_e = 0.0, sum_ape = 0.0, se = 0.0, ss = 0.0, see = 0.0, sss = 0.0, ses = 0.0;
    detail::error_bucket* const by_error = by_error_.data();
    detail::key_bucket* const by_key = by_key_.data();
    std::uint64_t* const ape_grid = ape_grid_.data();
    for (std::size_t k = 0; k < m; ++k) {
      const std::size_t i = s.selected[k];
      const double* const v = s.value[i];
      const float* const r = s.range[i];
      const std::uint64_t outlier = s.outlier[i];
      detail::error_bucket& b = by_error[s.error_bin[i]];
      b.count += 1;
      b.outliers += outlier;
      b.sum_error += v[0];
      for (int l = 0; l < 2; ++l) b.range[l] = std::min(b.range[l], r[l]);
      sum_e += v[0];
      if constexpr (with_key) {
        detail::key_bucket& kb = by_key[s.key_bin[i]];
        kb.count += 1;
        kb.outliers += outlier;
        kb.sum_error += v[0];
        kb.sum_key += v[1];
        for (int l = 0; l < 4; ++l) kb.range[l] = std::min(kb.range[l], r[l]);
        if constexpr (with_sigma) {
          ape_grid[s.ape_cell[i]] += 1;
          sum_ape += std::fabs(v[0] - v[1]);  // the key is σ
          const double de = v[0] - pe, ds = v[1] - ps;
          se += de;
          ss += ds;
          see += de * de;
          sss += ds * ds;
          ses += de * ds;
        }
      }
    }

    // Commit the chunk.
    count_ += m;
    outliers_ += counts.outliers;
    for (std::size_t k = 0; k < n_fixed; ++k) bad_counts_[k] += counts.above[k];
    for (std::size_t k = 3; k < thresholds.size(); ++k) {
      const double t = thresholds[k];
      std::uint32_t c = 0;
      for (std::size_t i = 0; i < size; ++i) c += (s.valid[i] != 0) & (s.value[i][0] > t);
      bad_counts_[k] += c;
    }
    sum_error_ += sum_e;
    if constexpr (with_sigma) {
      sum_ape_ += sum_ape;
      const double mm = static_cast<double>(m);
      co_moments c;
      c.n = mm;
      c.mean_e = pe + se / mm;
      c.mean_s = ps + ss / mm;
      c.m2_e = std::max(0.0, see - se * se / mm);
      c.m2_s = std::max(0.0, sss - ss * ss / mm);
      c.c = ses - se * ss / mm;
      moments_.merge(c);
    }
  }
}

// ------------------------------------------------------------------------------------ merging

namespace detail {
inline bool same_options(const accumulator_options& a, const accumulator_options& b) {
  return a.mode == b.mode && a.kind == b.kind && a.key_bits == b.key_bits &&
         a.metrics.max_disp == b.metrics.max_disp &&
         a.metrics.curve_points == b.metrics.curve_points &&
         a.metrics.sparsification_intervals == b.metrics.sparsification_intervals &&
         a.metrics.bad_thresholds == b.metrics.bad_thresholds &&
         a.metrics.ape_fraction == b.metrics.ape_fraction &&
         a.distribution.bins.count == b.distribution.bins.count &&
         a.distribution.bins.schedule == b.distribution.bins.schedule &&
         a.distribution.bins.alpha_max == b.distribution.bins.alpha_max &&
         a.distribution.histogram.lambda1 == b.distribution.histogram.lambda1 &&
         a.distribution.histogram.lambda2 == b.distribution.histogram.lambda2 &&
         a.distribution.inlier_k == b.distribution.inlier_k;
}
}  // namespace detail

inline void accumulator::merge(const accumulator& other) {
  SEDLOSS_CHECK(detail::same_options(options_, other.options_),
                "accumulator::merge: the two accumulators have different options (mode, kind, "
                "key_bits or metric settings)");
  count_ += other.count_;
  n_gt_ += other.n_gt_;
  outliers_ += other.outliers_;
  sum_error_ += other.sum_error_;
  sum_ape_ += other.sum_ape_;
  for (std::size_t k = 0; k < bad_counts_.size(); ++k) bad_counts_[k] += other.bad_counts_[k];
  moments_.merge(other.moments_);
  if (options_.mode == accumulator_mode::exact) {
    exact_.append(other.exact_);
    return;
  }
  for (std::size_t i = 0; i < by_error_.size(); ++i) by_error_[i].merge(other.by_error_[i]);
  for (std::size_t i = 0; i < by_key_.size(); ++i) by_key_[i].merge(other.by_key_[i]);
  for (std::size_t i = 0; i < ape_grid_.size(); ++i) ape_grid_[i] += other.ape_grid_[i];
}

// ------------------------------------------------------------------------------------ report

namespace detail {

/// Density curve from buckets in key order, with the straddling bucket's bound.
struct bucket_curve {
  std::vector<double> curve;
  double auc_bound = 0.0;
};

/// `value_of(bucket)` = (sum, range) of the ranked value: ε → (Σε, max−min), D1 → (outliers, 0/1).
template <class Bucket, class ValueOf>
bucket_curve density_from_buckets(const std::vector<Bucket>& buckets, std::size_t n, int points,
                                  ValueOf value_of) {
  bucket_curve r;
  const auto steps = static_cast<std::size_t>(points - 1);
  r.curve.assign(static_cast<std::size_t>(points),
                 n == 0 ? std::numeric_limits<double>::quiet_NaN() : 0.0);
  if (n == 0) return r;
  r.curve[0] = 0.0;
  std::size_t b = 0, below = 0;  // `below` pixels in buckets [0, b)
  double sum_below = 0.0;
  for (std::size_t i = 1; i <= steps; ++i) {
    const std::size_t c = i * n / steps;
    if (c == 0) continue;
    while (below + buckets[b].count < c) {  // advance to the bucket holding the c-th pixel
      below += buckets[b].count;
      sum_below += value_of(buckets[b]).first;
      ++b;
    }
    const Bucket& cut = buckets[b];
    const auto [sum, range] = value_of(cut);
    const double r_in = static_cast<double>(c - below), nb = static_cast<double>(cut.count);
    r.curve[i] = (sum_below + r_in * sum / nb) / static_cast<double>(c);
    if (i < steps) r.auc_bound += r_in * (nb - r_in) / nb * range / static_cast<double>(c);
  }
  r.auc_bound *= 100.0 / static_cast<double>(steps);
  return r;
}

/// Tie-rule sums of the first c pixels in bucket order for every c of `counts` (ascending),
/// in one pass over the buckets.
template <class Bucket, class ValueOf>
std::vector<double> prefixes_from_buckets(const std::vector<Bucket>& buckets,
                                          const std::vector<std::size_t>& counts,
                                          ValueOf value_of) {
  std::vector<double> sums(counts.size(), 0.0);
  std::size_t b = 0, below = 0;
  double sum_below = 0.0;
  for (std::size_t k = 0; k < counts.size(); ++k) {
    const std::size_t c = counts[k];
    if (c == 0) continue;
    while (below + buckets[b].count < c) {
      below += buckets[b].count;
      sum_below += value_of(buckets[b]).first;
      ++b;
    }
    sums[k] = sum_below + static_cast<double>(c - below) * value_of(buckets[b]).first /
                              static_cast<double>(buckets[b].count);
  }
  return sums;
}

/// Number of pixels Poggi's percentile rule keeps at step t when all keys are distinct.
inline std::size_t sparsification_keep(std::size_t n, std::size_t t, std::size_t intervals) {
  const std::size_t f = (n - 1) * t / intervals;
  const bool fractional = (n - 1) * t % intervals != 0;
  return n - f - (fractional ? 1 : 0);
}

}  // namespace detail

inline metrics_report accumulator::report() const {
  if (options_.mode == accumulator_mode::exact) return evaluate(exact_, options_.metrics);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const metric_options& mo = options_.metrics;
  metrics_report r;
  r.n_pixels = count_;
  r.n_gt = n_gt_;
  r.has_uncertainty = options_.kind != uncertainty_kind::none;
  r.has_sigma = has_sigma();
  const double n = static_cast<double>(count_);
  r.bad_thresholds = mo.bad_thresholds;
  r.bad.resize(bad_counts_.size());
  if (count_ == 0) {
    r = evaluate(exact_, mo);  // the all-NaN report of no pixel
    r.n_gt = n_gt_;
    return r;
  }
  r.epe = sum_error_ / n;
  r.d1 = static_cast<double>(outliers_) / n;
  for (std::size_t k = 0; k < bad_counts_.size(); ++k)
    r.bad[k] = static_cast<double>(bad_counts_[k]) / n;

  const auto eps_value = [](const auto& b) {
    return std::pair<double, double>{b.sum_error, b.single_key() ? 0.0 : b.error_range()};
  };
  const auto d1_value = [](const auto& b) {
    return std::pair<double, double>{
        static_cast<double>(b.outliers),
        !b.single_key() && b.outliers > 0 && b.outliers < b.count ? 1.0 : 0.0};
  };
  const auto opt = detail::density_from_buckets(by_error_, count_, mo.curve_points, eps_value);
  const auto opt_d1 = detail::density_from_buckets(by_error_, count_, mo.curve_points, d1_value);
  r.curve_opt = opt.curve;
  r.curve_d1_opt = opt_d1.curve;
  r.auc_opt = curve_auc(r.curve_opt);
  r.auc_opt_error_bound = opt.auc_bound;
  r.auc_d1_opt_curve = curve_auc(r.curve_d1_opt);
  r.auc_d1_opt = optimal_d1_auc(r.d1);

  r.auc_est = r.auc_d1_est = r.ape_mean = r.ape_median = r.pearson = nan;
  r.sparsification_epe.ause = r.sparsification_epe.aurg = nan;
  r.sparsification_d1.ause = r.sparsification_d1.aurg = nan;
  if (!r.has_uncertainty) return r;

  const auto est = detail::density_from_buckets(by_key_, count_, mo.curve_points, eps_value);
  const auto est_d1 = detail::density_from_buckets(by_key_, count_, mo.curve_points, d1_value);
  r.curve_est = est.curve;
  r.curve_d1_est = est_d1.curve;
  r.auc_est = curve_auc(r.curve_est);
  r.auc_d1_est = curve_auc(r.curve_d1_est);
  r.auc_est_error_bound = est.auc_bound;
  r.auc_d1_est_error_bound = est_d1.auc_bound;

  // Sparsification: keep the k_t most certain pixels (k_t as the percentile rule for distinct
  // keys).
  const auto intervals = static_cast<std::size_t>(mo.sparsification_intervals);
  std::vector<std::size_t> keeps(intervals);  // ascending: t = I−1 .. 0
  for (std::size_t t = 0; t < intervals; ++t)
    keeps[intervals - 1 - t] = detail::sparsification_keep(count_, t, intervals);
  const auto curve_of = [&](const auto& buckets, auto value_of) {
    const std::vector<double> sums = detail::prefixes_from_buckets(buckets, keeps, value_of);
    std::vector<double> c(intervals + 1, 0.0);
    for (std::size_t t = 0; t < intervals; ++t)
      c[t] = sums[intervals - 1 - t] / static_cast<double>(keeps[intervals - 1 - t]);
    return c;
  };
  const auto finish = [&](sparsification_result& s, double all) {
    s.metric_all = all;
    s.ause = trapezoid_unit(s.curve) - trapezoid_unit(s.oracle);
    s.aurg = all - trapezoid_unit(s.curve);
  };
  r.sparsification_epe.curve = curve_of(by_key_, eps_value);
  r.sparsification_epe.oracle = curve_of(by_error_, eps_value);
  finish(r.sparsification_epe, r.epe);
  r.sparsification_d1.curve = curve_of(by_key_, d1_value);
  {  // the D1 oracle ranks by the 0/1 outlier indicator itself: exact from the outlier count
    std::vector<double>& o = r.sparsification_d1.oracle;
    o.assign(intervals + 1, 0.0);
    const double b = static_cast<double>(outliers_);
    for (std::size_t t = 0; t < intervals; ++t) {
      // u = −indicator ascending: outliers_ values −1, then zeros; thr = lerp(u_(f), u_(f+1))
      const std::size_t f = (count_ - 1) * t / intervals;
      const double frac =
          static_cast<double>((count_ - 1) * t % intervals) / static_cast<double>(intervals);
      const double a = f < outliers_ ? -1.0 : 0.0;
      const double bb = f + 1 < count_ ? (f + 1 < outliers_ ? -1.0 : 0.0) : a;
      const double thr = frac >= 0.5 ? bb - (bb - a) * (1.0 - frac) : a + (bb - a) * frac;
      o[t] = thr <= -1.0 ? b / n : 0.0;  // keep u ≥ thr: everyone, or only the inliers (D1 = 0)
    }
  }
  finish(r.sparsification_d1, r.d1);
  if (!r.has_sigma) return r;

  r.ape_mean = sum_ape_ / n;
  r.pearson = moments_.m2_e > 0.0 && moments_.m2_s > 0.0
                  ? moments_.c / std::sqrt(moments_.m2_e * moments_.m2_s)
                  : nan;
  {  // APE median from the (ε, |ε−σ|) grid: rows in ε order, the 95 % cut row fractionally
    const std::size_t L = detail::log_buckets;
    const auto c = static_cast<std::size_t>(mo.ape_fraction * n);
    std::vector<double> weight(L, 0.0);
    std::size_t below = 0;
    for (std::size_t row = 0; row < L && below < c; ++row) {
      std::size_t row_count = 0;
      for (std::size_t col = 0; col < L; ++col) row_count += ape_grid_[row * L + col];
      if (row_count == 0) continue;
      const double w = below + row_count <= c
                           ? 1.0
                           : static_cast<double>(c - below) / static_cast<double>(row_count);
      for (std::size_t col = 0; col < L; ++col)
        weight[col] += w * static_cast<double>(ape_grid_[row * L + col]);
      below += row_count;
    }
    const auto quantile = [&](double position) {  // linear inside the covering bucket
      double covered = 0.0;
      for (std::size_t col = 0; col < L; ++col) {
        if (weight[col] > 0.0 && position < covered + weight[col]) {
          const auto [lo, hi] = detail::log_bucket_range(static_cast<std::uint32_t>(col));
          return lo + (hi - lo) * (position - covered + 0.5) / weight[col];
        }
        covered += weight[col];
      }
      return nan;
    };
    const double cc = static_cast<double>(c);
    r.ape_median = c == 0 ? nan : 0.5 * (quantile(0.5 * (cc - 1.0)) + quantile(0.5 * cc));
  }
  {  // KL with bucket means as sample values
    std::vector<double> ev, ew, sv, sw;
    for (const detail::error_bucket& b : by_error_)
      if (b.count) {
        ev.push_back(b.sum_error / static_cast<double>(b.count));
        ew.push_back(static_cast<double>(b.count));
      }
    for (const detail::key_bucket& b : by_key_)
      if (b.count) {
        sv.push_back(b.sum_key / static_cast<double>(b.count));
        sw.push_back(static_cast<double>(b.count));
      }
    r.kl = weighted_distribution_match(ev, ew, sv, sw, options_.distribution);
  }
  return r;
}

// ------------------------------------------------------------------------------------ bytes

namespace detail {
constexpr char accumulator_magic[8] = {'S', 'E', 'D', 'L', 'A', 'C', 'C', '1'};
constexpr std::uint32_t accumulator_version = 2;  // 2: compact buckets (error_bucket, key_bucket)
}  // namespace detail

inline std::vector<std::uint8_t> accumulator::serialize() const {
  detail::byte_writer w;
  for (char ch : detail::accumulator_magic) w.put(ch);
  w.put(detail::accumulator_version);
  const accumulator_options& o = options_;
  w.put(static_cast<std::uint32_t>(o.mode));
  w.put(static_cast<std::uint32_t>(o.kind));
  w.put(static_cast<std::int32_t>(o.key_bits));
  w.put(o.metrics.max_disp);
  w.put(static_cast<std::int32_t>(o.metrics.curve_points));
  w.put(static_cast<std::int32_t>(o.metrics.sparsification_intervals));
  w.put(o.metrics.ape_fraction);
  w.put(o.metrics.min_valid_fraction);
  w.put(static_cast<std::uint64_t>(o.metrics.bad_thresholds.size()));
  for (double t : o.metrics.bad_thresholds) w.put(t);
  w.put(static_cast<std::uint32_t>(o.distribution.bins.schedule));
  w.put(static_cast<std::int32_t>(o.distribution.bins.count));
  w.put(o.distribution.bins.alpha_max);
  w.put(o.distribution.histogram.lambda1);
  w.put(o.distribution.histogram.lambda2);
  w.put(o.distribution.inlier_k);
  w.put(static_cast<std::uint64_t>(count_));
  w.put(static_cast<std::uint64_t>(n_gt_));
  w.put(static_cast<std::uint64_t>(outliers_));
  w.put(sum_error_);
  w.put(sum_ape_);
  for (std::uint64_t b : bad_counts_) w.put(b);
  for (double v :
       {moments_.n, moments_.mean_e, moments_.mean_s, moments_.m2_e, moments_.m2_s, moments_.c})
    w.put(v);
  if (o.mode == accumulator_mode::exact) {
    w.put(static_cast<std::uint64_t>(exact_.size()));
    w.put(static_cast<std::uint64_t>(exact_.n_gt));
    for (std::size_t i = 0; i < exact_.size(); ++i) {
      w.put(exact_.error[i]);
      w.put(exact_.gt[i]);
      if (exact_.has_key) w.put(exact_.key[i]);
      if (exact_.has_sigma) w.put(exact_.sigma[i]);
    }
    return std::move(w.bytes);
  }
  const auto put_buckets = [&](const auto& buckets) {
    std::uint64_t nonzero = 0;
    for (const auto& b : buckets) nonzero += b.count ? 1 : 0;
    w.put(nonzero);
    for (std::size_t i = 0; i < buckets.size(); ++i)
      if (buckets[i].count) {
        w.put(static_cast<std::uint32_t>(i));
        w.put(buckets[i]);
      }
  };
  put_buckets(by_error_);
  put_buckets(by_key_);
  std::uint64_t nonzero = 0;
  for (std::uint64_t v : ape_grid_) nonzero += v ? 1 : 0;
  w.put(nonzero);
  for (std::size_t i = 0; i < ape_grid_.size(); ++i)
    if (ape_grid_[i]) {
      w.put(static_cast<std::uint32_t>(i));
      w.put(ape_grid_[i]);
    }
  return std::move(w.bytes);
}

inline accumulator accumulator::deserialize(span<const std::uint8_t> bytes) {
  detail::byte_reader rd{bytes};
  for (char ch : detail::accumulator_magic)
    if (rd.get<char>("magic") != ch)
      ::sedloss::detail::throw_io_error(
          "accumulator::deserialize: not sedloss accumulator data (bad magic)");
  const auto version = rd.get<std::uint32_t>("version");
  if (version != detail::accumulator_version)
    ::sedloss::detail::throw_io_error("accumulator::deserialize: unsupported version " +
                                      std::to_string(version));
  accumulator_options o;
  const auto mode = rd.get<std::uint32_t>("mode");
  const auto kind = rd.get<std::uint32_t>("kind");
  if (mode > 1 || kind > 3)
    ::sedloss::detail::throw_io_error("accumulator::deserialize: invalid mode or uncertainty kind");
  o.mode = static_cast<accumulator_mode>(mode);
  o.kind = static_cast<uncertainty_kind>(kind);
  o.key_bits = rd.get<std::int32_t>("key_bits");
  o.metrics.max_disp = rd.get<double>("max_disp");
  o.metrics.curve_points = rd.get<std::int32_t>("curve_points");
  o.metrics.sparsification_intervals = rd.get<std::int32_t>("sparsification_intervals");
  o.metrics.ape_fraction = rd.get<double>("ape_fraction");
  o.metrics.min_valid_fraction = rd.get<double>("min_valid_fraction");
  const auto n_thresholds = rd.get<std::uint64_t>("threshold count");
  rd.expect(n_thresholds, sizeof(double), "threshold list");
  o.metrics.bad_thresholds.clear();
  for (std::uint64_t i = 0; i < n_thresholds; ++i)
    o.metrics.bad_thresholds.push_back(rd.get<double>("threshold"));
  const auto schedule = rd.get<std::uint32_t>("bin schedule");
  if (schedule > 1)
    ::sedloss::detail::throw_io_error("accumulator::deserialize: invalid bin schedule");
  o.distribution.bins.schedule = static_cast<bin_schedule>(schedule);
  o.distribution.bins.count = rd.get<std::int32_t>("bin count");
  o.distribution.bins.alpha_max = rd.get<double>("alpha_max");
  o.distribution.histogram.lambda1 = rd.get<double>("lambda1");
  o.distribution.histogram.lambda2 = rd.get<double>("lambda2");
  o.distribution.inlier_k = rd.get<double>("inlier_k");
  if (o.key_bits < 8 || o.key_bits > 20 || o.metrics.curve_points < 2 ||
      o.metrics.curve_points > 10000 || o.metrics.sparsification_intervals < 1 ||
      o.metrics.sparsification_intervals > 10000 ||
      !(o.metrics.ape_fraction > 0.0 && o.metrics.ape_fraction <= 1.0) ||
      o.distribution.bins.count < 2 || o.distribution.bins.count > 10000)
    ::sedloss::detail::throw_io_error("accumulator::deserialize: option values out of range");
  accumulator a(o);
  a.count_ = rd.get<std::uint64_t>("pixel count");
  a.n_gt_ = rd.get<std::uint64_t>("gt count");
  a.outliers_ = rd.get<std::uint64_t>("outlier count");
  a.sum_error_ = rd.get<double>("error sum");
  a.sum_ape_ = rd.get<double>("ape sum");
  for (auto& b : a.bad_counts_) b = rd.get<std::uint64_t>("bad count");
  a.moments_.n = rd.get<double>("moments");
  a.moments_.mean_e = rd.get<double>("moments");
  a.moments_.mean_s = rd.get<double>("moments");
  a.moments_.m2_e = rd.get<double>("moments");
  a.moments_.m2_s = rd.get<double>("moments");
  a.moments_.c = rd.get<double>("moments");
  const auto fail = [](const std::string& what) {
    ::sedloss::detail::throw_io_error("accumulator::deserialize: " + what);
  };
  if (a.outliers_ > a.count_) fail("more outliers than pixels");
  for (auto b : a.bad_counts_)
    if (b > a.count_) fail("more bad pixels than pixels");
  if (o.mode == accumulator_mode::exact) {
    const auto n = rd.get<std::uint64_t>("sample count");
    a.exact_.n_gt = rd.get<std::uint64_t>("sample gt count");
    const std::size_t record =
        sizeof(double) * (2 + (a.exact_.has_key ? 1 : 0) + (a.exact_.has_sigma ? 1 : 0));
    rd.expect(n, record, "sample list");
    if (n != a.count_) fail("sample count differs from the pixel count");
    for (std::uint64_t i = 0; i < n; ++i) {
      a.exact_.error.push_back(rd.get<double>("error"));
      a.exact_.gt.push_back(rd.get<double>("gt"));
      if (a.exact_.has_key) a.exact_.key.push_back(rd.get<double>("key"));
      if (a.exact_.has_sigma) a.exact_.sigma.push_back(rd.get<double>("sigma"));
      if (std::isnan(a.exact_.error.back()) ||
          (a.exact_.has_key && std::isnan(a.exact_.key.back())))
        fail("NaN sample");
    }
  } else {
    const auto get_buckets = [&](auto& buckets, const char* what) {
      using bucket = typename std::decay_t<decltype(buckets)>::value_type;
      const auto nonzero = rd.get<std::uint64_t>(what);
      rd.expect(nonzero, sizeof(std::uint32_t) + sizeof(bucket), what);
      std::uint64_t total = 0;
      for (std::uint64_t k = 0; k < nonzero; ++k) {
        const auto i = rd.get<std::uint32_t>("bucket index");
        const auto b = rd.get<bucket>("bucket");
        // a repeated index would drop pixels (and report() would walk past the counts)
        if (i >= buckets.size() || buckets[i].count != 0 || !b.valid())
          fail(std::string(what) + ": invalid bucket " + std::to_string(i));
        buckets[i] = b;
        total += b.count;
      }
      if (!buckets.empty() && total != a.count_)
        fail(std::string(what) + ": bucket counts do not add up");
    };
    get_buckets(a.by_error_, "error histogram");
    get_buckets(a.by_key_, "key histogram");
    const auto nonzero = rd.get<std::uint64_t>("ape grid");
    rd.expect(nonzero, sizeof(std::uint32_t) + sizeof(std::uint64_t), "ape grid");
    std::uint64_t total = 0;
    for (std::uint64_t k = 0; k < nonzero; ++k) {
      const auto i = rd.get<std::uint32_t>("grid index");
      const auto v = rd.get<std::uint64_t>("grid count");
      if (i >= a.ape_grid_.size() || v == 0 || a.ape_grid_[i] != 0)
        fail("ape grid: invalid cell " + std::to_string(i));
      a.ape_grid_[i] = v;
      total += v;
    }
    if (!a.ape_grid_.empty() && total != a.count_) fail("ape grid: counts do not add up");
  }
  if (rd.at != bytes.size()) fail(std::to_string(bytes.size() - rd.at) + " trailing bytes");
  return a;
}

}  // namespace sedloss::metrics
