#pragma once
/// \file detail.hpp
/// Private to the adapter: the parsed options (options.cpp), the two implementations of the loss
/// of one scale (fused_path.cpp for CPU tensors, aten_path.cpp for any device), the input
/// checks shared by the functional interface and the module (functions.cpp), and the views that
/// hand tensor memory to the core.

#include <ATen/ATen.h>

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "sedloss/losses/sed_loss.hpp"
#include "sedloss/torch/sed_loss.hpp"

namespace sedloss::torch::detail {

// ------------------------------------------------------------------ options (options.cpp)

/// Everything one scale needs, parsed and validated once per call.
struct scale_config {
  sedloss::sed_loss_options core;                   // core.reduce points into `reducer`
  std::shared_ptr<const sedloss::reducer> reducer;  // keeps the reducer alive
  std::vector<double> alpha;                        // bin coefficients α_0..α_{m−1}
  bool force_aten = false;
};

/// Parses the string options and runs the core's option checks; TORCH_CHECK names the option.
scale_config make_scale_config(const SEDLossOptions& options);

// ------------------------------------------------------------------ one scale, two paths

/// One scale's values and (when requested) its gradients for an upstream gradient of 1.
struct scale_result {
  double loss = 0.0, nll = 0.0, kl = 0.0, inlier_fraction = 0.0, mean = 0.0, std = 0.0;
  sedloss::pixel_set_statistics valid, inliers;  // what the reference logs
  double soft_auc = 0.0;                         // A of the lambda_auc term (0 without)
  at::Tensor grad_pred;                          // undefined unless requested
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

/// The soft density–EPE AUC (sedloss/losses/soft_auc.hpp) of the valid pixels' errors `e` and
/// log σ `s` (1-d, one device) by ATen ops, with its gradients w.r.t. both when asked; the
/// cuts come from the core's make_soft_cuts on the order statistics of s (sort + searchsorted).
struct aten_soft_auc_result {
  double auc = 0.0;
  at::Tensor grad_error, grad_log_sigma;  // undefined unless asked
};
aten_soft_auc_result aten_soft_auc(const at::Tensor& e, const at::Tensor& s,
                                   const sedloss::soft_auc_options& options, bool need_grads);

/// A per-pixel training term of pred and log σ with its gradients (for an upstream 1).
struct pixel_term {
  double value = 0.0;
  at::Tensor grad_pred, grad_log_sigma;
};
/// The APE loss and the soft AUC by ATen ops over the valid pixels (mask nonzero, or
/// 0 < gt < max_disp): any device, the same formulas as sedloss::ape_loss and soft_auc.
pixel_term aten_ape_loss(const at::Tensor& pred, const at::Tensor& log_sigma, const at::Tensor& gt,
                         const at::Tensor& mask, double max_disp);
pixel_term aten_soft_auc_term(const at::Tensor& pred, const at::Tensor& log_sigma,
                              const at::Tensor& gt, const at::Tensor& mask,
                              const sedloss::soft_auc_options& options);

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

// ------------------------------------------------------------------ input checks (functions.cpp)

/// float64 stays float64; float32, float16 and bfloat16 are computed in float32.
at::ScalarType compute_dtype(const at::Tensor& a, const at::Tensor& b = {});

/// TORCH_CHECK that `t` is a defined floating-point tensor; `where` starts the message.
void check_floating(const char* where, const std::string& name, const at::Tensor& t);

/// TORCH_CHECK that `t` has the shape and device of `ref`.
void check_like(const char* where, const std::string& name, const at::Tensor& t,
                const std::string& ref_name, const at::Tensor& ref);

/// A defined mask must be bool or uint8 with the reference's shape and device; returned
/// contiguous (no copy when it already is).
at::Tensor prepare_mask(const char* where, const at::Tensor& mask, const std::string& ref_name,
                        const at::Tensor& ref);

/// One scale through SEDLossScaleFunction: casts to the compute dtype and makes the inputs
/// contiguous (differentiably), then splits the outputs into the loss and its breakdown.
/// Inputs already checked.
ScaleOutput run_scale(const at::Tensor& pred, const at::Tensor& log_sigma, const at::Tensor& gt,
                      const at::Tensor& mask, const scale_config& config);

// ------------------------------------------------------------------ tensor memory for the core

template <class Scalar>
span<const Scalar> const_view(const at::Tensor& t) {
  return t.defined() ? span<const Scalar>(t.data_ptr<Scalar>(), static_cast<std::size_t>(t.numel()))
                     : span<const Scalar>();
}

template <class Scalar>
span<Scalar> view(const at::Tensor& t) {
  return t.defined() ? span<Scalar>(t.data_ptr<Scalar>(), static_cast<std::size_t>(t.numel()))
                     : span<Scalar>();
}

/// bool and uint8 masks share the byte layout (0 / nonzero); both are read in place.
inline mask_view mask_bytes(const at::Tensor& mask) {
  if (!mask.defined()) return {};
  return {static_cast<const std::uint8_t*>(mask.data_ptr()),
          static_cast<std::size_t>(mask.numel())};
}

/// The core's input errors become c10::Error, as everything else the adapter throws.
template <class F>
auto rethrow_as_torch(F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const sedloss::invalid_argument& e) {
    TORCH_CHECK(false, e.what());
  }
}

}  // namespace sedloss::torch::detail
