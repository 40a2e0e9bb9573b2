#pragma once
/// \file soft_histogram.hpp
/// Differentiable soft histogram (paper eq. 4–5):
///   w_ij = λ1·exp(−(C_j − x_i)²/λ2),  p_ij = softmax_j(w_ij),  H_j = (1/n) Σ_i p_ij.
/// H sums to 1 and, since w ∈ [0, λ1], every bin gets at least 1/(m·e^λ1) from each sample.

#include <cmath>
#include <cstddef>
#include <limits>
#include <type_traits>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/fused_kernels.hpp"
#include "sedloss/error.hpp"
#include "sedloss/view.hpp"

namespace sedloss {

/// Reference values λ1 = 10 (weight scale) and λ2 = 5 (kernel width).
struct soft_histogram_options {
  double lambda1 = 10.0;
  double lambda2 = 5.0;
};

/// \throws invalid_argument unless λ1 is finite and λ2 is finite and > 0.
inline void check_soft_histogram_options(const soft_histogram_options& options) {
  SEDLOSS_CHECK(std::isfinite(options.lambda1),
                "soft_histogram_options: 'lambda1' is " << options.lambda1 << ", need finite");
  SEDLOSS_CHECK(
      std::isfinite(options.lambda2) && options.lambda2 > 0.0,
      "soft_histogram_options: 'lambda2' is " << options.lambda2 << ", need a finite value > 0");
}

/// The range of the options for inputs of type Scalar (docs/limits.md): |λ1| ≤ max/log2 e and
/// λ2 in [min, max] of Scalar (min: the smallest normal number), so that λ1·log2 e, λ2 and
/// q = √(log2 e/λ2) of the kernels are finite normal numbers, and their slope
/// 2|λ1|/√(λ2·log2 e) finite in double. A float option outside float's range would otherwise
/// turn the float kernels' constants into 0 or ∞ and the gradients into NaN.
/// \throws invalid_argument naming the option; `function` starts the message.
template <class Scalar>
void check_soft_histogram_range(const soft_histogram_options& options, const char* function) {
  using limits = std::numeric_limits<Scalar>;
  constexpr double log2e = 1.4426950408889634;
  const char* type = std::is_same_v<Scalar, float> ? "float" : "double";
  const double lambda1_max = static_cast<double>(limits::max()) / log2e;
  const double lambda2_min = static_cast<double>(limits::min());
  const double lambda2_max = static_cast<double>(limits::max());
  SEDLOSS_CHECK(std::fabs(options.lambda1) <= lambda1_max,
                function << ": option 'lambda1' is " << options.lambda1
                         << ", need |lambda1| <= " << lambda1_max << " for " << type << " inputs");
  SEDLOSS_CHECK(options.lambda2 >= lambda2_min && options.lambda2 <= lambda2_max,
                function << ": option 'lambda2' is " << options.lambda2 << ", need " << lambda2_min
                         << " <= lambda2 <= " << lambda2_max << " for " << type << " inputs");
  const double slope = 2.0 * std::fabs(options.lambda1) / std::sqrt(options.lambda2 * log2e);
  SEDLOSS_CHECK(std::isfinite(slope), function << ": options 'lambda1' = " << options.lambda1
                                               << " and 'lambda2' = " << options.lambda2
                                               << " make the kernel slope "
                                                  "2|lambda1|/sqrt(lambda2 log2 e) overflow");
}

namespace detail {

template <class Scalar>
void check_histogram_arguments(const char* function, span<const Scalar> x,
                               span<const double> centres, const soft_histogram_options& options,
                               mask_view mask) {
  check_soft_histogram_options(options);
  check_soft_histogram_range<Scalar>(options, function);
  SEDLOSS_CHECK(centres.size() >= 2, function << ": argument 'centres' has " << centres.size()
                                              << " elements, need at least 2");
  const std::size_t bad_centre = first_non_finite(centres.data(), 0, centres.size());
  SEDLOSS_CHECK(bad_centre == centres.size(),
                function << ": argument 'centres' is not finite at index " << bad_centre);
  SEDLOSS_CHECK(
      mask.empty() || mask.size() == x.size(),
      function << ": argument 'mask' has " << mask.size() << " elements, 'x' has " << x.size());
  const std::size_t bad = first_non_finite(x.data(), 0, x.size());
  SEDLOSS_CHECK(bad == x.size(), function << ": argument 'x' is not finite at index " << bad);
}

/// Calls tile(values, indices, cnt) for consecutive tiles of the masked-in samples of one block.
template <class Scalar, class Tile>
void for_each_tile(span<const Scalar> x, mask_view mask, std::size_t begin, std::size_t end,
                   Tile tile) {
  double values[tile_size];
  std::size_t indices[tile_size];
  std::size_t cnt = 0;
  for (std::size_t i = begin; i < end; ++i) {
    if (!mask.empty() && !mask[i]) continue;
    values[cnt] = static_cast<double>(x[i]);
    indices[cnt++] = i;
    if (cnt == tile_size) {
      tile(values, indices, cnt);
      cnt = 0;
    }
  }
  if (cnt > 0) tile(values, indices, cnt);
}

}  // namespace detail

/// Forward. `hist` (m = centres.size() values) receives H; samples are the elements of `x`
/// where `mask` is nonzero (all when empty). Defined: no sample → H = 0 in every bin.
/// \throws invalid_argument on size mismatch, m < 2, λ2 ≤ 0, options outside the range of
/// Scalar (check_soft_histogram_range) or non-finite x / centres.
template <class Scalar>
void soft_histogram(span<const Scalar> x, span<const double> centres,
                    const soft_histogram_options& options, span<double> hist, mask_view mask = {},
                    int threads = 0) {
  detail::check_histogram_arguments("soft_histogram", x, centres, options, mask);
  const std::size_t m = centres.size();
  detail::check_size("soft_histogram", "hist", hist.size(), "centres", m);
  const detail::block_partition blocks = detail::partition_blocks(x.size());
  const std::size_t width = m + 1;  // bins, then the sample count
  std::vector<double> partials(width * blocks.count);
  detail::with_kernel_precision<Scalar>(options.lambda1, [&](auto precision) {
    using K = decltype(precision);
    const detail::histogram_kernel<K> kernel(centres.data(), m, options.lambda1, options.lambda2);
    detail::for_each_block(
        blocks, threads, [m] { return detail::tile_workspace<K>(m); },
        [&](std::size_t b, detail::tile_workspace<K>& ws) {
          double* out = partials.data() + b * width;
          detail::for_each_tile(x, mask, blocks.begin(b), blocks.end(b),
                                [&](const double* values, const std::size_t*, std::size_t cnt) {
                                  detail::soft_histogram_tile(kernel, values, nullptr, cnt, ws,
                                                              out);
                                  out[m] += static_cast<double>(cnt);
                                });
        });
  });
  std::vector<double> totals(width);
  detail::sum_partials(partials, blocks.count, width, totals.data());
  const double n = totals[m];
  for (std::size_t j = 0; j < m; ++j) hist[j] = n > 0.0 ? totals[j] / n : 0.0;
}

/// Backward (VJP) from grad_hist = ∂L/∂H (m values). Optional outputs (empty = skip):
/// grad_x (n values, written; 0 where masked out; saturated at ±max of Scalar) and grad_centres
/// (m values, written).
template <class Scalar>
void soft_histogram_backward(span<const Scalar> x, span<const double> centres,
                             const soft_histogram_options& options, span<const double> grad_hist,
                             span<Scalar> grad_x, span<double> grad_centres, mask_view mask = {},
                             int threads = 0) {
  detail::check_histogram_arguments("soft_histogram_backward", x, centres, options, mask);
  const std::size_t m = centres.size();
  constexpr const char* f = "soft_histogram_backward";
  detail::check_size(f, "grad_hist", grad_hist.size(), "centres", m);
  detail::check_size(f, "grad_x", grad_x.size(), "x", x.size(), /*optional=*/true);
  detail::check_size(f, "grad_centres", grad_centres.size(), "centres", m, /*optional=*/true);
  std::size_t n = 0;
  if (mask.empty()) {
    n = x.size();
  } else {
    for (std::uint8_t v : mask) n += v != 0;
  }
  for (auto& g : grad_x) g = Scalar(0);
  for (auto& g : grad_centres) g = 0.0;
  if (n == 0 || (grad_x.empty() && grad_centres.empty())) return;
  std::vector<double> g(m);
  for (std::size_t j = 0; j < m; ++j) g[j] = grad_hist[j] / static_cast<double>(n);
  const detail::block_partition blocks = detail::partition_blocks(x.size());
  std::vector<double> partials(m * blocks.count);
  double unit = 1.0;  // g in units of a power of two that keeps the kernels finite
  detail::with_kernel_precision<Scalar>(options.lambda1, [&](auto precision) {
    using K = decltype(precision);
    const detail::histogram_kernel<K> kernel(centres.data(), m, options.lambda1, options.lambda2);
    unit = detail::histogram_gradient_unit(g.data(), m, static_cast<double>(kernel.slope));
    for (double& v : g) v /= unit;
    const std::vector<K> grad = detail::centred_gradient<K>(g.data(), m);
    detail::for_each_block(
        blocks, threads, [m] { return detail::tile_workspace<K>(m); },
        [&](std::size_t b, detail::tile_workspace<K>& ws) {
          double* out = partials.data() + b * m;
          double grad_tile[detail::tile_size];
          detail::for_each_tile(
              x, mask, blocks.begin(b), blocks.end(b),
              [&](const double* values, const std::size_t* idx, std::size_t cnt) {
                detail::soft_histogram_tile_backward(kernel, grad.data(), values, nullptr, cnt, ws,
                                                     grad_tile, out);
                if (!grad_x.empty())
                  for (std::size_t t = 0; t < cnt; ++t)
                    grad_x[idx[t]] = detail::saturate<Scalar>(grad_tile[t] * unit);
              });
        });
  });
  if (!grad_centres.empty()) {
    detail::sum_partials(partials, blocks.count, m, grad_centres.data());
    for (double& c : grad_centres) c *= unit;
  }
}

}  // namespace sedloss
