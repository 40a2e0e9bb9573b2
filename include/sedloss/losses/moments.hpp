#pragma once
/// \file moments.hpp
/// Mean and unbiased standard deviation of the errors (paper §3.2), with their
/// vector–Jacobian product. Two deterministic passes, accumulated in double.

#include <cmath>
#include <cstddef>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/error.hpp"
#include "sedloss/view.hpp"

namespace sedloss {

/// count n, mean μ = Σx/n and unbiased std b = sqrt(Σ(x−μ)²/(n−1)).
/// Defined degenerate values: n = 0 → μ = b = 0; n = 1 → b = 0.
struct moments {
  std::size_t count = 0;
  double mean = 0.0;
  double std = 0.0;
};

/// Moments of the elements of `x` where `mask` is nonzero (all elements when `mask` is empty).
/// \throws invalid_argument if sizes differ or x holds NaN/Inf (first index named).
template <class Scalar>
moments compute_moments(span<const Scalar> x, mask_view mask = {}, int threads = 0) {
  detail::check_size("compute_moments", "mask", mask.size(), "x", x.size(), /*optional=*/true);
  const std::size_t bad = detail::first_non_finite(x.data(), 0, x.size());
  SEDLOSS_CHECK(bad == x.size(), "compute_moments: argument 'x' is not finite at index " << bad);
  const detail::block_partition blocks = detail::partition_blocks(x.size());
  std::vector<double> partials(2 * blocks.count);
  auto no_workspace = [] { return 0; };
  detail::for_each_block(blocks, threads, no_workspace, [&](std::size_t b, int) {
    double count = 0.0, sum = 0.0;
    for (std::size_t i = blocks.begin(b); i < blocks.end(b); ++i)
      if (mask.empty() || mask[i]) {
        count += 1.0;
        sum += static_cast<double>(x[i]);
      }
    partials[2 * b] = count;
    partials[2 * b + 1] = sum;
  });
  double totals[2];
  detail::sum_partials(partials, blocks.count, 2, totals);
  moments result;
  result.count = static_cast<std::size_t>(totals[0]);
  if (result.count == 0) return result;
  result.mean = totals[1] / totals[0];
  if (result.count < 2) return result;
  detail::for_each_block(blocks, threads, no_workspace, [&](std::size_t b, int) {
    double sum = 0.0;
    for (std::size_t i = blocks.begin(b); i < blocks.end(b); ++i)
      if (mask.empty() || mask[i]) {
        const double d = static_cast<double>(x[i]) - result.mean;
        sum += d * d;
      }
    partials[b] = sum;
  });
  double squares;
  detail::sum_partials(partials, blocks.count, 1, &squares);
  result.std = std::sqrt(squares / (totals[0] - 1.0));
  return result;
}

/// Coefficients of the moments' VJP: ∂L/∂x_i = a + c·(x_i − μ) for every counted x_i, with
/// a = (∂L/∂μ)/n and c = (∂L/∂b)/((n−1)·b). Defined: c = 0 when b = 0 (or n < 2), i.e. no
/// gradient through a zero std; a = 0 when n = 0.
struct moments_vjp {
  double constant = 0.0;
  double slope = 0.0;
};

inline moments_vjp moments_vjp_coefficients(const moments& m, double d_loss_d_mean,
                                            double d_loss_d_std) noexcept {
  moments_vjp v;
  if (m.count == 0) return v;
  const double n = static_cast<double>(m.count);
  v.constant = d_loss_d_mean / n;
  if (m.count >= 2 && m.std > 0.0) v.slope = d_loss_d_std / ((n - 1.0) * m.std);
  return v;
}

/// Backward of compute_moments: grad_x[i] = (∂L/∂μ)/n + (∂L/∂b)(x_i − μ)/((n−1)b) for masked-in
/// elements, 0 elsewhere (written, not accumulated). `m` must come from compute_moments(x, mask).
template <class Scalar>
void moments_backward(span<const Scalar> x, const moments& m, double d_loss_d_mean,
                      double d_loss_d_std, span<Scalar> grad_x, mask_view mask = {}) {
  detail::check_size("moments_backward", "grad_x", grad_x.size(), "x", x.size());
  detail::check_size("moments_backward", "mask", mask.size(), "x", x.size(), /*optional=*/true);
  const moments_vjp v = moments_vjp_coefficients(m, d_loss_d_mean, d_loss_d_std);
  for (std::size_t i = 0; i < x.size(); ++i)
    grad_x[i] =
        (mask.empty() || mask[i])
            ? detail::saturate<Scalar>(v.constant + v.slope * (static_cast<double>(x[i]) - m.mean))
            : Scalar(0);
}

}  // namespace sedloss
