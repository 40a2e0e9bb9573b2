#pragma once
/// \file auc_term.hpp
/// The optional soft-AUC term of sed_loss_scale (sed_loss_options::lambda_auc): λ·A over the
/// scale's valid pixels (losses/soft_auc.hpp), added to the loss and to the gradients the
/// passes wrote. Included by losses/sed_loss.hpp after the option and breakdown types.

#include "sedloss/detail/sed_loss/plan.hpp"
#include "sedloss/losses/soft_auc.hpp"

namespace sedloss::detail {

/// \throws invalid_argument when the term cannot apply: no log σ (smooth_l1), a reducer (the
/// soft AUC's cuts are this process's order statistics), or bad soft_auc_options.
inline void check_auc_term(const sed_loss_options& options) {
  if (options.lambda_auc == 0.0) return;
  SEDLOSS_CHECK(std::isfinite(options.lambda_auc),
                "sed_loss_scale: option 'lambda_auc' is " << options.lambda_auc << ", need finite");
  SEDLOSS_CHECK(options.type != loss_type::smooth_l1,
                "sed_loss_scale: option 'lambda_auc' needs log sigma (loss type uc or kg)");
  SEDLOSS_CHECK(options.reduce == nullptr,
                "sed_loss_scale: option 'lambda_auc' is not available with a reducer: the soft "
                "AUC's cuts are order statistics of one process's pixels");
  check_soft_auc_options(options.auc, "sed_loss_scale (option 'auc')");
}

/// Adds λ·A and its gradients (times grad_scale) to `out` and the gradient outputs.
template <class Scalar>
void add_auc_term(span<const Scalar> pred, span<const Scalar> gt, span<const Scalar> log_sigma,
                  const sed_loss_options& options, span<Scalar> grad_pred,
                  span<Scalar> grad_log_sigma, mask_view mask, double grad_scale,
                  scale_breakdown& out) {
  soft_auc_options auc = options.auc;
  auc.max_disp = options.max_disp;
  auc.threads = options.threads;
  const pass_inputs<Scalar> in = make_pass_inputs(pred, gt, log_sigma, mask, options);
  const soft_auc_result r = soft_auc_passes(
      in, pred.size(), auc, grad_pred.empty() ? nullptr : grad_pred.data(),
      grad_log_sigma.empty() ? nullptr : grad_log_sigma.data(), grad_scale * options.lambda_auc,
      /*accumulate=*/true);
  out.soft_auc = r.auc;
  out.loss += options.lambda_auc * r.auc;
}

}  // namespace sedloss::detail
