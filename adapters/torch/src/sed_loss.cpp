/// \file sed_loss.cpp
/// Options parsing, the fused CPU path (core kernels writing straight into the gradient
/// tensors), the autograd Functions and the SEDLoss module.

#include "sedloss/torch/sed_loss.hpp"

#include <ATen/Parallel.h>

#include <cmath>
#include <limits>
#include <ostream>

#include "detail.hpp"

namespace sedloss {
namespace torch {

using at::Tensor;
using ::torch::autograd::AutogradContext;
using ::torch::autograd::variable_list;

namespace {

template <class Scalar>
span<const Scalar> const_view(const Tensor& t) {
  return t.defined() ? span<const Scalar>(t.data_ptr<Scalar>(), static_cast<std::size_t>(t.numel()))
                     : span<const Scalar>();
}

template <class Scalar>
span<Scalar> view(const Tensor& t) {
  return t.defined() ? span<Scalar>(t.data_ptr<Scalar>(), static_cast<std::size_t>(t.numel()))
                     : span<Scalar>();
}

/// bool and uint8 masks share the byte layout (0 / nonzero); both are read in place.
mask_view mask_bytes(const Tensor& mask) {
  if (!mask.defined()) return {};
  return mask_view(static_cast<const std::uint8_t*>(mask.data_ptr()),
                   static_cast<std::size_t>(mask.numel()));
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

}  // namespace

namespace detail {

scale_config make_scale_config(const SEDLossOptions& options) {
  scale_config c;
  sedloss::sed_loss_options& o = c.core;
  const std::string& type = options.loss_type();
  if (type == "UC" || type == "uc") {
    o.type = sedloss::loss_type::uc;
  } else if (type == "KG" || type == "kg") {
    o.type = sedloss::loss_type::kg;
  } else if (type == "smooth_l1") {
    o.type = sedloss::loss_type::smooth_l1;
  } else {
    TORCH_CHECK(false, "SEDLossOptions: loss_type must be \"UC\", \"KG\" or \"smooth_l1\", got \"",
                type, "\"");
  }
  const std::string& scale = options.bin_scale();
  TORCH_CHECK(scale == "log" || scale == "line" || scale == "linear",
              "SEDLossOptions: bin_scale must be \"log\" or \"line\", got \"", scale, "\"");
  o.bins.schedule = scale == "log" ? sedloss::bin_schedule::log : sedloss::bin_schedule::linear;
  TORCH_CHECK(options.n_bins() >= 2 && options.n_bins() <= std::numeric_limits<int>::max(),
              "SEDLossOptions: n_bins is ", options.n_bins(), ", need at least 2");
  o.bins.count = static_cast<int>(options.n_bins());
  TORCH_CHECK(std::isfinite(options.alpha_max()) && options.alpha_max() > 0.0,
              "SEDLossOptions: alpha_max is ", options.alpha_max(), ", need a finite value > 0");
  o.bins.alpha_max = options.alpha_max();
  TORCH_CHECK(std::isfinite(options.lambda1()), "SEDLossOptions: lambda1 is ", options.lambda1(),
              ", need a finite value");
  TORCH_CHECK(std::isfinite(options.lambda2()) && options.lambda2() > 0.0,
              "SEDLossOptions: lambda2 is ", options.lambda2(), ", need a finite value > 0");
  o.histogram.lambda1 = options.lambda1();
  o.histogram.lambda2 = options.lambda2();
  const std::string& rule = options.inliers();
  if (rule == "none") {
    o.inliers.rule = sedloss::inlier_rule::none;
  } else if (rule == "hard") {
    o.inliers.rule = sedloss::inlier_rule::fixed;
  } else if (rule == "soft") {
    o.inliers.rule = sedloss::inlier_rule::adaptive;
  } else if (rule == "soft_one_sided") {
    o.inliers.rule = sedloss::inlier_rule::adaptive_one_sided;
  } else {
    TORCH_CHECK(false,
                "SEDLossOptions: inliers must be \"none\", \"hard\", \"soft\" or "
                "\"soft_one_sided\", got \"",
                rule, "\"");
  }
  TORCH_CHECK(rule == "none" || (std::isfinite(options.k()) && options.k() > 0.0),
              "SEDLossOptions: k is ", options.k(), ", need a finite value > 0");
  o.inliers.k = options.k();
  const std::string& nll = options.likelihood();
  TORCH_CHECK(nll == "laplace" || nll == "gaussian",
              "SEDLossOptions: likelihood must be \"laplace\" or \"gaussian\", got \"", nll, "\"");
  o.nll = nll == "laplace" ? sedloss::likelihood::laplace : sedloss::likelihood::gaussian;
  TORCH_CHECK(!std::isnan(options.max_disp()), "SEDLossOptions: max_disp is NaN");
  o.max_disp = options.max_disp();
  o.detach_centres = options.detach_centres();
  o.evaluation = options.exact_histograms() ? sedloss::histogram_evaluation::exact
                                            : sedloss::histogram_evaluation::automatic;
  o.bins.float32_centres = options.float32_centres();  // before c.alpha: α rounded to float
  for (std::size_t k = 0; k < options.weights().size(); ++k)
    TORCH_CHECK(std::isfinite(options.weights()[k]), "SEDLossOptions: weights[", k, "] is ",
                options.weights()[k], ", need a finite value");
  c.reducer = options.reducer();
  o.reduce = c.reducer.get();
  c.alpha = sedloss::bin_coefficients(o.bins);
  c.force_aten = options.force_aten();
  return c;
}

namespace {

template <class Scalar>
scale_result fused_scale(const Tensor& pred, const Tensor& log_sigma, const Tensor& gt,
                         const Tensor& mask, const scale_config& config, bool need_grad_pred,
                         bool need_grad_log_sigma) {
  scale_result out;
  const bool uses_sigma = config.core.type != sedloss::loss_type::smooth_l1;
  // The gradients are written by the kernel straight into these tensors' memory.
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
  return out;
}

}  // namespace

scale_result fused_sed_loss_scale(const Tensor& pred, const Tensor& log_sigma, const Tensor& gt,
                                  const Tensor& mask, const scale_config& config,
                                  bool need_grad_pred, bool need_grad_log_sigma) {
  if (pred.scalar_type() == at::kDouble)
    return fused_scale<double>(pred, log_sigma, gt, mask, config, need_grad_pred,
                               need_grad_log_sigma);
  return fused_scale<float>(pred, log_sigma, gt, mask, config, need_grad_pred, need_grad_log_sigma);
}

}  // namespace detail

// ------------------------------------------------------------------ input preparation

namespace {

/// float64 stays float64; float32, float16 and bfloat16 are computed in float32.
at::ScalarType compute_dtype(const Tensor& a, const Tensor& b = {}) {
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

/// A defined mask must be bool or uint8 with the reference's shape and device; returned
/// contiguous (no copy when it already is).
Tensor prepare_mask(const char* where, const Tensor& mask, const std::string& ref_name,
                    const Tensor& ref) {
  if (!mask.defined()) return {};
  TORCH_CHECK(mask.scalar_type() == at::kBool || mask.scalar_type() == at::kByte, where,
              ": mask must be a bool or uint8 tensor, got ", mask.scalar_type());
  check_like(where, "mask", mask, ref_name, ref);
  return mask.contiguous();
}

c10::optional<Tensor> optional(const Tensor& t) {
  return t.defined() ? c10::optional<Tensor>(t) : c10::nullopt;
}

bool needs_grad(const Tensor& t) {
  return t.defined() && t.requires_grad() && ::torch::autograd::GradMode::is_enabled();
}

/// One scale with the module's names in messages; inputs already checked.
ScaleOutput run_scale(const Tensor& pred, const Tensor& log_sigma, const Tensor& gt,
                      const Tensor& mask, const detail::scale_config& config) {
  const bool uses_sigma = config.core.type != sedloss::loss_type::smooth_l1;
  const at::ScalarType dtype = compute_dtype(pred, uses_sigma ? log_sigma : Tensor());
  // Differentiable casts and copies: autograd maps the gradient back to the caller's
  // dtype and strides.
  const Tensor p = pred.to(dtype).contiguous();
  const Tensor s = uses_sigma ? log_sigma.to(dtype).contiguous() : Tensor();
  const Tensor g = gt.detach().to(dtype).contiguous();
  const variable_list outputs = SEDLossScaleFunction::apply(p, optional(s), g, optional(mask),
                                                            config, needs_grad(p), needs_grad(s));
  const Tensor stats = outputs[1];
  const double* v = stats.data_ptr<double>();
  ScaleOutput out;
  out.loss = outputs[0];
  const auto scalar = [](double x) { return at::scalar_tensor(x, at::dtype(at::kDouble)); };
  out.stats = {scalar(v[0]), scalar(v[1]), scalar(v[2]), scalar(v[3]), scalar(v[4]), scalar(v[5])};
  return out;
}

}  // namespace

// ------------------------------------------------------------------ autograd Functions

namespace {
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
  Tensor stats =
      at::tensor(std::vector<double>{r.loss, r.nll, r.kl, r.inlier_fraction, r.mean, r.std},
                 at::dtype(at::kDouble));
  ctx->mark_non_differentiable({stats});
  return {at::scalar_tensor(r.loss, pred.options()), stats};
}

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
  rethrow_as_torch([&] {
    if (x.scalar_type() == at::kDouble)
      sedloss::soft_histogram<double>(const_view<double>(x), c, o, hist, mask_bytes(mask),
                                      at::get_num_threads());
    else
      sedloss::soft_histogram<float>(const_view<float>(x), c, o, hist, mask_bytes(mask),
                                     at::get_num_threads());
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
    rethrow_as_torch([&] {
      if (x.scalar_type() == at::kDouble)
        sedloss::soft_histogram_backward<double>(const_view<double>(x), c, o, g,
                                                 view<double>(grad_x), gc, mask_bytes(mask),
                                                 at::get_num_threads());
      else
        sedloss::soft_histogram_backward<float>(const_view<float>(x), c, o, g, view<float>(grad_x),
                                                gc, mask_bytes(mask), at::get_num_threads());
      return 0;
    });
    grad_centres = detail::from_host(gc, centres.options());
  }
  return {grad_x, grad_centres, Tensor(), Tensor(), Tensor(), Tensor()};
}

Tensor HistogramKLFunction::forward(AutogradContext* ctx, const Tensor& p, const Tensor& q,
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
    const double kl = rethrow_as_torch([&] { return sedloss::kl_divergence(hp, hq, gp, gq); });
    value = at::scalar_tensor(kl, p.options());
    grad_p = detail::from_host(gp, p.options());
    grad_q = detail::from_host(gq, q.options());
  }
  save_input_gradients(ctx, grad_p, grad_q);
  return value;
}

variable_list HistogramKLFunction::backward(AutogradContext* ctx, variable_list grad_outputs) {
  return scaled_input_gradients(ctx, grad_outputs, /*input_count=*/3, "HistogramKLFunction");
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
    const mask_view m = mask_bytes(mask);
    auto run = [&](auto zero) {
      using Scalar = decltype(zero);
      const span<const Scalar> e = const_view<Scalar>(error), s = const_view<Scalar>(log_sigma);
      const span<Scalar> ge = view<Scalar>(grad_error), gs = view<Scalar>(grad_log_sigma);
      double n = 0.0, sum = 0.0;
      for (std::size_t i = 0; i < e.size(); ++i) n += (m.empty() || m[i]) ? 1.0 : 0.0;
      for (std::size_t i = 0; i < e.size(); ++i) {
        if (!(m.empty() || m[i])) {
          ge[i] = gs[i] = Scalar(0);
          continue;
        }
        const sedloss::nll_value v = sedloss::nll(
            sedloss::likelihood::laplace, static_cast<double>(e[i]), static_cast<double>(s[i]));
        sum += v.value;
        ge[i] = static_cast<Scalar>(v.d_error / n);
        gs[i] = static_cast<Scalar>(v.d_log_sigma / n);
      }
      return n > 0 ? sum / n : 0.0;
    };
    const double mean = error.scalar_type() == at::kDouble ? run(double(0)) : run(float(0));
    value = at::scalar_tensor(mean, error.options());
  }
  save_input_gradients(ctx, grad_error, grad_log_sigma);
  return value;
}

variable_list LaplaceNLLFunction::backward(AutogradContext* ctx, variable_list grad_outputs) {
  return scaled_input_gradients(ctx, grad_outputs, /*input_count=*/4, "LaplaceNLLFunction");
}

// ------------------------------------------------------------------ functional interface

ScaleOutput sed_loss_scale(const Tensor& pred, const Tensor& log_sigma, const Tensor& gt,
                           const SEDLossOptions& options, const Tensor& mask) {
  const detail::scale_config config = detail::make_scale_config(options);
  const bool uses_sigma = config.core.type != sedloss::loss_type::smooth_l1;
  check_floating("sed_loss_scale", "gt", gt);
  check_floating("sed_loss_scale", "pred", pred);
  check_like("sed_loss_scale", "pred", pred, "gt", gt);
  if (uses_sigma) {
    check_floating("sed_loss_scale", "log_sigma", log_sigma);
    check_like("sed_loss_scale", "log_sigma", log_sigma, "gt", gt);
  }
  return run_scale(pred, log_sigma, gt, prepare_mask("sed_loss_scale", mask, "gt", gt), config);
}

Tensor soft_histogram(const Tensor& x, const Tensor& centres, double lambda1, double lambda2,
                      const Tensor& mask, bool force_aten) {
  check_floating("soft_histogram", "x", x);
  check_floating("soft_histogram", "centres", centres);
  TORCH_CHECK(centres.dim() == 1 && centres.numel() >= 2,
              "soft_histogram: centres must be 1-D with at least 2 elements, got shape ",
              centres.sizes());
  TORCH_CHECK(centres.device() == x.device(), "soft_histogram: centres is on ", centres.device(),
              " but x is on ", x.device());
  TORCH_CHECK(std::isfinite(lambda1) && std::isfinite(lambda2) && lambda2 > 0.0,
              "soft_histogram: lambda1 = ", lambda1, ", lambda2 = ", lambda2,
              ": need finite values and lambda2 > 0");
  const at::ScalarType dtype = compute_dtype(x);
  return SoftHistogramFunction::apply(x.to(dtype).contiguous(), centres.to(dtype).contiguous(),
                                      optional(prepare_mask("soft_histogram", mask, "x", x)),
                                      lambda1, lambda2, force_aten);
}

Tensor histogram_kl(const Tensor& p, const Tensor& q, bool force_aten) {
  check_floating("histogram_kl", "p", p);
  check_floating("histogram_kl", "q", q);
  TORCH_CHECK(p.dim() == 1, "histogram_kl: p must be 1-D, got shape ", p.sizes());
  check_like("histogram_kl", "q", q, "p", p);
  const at::ScalarType dtype = compute_dtype(p, q);
  return HistogramKLFunction::apply(p.to(dtype).contiguous(), q.to(dtype).contiguous(), force_aten);
}

Tensor laplace_nll(const Tensor& error, const Tensor& log_sigma, const Tensor& mask,
                   bool force_aten) {
  check_floating("laplace_nll", "error", error);
  check_floating("laplace_nll", "log_sigma", log_sigma);
  check_like("laplace_nll", "log_sigma", log_sigma, "error", error);
  const at::ScalarType dtype = compute_dtype(error, log_sigma);
  return LaplaceNLLFunction::apply(error.to(dtype).contiguous(), log_sigma.to(dtype).contiguous(),
                                   optional(prepare_mask("laplace_nll", mask, "error", error)),
                                   force_aten);
}

// ------------------------------------------------------------------ module

SEDLossImpl::SEDLossImpl(SEDLossOptions options_) : options(std::move(options_)) { reset(); }

void SEDLossImpl::reset() { (void)detail::make_scale_config(options); }

void SEDLossImpl::pretty_print(std::ostream& stream) const {
  stream << "sedloss::torch::SEDLoss(loss_type=" << options.loss_type()
         << ", n_bins=" << options.n_bins() << ", bin_scale=" << options.bin_scale()
         << ", inliers=" << options.inliers() << ", k=" << options.k() << ")";
}

SEDLossOutput SEDLossImpl::forward(const std::vector<Tensor>& disp_scales,
                                   const std::vector<Tensor>& log_sigma_scales, const Tensor& gt,
                                   const Tensor& mask) {
  // Parsed per call (a few string compares and m powers): edits of `options` always apply.
  const detail::scale_config config = detail::make_scale_config(options);
  const bool uses_sigma = config.core.type != sedloss::loss_type::smooth_l1;
  const std::size_t count = disp_scales.size();
  TORCH_CHECK(count >= 1, "SEDLoss: disp_scales is empty, need at least one scale");
  TORCH_CHECK(log_sigma_scales.size() == count || (!uses_sigma && log_sigma_scales.empty()),
              "SEDLoss: log_sigma_scales has ", log_sigma_scales.size(),
              " tensors, disp_scales has ", count,
              uses_sigma ? "" : " (it may be empty for smooth_l1)");
  TORCH_CHECK(options.weights().size() >= count, "SEDLoss: options.weights has ",
              options.weights().size(), " values for ", count, " scales");
  check_floating("SEDLoss", "gt", gt);
  const Tensor valid = prepare_mask("SEDLoss", mask, "gt", gt);
  for (std::size_t k = 0; k < count; ++k) {
    const std::string d_name = "disp_scales[" + std::to_string(k) + "]";
    check_floating("SEDLoss", d_name, disp_scales[k]);
    check_like("SEDLoss", d_name, disp_scales[k], "gt", gt);
    if (uses_sigma) {
      const std::string s_name = "log_sigma_scales[" + std::to_string(k) + "]";
      check_floating("SEDLoss", s_name, log_sigma_scales[k]);
      check_like("SEDLoss", s_name, log_sigma_scales[k], "gt", gt);
    }
  }
  SEDLossOutput out;
  out.scales.reserve(count);
  for (std::size_t k = 0; k < count; ++k) {
    ScaleOutput r;
    try {
      r = run_scale(disp_scales[k], uses_sigma ? log_sigma_scales[k] : Tensor(), gt, valid, config);
    } catch (const c10::Error& e) {
      TORCH_CHECK(false, "SEDLoss: scale ", k, " (disp_scales[", k,
                  "]): ", e.what_without_backtrace());
    }
    const Tensor weighted = r.loss * options.weights()[k];
    out.total = k == 0 ? weighted : out.total + weighted;
    out.scales.push_back(std::move(r.stats));
  }
  return out;
}

}  // namespace torch
}  // namespace sedloss
