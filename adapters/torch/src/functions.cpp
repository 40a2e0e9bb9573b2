/// \file functions.cpp
/// The autograd Functions (their backward is the library's analytic gradient) and the
/// functional interface that checks the inputs and calls them.

#include <ATen/Parallel.h>

#include <cmath>

#include "detail.hpp"
#include "sedloss/losses/ape.hpp"

namespace sedloss::torch {

using at::Tensor;
using ::torch::autograd::AutogradContext;
using ::torch::autograd::variable_list;

// ------------------------------------------------------------------ input checks

namespace detail {

at::ScalarType compute_dtype(const Tensor& a, const Tensor& b) {
  const bool is_double =
      a.scalar_type() == at::kDouble || (b.defined() && b.scalar_type() == at::kDouble);
  return is_double ? at::kDouble : at::kFloat;
}

void check_floating(const char* where, const std::string& name, const Tensor& t) {
  TORCH_CHECK(t.defined(), where, ": ", name, " is an undefined tensor");
  TORCH_CHECK(at::isFloatingType(t.scalar_type()), where, ": ", name,
              " must be a floating-point tensor, got ", t.scalar_type());
}

void check_like(const char* where, const std::string& name, const Tensor& t,
                const std::string& ref_name, const Tensor& ref) {
  TORCH_CHECK(t.sizes() == ref.sizes(), where, ": ", name, " has shape ", t.sizes(), ", expected ",
              ref.sizes(), " (the shape of ", ref_name, ")");
  TORCH_CHECK(t.device() == ref.device(), where, ": ", name, " is on ", t.device(), " but ",
              ref_name, " is on ", ref.device());
}

Tensor prepare_mask(const char* where, const Tensor& mask, const std::string& ref_name,
                    const Tensor& ref) {
  if (!mask.defined()) return {};
  TORCH_CHECK(mask.scalar_type() == at::kBool || mask.scalar_type() == at::kByte, where,
              ": mask must be a bool or uint8 tensor, got ", mask.scalar_type());
  check_like(where, "mask", mask, ref_name, ref);
  return mask.contiguous();
}

}  // namespace detail

namespace {

c10::optional<Tensor> optional(const Tensor& t) {
  return t.defined() ? c10::optional<Tensor>(t) : c10::nullopt;
}

bool needs_grad(const Tensor& t) {
  return t.defined() && t.requires_grad() && ::torch::autograd::GradMode::is_enabled();
}

void check_no_double_backward(const char* function) {
  // The saved gradients are constants: a graph of the backward would silently be wrong.
  TORCH_CHECK(!::torch::autograd::GradMode::is_enabled(), function,
              ": double backward (create_graph=true) is not supported");
}

// The Functions below whose forward already computes the gradients of their first two inputs
// (for an upstream gradient of 1) keep them in ctx; backward scales them by the upstream one.
void save_input_gradients(AutogradContext* ctx, const Tensor& grad_first,
                          const Tensor& grad_second) {
  ctx->saved_data["grad_first"] = grad_first;
  ctx->saved_data["grad_second"] = grad_second;
}

/// {grad_first·g, grad_second·g, then undefined for the other inputs}; undefined stays undefined.
variable_list scaled_input_gradients(AutogradContext* ctx, const variable_list& grad_outputs,
                                     std::size_t input_count, const char* function) {
  check_no_double_backward(function);
  const Tensor& g = grad_outputs[0];
  const auto scaled = [&](const char* key) {
    const Tensor t = ctx->saved_data[key].toTensor();
    return t.defined() ? t * g : Tensor();
  };
  variable_list grads(input_count);
  grads[0] = scaled("grad_first");
  grads[1] = scaled("grad_second");
  return grads;
}

}  // namespace

// ------------------------------------------------------------------ autograd Functions

variable_list SEDLossScaleFunction::forward(AutogradContext* ctx, const Tensor& pred,
                                            const c10::optional<Tensor>& log_sigma_or_none,
                                            const Tensor& gt,
                                            const c10::optional<Tensor>& mask_or_none,
                                            const detail::scale_config& config, bool need_grad_pred,
                                            bool need_grad_log_sigma) {
  const Tensor log_sigma = log_sigma_or_none.value_or(Tensor());
  const Tensor mask = mask_or_none.value_or(Tensor());
  const bool fused = pred.device().is_cpu() && !config.force_aten;
  const detail::scale_result r =
      fused ? detail::fused_sed_loss_scale(pred, log_sigma, gt, mask, config, need_grad_pred,
                                           need_grad_log_sigma)
            : detail::aten_sed_loss_scale(pred, log_sigma, gt, mask, config, need_grad_pred,
                                          need_grad_log_sigma);
  // Gradients for an upstream gradient of 1, computed in the same pass as the value.
  save_input_gradients(ctx, r.grad_pred, r.grad_log_sigma);
  std::vector<double> values{r.loss, r.nll, r.kl, r.inlier_fraction, r.mean, r.std};
  for (const sedloss::pixel_set_statistics& set : {r.valid, r.inliers})
    values.insert(values.end(), {static_cast<double>(set.count), set.mean_nll, set.mean_distance,
                                 set.mean_log_sigma, set.mean_error, set.std_error, set.std_sigma});
  values.push_back(r.soft_auc);
  Tensor stats = at::tensor(values, at::dtype(at::kDouble));
  ctx->mark_non_differentiable({stats});
  return {at::scalar_tensor(r.loss, pred.options()), stats};
}

// By value: the signature torch::autograd::Function calls.
// NOLINTNEXTLINE(performance-unnecessary-value-param)
variable_list SEDLossScaleFunction::backward(AutogradContext* ctx, variable_list grad_outputs) {
  return scaled_input_gradients(ctx, grad_outputs, /*input_count=*/7, "SEDLossScaleFunction");
}

Tensor SoftHistogramFunction::forward(AutogradContext* ctx, const Tensor& x, const Tensor& centres,
                                      const c10::optional<Tensor>& mask_or_none, double lambda1,
                                      double lambda2, bool force_aten) {
  const Tensor mask = mask_or_none.value_or(Tensor());
  ctx->save_for_backward({x, centres});
  ctx->saved_data["mask"] = mask;
  ctx->saved_data["lambda1"] = lambda1;
  ctx->saved_data["lambda2"] = lambda2;
  ctx->saved_data["force_aten"] = force_aten;
  if (!x.device().is_cpu() || force_aten)
    return detail::aten_soft_histogram(x, centres, mask, lambda1, lambda2);
  const std::vector<double> c = detail::to_host(centres);
  std::vector<double> hist(c.size());
  const sedloss::soft_histogram_options o{lambda1, lambda2};
  detail::rethrow_as_torch([&] {
    if (x.scalar_type() == at::kDouble)
      sedloss::soft_histogram<double>(detail::const_view<double>(x), c, o, hist,
                                      detail::mask_bytes(mask), at::get_num_threads());
    else
      sedloss::soft_histogram<float>(detail::const_view<float>(x), c, o, hist,
                                     detail::mask_bytes(mask), at::get_num_threads());
    return 0;
  });
  return detail::from_host(hist, x.options());
}

variable_list SoftHistogramFunction::backward(AutogradContext* ctx, variable_list grad_outputs) {
  check_no_double_backward("SoftHistogramFunction");
  const variable_list saved = ctx->get_saved_variables();
  const Tensor& x = saved[0];
  const Tensor& centres = saved[1];
  const Tensor mask = ctx->saved_data["mask"].toTensor();
  const double lambda1 = ctx->saved_data["lambda1"].toDouble();
  const double lambda2 = ctx->saved_data["lambda2"].toDouble();
  const bool force_aten = ctx->saved_data["force_aten"].toBool();
  const Tensor& grad_hist = grad_outputs[0];
  Tensor grad_x, grad_centres;
  if (!x.device().is_cpu() || force_aten) {
    std::tie(grad_x, grad_centres) =
        detail::aten_soft_histogram_backward(x, centres, mask, lambda1, lambda2, grad_hist);
  } else {
    const std::vector<double> c = detail::to_host(centres);
    const std::vector<double> g = detail::to_host(grad_hist);
    std::vector<double> gc(c.size());
    grad_x = at::empty_like(x);
    const sedloss::soft_histogram_options o{lambda1, lambda2};
    detail::rethrow_as_torch([&] {
      if (x.scalar_type() == at::kDouble)
        sedloss::soft_histogram_backward<double>(detail::const_view<double>(x), c, o, g,
                                                 detail::view<double>(grad_x), gc,
                                                 detail::mask_bytes(mask), at::get_num_threads());
      else
        sedloss::soft_histogram_backward<float>(detail::const_view<float>(x), c, o, g,
                                                detail::view<float>(grad_x), gc,
                                                detail::mask_bytes(mask), at::get_num_threads());
      return 0;
    });
    grad_centres = detail::from_host(gc, centres.options());
  }
  return {grad_x, grad_centres, Tensor(), Tensor(), Tensor(), Tensor()};
}

Tensor KLDivergenceFunction::forward(AutogradContext* ctx, const Tensor& p, const Tensor& q,
                                     bool force_aten) {
  Tensor value, grad_p, grad_q;
  if (!p.device().is_cpu() || force_aten) {
    // Same convention as the core: a bin with p_j = 0 contributes 0 (xlogy).
    const Tensor positive = p.gt(0);
    const Tensor log_ratio = at::where(positive, at::log(p) - at::log(q), at::zeros_like(p));
    value = (p * log_ratio).sum();
    grad_p = at::where(positive, log_ratio + 1.0, at::zeros_like(p));
    grad_q = at::where(positive, -p / q, at::zeros_like(p));
  } else {
    const std::vector<double> hp = detail::to_host(p), hq = detail::to_host(q);
    std::vector<double> gp(hp.size()), gq(hq.size());
    const double kl =
        detail::rethrow_as_torch([&] { return sedloss::kl_divergence(hp, hq, gp, gq); });
    value = at::scalar_tensor(kl, p.options());
    grad_p = detail::from_host(gp, p.options());
    grad_q = detail::from_host(gq, q.options());
  }
  save_input_gradients(ctx, grad_p, grad_q);
  return value;
}

// By value: the signature torch::autograd::Function calls.
// NOLINTNEXTLINE(performance-unnecessary-value-param)
variable_list KLDivergenceFunction::backward(AutogradContext* ctx, variable_list grad_outputs) {
  return scaled_input_gradients(ctx, grad_outputs, /*input_count=*/3, "KLDivergenceFunction");
}

Tensor LaplaceNLLFunction::forward(AutogradContext* ctx, const Tensor& error,
                                   const Tensor& log_sigma,
                                   const c10::optional<Tensor>& mask_or_none, bool force_aten) {
  const Tensor mask = mask_or_none.value_or(Tensor());
  Tensor value, grad_error, grad_log_sigma;
  if (!error.device().is_cpu() || force_aten) {
    const Tensor used = mask.defined() ? mask.ne(0).to(error.scalar_type()) : at::ones_like(error);
    const double n = used.sum().item<double>();
    const Tensor coef = n > 0 ? used / n : at::zeros_like(error);
    const Tensor inv_sigma = at::exp(-log_sigma);
    value = (coef * (error * inv_sigma + log_sigma)).sum();
    grad_error = coef * inv_sigma;
    grad_log_sigma = coef * (1.0 - error * inv_sigma);
  } else {
    grad_error = at::empty_like(error);
    grad_log_sigma = at::empty_like(log_sigma);
    const auto run = [&](auto zero) {
      using Scalar = decltype(zero);
      return sedloss::nll_mean<Scalar>(
          sedloss::likelihood::laplace, detail::const_view<Scalar>(error),
          detail::const_view<Scalar>(log_sigma), detail::mask_bytes(mask),
          detail::view<Scalar>(grad_error), detail::view<Scalar>(grad_log_sigma));
    };
    const double mean = error.scalar_type() == at::kDouble ? run(double(0)) : run(float(0));
    value = at::scalar_tensor(mean, error.options());
  }
  save_input_gradients(ctx, grad_error, grad_log_sigma);
  return value;
}

// By value: the signature torch::autograd::Function calls.
// NOLINTNEXTLINE(performance-unnecessary-value-param)
variable_list LaplaceNLLFunction::backward(AutogradContext* ctx, variable_list grad_outputs) {
  return scaled_input_gradients(ctx, grad_outputs, /*input_count=*/4, "LaplaceNLLFunction");
}

/// The training terms on CPU: the core's ape_loss or soft_auc with their gradients.
template <class Scalar, class Term>
detail::pixel_term fused_pixel_term(const Tensor& pred, const Tensor& log_sigma, const Tensor& gt,
                                    const Tensor& mask, Term&& term) {
  detail::pixel_term out;
  out.grad_pred = at::empty_like(pred);
  out.grad_log_sigma = at::empty_like(log_sigma);
  out.value = detail::rethrow_as_torch([&] {
    return term(detail::const_view<Scalar>(pred), detail::const_view<Scalar>(log_sigma),
                detail::const_view<Scalar>(gt), detail::view<Scalar>(out.grad_pred),
                detail::view<Scalar>(out.grad_log_sigma), detail::mask_bytes(mask));
  });
  return out;
}

Tensor APELossFunction::forward(AutogradContext* ctx, const Tensor& pred, const Tensor& log_sigma,
                                const Tensor& gt, const c10::optional<Tensor>& mask_or_none,
                                double max_disp, bool force_aten) {
  const Tensor mask = mask_or_none.value_or(Tensor());
  detail::pixel_term r;
  if (!pred.device().is_cpu() || force_aten) {
    r = detail::aten_ape_loss(pred, log_sigma, gt, mask, max_disp);
  } else {
    sedloss::ape_options o;
    o.max_disp = max_disp;
    o.threads = at::get_num_threads();
    const auto run = [&](auto zero) {
      using Scalar = decltype(zero);
      return fused_pixel_term<Scalar>(
          pred, log_sigma, gt, mask, [&](auto p, auto s, auto g, auto gp, auto gs, auto m) {
            return sedloss::ape_loss<Scalar>(p, g, s, o, gp, gs, m).loss;
          });
    };
    r = pred.scalar_type() == at::kDouble ? run(double(0)) : run(float(0));
  }
  save_input_gradients(ctx, r.grad_pred, r.grad_log_sigma);
  return at::scalar_tensor(r.value, pred.options());
}

// By value: the signature torch::autograd::Function calls.
// NOLINTNEXTLINE(performance-unnecessary-value-param)
variable_list APELossFunction::backward(AutogradContext* ctx, variable_list grad_outputs) {
  return scaled_input_gradients(ctx, grad_outputs, /*input_count=*/6, "APELossFunction");
}

Tensor SoftAUCFunction::forward(AutogradContext* ctx, const Tensor& pred, const Tensor& log_sigma,
                                const Tensor& gt, const c10::optional<Tensor>& mask_or_none,
                                int64_t points, double temperature, double max_disp,
                                bool force_aten) {
  const Tensor mask = mask_or_none.value_or(Tensor());
  sedloss::soft_auc_options o;
  o.points = static_cast<int>(points);
  o.temperature = temperature;
  o.max_disp = max_disp;
  o.threads = at::get_num_threads();
  detail::pixel_term r;
  if (!pred.device().is_cpu() || force_aten) {
    r = detail::aten_soft_auc_term(pred, log_sigma, gt, mask, o);
  } else {
    const auto run = [&](auto zero) {
      using Scalar = decltype(zero);
      return fused_pixel_term<Scalar>(pred, log_sigma, gt, mask,
                                      [&](auto p, auto s, auto g, auto gp, auto gs, auto m) {
                                        return sedloss::soft_auc<Scalar>(p, g, s, o, gp, gs, m).auc;
                                      });
    };
    r = pred.scalar_type() == at::kDouble ? run(double(0)) : run(float(0));
  }
  save_input_gradients(ctx, r.grad_pred, r.grad_log_sigma);
  return at::scalar_tensor(r.value, pred.options());
}

// By value: the signature torch::autograd::Function calls.
// NOLINTNEXTLINE(performance-unnecessary-value-param)
variable_list SoftAUCFunction::backward(AutogradContext* ctx, variable_list grad_outputs) {
  return scaled_input_gradients(ctx, grad_outputs, /*input_count=*/8, "SoftAUCFunction");
}

// ------------------------------------------------------------------ functional interface

namespace detail {

ScaleOutput run_scale(const Tensor& pred, const Tensor& log_sigma, const Tensor& gt,
                      const Tensor& mask, const scale_config& config) {
  const bool uses_sigma = config.core.type != sedloss::loss_type::smooth_l1;
  const at::ScalarType dtype = compute_dtype(pred, uses_sigma ? log_sigma : Tensor());
  // Differentiable casts and copies: autograd maps the gradient back to the caller's
  // dtype and strides.
  const Tensor p = pred.to(dtype).contiguous();
  const Tensor s = uses_sigma ? log_sigma.to(dtype).contiguous() : Tensor();
  const Tensor g = gt.detach().to(dtype).contiguous();
  const variable_list outputs = SEDLossScaleFunction::apply(p, optional(s), g, optional(mask),
                                                            config, needs_grad(p), needs_grad(s));
  const Tensor& stats = outputs[1];
  const double* v = stats.data_ptr<double>();
  ScaleOutput out;
  out.loss = outputs[0];
  const auto scalar = [](double x) { return at::scalar_tensor(x, at::dtype(at::kDouble)); };
  const auto set = [&](const double* w) {
    return PixelSetStats{scalar(w[0]), scalar(w[1]), scalar(w[2]), scalar(w[3]),
                         scalar(w[4]), scalar(w[5]), scalar(w[6])};
  };
  out.stats = {scalar(v[0]), scalar(v[1]), scalar(v[2]), scalar(v[3]), scalar(v[4]),
               scalar(v[5]), set(v + 6),   set(v + 13),  scalar(v[20])};
  return out;
}

}  // namespace detail

ScaleOutput sed_loss_scale(const Tensor& pred, const Tensor& log_sigma, const Tensor& gt,
                           const SEDLossOptions& options, const Tensor& mask) {
  const detail::scale_config config = detail::make_scale_config(options);
  const bool uses_sigma = config.core.type != sedloss::loss_type::smooth_l1;
  detail::check_floating("sed_loss_scale", "gt", gt);
  detail::check_floating("sed_loss_scale", "pred", pred);
  detail::check_like("sed_loss_scale", "pred", pred, "gt", gt);
  if (uses_sigma) {
    detail::check_floating("sed_loss_scale", "log_sigma", log_sigma);
    detail::check_like("sed_loss_scale", "log_sigma", log_sigma, "gt", gt);
  }
  return detail::run_scale(pred, log_sigma, gt,
                           detail::prepare_mask("sed_loss_scale", mask, "gt", gt), config);
}

Tensor soft_histogram(const Tensor& x, const Tensor& centres, double lambda1, double lambda2,
                      const Tensor& mask, bool force_aten) {
  detail::check_floating("soft_histogram", "x", x);
  detail::check_floating("soft_histogram", "centres", centres);
  TORCH_CHECK(centres.dim() == 1 && centres.numel() >= 2,
              "soft_histogram: centres must be 1-D with at least 2 elements, got shape ",
              centres.sizes());
  TORCH_CHECK(centres.device() == x.device(), "soft_histogram: centres is on ", centres.device(),
              " but x is on ", x.device());
  try {
    sedloss::check_soft_histogram_options({lambda1, lambda2});
  } catch (const sedloss::invalid_argument& e) {
    TORCH_CHECK(false, "soft_histogram: ", e.what());
  }
  const at::ScalarType dtype = detail::compute_dtype(x);
  return SoftHistogramFunction::apply(
      x.to(dtype).contiguous(), centres.to(dtype).contiguous(),
      optional(detail::prepare_mask("soft_histogram", mask, "x", x)), lambda1, lambda2, force_aten);
}

Tensor kl_divergence(const Tensor& p, const Tensor& q, bool force_aten) {
  detail::check_floating("kl_divergence", "p", p);
  detail::check_floating("kl_divergence", "q", q);
  TORCH_CHECK(p.dim() == 1, "kl_divergence: p must be 1-D, got shape ", p.sizes());
  detail::check_like("kl_divergence", "q", q, "p", p);
  const at::ScalarType dtype = detail::compute_dtype(p, q);
  return KLDivergenceFunction::apply(p.to(dtype).contiguous(), q.to(dtype).contiguous(),
                                     force_aten);
}

Tensor laplace_nll(const Tensor& error, const Tensor& log_sigma, const Tensor& mask,
                   bool force_aten) {
  detail::check_floating("laplace_nll", "error", error);
  detail::check_floating("laplace_nll", "log_sigma", log_sigma);
  detail::check_like("laplace_nll", "log_sigma", log_sigma, "error", error);
  const at::ScalarType dtype = detail::compute_dtype(error, log_sigma);
  return LaplaceNLLFunction::apply(
      error.to(dtype).contiguous(), log_sigma.to(dtype).contiguous(),
      optional(detail::prepare_mask("laplace_nll", mask, "error", error)), force_aten);
}

namespace {
/// The checks and preparation of the training terms' inputs: pred, log_sigma, gt floating,
/// of one shape and device, computed in their common dtype, contiguous.
struct term_inputs {
  Tensor pred, log_sigma, gt, mask;
};
term_inputs prepare_term(const char* where, const Tensor& pred, const Tensor& log_sigma,
                         const Tensor& gt, const Tensor& mask) {
  detail::check_floating(where, "pred", pred);
  detail::check_floating(where, "log_sigma", log_sigma);
  detail::check_floating(where, "gt", gt);
  detail::check_like(where, "pred", pred, "gt", gt);
  detail::check_like(where, "log_sigma", log_sigma, "gt", gt);
  const at::ScalarType dtype = detail::compute_dtype(pred, log_sigma);
  return {pred.to(dtype).contiguous(), log_sigma.to(dtype).contiguous(),
          gt.detach().to(dtype).contiguous(), detail::prepare_mask(where, mask, "gt", gt)};
}
}  // namespace

Tensor ape_loss(const Tensor& pred, const Tensor& log_sigma, const Tensor& gt, const Tensor& mask,
                double max_disp, bool force_aten) {
  TORCH_CHECK(!std::isnan(max_disp), "ape_loss: max_disp is NaN");
  const term_inputs in = prepare_term("ape_loss", pred, log_sigma, gt, mask);
  return APELossFunction::apply(in.pred, in.log_sigma, in.gt, optional(in.mask), max_disp,
                                force_aten);
}

Tensor soft_auc(const Tensor& pred, const Tensor& log_sigma, const Tensor& gt, const Tensor& mask,
                int64_t points, double temperature, double max_disp, bool force_aten) {
  TORCH_CHECK(points >= 2 && points <= 1000000, "soft_auc: points is ", points, ", need 2 … 10^6");
  sedloss::soft_auc_options o;
  o.points = static_cast<int>(points);
  o.temperature = temperature;
  o.max_disp = max_disp;
  try {
    sedloss::detail::check_soft_auc_options(o, "soft_auc");
  } catch (const sedloss::invalid_argument& e) {
    TORCH_CHECK(false, e.what());
  }
  const term_inputs in = prepare_term("soft_auc", pred, log_sigma, gt, mask);
  return SoftAUCFunction::apply(in.pred, in.log_sigma, in.gt, optional(in.mask), points,
                                temperature, max_disp, force_aten);
}

}  // namespace sedloss::torch
