#pragma once
/// \file nll.hpp
/// Per-pixel negative log-likelihood of the error under the predicted uncertainty
/// (paper eq. 2; Kendall & Gal, Ilg et al.), with s = log σ:
///   laplace:  ℓ = ε·e^{−s} + s,          ∂ℓ/∂ε = e^{−s},     ∂ℓ/∂s = 1 − ε·e^{−s}
///   gaussian: ℓ = ε²·e^{−2s}/2 + s,      ∂ℓ/∂ε = ε·e^{−2s},  ∂ℓ/∂s = 1 − ε²·e^{−2s}
/// Always evaluated in double: at s = −100, e^{−s} ≈ 2.7e43 overflows float but not double.

#include <cmath>

namespace sedloss {

enum class likelihood { laplace, gaussian };

/// Value and both derivatives of the scalar kernel (ceres-style: one call).
struct nll_value {
  double value = 0.0;
  double d_error = 0.0;
  double d_log_sigma = 0.0;
};

namespace detail {
/// The kernel from a precomputed inv_sigma = e^{−s} (the fused loss batches that exp).
inline nll_value nll_from_inverse_sigma(likelihood kind, double error, double log_sigma,
                                        double inv_sigma) noexcept {
  if (kind == likelihood::laplace) {
    const double scaled = error * inv_sigma;
    return {scaled + log_sigma, inv_sigma, 1.0 - scaled};
  }
  const double inv_var = inv_sigma * inv_sigma;
  const double scaled = error * error * inv_var;
  return {0.5 * scaled + log_sigma, error * inv_var, 1.0 - scaled};
}
}  // namespace detail

/// ℓ(ε, s) and its derivatives; `error` = ε ≥ 0, `log_sigma` = s.
inline nll_value nll(likelihood kind, double error, double log_sigma) noexcept {
  return detail::nll_from_inverse_sigma(kind, error, log_sigma, std::exp(-log_sigma));
}

}  // namespace sedloss
