#pragma once
/// \file detail.hpp
/// Private to the adapter: the parsed options and the two implementations of each operation
/// (fused core kernels for CPU tensors, ATen tensor ops for any device).

#include <ATen/ATen.h>

#include <memory>
#include <utility>
#include <vector>

#include "sedloss/losses/sed_loss.hpp"
#include "sedloss/torch/sed_loss.hpp"

namespace sedloss {
namespace torch {
namespace detail {

/// Everything one scale needs, parsed and validated once (SEDLossImpl::reset()).
struct scale_config {
  sedloss::sed_loss_options core;                   // core.reduce points into `reducer`
  std::shared_ptr<const sedloss::reducer> reducer;  // keeps the reducer alive
  std::vector<double> alpha;                        // bin coefficients α_0..α_{m−1}
  bool force_aten = false;
};

/// Parses the string options; TORCH_CHECK names the offending option.
scale_config make_scale_config(const SEDLossOptions& options);

/// One scale's values and (when requested) its gradients for an upstream gradient of 1.
struct scale_result {
  double loss = 0.0, nll = 0.0, kl = 0.0, inlier_fraction = 0.0, mean = 0.0, std = 0.0;
  at::Tensor grad_pred;       // undefined unless requested
  at::Tensor grad_log_sigma;  // undefined unless requested (and never for smooth_l1)
};

/// Inputs: contiguous, one dtype (float or double), one device; `mask` uint8/bool or undefined;
/// `log_sigma` undefined for smooth_l1.
scale_result fused_sed_loss_scale(const at::Tensor& pred, const at::Tensor& log_sigma,
                                  const at::Tensor& gt, const at::Tensor& mask,
                                  const scale_config& config, bool need_grad_pred,
                                  bool need_grad_log_sigma);
scale_result aten_sed_loss_scale(const at::Tensor& pred, const at::Tensor& log_sigma,
                                 const at::Tensor& gt, const at::Tensor& mask,
                                 const scale_config& config, bool need_grad_pred,
                                 bool need_grad_log_sigma);

/// ATen soft histogram of x where mask (undefined = all), and its VJP {grad_x, grad_centres}.
at::Tensor aten_soft_histogram(const at::Tensor& x, const at::Tensor& centres,
                               const at::Tensor& mask, double lambda1, double lambda2);
std::pair<at::Tensor, at::Tensor> aten_soft_histogram_backward(const at::Tensor& x,
                                                               const at::Tensor& centres,
                                                               const at::Tensor& mask,
                                                               double lambda1, double lambda2,
                                                               const at::Tensor& grad_hist);

/// The small statistic vectors travel to the host for the reducer and back.
std::vector<double> to_host(const at::Tensor& t);
at::Tensor from_host(const std::vector<double>& values, const at::TensorOptions& like);

}  // namespace detail
}  // namespace torch
}  // namespace sedloss
