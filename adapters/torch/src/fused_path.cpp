/// \file fused_path.cpp
/// The loss of one scale on CPU tensors: the core's fused sed_loss_scale, which writes the
/// gradients straight into the gradient tensors' memory (no n×m tensor is ever created).

#include <ATen/Parallel.h>

#include "detail.hpp"

namespace sedloss::torch::detail {

namespace {

template <class Scalar>
scale_result fused_scale(const at::Tensor& pred, const at::Tensor& log_sigma, const at::Tensor& gt,
                         const at::Tensor& mask, const scale_config& config, bool need_grad_pred,
                         bool need_grad_log_sigma) {
  scale_result out;
  const bool uses_sigma = config.core.type != sedloss::loss_type::smooth_l1;
  if (need_grad_pred) out.grad_pred = at::empty_like(pred);
  if (need_grad_log_sigma && uses_sigma) out.grad_log_sigma = at::empty_like(log_sigma);
  sedloss::sed_loss_options o = config.core;
  o.threads = at::get_num_threads();  // torch::set_num_threads governs both
  const sedloss::scale_breakdown b = rethrow_as_torch([&] {
    return sedloss::sed_loss_scale<Scalar>(
        const_view<Scalar>(pred), const_view<Scalar>(gt),
        uses_sigma ? const_view<Scalar>(log_sigma) : span<const Scalar>(), o,
        view<Scalar>(out.grad_pred), view<Scalar>(out.grad_log_sigma), mask_bytes(mask));
  });
  out.loss = b.loss;
  out.nll = b.nll;
  out.kl = b.kl;
  out.inlier_fraction = b.inlier_fraction;
  out.mean = b.mean;
  out.std = b.std;
  out.valid = b.valid;
  out.inliers = b.inliers;
  out.soft_auc = b.soft_auc;
  return out;
}

}  // namespace

scale_result fused_sed_loss_scale(const at::Tensor& pred, const at::Tensor& log_sigma,
                                  const at::Tensor& gt, const at::Tensor& mask,
                                  const scale_config& config, bool need_grad_pred,
                                  bool need_grad_log_sigma) {
  if (pred.scalar_type() == at::kDouble)
    return fused_scale<double>(pred, log_sigma, gt, mask, config, need_grad_pred,
                               need_grad_log_sigma);
  return fused_scale<float>(pred, log_sigma, gt, mask, config, need_grad_pred, need_grad_log_sigma);
}

}  // namespace sedloss::torch::detail
