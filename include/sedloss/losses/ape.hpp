#pragma once
/// \file ape.hpp
/// The absolute prediction error (APE, paper §4.1) as a loss with its analytic gradient:
///   L = (1/|I|) Σ_{i∈I} |ε_i − σ_i|,   ε_i = |pred_i − gt_i|,  σ_i = e^{s_i},
///   ∂L/∂pred_i = sign(ε_i − σ_i)·sign(pred_i − gt_i)/|I|,   ∂L/∂s_i = −sign(ε_i − σ_i)·σ_i/|I|,
/// over the set I of valid pixels (mask nonzero, or 0 < gt < max_disp), or of their inliers
/// (losses/inliers.hpp, on μ and b of the valid errors). sign(0) = 0: the subgradient 0 where
/// ε = σ and where pred = gt. The metric of the same name is metrics::ape_mean.

#include <cmath>
#include <cstddef>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/sed_loss/moments_pass.hpp"
#include "sedloss/detail/sed_loss/pixels.hpp"
#include "sedloss/error.hpp"
#include "sedloss/losses/inliers.hpp"
#include "sedloss/view.hpp"

namespace sedloss {

/// Options of ape_loss. The default takes every valid pixel.
struct ape_options {
  inlier_options inliers{inlier_rule::none, 3.0};
  double max_disp = 192.0;  ///< validity 0 < gt < max_disp when no mask is given
  int threads = 0;          ///< 0 = OpenMP default; results identical for any value
};

/// Value of ape_loss and the pixels it averaged.
struct ape_result {
  double loss = 0.0;
  std::size_t count = 0;  ///< |I|
};

namespace detail {
inline double sign_of(double x) noexcept { return (x > 0.0 ? 1.0 : 0.0) - (x < 0.0 ? 1.0 : 0.0); }
}  // namespace detail

/// The APE loss of the file comment. Gradients (optional, empty = skip; written for every
/// pixel, 0 outside I) are multiplied by grad_scale and saturated at ±max of Scalar.
/// No pixel in I → loss 0, all gradients 0.
/// \throws invalid_argument on size mismatches, NaN/Inf in pred, gt or log_sigma (first index),
/// an error above sed_loss_max_error, a NaN max_disp or bad inlier options.
template <class Scalar>
ape_result ape_loss(span<const Scalar> pred, span<const Scalar> gt, span<const Scalar> log_sigma,
                    const ape_options& options = {}, span<Scalar> grad_pred = {},
                    span<Scalar> grad_log_sigma = {}, mask_view mask = {},
                    double grad_scale = 1.0) {
  constexpr const char* f = "ape_loss";
  const std::size_t size = pred.size();
  detail::check_pixel_arguments(f, pred, gt, log_sigma, grad_pred, grad_log_sigma, mask,
                                /*log_sigma_optional=*/false, grad_scale);
  check_inlier_options(options.inliers);
  SEDLOSS_CHECK(!std::isnan(options.max_disp), "ape_loss: option 'max_disp' is NaN");
  const detail::pass_inputs<Scalar> in{
      detail::pixel_inputs<Scalar>(pred.data(), gt.data(), log_sigma.data(),
                                   mask.empty() ? nullptr : mask.data(), options.max_disp),
      detail::partition_blocks(size), options.threads, nullptr, f};
  const detail::error_moments_result moments =
      detail::error_moments_pass(in, detail::moments_max_error);
  const detail::block_partition& blocks = in.blocks;
  constexpr std::size_t N = detail::tile_size;

  // Per tile: the members of I (valid and inlier), ε and σ.
  struct tile_values {
    double valid[N], error[N], member[N], sigma[N];
  };
  auto load = [&](std::size_t start, std::size_t len, tile_values& v) {
    detail::valid_errors(in.pixels, start, len, v.valid, v.error);
    detail::inlier_flags(options.inliers, moments.stats.mean, moments.stats.std, v.error, len,
                         v.member);
    for (std::size_t t = 0; t < len; ++t) {
      v.member[t] *= v.valid[t];
      v.sigma[t] = std::exp(static_cast<double>(log_sigma[start + t]));
    }
  };
  // Pass: |I| and Σ_I |ε − σ| per block, summed in block order.
  std::vector<double> partials(2 * blocks.count, 0.0);
  detail::for_each_block(
      blocks, in.threads, [] { return tile_values{}; },
      [&](std::size_t b, tile_values& v) {
        double count = 0.0, sum = 0.0;
        for (std::size_t start = blocks.begin(b); start < blocks.end(b); start += N) {
          const std::size_t len = std::min(N, blocks.end(b) - start);
          load(start, len, v);
          double term[N];
          for (std::size_t t = 0; t < len; ++t)
            term[t] = v.member[t] != 0.0 ? std::fabs(v.error[t] - v.sigma[t]) : 0.0;
          count += detail::sum_by_lanes(v.member, len);
          sum += detail::sum_by_lanes(term, len);
        }
        partials[2 * b] = count;
        partials[2 * b + 1] = sum;
      });
  double totals[2];
  detail::sum_partials(partials, blocks.count, 2, totals);
  ape_result out;
  out.count = static_cast<std::size_t>(totals[0]);
  out.loss = totals[0] > 0.0 ? totals[1] / totals[0] : 0.0;
  if (grad_pred.empty() && grad_log_sigma.empty()) return out;
  const double coef = totals[0] > 0.0 ? grad_scale / totals[0] : 0.0;
  detail::for_each_block(
      blocks, in.threads, [] { return tile_values{}; },
      [&](std::size_t b, tile_values& v) {
        for (std::size_t start = blocks.begin(b); start < blocks.end(b); start += N) {
          const std::size_t len = std::min(N, blocks.end(b) - start);
          load(start, len, v);
          for (std::size_t t = 0; t < len; ++t) {
            const std::size_t i = start + t;
            const double side = v.member[t] * detail::sign_of(v.error[t] - v.sigma[t]) * coef;
            if (!grad_pred.empty())
              grad_pred[i] =
                  detail::saturate<Scalar>(side * detail::sign_of(static_cast<double>(pred[i]) -
                                                                  static_cast<double>(gt[i])));
            if (!grad_log_sigma.empty())
              grad_log_sigma[i] = detail::saturate<Scalar>(side != 0.0 ? -side * v.sigma[t] : 0.0);
          }
        }
      });
  return out;
}

}  // namespace sedloss
