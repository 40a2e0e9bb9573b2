/// \file aten_path.cpp
/// The analytic forward and backward of the loss written with ATen tensor ops, so that it runs
/// on any device (CUDA, MPS, ...). Same formulas, passes and reducer stages as the fused core
/// (sedloss/losses/sed_loss.hpp); the soft assignments are made chunk by chunk (a bounded
/// workspace, no n×m matrix), recomputed in the backward.
/// Explicit formulas throughout: no autograd is recorded here.

#include <algorithm>
#include <cmath>

#include "detail.hpp"

namespace sedloss::torch::detail {

std::vector<double> to_host(const at::Tensor& t) {
  // Move first, convert on the host: some devices (MPS) have no float64.
  const at::Tensor host = t.detach().to(at::kCPU).to(at::kDouble).contiguous();
  const double* data = host.data_ptr<double>();
  return std::vector<double>(data, data + host.numel());
}

at::Tensor from_host(const std::vector<double>& values, const at::TensorOptions& like) {
  return at::tensor(values, at::dtype(at::kDouble)).to(like.dtype()).to(like.device());
}

namespace {

using at::Tensor;

/// Soft assignments (paper eq. 4–5) of chunks of samples to m centres, in the layout [m, chunk]:
/// bins as rows and pixels contiguous, so that every op is one long contiguous pass. Four reused
/// [m, chunk] buffers are the whole workspace: bounded whatever n (2^18 elements each, 1 MiB in
/// float). No matrix products: on the CPU they would go to a BLAS whose threads the caller's
/// thread setting does not reach.
class chunked_assignment {
 public:
  /// At most this many (pixel, bin) pairs per buffer.
  static constexpr int64_t max_elements = int64_t{1} << 18;

  chunked_assignment(const Tensor& centres, double lambda1, double lambda2, int64_t n)
      : m_(centres.numel()),
        chunk_(std::min(n, std::max<int64_t>(1024, max_elements / m_))),
        lambda1_(lambda1),
        lambda2_(lambda2),
        // w_ij ∈ [min(λ1, 0), max(λ1, 0)], so exp(w_ij − max(λ1, 0)) ∈ [e^{−|λ1|}, 1]: no
        // overflow, and no underflow to 0 while |λ1| stays below the limit of the dtype.
        constant_shift_(std::fabs(lambda1) <=
                        (centres.scalar_type() == at::kDouble ? 600.0 : 40.0)),
        centres_(centres.reshape({m_, 1})),
        zero_(at::zeros({}, centres.options())),
        minus_shift_(at::full({}, -std::max(lambda1, 0.0), centres.options())),
        diff_buffer_(at::empty({m_ * chunk_}, centres.options())),
        kernel_buffer_(at::empty_like(diff_buffer_)),
        p_buffer_(at::empty_like(diff_buffer_)),
        scratch_buffer_(at::empty_like(diff_buffer_)) {}

  int64_t chunk() const { return chunk_; }

  /// Fills diff, kernel and p ([m, x_part.numel()] views of the buffers) for x_part.
  void assign(const Tensor& x_part) {
    const int64_t c = x_part.numel();
    diff = matrix(diff_buffer_, c);
    kernel = matrix(kernel_buffer_, c);
    p = matrix(p_buffer_, c);
    at::sub_out(diff, centres_, x_part.reshape({1, c}));
    at::addcmul_out(kernel, zero_, diff, diff, -1.0 / lambda2_);
    kernel.exp_();
    if (constant_shift_) {
      at::add_out(p, minus_shift_, kernel, lambda1_);
    } else {  // the softmax's own shift: the per-pixel maximum of w
      at::mul_out(p, kernel, at::full({}, lambda1_, kernel.options()));
      p.sub_(p.amax(0, /*keepdim=*/true));
    }
    p.exp_();
    p.mul_(p.sum(0, /*keepdim=*/true).reciprocal_());
  }

  /// An [m, c] view of the fourth buffer, for the caller's intermediates.
  Tensor scratch(int64_t c) const { return matrix(scratch_buffer_, c); }

