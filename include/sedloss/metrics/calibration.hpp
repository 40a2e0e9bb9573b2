#pragma once
/// \file calibration.hpp
/// Calibration of a Laplace uncertainty σ (definitions in tools/README.md, "Calibration").
///
/// If ε = |d̂ − d| follows |Laplace(0, σ)|, then P(ε ≤ q·σ) = 1 − e^(−q), so the central
/// interval of probability p is ε ≤ −ln(1 − p)·σ. Over the valid pixels:
///   coverage(p)        = #{ε ≤ −ln(1 − p)·σ} / n,   p = 0.05, 0.10, …, 0.95
///   calibration error  = mean over those 19 p of |coverage(p) − p|
///   NLL                = mean of ε/σ + ln(2σ)       (paper eq. 2 keeps s = ln σ and drops ln 2)
///   normalised AUC     = AUC Est. / EPE              (factors the accuracy out of the AUC)
/// and the reference's "S vs. Prediction" reading: for k = 1, 2, 3, 4, 8, 16, 32, 64 the
/// fraction of pixels with ε ≤ k·σ and their mean ε. Products and comparisons are in double.
///
/// calibration_sums holds what these need as running sums (counts and Σε per cell between
/// consecutive multipliers, Σ NLL), so that accumulators in either mode merge and serialise it
/// exactly. A pixel with σ = 0 has an infinite NLL (counted, the NLL is then +inf).

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <utility>
#include <vector>

#include "sedloss/detail/config.hpp"

namespace sedloss::metrics {

/// The interval probabilities p of the coverage (0.05, 0.10, …, 0.95).
constexpr int calibration_levels = 19;
/// The k of the reference's "S vs. Prediction" table (ε ≤ k·σ).
constexpr std::array<double, 8> sigma_multiples{1, 2, 3, 4, 8, 16, 32, 64};

namespace detail {
/// Every multiplier q of a comparison ε ≤ q·σ, ascending: −ln(1 − p) for the 19 levels and the
/// 8 sigma_multiples (no two equal).
inline const std::array<double, calibration_levels + sigma_multiples.size()>&
calibration_multipliers() {
  static const auto table = [] {
    std::array<double, calibration_levels + sigma_multiples.size()> q{};
    std::size_t k = 0;
    for (int j = 1; j <= calibration_levels; ++j) q[k++] = -std::log1p(-0.05 * j);
    for (double m : sigma_multiples) q[k++] = m;
    std::sort(q.begin(), q.end());
    return q;
  }();
  return table;
}
inline std::size_t multiplier_index(double q) {
  const auto& t = calibration_multipliers();
  for (std::size_t i = 0; i < t.size(); ++i)
    if (t[i] == q) return i;
  return t.size();
}
}  // namespace detail

/// Running sums of the calibration readings (see the file comment); merge() adds.
struct calibration_sums {
  static constexpr std::size_t multipliers = calibration_levels + sigma_multiples.size();
  /// cell c holds the pixels with exactly c multipliers q for which ε > q·σ
  std::array<std::uint64_t, multipliers + 1> count{};
  std::array<double, multipliers + 1> sum_error{};  ///< Σε per cell
  double sum_nll = 0.0;                             ///< Σ (ε/σ + ln 2σ) over σ > 0
  std::uint64_t zero_sigma = 0;                     ///< pixels with σ = 0 (NLL +inf)

