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

/// Defaults: log schedule, m = 11 bins, α_max = 5 (α runs from 0 to 5), exact centres.
struct bin_options {
  bin_schedule schedule = bin_schedule::log;
  int count = 11;
  double alpha_max = 5.0;
  /// true: reproduce the reference PyTorch code's float32 centres. The reference builds α with
  /// torch.logspace / torch.linspace at their default dtype float32, and `μ + α·b` then stays
  /// float32 even for float64 inputs (a 1-d float32 tensor wins type promotion over the 0-d
  /// float64 μ and b); only (C_j − x)² is promoted back. With this flag α_j is computed as
  /// torch 1.13 (CPU) computes it in float32 (see float32_bin_coefficients) and
  /// C_j = fl32(fl32(μ) + fl32(α_j·fl32(b))); the gradient uses the same α_j (∂C_j/∂μ = 1,
  /// ∂C_j/∂b = α_j) and everything else stays double. Left false, the core evaluates the
  /// formulas exactly; the difference is ~1e-10 relative in the loss and up to ~1e-5 relative
  /// in single gradient elements.
  bool float32_centres = false;
};

/// \throws invalid_argument if count < 2 or α_max is not finite and > 0.
inline void check_bin_options(const bin_options& options) {
  SEDLOSS_CHECK(options.count >= 2,
                "bin_options: 'count' is " << options.count << ", need at least 2 bins");
  SEDLOSS_CHECK(std::isfinite(options.alpha_max) && options.alpha_max > 0.0,
                "bin_options: 'alpha_max' is " << options.alpha_max << ", need a finite value > 0");
}

/// α_j as torch 1.13 on CPU (AVX2 kernels) computes them in float32, the way the reference
/// builds them: `torch.logspace(0, log(1+α_max)/log(10), m) − 1` and `torch.linspace(0, α_max, m)`.
/// Both fill the first m/2 elements from the start and the rest from the end:
///   logspace: exponent in double from the float32 end point, e = j·Δ or end − (m−1−j)·Δ with
///     Δ = end/(m−1), value fl32(10^e), then the float32 subtraction of 1;
///   linspace: float32 step Δ = fl32(α_max)/(m−1); scalar elements fma(Δ, j, 0) or
///     fma(−Δ, m−1−j, α_max) (the kernel is compiled with FMA contraction); elements in runs
///     of 16 take two 8-lane vectors, each from its first element b as b + fl32(k·Δ), k < 8.
/// Matches torch 1.13.1 bit for bit for m = 2..64 (tests/losses/test_float32_centres.cpp,
/// tests/torch/test_sed_loss.cpp); the linspace run structure is that of the AVX2 kernels.
inline std::vector<double> float32_bin_coefficients(const bin_options& options) {
  check_bin_options(options);
  const int m = options.count;
  const int halfway = m / 2;
  std::vector<double> alpha(static_cast<std::size_t>(m));
  if (options.schedule == bin_schedule::log) {
    const double end = static_cast<float>(std::log(1.0 + options.alpha_max) / std::log(10.0));
    const double step = end / static_cast<double>(m - 1);
    for (int j = 0; j < m; ++j) {
      // volatile: the product must round before the subtraction, as in torch (no FMA).
      const volatile double offset = step * static_cast<double>(j < halfway ? j : m - 1 - j);
      const double exponent = j < halfway ? offset : end - offset;
      const float value = static_cast<float>(std::pow(10.0, exponent));
      alpha[static_cast<std::size_t>(j)] = value - 1.0f;
    }
    return alpha;
  }
  const float end = static_cast<float>(options.alpha_max);
  const float step = end / static_cast<float>(m - 1);
  auto scalar_element = [&](int j) {
    return j < halfway ? std::fma(step, static_cast<float>(j), 0.0f)
                       : std::fma(-step, static_cast<float>(m - 1 - j), end);
  };
  constexpr int lanes = 8;
  int j = 0;
  for (; j + 2 * lanes <= m; j += 2 * lanes)
    for (int first = j; first < j + 2 * lanes; first += lanes) {
      const float base = scalar_element(first);
      for (int k = 0; k < lanes; ++k) {
        // k·Δ rounds on its own: exact in double, then rounded to float (no FMA can fuse it).
        const float product = static_cast<float>(static_cast<double>(k) * step);
        alpha[static_cast<std::size_t>(first + k)] = base + product;
      }
    }
  for (; j < m; ++j) alpha[static_cast<std::size_t>(j)] = scalar_element(j);
  return alpha;
}

/// α_0..α_{m−1} of the schedule (α_0 = 0, α_{m−1} = α_max up to rounding); with
/// options.float32_centres, float32_bin_coefficients(options).
inline std::vector<double> bin_coefficients(const bin_options& options) {
  check_bin_options(options);
  if (options.float32_centres) return float32_bin_coefficients(options);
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

/// centres[j] = mean + alpha[j]·std; with `float32_centres` (bin_options::float32_centres)
/// fl32(fl32(mean) + fl32(fl32(alpha[j])·fl32(std))), as torch's float32 ops compute it.
inline void bin_centres(span<const double> alpha, double mean, double std, span<double> centres,
                        bool float32_centres = false) {
  detail::check_size("bin_centres", "centres", centres.size(), "alpha", alpha.size());
  if (!float32_centres) {
    for (std::size_t j = 0; j < alpha.size(); ++j) centres[j] = mean + alpha[j] * std;
    return;
  }
  const float mean32 = static_cast<float>(mean), std32 = static_cast<float>(std);
  for (std::size_t j = 0; j < alpha.size(); ++j) {
    // Two float roundings (torch's mul, then add): the product rounds on its own, exactly as
    // the double product of two floats rounded to float, so no FMA can fuse it with the sum.
    const float product =
        static_cast<float>(static_cast<double>(static_cast<float>(alpha[j])) * std32);
    centres[j] = mean32 + product;
  }
}

/// VJP of bin_centres: ∂L/∂μ = Σ_j ∂L/∂C_j, ∂L/∂b = Σ_j α_j ∂L/∂C_j.
struct centre_gradient {
  double d_loss_d_mean = 0.0;
  double d_loss_d_std = 0.0;
};

inline centre_gradient bin_centres_backward(span<const double> alpha,
                                            span<const double> grad_centres) {
  detail::check_size("bin_centres_backward", "grad_centres", grad_centres.size(), "alpha",
                     alpha.size());
  centre_gradient g;
  for (std::size_t j = 0; j < alpha.size(); ++j) {
    g.d_loss_d_mean += grad_centres[j];
    g.d_loss_d_std += alpha[j] * grad_centres[j];
  }
  return g;
}

}  // namespace sedloss
