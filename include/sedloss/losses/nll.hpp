#pragma once
/// \file nll.hpp
/// Per-pixel negative log-likelihood of the error under the predicted uncertainty
/// (paper eq. 2; Kendall & Gal, Ilg et al.), with s = log σ:
///   laplace:  ℓ = ε·e^{−s} + s,          ∂ℓ/∂ε = e^{−s},     ∂ℓ/∂s = 1 − ε·e^{−s}
///   gaussian: ℓ = ε²·e^{−2s}/2 + s,      ∂ℓ/∂ε = ε·e^{−2s},  ∂ℓ/∂s = 1 − ε²·e^{−2s}
/// Always evaluated in double: at s = −100, e^{−s} ≈ 2.7e43 overflows float but not double.
/// nll_mean: the mean over an array, with its gradients.

#include <cmath>
#include <cstddef>

#include "sedloss/error.hpp"
#include "sedloss/view.hpp"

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

/// mean_i ℓ(ε_i, s_i) over the elements where `mask` is nonzero (all when empty), in double and
/// in index order, with ∂/∂ε_i and ∂/∂s_i of the mean written to grad_error / grad_log_sigma
/// (optional, empty = skip; 0 outside the mask). No element → 0 and zero gradients.
/// \throws invalid_argument on size mismatches.
template <class Scalar>
double nll_mean(likelihood kind, span<const Scalar> error, span<const Scalar> log_sigma,
                mask_view mask = {}, span<Scalar> grad_error = {},
                span<Scalar> grad_log_sigma = {}) {
  constexpr const char* f = "nll_mean";
  const std::size_t size = error.size();
  detail::check_size(f, "log_sigma", log_sigma.size(), "error", size);
  detail::check_size(f, "mask", mask.size(), "error", size, /*optional=*/true);
  detail::check_size(f, "grad_error", grad_error.size(), "error", size, /*optional=*/true);
  detail::check_size(f, "grad_log_sigma", grad_log_sigma.size(), "error", size,
                     /*optional=*/true);
  const auto used = [&](std::size_t i) { return mask.empty() || mask[i] != 0; };
  double n = 0.0;
  for (std::size_t i = 0; i < size; ++i) n += used(i) ? 1.0 : 0.0;
  double sum = 0.0;
  for (std::size_t i = 0; i < size; ++i) {
    nll_value v;
    if (used(i)) {
      v = nll(kind, static_cast<double>(error[i]), static_cast<double>(log_sigma[i]));
      sum += v.value;
    }
    if (!grad_error.empty()) grad_error[i] = static_cast<Scalar>(used(i) ? v.d_error / n : 0.0);
    if (!grad_log_sigma.empty())
      grad_log_sigma[i] = static_cast<Scalar>(used(i) ? v.d_log_sigma / n : 0.0);
  }
  return n > 0.0 ? sum / n : 0.0;
}

}  // namespace sedloss