  /// The cell of a pixel, #{i : ε > q_i·σ}, counted over every multiplier: the comparisons
  /// are independent, so the work of successive pixels overlaps, and over an array it
  /// vectorises (a binary search chains its steps' loads, multiplies and compares: ~50 cycles
  /// of latency a pixel).
  static std::size_t cell_of(double error, double sigma, const double* q) {
    std::size_t cell = 0;
    for (std::size_t k = 0; k < multipliers; ++k) cell += error > q[k] * sigma ? 1 : 0;
    return cell;
  }
  /// cell_of() with the multipliers two at a time in vector registers (GCC/Clang vector
  /// extensions; plain SSE2 on x86-64): the same products and comparisons, a third of the time
  /// of the scalar loop, which compilers do not vectorise over the multipliers.
  static std::size_t cell_of(double error, double sigma) {
#if defined(__GNUC__)
    using pair = double __attribute__((vector_size(16)));
    using mask = std::int64_t __attribute__((vector_size(16)));
    // the multipliers and one +inf (never counted: ε > +inf·σ is false, also for σ = 0)
    static const std::array<pair, (multipliers + 2) / 2> q = [] {
      std::array<double, 2 * ((multipliers + 2) / 2)> padded{};
      padded.fill(std::numeric_limits<double>::infinity());
      const auto& m = detail::calibration_multipliers();
      std::copy(m.begin(), m.end(), padded.begin());
      std::array<pair, (multipliers + 2) / 2> out{};
      for (std::size_t k = 0; k < out.size(); ++k) out[k] = pair{padded[2 * k], padded[2 * k + 1]};
      return out;
    }();
    const pair e = {error, error}, s = {sigma, sigma};
    mask count = {0, 0};
    for (const pair& qk : q) count += e > qk * s;  // a true comparison is −1
    return static_cast<std::size_t>(-(count[0] + count[1]));
#else
    return cell_of(error, sigma, detail::calibration_multipliers().data());
#endif
  }
  /// cell_of() of n pixels into `cell`, one multiplier at a time over the array, so that the
  /// loop over the pixels vectorises (inlined into the accumulator's dispatched first pass).
  template <class T>
  SEDLOSS_ALWAYS_INLINE static void cells_of(const T* error, const T* sigma, std::size_t n,
                                             const double* q, std::uint32_t* cell) {
    for (std::size_t i = 0; i < n; ++i) cell[i] = 0;
    for (std::size_t k = 0; k < multipliers; ++k)
      for (std::size_t i = 0; i < n; ++i)
        cell[i] += static_cast<double>(error[i]) > q[k] * static_cast<double>(sigma[i]) ? 1u : 0u;
  }
  void add(double error, double sigma) { add_to_cell(cell_of(error, sigma), error, sigma); }
  /// add() for a pixel whose cell_of() is known.
  void add_to_cell(std::size_t cell, double error, double sigma) {
    count[cell] += 1;
    sum_error[cell] += error;
    if (sigma > 0.0)
      sum_nll += error / sigma + std::log(2.0 * sigma);
    else
      zero_sigma += 1;
  }
  void merge(const calibration_sums& o) {
    for (std::size_t c = 0; c <= multipliers; ++c) {
      count[c] += o.count[c];
      sum_error[c] += o.sum_error[c];
    }
    sum_nll += o.sum_nll;
    zero_sigma += o.zero_sigma;
  }
  std::uint64_t total() const {
    std::uint64_t n = 0;
    for (std::uint64_t c : count) n += c;
    return n;
  }
  /// (#, Σε) of the pixels with ε ≤ q·σ, for q one of the multipliers.
  std::pair<std::uint64_t, double> within(double q) const {
    const std::size_t j = detail::multiplier_index(q);
    std::uint64_t n = 0;
    double s = 0.0;
    // ε ≤ q_j·σ ⇔ ε ≤ q_i·σ for every i ≥ j ⇔ the pixel's cell is ≤ j
    for (std::size_t c = 0; c <= j && c <= multipliers; ++c) {
      n += count[c];
      s += sum_error[c];
    }
    return {n, s};
  }
};

/// The calibration readings of a set of pixels (NaN without σ or without pixels).
struct calibration_result {
  std::vector<double> levels;    ///< p = 0.05 … 0.95
  std::vector<double> coverage;  ///< fraction with ε ≤ −ln(1 − p)·σ, per level
  double calibration_error = std::numeric_limits<double>::quiet_NaN();  ///< mean |coverage − p|
  double nll = std::numeric_limits<double>::quiet_NaN();  ///< mean ε/σ + ln 2σ (+inf if σ = 0)
  double normalised_auc = std::numeric_limits<double>::quiet_NaN();  ///< AUC Est. / EPE
  std::vector<double> multiples;        ///< k of "S vs. Prediction" (1, 2, 3, 4, 8, 16, 32, 64)
  std::vector<double> within_fraction;  ///< fraction with ε ≤ k·σ
  std::vector<double> within_epe;       ///< mean ε over them (NaN if none)
};

/// The readings from running sums; `auc_est` and `epe` give the normalised AUC.
inline calibration_result finish_calibration(const calibration_sums& s, double auc_est,
                                             double epe) {
  calibration_result c;
  const std::uint64_t n = s.total();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double nd = static_cast<double>(n);
  double err = 0.0;
  for (int j = 1; j <= calibration_levels; ++j) {
    const double p = 0.05 * j;
    c.levels.push_back(p);
    const double cov = n ? static_cast<double>(s.within(-std::log1p(-p)).first) / nd : nan;
    c.coverage.push_back(cov);
    err += std::fabs(cov - p);
  }
  for (double k : sigma_multiples) {
    const auto [m, sum] = s.within(k);
    c.multiples.push_back(k);
    c.within_fraction.push_back(n ? static_cast<double>(m) / nd : nan);
    c.within_epe.push_back(m ? sum / static_cast<double>(m) : nan);
  }
  if (n == 0) return c;
  c.calibration_error = err / calibration_levels;
  c.nll = s.zero_sigma ? std::numeric_limits<double>::infinity() : s.sum_nll / nd;
  c.normalised_auc = epe > 0.0 ? auc_est / epe : nan;
  return c;
}

}  // namespace sedloss::metrics
