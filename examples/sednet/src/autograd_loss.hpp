#pragma once
/// \file autograd_loss.hpp
/// `sednet train --loss_impl autograd`: the SEDNet loss written as plain LibTorch tensor ops
/// under autograd, the way the reference trainer's models/loss.py computes it (boolean-mask
/// gather, mean and unbiased std, centres μ + α·b, exp, softmax over n×m soft assignments,
/// kl_div with reduction sum, Laplace NLL over the inliers; tests/python/plain_reference.py
/// states the same in Python). It exists to compare the fused loss (sedloss::torch::SEDLoss)
/// against the reference's formulation inside a real training step: same values and gradients
/// within float rounding, and the time the loss takes either way (--profile).

#include <torch/torch.h>

#include <sedloss/torch/sed_loss.hpp>
#include <vector>

namespace sednet {

/// Σ_k weights[k]·loss_k over the scales, as SEDLoss::forward with the same options and mask
/// (`valid`, bool, gt's shape). Supported: loss_type UC, KG, smooth_l1; bin_scale log / line;
/// inliers soft, soft_one_sided, hard, none; float32_centres and detach_centres; the Laplace
/// likelihood. The scale statistics hold loss, nll, kl, inlier_fraction, mean and std (the
/// pixel-set statistics are left undefined). No valid pixel in a scale → loss 0 with zero
/// gradient; no inlier → the mean over all valid pixels without the KL (as SEDLoss).
/// \throws sedloss::invalid_argument for options it does not implement (lambda_auc, a reducer,
/// the Gaussian likelihood) or a weight count that differs from the scale count.
sedloss::torch::SEDLossOutput autograd_sed_loss(const std::vector<torch::Tensor>& disp_scales,
                                                const std::vector<torch::Tensor>& log_sigma_scales,
                                                const torch::Tensor& gt, const torch::Tensor& valid,
                                                const sedloss::torch::SEDLossOptions& options);

/// Throws sedloss::invalid_argument (naming the trainer flag) when autograd_sed_loss does not
/// implement `options`.
void check_autograd_loss_options(const sedloss::torch::SEDLossOptions& options);

}  // namespace sednet