  Tensor diff;    // C_j − x_i
  Tensor kernel;  // exp(−(C_j − x_i)²/λ2); w_ij = λ1·kernel
  Tensor p;       // softmax_j(w_ij)

 private:
  Tensor matrix(const Tensor& buffer, int64_t c) const {
    return buffer.narrow(0, 0, m_ * c).view({m_, c});
  }

  int64_t m_, chunk_;
  double lambda1_, lambda2_;
  bool constant_shift_;
  Tensor centres_, zero_, minus_shift_;  // [m, 1] and 0-dim scalars on the device
  Tensor diff_buffer_, kernel_buffer_, p_buffer_, scratch_buffer_;
};

/// Σ_i p_ij of the soft assignments of x, chunk by chunk.
Tensor soft_assignment_sums(const Tensor& x, const Tensor& centres, double lambda1,
                            double lambda2) {
  Tensor sums = at::zeros_like(centres);
  if (x.numel() == 0) return sums;
  chunked_assignment a(centres, lambda1, lambda2, x.numel());
  for (int64_t start = 0; start < x.numel(); start += a.chunk()) {
    a.assign(x.slice(0, start, std::min(start + a.chunk(), x.numel())));
    sums += a.p.sum(1);
  }
  return sums;
}

/// The VJP of Σ_i p_ij for the upstream g ([m]): {∂/∂x (x's shape), ∂/∂centres ([m])},
/// recomputing the assignments chunk by chunk. softmax: ∂L/∂w_ij = p_ij (g_j − ḡ_i) with
/// ḡ_i = Σ_k p_ik g_k; then ∂w_ij/∂x_i = −∂w_ij/∂C_j = λ1·kernel_ij·2(C_j − x_i)/λ2.
std::pair<Tensor, Tensor> soft_assignment_sums_backward(const Tensor& x, const Tensor& centres,
                                                        double lambda1, double lambda2,
                                                        const Tensor& g) {
  Tensor grad_x = at::empty_like(x), grad_centres = at::zeros_like(centres);
  if (x.numel() == 0) return {grad_x, grad_centres};
  const Tensor g_column = g.reshape({-1, 1});
  const double scale = 2.0 * lambda1 / lambda2;
  chunked_assignment a(centres, lambda1, lambda2, x.numel());
  for (int64_t start = 0; start < x.numel(); start += a.chunk()) {
    const int64_t end = std::min(start + a.chunk(), x.numel());
    a.assign(x.slice(0, start, end));
    Tensor t = a.scratch(end - start);
    at::mul_out(t, a.p, g_column);
    t.addcmul_(a.p, t.sum(0, /*keepdim=*/true), -1.0);  // ∂L/∂w_ij
    t.mul_(a.kernel).mul_(a.diff);
    Tensor dx = grad_x.slice(0, start, end);
    at::sum_out(dx, t, 0);
    dx.mul_(scale);
    grad_centres.sub_(t.sum(1), scale);
  }
  return {grad_x, grad_centres};
}

void all_reduce(const sedloss::reducer* r, std::vector<double>& values) {
  if (r != nullptr) r->all_reduce_sum(values.data(), values.size());
}

/// The core's finiteness contract (every element, valid or not), with the first bad index.
void check_finite(const Tensor& x, const char* name, const char* where = "sed_loss_scale") {
  if (!x.defined() || at::isfinite(x).all().item<bool>()) return;
  const int64_t index =
      at::logical_not(at::isfinite(x)).reshape(-1).nonzero()[0][0].item<int64_t>();
  TORCH_CHECK(false, where, ": argument '", name, "' is not finite at index ", index);
}

/// check_finite of the three inputs of a per-pixel term.
void check_finite_inputs(const Tensor& pred, const Tensor& gt, const Tensor& log_sigma,
                         const char* where) {
  check_finite(pred, "pred", where);
  check_finite(gt, "gt", where);
  check_finite(log_sigma, "log_sigma", where);
}

Tensor valid_mask(const Tensor& gt, const Tensor& mask, double max_disp) {
  if (mask.defined()) return mask.ne(0);
  return at::logical_and(gt.gt(0), gt.lt(max_disp));
}

Tensor inlier_mask(const Tensor& e, const sedloss::inlier_options& o, double mean, double std) {
  switch (o.rule) {
    case sedloss::inlier_rule::none:
      return at::ones_like(e, e.options().dtype(at::kBool));
    case sedloss::inlier_rule::fixed:
      return e.lt(o.k);
    case sedloss::inlier_rule::adaptive:
      return (e - mean).abs().lt(o.k * std);
    case sedloss::inlier_rule::adaptive_one_sided:
      return e.lt(mean + o.k * std);
  }
  return at::ones_like(e, e.options().dtype(at::kBool));
}

}  // namespace

scale_result aten_sed_loss_scale(const Tensor& pred, const Tensor& log_sigma, const Tensor& gt,
                                 const Tensor& mask, const scale_config& config,
                                 bool need_grad_pred, bool need_grad_log_sigma) {
  const sedloss::sed_loss_options& o = config.core;
  const bool uses_sigma = o.type != sedloss::loss_type::smooth_l1;
  const bool is_uc = o.type == sedloss::loss_type::uc;
  const std::size_t m = config.alpha.size();
  const double lambda1 = o.histogram.lambda1, lambda2 = o.histogram.lambda2;
  check_finite(pred, "pred");
  check_finite(gt, "gt");
  if (uses_sigma) check_finite(log_sigma, "log_sigma");

  scale_result out;
  const bool want_pred = need_grad_pred, want_sigma = need_grad_log_sigma && uses_sigma;
  if (want_pred) out.grad_pred = at::zeros_like(pred);
  if (want_sigma) out.grad_log_sigma = at::zeros_like(log_sigma);

  const Tensor valid = valid_mask(gt, mask, o.max_disp);
  const Tensor d = pred.masked_select(valid) - gt.masked_select(valid);
  const Tensor e = d.abs();

  // Stage 1: count, Σε and Σs → μ and the reference of σ's logged moments.
  std::vector<double> stage1{
      static_cast<double>(e.numel()), e.sum().item<double>(),
      uses_sigma ? log_sigma.masked_select(valid).sum().item<double>() : 0.0};
  all_reduce(o.reduce, stage1);
  const double n = stage1[0];
  if (n == 0.0) return out;
  const double mean = stage1[1] / n;
  out.mean = mean;
  // As the core's pass 2: σ's moments about K = e^{mean s} (detail/sed_loss/tile_kernels.hpp).
  const sedloss::detail::pixel_statistics_settings references{
      mean, std::exp(std::clamp(stage1[2] / n, -700.0, 700.0)), uses_sigma};

  // Stage 2: Σ(ε − μ)² → b (unbiased).
  std::vector<double> stage2{(e - mean).square().sum().item<double>()};
  all_reduce(o.reduce, stage2);
  const double std_dev = n >= 2.0 ? std::sqrt(stage2[0] / (n - 1.0)) : 0.0;
  out.std = std_dev;

  // Stage 3: both histograms, likelihood sums over inliers and valid pixels, inlier count.
  const Tensor inliers = inlier_mask(e, o.inliers, mean, std_dev);
  Tensor s, inv_sigma, sigma, ell;
  if (uses_sigma) {
    s = log_sigma.masked_select(valid);
    inv_sigma = at::exp(-s);
    sigma = at::exp(s);
    ell = o.nll == sedloss::likelihood::laplace ? e * inv_sigma + s
                                                : 0.5 * (e * inv_sigma).square() + s;
  } else {
    ell = at::where(e.lt(1.0), 0.5 * e.square(), e - 0.5);
  }
  // C_j = μ + α_j·b; with float32_centres as torch's float32 ops: fl32(fl32(μ) +
  // fl32(α_j·fl32(b))).
  const Tensor centres = o.bins.float32_centres
                             ? (from_host(config.alpha, e.options().dtype(at::kFloat)) *
                                    static_cast<double>(static_cast<float>(std_dev)) +
                                static_cast<double>(static_cast<float>(mean)))
                                   .to(e.scalar_type())
                             : from_host(config.alpha, e.options()) * std_dev + mean;
  using namespace sedloss::detail;  // the pixel_sum layout of the core's pass 2
  std::vector<double> stage3(2 * m + pixel_sum_count, 0.0);
  double* pixel = stage3.data() + 2 * m;
  if (is_uc) {
    const std::vector<double> h_error = to_host(soft_assignment_sums(e, centres, lambda1, lambda2));
    const std::vector<double> h_sigma =
        to_host(soft_assignment_sums(sigma, centres, lambda1, lambda2));
    std::copy(h_error.begin(), h_error.end(), stage3.begin());
    std::copy(h_sigma.begin(), h_sigma.end(), stage3.begin() + static_cast<std::ptrdiff_t>(m));
  }
  const auto sum = [](const Tensor& t) { return t.sum().item<double>(); };
  pixel[nll_inliers] = sum(ell.masked_select(inliers));
  pixel[nll_valid] = sum(ell);
  pixel[inlier_count] = sum(inliers);
  const Tensor inlier_error = e.masked_select(inliers) - mean;
  pixel[error_inliers] = sum(inlier_error);
  pixel[error_squares_inliers] = sum(inlier_error.square());
  if (uses_sigma) {
    const Tensor shifted = sigma - references.sigma_reference;
    const Tensor inlier_shifted = shifted.masked_select(inliers);
    pixel[log_sigma_valid] = sum(s);
    pixel[log_sigma_inliers] = sum(s.masked_select(inliers));
    pixel[sigma_valid] = sum(shifted);
    pixel[sigma_squares_valid] = sum(shifted.square());
    pixel[sigma_inliers] = sum(inlier_shifted);
    pixel[sigma_squares_inliers] = sum(inlier_shifted.square());
  }
  all_reduce(o.reduce, stage3);

  const double n_inliers = pixel[inlier_count];
  const bool no_inlier = n_inliers == 0.0;
  out.inlier_fraction = n_inliers / n;
  sedloss::scale_breakdown logged;
  pixel_statistics(n, sedloss::moments{static_cast<std::size_t>(n), mean, std_dev}, pixel,
                   references, logged);
  out.valid = logged.valid;
  out.inliers = logged.inliers;
  out.nll = no_inlier ? out.valid.mean_nll : out.inliers.mean_nll;
  const bool kl_active = is_uc && !no_inlier && std_dev > 0.0;
  std::vector<double> grad_hist_error(m, 0.0), grad_hist_sigma(m, 0.0);
  if (kl_active) {
    std::vector<double> h_error(m), h_sigma(m);
    for (std::size_t j = 0; j < m; ++j) {
      h_error[j] = stage3[j] / n;
      h_sigma[j] = stage3[m + j] / n;
    }
    out.kl = sedloss::kl_divergence(h_error, h_sigma, grad_hist_error, grad_hist_sigma);
  }
  out.loss = out.nll + out.kl;
  aten_soft_auc_result auc;
  if (o.lambda_auc != 0.0) {
    sedloss::soft_auc_options auc_options = o.auc;
    auc = aten_soft_auc(e, s, auc_options, want_pred || want_sigma);
    out.soft_auc = auc.auc;
    out.loss += o.lambda_auc * auc.auc;
  }
  if (!want_pred && !want_sigma) return out;

  // Gradients for an upstream gradient of 1.
  const Tensor used = no_inlier ? at::ones_like(e) : inliers.to(e.scalar_type());
  const Tensor coef = used * (1.0 / (no_inlier ? n : n_inliers));
  Tensor grad_error, grad_s;
  if (uses_sigma) {
    if (o.nll == sedloss::likelihood::laplace) {
      grad_error = coef * inv_sigma;
      grad_s = coef * (1.0 - e * inv_sigma);
    } else {
      const Tensor scaled = (e * inv_sigma).square();
      grad_error = coef * e * inv_sigma.square();
      grad_s = coef * (1.0 - scaled);
    }
  } else {
    grad_error = coef * at::where(e.lt(1.0), e, at::ones_like(e));
  }
  const bool centre_path = kl_active && want_pred && !o.detach_centres;
  if (kl_active) {
    // ∂L/∂(Σ_i p_ij) = ∂KL/∂H(j) / n.
    std::vector<double> g_error(m), g_sigma(m);
    for (std::size_t j = 0; j < m; ++j) {
      g_error[j] = grad_hist_error[j] / n;
      g_sigma[j] = grad_hist_sigma[j] / n;
    }
    auto [dx_error, dc_error] = soft_assignment_sums_backward(e, centres, lambda1, lambda2,
                                                              from_host(g_error, e.options()));
    auto [dx_sigma, dc_sigma] = soft_assignment_sums_backward(sigma, centres, lambda1, lambda2,
                                                              from_host(g_sigma, e.options()));
    grad_error = grad_error + dx_error;
    // ∂L/∂s = ∂L/∂σ·σ; 0·∞ guarded as in the core.
    grad_s = grad_s + at::where(dx_sigma.eq(0), at::zeros_like(dx_sigma), dx_sigma * sigma);
    if (centre_path) {
      std::vector<double> grad_centres = to_host(dc_error + dc_sigma);
      all_reduce(o.reduce, grad_centres);
      const sedloss::centre_gradient g = sedloss::bin_centres_backward(config.alpha, grad_centres);
      const sedloss::moments stats{static_cast<std::size_t>(n), mean, std_dev};
      const sedloss::moments_vjp path =
          sedloss::moments_vjp_coefficients(stats, g.d_loss_d_mean, g.d_loss_d_std);
      grad_error = grad_error + path.constant + path.slope * (e - mean);
    }
  }
  if (o.lambda_auc != 0.0) {
    grad_error = grad_error + o.lambda_auc * auc.grad_error;
    grad_s = grad_s + o.lambda_auc * auc.grad_log_sigma;
  }
  if (want_pred) out.grad_pred.masked_scatter_(valid, grad_error * at::sign(d));
  if (want_sigma) out.grad_log_sigma.masked_scatter_(valid, grad_s);
  return out;
}

aten_soft_auc_result aten_soft_auc(const Tensor& e, const Tensor& s,
                                   const sedloss::soft_auc_options& o, bool need_grads) {
  using namespace sedloss::detail;  // the core's cut construction
  aten_soft_auc_result out;
  const auto n = static_cast<std::size_t>(e.numel());
  if (n == 0) {
    if (need_grads) out.grad_error = out.grad_log_sigma = at::zeros_like(e);
    return out;
  }
  // In double, as the core: a cut halfway between two float keys must not round onto either.
  const Tensor ed = e.reshape(-1).to(at::kDouble), sd = s.reshape(-1).detach().to(at::kDouble);
  const soft_cut_plan plan = plan_soft_cuts(n, o);
  std::vector<ranked_key> keys(plan.positions.size());
  if (!plan.positions.empty()) {
    const Tensor sorted = std::get<0>(sd.sort());
    const std::vector<int64_t> index(plan.positions.begin(), plan.positions.end());
    const Tensor values =
        sorted.index_select(0, at::tensor(index, at::dtype(at::kLong)).to(sorted.device()));
    const std::vector<double> v = to_host(values);
    const std::vector<double> less = to_host(at::searchsorted(sorted, values));
    const std::vector<double> upto =
        to_host(at::searchsorted(sorted, values, /*out_int32=*/false, /*right=*/true));
    for (std::size_t k = 0; k < keys.size(); ++k)
      keys[k] = {v[k], static_cast<std::size_t>(less[k]),
                 static_cast<std::size_t>(upto[k] - less[k])};
  }
  const std::vector<soft_cut> cuts = make_soft_cuts(n, o, plan, keys);
  const double a = 100.0 / static_cast<double>(o.points - 1), count = static_cast<double>(n);
  out.auc = 0.5 * a * ed.mean().item<double>();
  Tensor d_error, d_s;
  if (need_grads) {
    d_error = at::full_like(ed, 0.5 * a / count);
    d_s = at::zeros_like(ed);
  }
  for (const soft_cut& cut : cuts) {
    const Tensor x =
        cut.hard ? at::where(sd < cut.t, at::ones_like(sd),
                             at::where(sd > cut.t, -at::ones_like(sd), at::full_like(sd, cut.beta)))
                 : (cut.t - sd) * cut.inv_tau + cut.beta;
    const Tensor u = (0.5 * x + 0.5).clamp(0.0, 1.0);
    const Tensor g = u * u * u * (10.0 + u * (6.0 * u - 15.0));
    const double f = g.sum().item<double>(), y = (g * ed).sum().item<double>() / f;
    out.auc += a * y;
    if (!need_grads) continue;
    const double coef = a / f;
    d_error = d_error + coef * g;
    if (!cut.hard) {
      const Tensor v = u * (1.0 - u);
      d_s = d_s - (15.0 * cut.inv_tau * coef) * v * v * (ed - y);
    }
  }
  if (need_grads) {
    out.grad_error = d_error.to(e.scalar_type()).view_as(e);
    out.grad_log_sigma = d_s.to(e.scalar_type()).view_as(e);
  }
  return out;
}

pixel_term aten_ape_loss(const Tensor& pred, const Tensor& log_sigma, const Tensor& gt,
                         const Tensor& mask, double max_disp) {
  check_finite_inputs(pred, gt, log_sigma, "ape_loss");
  const Tensor valid = valid_mask(gt, mask, max_disp).to(pred.scalar_type());
  const Tensor d = pred - gt, sigma = at::exp(log_sigma);
  const Tensor side = at::sign(d.abs() - sigma) * valid;
  const double n = valid.sum().item<double>();
  pixel_term out;
  out.value = n > 0 ? ((d.abs() - sigma).abs() * valid).sum().item<double>() / n : 0.0;
  const double coef = n > 0 ? 1.0 / n : 0.0;
  out.grad_pred = side * at::sign(d) * coef;
  out.grad_log_sigma = -side * sigma * coef;
  return out;
}

pixel_term aten_soft_auc_term(const Tensor& pred, const Tensor& log_sigma, const Tensor& gt,
                              const Tensor& mask, const sedloss::soft_auc_options& options) {
  check_finite_inputs(pred, gt, log_sigma, "soft_auc");
  const Tensor valid = valid_mask(gt, mask, options.max_disp);
  const Tensor d = pred.masked_select(valid) - gt.masked_select(valid);
  const aten_soft_auc_result r =
      aten_soft_auc(d.abs(), log_sigma.masked_select(valid), options, /*need_grads=*/true);
  pixel_term out;
  out.value = r.auc;
  out.grad_pred = at::zeros_like(pred).masked_scatter_(valid, r.grad_error * at::sign(d));
  out.grad_log_sigma = at::zeros_like(log_sigma).masked_scatter_(valid, r.grad_log_sigma);
  return out;
}

at::Tensor aten_soft_histogram(const Tensor& x, const Tensor& centres, const Tensor& mask,
                               double lambda1, double lambda2) {
  const Tensor samples = mask.defined() ? x.masked_select(mask.ne(0)) : x.reshape(-1);
  const Tensor c = centres.to(x.scalar_type());
  if (samples.numel() == 0) return at::zeros_like(c);
  return soft_assignment_sums(samples, c, lambda1, lambda2) / static_cast<double>(samples.numel());
}

std::pair<at::Tensor, at::Tensor> aten_soft_histogram_backward(const Tensor& x,
                                                               const Tensor& centres,
                                                               const Tensor& mask, double lambda1,
                                                               double lambda2,
                                                               const Tensor& grad_hist) {
  const Tensor samples = mask.defined() ? x.masked_select(mask.ne(0)) : x.reshape(-1);
  const Tensor c = centres.to(x.scalar_type());
  Tensor grad_x = at::zeros_like(x);
  if (samples.numel() == 0) return {grad_x, at::zeros_like(c)};
  auto [dx, dc] = soft_assignment_sums_backward(
      samples, c, lambda1, lambda2,
      grad_hist.to(x.scalar_type()) / static_cast<double>(samples.numel()));
  if (mask.defined()) {
    grad_x.masked_scatter_(mask.ne(0), dx);
  } else {
    grad_x = dx.view_as(x);
  }
  return {grad_x, dc};
}

}  // namespace sedloss::torch::detail
