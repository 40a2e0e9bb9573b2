#pragma once
/// \file accumulator.hpp
/// Dataset-scale evaluation: images are added one at a time, two accumulators merge, the state
/// serialises to bytes, and report() yields every metric of report.hpp for all pixels pooled.
///
/// **Modes.**
/// - `exact`: stores the valid pixels (17 bytes each with an uncertainty: ε, the D1 outlier flag,
///   σ or the key); report() = evaluate() of all of them.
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
///
/// Parts (detail/accumulator/): ordered_bits.hpp (the float keys), buckets.hpp, first_pass.hpp
/// (add()'s vectorised pass), report.hpp (report() in histogram mode), byte_io.hpp and
/// serialization.hpp (one list of fields for serialize() and deserialize()).

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>
#include <string>
#include <type_traits>
#include <vector>

#include "sedloss/detail/accumulator/buckets.hpp"
#include "sedloss/detail/accumulator/first_pass.hpp"
#include "sedloss/detail/accumulator/ordered_bits.hpp"
#include "sedloss/detail/huge_pages.hpp"
#include "sedloss/metrics/calibration.hpp"
#include "sedloss/metrics/report.hpp"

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
      add_samples(gather(pred, gt, uncertainty, options_.kind, options_.metrics, mask));
      return;
    }
    add_histogram(pred, gt, uncertainty, mask);
  }

  /// Exact mode: adds samples already gathered with gather(…, options().kind,
  /// options().metrics, …) — the same as add() of their image, without gathering twice.
  /// \throws sedloss::invalid_argument in histogram mode or for samples of another kind.
  void add_samples(const sample_set& s) {
    SEDLOSS_CHECK(options_.mode == accumulator_mode::exact,
                  "accumulator::add_samples: only the exact mode takes gathered samples");
    SEDLOSS_CHECK(s.has_key == exact_.has_key && s.has_sigma == exact_.has_sigma,
                  "accumulator::add_samples: the samples carry another kind of uncertainty");
    count_ += s.size();
    n_gt_ += s.n_gt;
    exact_.append(s);  // with its signed-error moments and calibration sums
  }

  /// Exact mode: room for `pixels` stored samples in all, allocated now (one allocation instead
  /// of the growth copies of a pooled set built image by image); no effect in histogram mode.
  void reserve(std::size_t pixels) {
    if (options_.mode != accumulator_mode::exact) return;
    exact_.error.reserve(pixels);
    exact_.outlier.reserve(pixels);
    if (exact_.has_sigma)
      exact_.sigma.reserve(pixels);
    else if (exact_.has_key)
      exact_.key.reserve(pixels);
    for (const std::vector<double>* v : {&exact_.error, &exact_.sigma, &exact_.key})
      sedloss::detail::advise_huge_pages(v->data(), v->capacity() * sizeof(double));
    sedloss::detail::advise_huge_pages(exact_.outlier.data(), exact_.outlier.capacity());
  }
  /// Bytes one stored sample takes in exact mode (0 in histogram mode, which stores none).
  std::size_t bytes_per_stored_pixel() const noexcept {
    if (options_.mode != accumulator_mode::exact) return 0;
    // ε, the D1 outlier flag and the key (σ or −confidence)
    return sizeof(double) * (exact_.has_key ? 2 : 1) + 1;
  }

  /// Adds the pixels of another accumulator with equal options.
  void merge(const accumulator& other);

  /// All metrics over every pixel added (histogram mode: with the error bounds filled in).
  metrics_report report() const;

  /// The stored valid pixels (exact mode), e.g. for compute_offline_report().
  /// \throws sedloss::invalid_argument in histogram mode, which does not store them.
  const sample_set& samples() const {
    SEDLOSS_CHECK(options_.mode == accumulator_mode::exact,
                  "accumulator::samples: only the exact mode stores the pixels");
    return exact_;
  }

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

  /// The running sums of `s` added as the histogram mode keeps them (for serialize() in exact
  /// mode, whose state is the samples).
  void add_running_sums(const sample_set& s);
  template <class Scalar>
  void add_histogram(span<const Scalar> pred, span<const Scalar> gt, span<const Scalar> uncertainty,
                     mask_view mask);
  template <class T, uncertainty_kind Kind, bool Masked>
  void add_chunks(const T* pred, const T* gt, const T* uncertainty, const std::uint8_t* mask,
                  std::size_t n);

  /// The fields of the byte format, in order, for detail::byte_writer (Self const) and
  /// detail::byte_reader alike (serialization.hpp): the options, then the running sums.
  template <class Io, class Options>
  static void visit_options(Io& io, Options& options);
  template <class Io, class Self>
  static void visit_state(Io& io, Self& a);

  accumulator_options options_;
  std::size_t count_ = 0, n_gt_ = 0;
  // exact running sums of the histogram mode (the exact mode derives them from its samples)
  std::size_t outliers_ = 0;
  double sum_error_ = 0.0, sum_ape_ = 0.0, sum_sq_error_ = 0.0;
  std::vector<std::uint64_t> bad_counts_;
  co_moments moments_;
  running_moments signed_;        // of d − d̂
  calibration_sums calibration_;  // with a σ
  // exact mode
  sample_set exact_;
  // histogram mode
  std::vector<detail::error_bucket> by_error_;
  std::vector<detail::key_bucket> by_key_;
  std::vector<std::uint64_t> ape_grid_;  // row = log bucket of ε, column = log bucket of |ε−σ|
};

