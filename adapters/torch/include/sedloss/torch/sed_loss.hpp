#pragma once
/// \file sed_loss.hpp
/// LibTorch adapter: the SEDNet loss as a torch-style module (`sedloss::torch::SEDLoss`) and
/// as autograd Functions whose backward is the library's analytic gradient.
///
/// CPU tensors run the fused sedloss kernels (no n×m tensor is ever created; the gradients are
/// written straight into the gradient tensors' memory). Tensors on any other device (CUDA, MPS,
/// …) run the same analytic forward and backward written with ATen tensor ops (not autograd of
/// the formula). float32 and float64 are computed in their own precision (the fused path
/// accumulates in double); float16 / bfloat16 inputs are upcast to float32.
///
/// Semantics (paper eq. 2–6 and §3.4, reference SEDNet `models/loss.py`; docs/design.md), per
/// scale with the n valid pixels (`mask`, or `0 < gt < max_disp` when no mask is given),
/// ε = |d̂ − d|, s = log σ:
///   μ = mean ε, b = unbiased std ε, C_j = μ + α_j·b (gradient flows through μ and b; by
///   default rounded to float32 as the reference does, see SEDLossOptions::float32_centres),
///   H(j) = (1/n) Σ_i softmax_j(λ1·exp(−(C_j − x_i)²/λ2)) for x = ε and x = σ = e^s,
///   UC:  loss = mean_inliers(ε·e^{−s} + s) + Σ_j H_ε(j)(log H_ε(j) − log H_σ(j)),
///   KG:  loss = mean_inliers(ε·e^{−s} + s),
///   smooth_l1: loss = mean_inliers smoothL1_{β=1}(d̂ − d),
///   total = Σ_k weights[k]·loss_k (scales coarsest first).
/// Defined edge cases (the reference returns NaN or differs): no valid pixel → loss 0 with
/// zero gradient; no inlier → mean over all valid pixels without the KL; n = 1 or b = 0 →
/// b = 0, KL = 0 (both histograms uniform) and no gradient through b; ∂|x|/∂x = 0 at x = 0.

#include <torch/arg.h>
#include <torch/csrc/autograd/custom_function.h>
#include <torch/nn/cloneable.h>
#include <torch/nn/pimpl.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "sedloss/losses/reducer.hpp"

