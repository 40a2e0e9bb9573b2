#pragma once
/// \file first_pass.hpp
/// The branch-free first pass of accumulator::add() over a chunk of pixels, run through the
/// library's instruction-set dispatch (detail/dispatch.hpp).

#include <cmath>
#include <cstddef>
#include <cstdint>

#include "sedloss/detail/accumulator/buckets.hpp"
#include "sedloss/detail/accumulator/ordered_bits.hpp"
#include "sedloss/detail/config.hpp"
#include "sedloss/detail/dispatch.hpp"
#include "sedloss/metrics/calibration.hpp"
#include "sedloss/metrics/common.hpp"

namespace sedloss::metrics::detail {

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
  std::uint32_t calibration_cell[add_chunk];  ///< calibration_sums::cell_of (with a σ)
  std::uint32_t selected[add_chunk];          ///< chunk positions of the valid pixels
  T sigma[add_chunk];                         ///< exp(log σ) (kind log_sigma only)
  T error[add_chunk];                         ///< ε in the input precision
};

/// Constants of add()'s first pass, in the input precision T (see bound_below).
template <class T>
struct first_pass_settings {
  T max_disp;       ///< the validity rule gt < max_disp
  T thresholds[3];  ///< the first three thres-k (the usual 1, 2, 3 px), ∞ where there are fewer
  int shift;        ///< 32 − key_bits
  /// calibration_multipliers(), ascending (with a σ)
  double multipliers[calibration_sums::multipliers];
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
SEDLOSS_ALWAYS_INLINE first_pass_counts first_pass(const first_pass_settings<T>& c, const T* p,
                                                   const T* g, const T* u, const std::uint8_t* mask,
                                                   std::size_t size, add_scratch<T>& s) {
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
    s.error[i] = e;
    s.value[i][0] = static_cast<double>(e);
    s.value[i][1] = static_cast<double>(key);
    s.range[i][0] = float_below(e);
    s.range[i][1] = -float_above(e);
    s.range[i][2] = float_below(key);
    s.range[i][3] = -float_above(key);
  }
  if constexpr (with_sigma)
    calibration_sums::cells_of(s.error, u, size, c.multipliers, s.calibration_cell);
  r.n_gt = n_gt;
  r.outliers = outliers;
  r.bad = bad;
  r.above[0] = above0;
  r.above[1] = above1;
  r.above[2] = above2;
  return r;
}

/// first_pass as a kernel of the library's dispatch (sedloss::detail::dispatch): compiled for
/// AVX2 and AVX-512 as well and picked per process, SEDLOSS_VECTOR_LEVEL included. It gives the
/// same bits at every vector width (see first_pass). (The second pass gains nothing from wider
/// vectors: its scattered bucket updates bound it.)
template <class T, uncertainty_kind Kind, bool Masked>
struct first_pass_kernel {
  template <std::size_t Bytes>
  SEDLOSS_ALWAYS_INLINE static void run(const first_pass_settings<T>& c, const T* p, const T* g,
                                        const T* u, const std::uint8_t* mask, std::size_t size,
                                        add_scratch<T>& s, first_pass_counts& counts) {
    counts = first_pass<T, Kind, Masked>(c, p, g, u, mask, size, s);
  }
};

template <class T, uncertainty_kind Kind, bool Masked>
first_pass_counts first_pass_dispatch(const first_pass_settings<T>& c, const T* p, const T* g,
                                      const T* u, const std::uint8_t* mask, std::size_t size,
                                      add_scratch<T>& s) {
  first_pass_counts counts;
  ::sedloss::detail::dispatch<first_pass_kernel<T, Kind, Masked>>(c, p, g, u, mask, size, s,
                                                                  counts);
  return counts;
}

}  // namespace sedloss::metrics::detail
