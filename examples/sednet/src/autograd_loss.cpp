#include "autograd_loss.hpp"

#include <cmath>
#include <sedloss/error.hpp>
#include <sedloss/losses/bins.hpp>
#include <sedloss/losses/option_names.hpp>
#include <string>

namespace sednet {
namespace {

using torch::Tensor;

/// A detached 0-d float64 CPU copy (what the fused loss's statistics are).
Tensor stat(const Tensor& t) { return t.detach().to(torch::kCPU, torch::kFloat64); }

/// α_j in float32, as the reference makes them (torch.logspace / linspace at the default dtype;
/// the core reproduces those values bit for bit).
Tensor bin_coefficients(const sedloss::torch::SEDLossOptions& o) {
  sedloss::bin_options bins;
  bins.count = static_cast<int>(o.n_bins());
  bins.schedule = sedloss::parse_bin_schedule(o.bin_scale());
  bins.alpha_max = o.alpha_max();
  return torch::tensor(sedloss::float32_bin_coefficients(bins), torch::kFloat64)
      .to(torch::kFloat32);
}

/// H_j = (1/n) Σ_i softmax_j(λ1·exp(−(C_j − x_i)²/λ2)): the reference's n×m soft assignment.
Tensor soft_histogram(const Tensor& x, const Tensor& centres, double lambda1, double lambda2) {
  const Tensor d = centres.unsqueeze(0) - x.unsqueeze(1);
  return torch::softmax(lambda1 * torch::exp(-(d * d) / lambda2), 1).mean(0);
}

/// Inliers of the likelihood term (not differentiated, as the reference's boolean index).
Tensor inlier_mask(const Tensor& error, const Tensor& mu, const Tensor& b,
                   const sedloss::torch::SEDLossOptions& o) {
  torch::NoGradGuard no_grad;
  const std::string& rule = o.inliers();
  if (rule == "soft") return (error - mu).abs() < o.k() * b;
  if (rule == "soft_one_sided") return error < mu + o.k() * b;
  if (rule == "hard") return error < o.k();
  return torch::ones_like(error, torch::kBool);
}

sedloss::torch::ScaleOutput scale_loss(const Tensor& disp, const Tensor& log_sigma,
                                       const Tensor& gt, const Tensor& valid, const Tensor& alpha,
                                       const sedloss::torch::SEDLossOptions& o) {
  sedloss::torch::ScaleOutput out;
  const Tensor d = disp.index({valid}), g = gt.index({valid});
  const Tensor error = (d - g).abs();
  const std::int64_t n = error.numel();
  const Tensor zero = torch::zeros({}, disp.options());
  if (n == 0) {
    // Zero, but still a function of the prediction: backward gives zero gradients.
    out.loss = disp.sum() * 0;
    out.stats.loss = out.stats.nll = out.stats.kl = out.stats.inlier_fraction = out.stats.mean =
        out.stats.std = stat(zero);
    return out;
  }
  const Tensor mu = error.mean();
  // One pixel has no spread: b = 0 without a gradient (SEDLoss's defined case).
  const Tensor b = n > 1 ? error.std() : zero;
  const Tensor inliers = inlier_mask(error, mu, b, o);
  const std::int64_t n_inliers = inliers.sum().item<std::int64_t>();

  Tensor ell, kl = zero;
  if (o.loss_type() == "smooth_l1") {
    ell = torch::smooth_l1_loss(d, g, at::Reduction::None);
  } else {
    const Tensor s = log_sigma.index({valid});
    const Tensor sigma = torch::exp(s);
    ell = error / sigma + s;  // Laplace NLL
    if (o.loss_type() == "UC") {
      // The reference's centres are float32 (the 1-d float32 α wins type promotion).
      Tensor centres =
          o.float32_centres()
              ? (mu.to(torch::kFloat32) + alpha * b.to(torch::kFloat32)).to(error.scalar_type())
              : mu + alpha.to(error.scalar_type()) * b;
      if (o.detach_centres()) centres = centres.detach();
      const Tensor h_error = soft_histogram(error, centres, o.lambda1(), o.lambda2());
      const Tensor h_sigma = soft_histogram(sigma, centres, o.lambda1(), o.lambda2());
      kl = torch::kl_div(h_sigma.log(), h_error, at::Reduction::Sum);
    }
  }
  Tensor nll;
  if (n_inliers > 0) {
    nll = ell.index({inliers}).mean();
    out.loss = nll + kl;
  } else {
    nll = ell.mean();  // no inlier: all valid pixels, no KL
    kl = zero;
    out.loss = nll;
  }
  out.stats.loss = stat(out.loss);
  out.stats.nll = stat(nll);
  out.stats.kl = stat(kl);
  out.stats.inlier_fraction =
      torch::tensor(static_cast<double>(n_inliers) / static_cast<double>(n), torch::kFloat64);
  out.stats.mean = stat(mu);
  out.stats.std = stat(b);
  return out;
}

}  // namespace

void check_autograd_loss_options(const sedloss::torch::SEDLossOptions& o) {
  const std::string& t = o.loss_type();
  SEDLOSS_CHECK(t == "UC" || t == "KG" || t == "smooth_l1",
                "--loss_impl autograd: --loss_type " << t << " is not implemented");
  SEDLOSS_CHECK(o.bin_scale() == "log" || o.bin_scale() == "line",
                "--loss_impl autograd: --bin_scale " << o.bin_scale() << " is not implemented");
  const std::string& rule = o.inliers();
  SEDLOSS_CHECK(rule == "soft" || rule == "soft_one_sided" || rule == "hard" || rule == "none",
                "--loss_impl autograd: --mask " << rule << " is not implemented");
  SEDLOSS_CHECK(o.n_bins() >= 2, "--loss_impl autograd: --n_bins " << o.n_bins() << " < 2");
  SEDLOSS_CHECK(
      o.lambda_auc() == 0.0,
      "--loss_impl autograd has no soft AUC term; use --loss_impl fused for --lambda_auc");
  SEDLOSS_CHECK(o.reducer() == nullptr,
                "--loss_impl autograd computes per-process statistics only; add "
                "--per_rank_statistics or use --loss_impl fused");
  SEDLOSS_CHECK(o.likelihood() == "laplace",
                "--loss_impl autograd: likelihood " << o.likelihood() << " is not implemented");
}

sedloss::torch::SEDLossOutput autograd_sed_loss(const std::vector<Tensor>& disp_scales,
                                                const std::vector<Tensor>& log_sigma_scales,
                                                const Tensor& gt, const Tensor& valid,
                                                const sedloss::torch::SEDLossOptions& options) {
  check_autograd_loss_options(options);
  const bool uses_sigma = options.loss_type() != "smooth_l1";
  SEDLOSS_CHECK(options.weights().size() == disp_scales.size(),
                "--loss_impl autograd: " << options.weights().size() << " scale weights for "
                                         << disp_scales.size() << " scales");
  SEDLOSS_CHECK(!uses_sigma || log_sigma_scales.size() == disp_scales.size(),
                "--loss_impl autograd: " << log_sigma_scales.size() << " log sigma maps for "
                                         << disp_scales.size() << " scales");
  const Tensor alpha = bin_coefficients(options).to(gt.device());
  const Tensor mask = valid.to(torch::kBool);
  sedloss::torch::SEDLossOutput out;
  for (std::size_t k = 0; k < disp_scales.size(); ++k) {
    sedloss::torch::ScaleOutput r = scale_loss(
        disp_scales[k], uses_sigma ? log_sigma_scales[k] : Tensor(), gt, mask, alpha, options);
    const Tensor weighted = r.loss * options.weights()[k];
    out.total = k == 0 ? weighted : out.total + weighted;
    out.scales.push_back(std::move(r.stats));
  }
  return out;
}

}  // namespace sednet