namespace sedloss::torch {

/// Options of SEDLoss, fluent (`SEDLossOptions().loss_type("KG").n_bins(50)`).
/// Defaults are the published SEDNet configuration (reference `UC` loss, 11 log bins,
/// adaptive two-sided inliers with k = 3, scale weights 0.5, 0.5, 0.7, 1.0) with the
/// reference's float32 bin centres (float32_centres); the numeric options are checked by the
/// core's option checks (sedloss::check_bin_options, check_soft_histogram_options,
/// check_inlier_options).
struct SEDLossOptions {
  /// "UC" (SEDNet: NLL + KL), "KG" (NLL only), "smooth_l1" (GwcNet baseline, no uncertainty).
  TORCH_ARG(std::string, loss_type) = "UC";
  /// Number m of histogram bins (≥ 2).
  TORCH_ARG(int64_t, n_bins) = 11;
  /// Bin schedule: "log" (α_j = 10^(j·log10(1+α_max)/(m−1)) − 1) or "line" / "linear"
  /// (α_j = j·α_max/(m−1)).
  TORCH_ARG(std::string, bin_scale) = "log";
  /// Largest bin coefficient α_{m−1} (the reference fixes it to 5).
  TORCH_ARG(double, alpha_max) = 5.0;
  /// Soft-assignment weight scale λ1 and kernel width λ2 (paper eq. 4; reference 10 and 5).
  TORCH_ARG(double, lambda1) = 10.0;
  TORCH_ARG(double, lambda2) = 5.0;
  /// Inlier rule of the likelihood term: "none"; "hard" (ε < k); "soft" (|ε − μ| < k·b, the
  /// reference, two-sided); "soft_one_sided" (ε < μ + k·b, the paper's wording).
  TORCH_ARG(std::string, inliers) = "soft";
  TORCH_ARG(double, k) = 3.0;
  /// Scale weights c_k, coarsest first: exactly one per scale (as sedloss::sed_loss_multi_scale;
  /// the defaults are sedloss::default_scale_weights(), for the reference's K = 4 scales).
  TORCH_ARG(std::vector<double>, weights) = std::vector<double>{0.5, 0.5, 0.7, 1.0};
  /// Validity rule 0 < gt < max_disp, used when no mask is passed.
  TORCH_ARG(double, max_disp) = 192.0;
  /// true: no gradient through μ and b into the bin centres.
  TORCH_ARG(bool, detach_centres) = false;
  /// true (default, as the reference module): bin coefficients and centres in float32, as the
  /// reference computes them (torch.logspace / linspace at their default float32, and
  /// `μ + α·b` stays float32 since the 1-d float32 α wins type promotion over the 0-d μ, b):
  /// α_j as torch's float32 logspace/linspace, C_j = fl32(fl32(μ) + fl32(α_j·fl32(b))), used
  /// in the input dtype; the gradient flows with the same float α_j. false: exact double
  /// centres μ + α_j·b (the core's default, sedloss::bin_options::float32_centres). The
  /// reference is reproduced only with true: then the loss agrees to ~1e-16 relative and the
  /// gradients to ~1e-8 (max-norm relative; the reference's autograd also rounds ∂L/∂C_j to
  /// float32). With false the loss differs by up to ~1.5e-8 relative (at 50 bins), the log σ
  /// gradients by up to ~1.2e-5 and single disparity-gradient elements by up to ~1e-4
  /// (tests/torch/test_sed_loss.cpp prints the differences on its data).
  TORCH_ARG(bool, float32_centres) = true;
  /// "laplace" (ε/σ + log σ, the paper) or "gaussian" (ε²/(2σ²) + log σ).
  TORCH_ARG(std::string, likelihood) = "laplace";
  /// Optional cross-process sum of the loss statistics (data-parallel training, see
  /// sedloss/losses/reducer.hpp). Every process then gets the loss of the whole batch and the
  /// gradient of its own part; all processes must make the same calls.
  TORCH_ARG(std::shared_ptr<const sedloss::reducer>, reducer) = nullptr;
  /// Run the ATen-op implementation even for CPU tensors (tests, comparisons).
  TORCH_ARG(bool, force_aten) = false;
  /// true: the CPU path evaluates every (pixel, bin) pair by its exponentials even for float32
  /// inputs, which otherwise go through tabulated histograms on large batches
  /// (sedloss::histogram_evaluation; within float's rounding of each other).
  TORCH_ARG(bool, exact_histograms) = false;
  /// Weight λ of an extra soft density–EPE AUC term λ·A per scale (sedloss/losses/soft_auc.hpp;
  /// A ×100 as the AUC Est. metric): 0 (default) is the published loss, unchanged bit for bit.
  /// Needs log σ (UC or KG) and no reducer.
  TORCH_ARG(double, lambda_auc) = 0.0;
  /// The soft AUC's points P (densities 0, 1/(P−1), …, 1) and temperature τ.
  TORCH_ARG(int64_t, auc_points) = 21;
  TORCH_ARG(double, auc_temperature) = 0.5;
};

/// Statistics of one set of pixels (the valid ones or the inliers), as the reference trainer
/// logs them (its key in brackets): detached 0-d float64 CPU tensors (sedloss::
/// pixel_set_statistics; means 0 for an empty set, unbiased standard deviations, 0 below two
/// pixels).
struct PixelSetStats {
  ::torch::Tensor count;           ///< pixels in the set
  ::torch::Tensor mean_nll;        ///< mean ℓ ["loss" minus the KL]
  ::torch::Tensor mean_distance;   ///< mean ε/σ (laplace) or ε²/(2σ²) ["loss_mdist"]
  ::torch::Tensor mean_log_sigma;  ///< mean s ["loss_logs"]
  ::torch::Tensor mean_error;      ///< mean ε ["avg_epe"]
  ::torch::Tensor std_error;       ///< std of ε ["std_epe"]
  ::torch::Tensor std_sigma;       ///< std of σ ["std_s"]
};

/// Per-scale breakdown for logging: detached 0-d float64 CPU tensors. The reference's "loss/k"
/// is valid.mean_nll + kl, its "loss/inlier/k" inliers.mean_nll + kl.
struct ScaleStats {
  ::torch::Tensor loss;             ///< loss_k (before the scale weight)
  ::torch::Tensor nll;              ///< the likelihood mean (smooth-L1 mean for smooth_l1)
  ::torch::Tensor kl;               ///< the KL term that entered loss_k (0 if none)
  ::torch::Tensor inlier_fraction;  ///< inliers / valid pixels, in [0, 1] (reference logs ×100)
  ::torch::Tensor mean;             ///< μ of the errors
  ::torch::Tensor std;              ///< unbiased b of the errors
  PixelSetStats valid;              ///< over the valid pixels
  PixelSetStats inliers;            ///< over the inliers
  ::torch::Tensor soft_auc;         ///< A of the lambda_auc term (0 when lambda_auc = 0)
};

/// Result of SEDLoss::forward.
struct SEDLossOutput {
  ::torch::Tensor total;           ///< Σ_k c_k·loss_k, 0-d, differentiable
  std::vector<ScaleStats> scales;  ///< one per scale, coarsest first
};

/// Result of one scale: the differentiable loss and its breakdown.
struct ScaleOutput {
  ::torch::Tensor loss;  ///< 0-d, on the input's device, in the compute dtype
  ScaleStats stats;
};

/// The SEDNet multi-scale loss as a LibTorch module.
///   auto loss = sedloss::torch::SEDLoss(sedloss::torch::SEDLossOptions().n_bins(11));
///   auto out = loss(disp_scales, log_sigma_scales, gt);  out.total.backward();
class SEDLossImpl : public ::torch::nn::Cloneable<SEDLossImpl> {
 public:
  explicit SEDLossImpl(SEDLossOptions options_ = {});

