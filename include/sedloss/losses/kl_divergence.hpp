#pragma once
/// \file kl_divergence.hpp
/// Discrete KL divergence between two histograms (paper eq. 6; the error histogram is the
/// reference distribution p, the uncertainty histogram is q):
///   KL(p ‖ q) = Σ_j p_j (log p_j − log q_j).

#include <cmath>
#include <cstddef>

#include "sedloss/error.hpp"
#include "sedloss/view.hpp"

namespace sedloss {

/// Value and optional gradients (empty span = skip; written, not accumulated):
///   ∂KL/∂p_j = log p_j − log q_j + 1,  ∂KL/∂q_j = −p_j/q_j.
/// Defined: a bin with p_j = 0 contributes 0 and ∂KL/∂p_j = 0 (as torch's xlogy convention).
/// \throws invalid_argument on size mismatch, negative or non-finite entries, or q_j = 0 < p_j.
inline double kl_divergence(span<const double> p, span<const double> q, span<double> grad_p = {},
                            span<double> grad_q = {}) {
  const std::size_t m = p.size();
  detail::check_size("kl_divergence", "q", q.size(), "p", m);
  detail::check_size("kl_divergence", "grad_p", grad_p.size(), "p", m, /*optional=*/true);
  detail::check_size("kl_divergence", "grad_q", grad_q.size(), "q", m, /*optional=*/true);
  double value = 0.0;
  for (std::size_t j = 0; j < m; ++j) {
    SEDLOSS_CHECK(std::isfinite(p[j]) && p[j] >= 0.0,
                  "kl_divergence: argument 'p' is " << p[j] << " at index " << j);
    SEDLOSS_CHECK(std::isfinite(q[j]) && q[j] >= 0.0,
                  "kl_divergence: argument 'q' is " << q[j] << " at index " << j);
    SEDLOSS_CHECK(q[j] > 0.0 || p[j] == 0.0,
                  "kl_divergence: argument 'q' is 0 at index " << j << " where p is " << p[j]);
    if (p[j] > 0.0) {
      const double log_ratio = std::log(p[j]) - std::log(q[j]);
      value += p[j] * log_ratio;
      if (!grad_p.empty()) grad_p[j] = log_ratio + 1.0;
      if (!grad_q.empty()) grad_q[j] = -p[j] / q[j];
    } else {
      if (!grad_p.empty()) grad_p[j] = 0.0;
      if (!grad_q.empty()) grad_q[j] = 0.0;
    }
  }
  return value;
}

}  // namespace sedloss
