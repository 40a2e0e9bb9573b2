#pragma once
/// \file bins.hpp
/// Bin schedules and centres of the soft histograms (paper §3.2): C_j = μ + α_j·b.

#include <cmath>
#include <cstddef>
#include <vector>

#include "sedloss/error.hpp"
#include "sedloss/view.hpp"

namespace sedloss {

/// `log`: α_j = 10^(j·log10(1+α_max)/(m−1)) − 1 (dense near 0; every published SEDNet result).
/// `linear`: α_j = j·α_max/(m−1).
enum class bin_schedule { log, linear };

/// Defaults: log schedule, m = 11 bins, α_max = 5 (α runs from 0 to 5).
struct bin_options {
  bin_schedule schedule = bin_schedule::log;
  int count = 11;
  double alpha_max = 5.0;
};

/// \throws invalid_argument if count < 2 or α_max is not finite and > 0.
inline void check_bin_options(const bin_options& options) {
  SEDLOSS_CHECK(options.count >= 2, "bin_options: 'count' is " << options.count
                                                               << ", need at least 2 bins");
  SEDLOSS_CHECK(std::isfinite(options.alpha_max) && options.alpha_max > 0.0,
                "bin_options: 'alpha_max' is " << options.alpha_max << ", need a finite value > 0");
}

/// α_0..α_{m−1} of the schedule (α_0 = 0, α_{m−1} = α_max up to rounding).
inline std::vector<double> bin_coefficients(const bin_options& options) {
  check_bin_options(options);
  const auto m = static_cast<std::size_t>(options.count);
  std::vector<double> alpha(m);
  const double last = static_cast<double>(m - 1);
  const double top = std::log10(1.0 + options.alpha_max);
  for (std::size_t j = 0; j < m; ++j) {
    const double u = static_cast<double>(j) / last;
    alpha[j] = options.schedule == bin_schedule::log ? std::pow(10.0, u * top) - 1.0
                                                     : u * options.alpha_max;
  }
  return alpha;
}

/// centres[j] = mean + alpha[j]·std.
inline void bin_centres(span<const double> alpha, double mean, double std, span<double> centres) {
  SEDLOSS_CHECK(centres.size() == alpha.size(), "bin_centres: argument 'centres' has "
                                                    << centres.size() << " elements, 'alpha' has "
                                                    << alpha.size());
  for (std::size_t j = 0; j < alpha.size(); ++j) centres[j] = mean + alpha[j] * std;
}

/// VJP of bin_centres: ∂L/∂μ = Σ_j ∂L/∂C_j, ∂L/∂b = Σ_j α_j ∂L/∂C_j.
struct centre_gradient {
  double d_loss_d_mean = 0.0;
  double d_loss_d_std = 0.0;
};

inline centre_gradient bin_centres_backward(span<const double> alpha,
                                            span<const double> grad_centres) {
  SEDLOSS_CHECK(grad_centres.size() == alpha.size(),
                "bin_centres_backward: argument 'grad_centres' has "
                    << grad_centres.size() << " elements, 'alpha' has " << alpha.size());
  centre_gradient g;
  for (std::size_t j = 0; j < alpha.size(); ++j) {
    g.d_loss_d_mean += grad_centres[j];
    g.d_loss_d_std += alpha[j] * grad_centres[j];
  }
  return g;
}

}  // namespace sedloss