// ------------------------------------------------------------------------------------ adding

inline void accumulator::add_running_sums(const sample_set& s) {
  co_moments image;
  double se = 0, ss = 0, see = 0, sss = 0, ses = 0;
  const double pe = s.size() ? s.error[0] : 0.0, ps = s.has_sigma && s.size() ? s.sigma[0] : 0.0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const double e = s.error[i];
    sum_error_ += e;
    sum_sq_error_ += e * e;
    outliers_ += s.outlier[i];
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
  signed_.merge(s.signed_error);
  calibration_.merge(s.calibration);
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
  sedloss::detail::check_size("accumulator::add", "pred", pred.size(), "gt", n);
  sedloss::detail::check_size("accumulator::add", "mask", mask.size(), "gt", n, /*optional=*/true);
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
  std::copy(detail::calibration_multipliers().begin(), detail::calibration_multipliers().end(),
            settings.multipliers);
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
    const double pd = static_cast<double>(g[first] - p[first]);  // d − d̂, the reference's sign
    double sum_d = 0.0, sum_dd = 0.0, sum_ee = 0.0;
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
      sum_ee += v[0] * v[0];
      const double dd = static_cast<double>(g[i] - p[i]) - pd;
      sum_d += dd;
      sum_dd += dd * dd;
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
          calibration_.add_to_cell(s.calibration_cell[i], v[0], v[1]);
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
    sum_sq_error_ += sum_ee;
    signed_.add_shifted(static_cast<double>(m), pd, sum_d, sum_dd);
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
         a.metrics.quantile_levels == b.metrics.quantile_levels &&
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
  if (options_.mode == accumulator_mode::exact) {
    exact_.append(other.exact_);
    return;
  }
  outliers_ += other.outliers_;
  sum_error_ += other.sum_error_;
  sum_ape_ += other.sum_ape_;
  sum_sq_error_ += other.sum_sq_error_;
  for (std::size_t k = 0; k < bad_counts_.size(); ++k) bad_counts_[k] += other.bad_counts_[k];
  moments_.merge(other.moments_);
  signed_.merge(other.signed_);
  calibration_.merge(other.calibration_);
  for (std::size_t i = 0; i < by_error_.size(); ++i) by_error_[i].merge(other.by_error_[i]);
  for (std::size_t i = 0; i < by_key_.size(); ++i) by_key_[i].merge(other.by_key_[i]);
  for (std::size_t i = 0; i < ape_grid_.size(); ++i) ape_grid_[i] += other.ape_grid_[i];
}

}  // namespace sedloss::metrics

#include "sedloss/detail/accumulator/report.hpp"
#include "sedloss/detail/accumulator/serialization.hpp"
