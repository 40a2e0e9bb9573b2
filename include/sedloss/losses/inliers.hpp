#pragma once
/// \file inliers.hpp
/// Inlier rules for the likelihood term (paper §4.3 and supplement). The rule is a comparison:
/// no gradient flows through it.

#include <cmath>
#include <cstddef>

#include "sedloss/error.hpp"

namespace sedloss {

/// none: every valid pixel; fixed: ε < k ("hard", paper EPE < 5);
/// adaptive: |ε − μ| < k·b (reference "soft", two-sided, the default);
/// adaptive_one_sided: ε < μ + k·b (the paper's wording).
enum class inlier_rule { none, fixed, adaptive, adaptive_one_sided };

/// Default: adaptive two-sided with k = 3 (the reference).
struct inlier_options {
  inlier_rule rule = inlier_rule::adaptive;
  double k = 3.0;
};

/// \throws invalid_argument unless k is finite and > 0 (for every rule but none).
inline void check_inlier_options(const inlier_options& options) {
  SEDLOSS_CHECK(options.rule == inlier_rule::none || (std::isfinite(options.k) && options.k > 0.0),
                "inlier_options: 'k' is " << options.k << ", need a finite value > 0");
}

/// Whether a pixel with error ε takes part in the likelihood term, given the error moments.
/// Note: with b = 0 the adaptive rules (strict comparisons) admit no pixel.
inline bool is_inlier(const inlier_options& options, double error, double mean,
                      double std) noexcept {
  switch (options.rule) {
    case inlier_rule::none:
      return true;
    case inlier_rule::fixed:
      return error < options.k;
    case inlier_rule::adaptive:
      return std::fabs(error - mean) < options.k * std;
    case inlier_rule::adaptive_one_sided:
      return error < mean + options.k * std;
  }
  return true;
}

namespace detail {
/// inlier[t] = is_inlier(error[t]) ? 1 : 0 for t < count, the rule chosen once (vectorises).
inline void inlier_flags(const inlier_options& options, double mean, double std,
                         const double* __restrict error, std::size_t count,
                         double* __restrict inlier) noexcept {
  const double k = options.k, band = options.k * std, upper = mean + options.k * std;
  switch (options.rule) {
    case inlier_rule::none:
      for (std::size_t t = 0; t < count; ++t) inlier[t] = 1.0;
      return;
    case inlier_rule::fixed:
      for (std::size_t t = 0; t < count; ++t) inlier[t] = error[t] < k ? 1.0 : 0.0;
      return;
    case inlier_rule::adaptive:
      for (std::size_t t = 0; t < count; ++t) {
        const double distance = std::fabs(error[t] - mean);
        inlier[t] = distance < band ? 1.0 : 0.0;
      }
      return;
    case inlier_rule::adaptive_one_sided:
      for (std::size_t t = 0; t < count; ++t) inlier[t] = error[t] < upper ? 1.0 : 0.0;
      return;
  }
}
}  // namespace detail

}  // namespace sedloss