  /// \param disp_scales      K ≥ 1 predicted disparity maps, coarsest first, each of gt's shape
  ///                         (typically [B,H,W]); floating point, any strides.
  ///                         options.weights must hold exactly K values.
  /// \param log_sigma_scales K predicted log-uncertainty maps s = log σ (same shapes); may be
  ///                         empty for smooth_l1 (ignored there).
  /// \param gt               ground-truth disparity.
  /// \param mask             optional bool/uint8 validity mask (nonzero = valid) of gt's shape;
  ///                         replaces the rule 0 < gt < max_disp.
  SEDLossOutput forward(const std::vector<::torch::Tensor>& disp_scales,
                        const std::vector<::torch::Tensor>& log_sigma_scales,
                        const ::torch::Tensor& gt, const ::torch::Tensor& mask = {});

  /// Validates the options (TORCH_CHECK naming the option). The module holds no parameters or
  /// buffers; the options are parsed again by every call, so edits of `options` always apply.
  void reset() override;

  void pretty_print(std::ostream& stream) const override;

  SEDLossOptions options;
};

/// The module holder (what TORCH_MODULE(SEDLoss) would declare; spelled out because inside
/// namespace sedloss::torch the macro's unqualified `torch::nn` would name this namespace).
class SEDLoss : public ::torch::nn::ModuleHolder<SEDLossImpl> {
 public:
  using ::torch::nn::ModuleHolder<SEDLossImpl>::ModuleHolder;
  using Impl = SEDLossImpl;
};

// ------------------------------------------------------------------ functional interface

/// One scale of the loss (see the file comment); `options.weights` is not used.
/// Names in error messages: 'pred', 'log_sigma', 'gt', 'mask'.
ScaleOutput sed_loss_scale(const ::torch::Tensor& pred, const ::torch::Tensor& log_sigma,
                           const ::torch::Tensor& gt, const SEDLossOptions& options = {},
                           const ::torch::Tensor& mask = {});

/// Soft histogram (paper eq. 4–5) of the elements of `x` where `mask` is nonzero (all when
/// undefined): H_j = (1/n) Σ_i softmax_j(λ1·exp(−(C_j − x_i)²/λ2)). Returns [m] in x's
/// (compute) dtype; differentiable in x and `centres` ([m]). No sample → H = 0.
::torch::Tensor soft_histogram(const ::torch::Tensor& x, const ::torch::Tensor& centres,
                               double lambda1 = 10.0, double lambda2 = 5.0,
                               const ::torch::Tensor& mask = {}, bool force_aten = false);

/// KL(p ‖ q) = Σ_j p_j (log p_j − log q_j) of two [m] histograms (paper eq. 6, the reference's
/// kl_div(log q, p, reduction='sum'); sedloss::kl_divergence on CPU); 0-d, differentiable in
/// both.
::torch::Tensor kl_divergence(const ::torch::Tensor& p, const ::torch::Tensor& q,
                              bool force_aten = false);

/// Laplace negative log-likelihood mean_i(ε_i·e^{−s_i} + s_i) (paper eq. 2; the core's
/// sedloss::nll per element on CPU) over the elements where `mask` is nonzero (all when
/// undefined); 0-d, differentiable in `error` and `log_sigma`. No element → 0.
::torch::Tensor laplace_nll(const ::torch::Tensor& error, const ::torch::Tensor& log_sigma,
                            const ::torch::Tensor& mask = {}, bool force_aten = false);

/// The APE loss mean_I |ε − σ| over the valid pixels I (mask nonzero, or 0 < gt < max_disp),
/// ε = |pred − gt|, σ = e^{log_sigma} (sedloss::ape_loss on CPU); 0-d, differentiable in pred
/// and log_sigma (subgradient 0 at ε = σ). No valid pixel → 0.
::torch::Tensor ape_loss(const ::torch::Tensor& pred, const ::torch::Tensor& log_sigma,
                         const ::torch::Tensor& gt, const ::torch::Tensor& mask = {},
                         double max_disp = 192.0, bool force_aten = false);

/// The soft density–EPE AUC (×100) of the valid pixels (sedloss::soft_auc on CPU; its file
/// comment has the construction and its limit): 0-d, differentiable in pred and log_sigma, the
/// cuts detached. `points` P ≥ 2, `temperature` τ ≥ 0. No valid pixel → 0.
::torch::Tensor soft_auc(const ::torch::Tensor& pred, const ::torch::Tensor& log_sigma,
                         const ::torch::Tensor& gt, const ::torch::Tensor& mask = {},
                         int64_t points = 21, double temperature = 0.5, double max_disp = 192.0,
                         bool force_aten = false);

// ------------------------------------------------------------------ autograd Functions

namespace detail {
struct scale_config;  // parsed options + bin coefficients (src/detail.hpp, src/options.cpp)
}  // namespace detail

/// Soft histogram; inputs contiguous, same dtype/device; mask uint8/bool or absent.
/// (Optional tensors are c10::optional: autograd Functions take no undefined Tensor.)
struct SoftHistogramFunction : public ::torch::autograd::Function<SoftHistogramFunction> {
  static ::torch::Tensor forward(::torch::autograd::AutogradContext* ctx, const ::torch::Tensor& x,
                                 const ::torch::Tensor& centres,
                                 const c10::optional<::torch::Tensor>& mask, double lambda1,
                                 double lambda2, bool force_aten);
  static ::torch::autograd::variable_list backward(::torch::autograd::AutogradContext* ctx,
                                                   ::torch::autograd::variable_list grad_outputs);
};

/// Histogram KL divergence KL(p ‖ q); inputs [m], same dtype/device.
struct KLDivergenceFunction : public ::torch::autograd::Function<KLDivergenceFunction> {
  static ::torch::Tensor forward(::torch::autograd::AutogradContext* ctx, const ::torch::Tensor& p,
                                 const ::torch::Tensor& q, bool force_aten);
  static ::torch::autograd::variable_list backward(::torch::autograd::AutogradContext* ctx,
                                                   ::torch::autograd::variable_list grad_outputs);
};

/// Laplace NLL mean; inputs contiguous, same shape/dtype/device.
struct LaplaceNLLFunction : public ::torch::autograd::Function<LaplaceNLLFunction> {
  static ::torch::Tensor forward(::torch::autograd::AutogradContext* ctx,
                                 const ::torch::Tensor& error, const ::torch::Tensor& log_sigma,
                                 const c10::optional<::torch::Tensor>& mask, bool force_aten);
  static ::torch::autograd::variable_list backward(::torch::autograd::AutogradContext* ctx,
                                                   ::torch::autograd::variable_list grad_outputs);
};

/// APE loss and soft AUC of pred, log σ and gt (contiguous, same shape/dtype/device; mask
/// uint8/bool or absent); the gradients are computed with the value and scaled in backward.
struct APELossFunction : public ::torch::autograd::Function<APELossFunction> {
  static ::torch::Tensor forward(::torch::autograd::AutogradContext* ctx,
                                 const ::torch::Tensor& pred, const ::torch::Tensor& log_sigma,
                                 const ::torch::Tensor& gt,
                                 const c10::optional<::torch::Tensor>& mask, double max_disp,
                                 bool force_aten);
  static ::torch::autograd::variable_list backward(::torch::autograd::AutogradContext* ctx,
                                                   ::torch::autograd::variable_list grad_outputs);
};
struct SoftAUCFunction : public ::torch::autograd::Function<SoftAUCFunction> {
  static ::torch::Tensor forward(::torch::autograd::AutogradContext* ctx,
                                 const ::torch::Tensor& pred, const ::torch::Tensor& log_sigma,
                                 const ::torch::Tensor& gt,
                                 const c10::optional<::torch::Tensor>& mask, int64_t points,
                                 double temperature, double max_disp, bool force_aten);
  static ::torch::autograd::variable_list backward(::torch::autograd::AutogradContext* ctx,
                                                   ::torch::autograd::variable_list grad_outputs);
};

/// One scale of the SEDNet loss. Outputs {loss (0-d), stats ([21] float64 CPU, not
/// differentiable: loss, nll, kl, inlier_fraction, mean, std, the valid and the inlier
/// PixelSetStats (7 each), soft_auc)}. The gradient is computed
/// together with the forward (one fused pass) and scaled by the incoming gradient in backward;
/// double backward is not supported. Inputs contiguous, same dtype/device (sed_loss_scale()
/// prepares them).
struct SEDLossScaleFunction : public ::torch::autograd::Function<SEDLossScaleFunction> {
  static ::torch::autograd::variable_list forward(::torch::autograd::AutogradContext* ctx,
                                                  const ::torch::Tensor& pred,
                                                  const c10::optional<::torch::Tensor>& log_sigma,
                                                  const ::torch::Tensor& gt,
                                                  const c10::optional<::torch::Tensor>& mask,
                                                  const detail::scale_config& config,
                                                  bool need_grad_pred, bool need_grad_log_sigma);
  static ::torch::autograd::variable_list backward(::torch::autograd::AutogradContext* ctx,
                                                   ::torch::autograd::variable_list grad_outputs);
};

}  // namespace sedloss::torch
