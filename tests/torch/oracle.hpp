#pragma once
/// \file oracle.hpp
/// Independent reference for the adapter tests: the straightforward formula of the paper
/// (eq. 2–6, §3.4; the semantics of docs/design.md) written with plain LibTorch ops,
/// differentiated by torch autograd (n×m tensors, no sedloss code), plus the test data
/// generator.

#include <torch/torch.h>

#include <cmath>
#include <string>
#include <vector>

#include "sedloss/torch/sed_loss.hpp"

namespace oracle {

using torch::Tensor;

/// Valid pixels: the mask, else 0 < gt < max_disp.
inline Tensor valid_pixels(const Tensor& gt, const Tensor& mask, double max_disp) {
  if (mask.defined()) return mask.to(torch::kBool);
  return (gt > 0).logical_and(gt < max_disp);
}

/// loss_k of one scale as a differentiable function of pred and log_sigma (docs/design.md):
/// ε = |pred − gt|, μ = mean ε, b = std ε (unbiased), C_j = μ + α_j b (float32, see below),
/// H(x)_j = (1/n) Σ_i softmax_j(λ1 exp(−(C_j − x_i)²/λ2)),
/// UC = mean_inliers(ε/σ + s) + kl_div(log H(σ), H(ε), sum); KG without the KL; smooth_l1 with
/// smoothL1(pred − gt). No inlier → mean over valid pixels, no KL; no valid pixel → 0.
/// With o.float32_centres() the centres are the reference's float32 values; their gradient is
/// taken in the input dtype, or, with `float32_centre_grad`, exactly as autograd of the
/// reference's expression (∂L/∂C rounded to float32).
inline Tensor scale_loss(const Tensor& pred, const Tensor& log_sigma, const Tensor& gt,
                         const Tensor& mask, const sedloss::torch::SEDLossOptions& o,
                         bool float32_centre_grad = false) {
  const Tensor valid = valid_pixels(gt, mask, o.max_disp());
  const Tensor p = pred.masked_select(valid), g = gt.masked_select(valid);
  const Tensor e = (p - g).abs();
  const int64_t n = e.numel();
  const bool smooth = o.loss_type() == "smooth_l1";
  Tensor zero = pred.sum() * 0.0;
  if (!smooth) zero = zero + log_sigma.sum() * 0.0;
  if (n == 0) return zero;
  const Tensor mu = e.mean();
  Tensor b = n > 1 ? e.std(/*unbiased=*/true) : torch::zeros({}, e.options());
  // torch's std backward is 0/0 at b = 0; the library defines no gradient through a zero std.
  if (b.item<double>() == 0.0) b = torch::zeros({}, e.options());

  Tensor ell;
  if (smooth) {
    ell = torch::nn::functional::smooth_l1_loss(
        p, g, torch::nn::functional::SmoothL1LossFuncOptions().reduction(torch::kNone));
  } else {
    const Tensor s = log_sigma.masked_select(valid);
    ell = o.likelihood() == "laplace" ? e / torch::exp(s) + s
                                      : e.pow(2) / (2.0 * torch::exp(2.0 * s)) + s;
  }
  Tensor inliers;
  {
    torch::NoGradGuard no_grad;
    const double m = mu.item<double>(), sd = b.item<double>(), k = o.k();
    if (o.inliers() == "none")
      inliers = torch::ones_like(e, torch::kBool);
    else if (o.inliers() == "hard")
      inliers = e < k;
    else if (o.inliers() == "soft")
      inliers = (e - m).abs() < k * sd;
    else
      inliers = e < m + k * sd;
  }
  if (inliers.sum().item<int64_t>() == 0) return ell.mean() + zero;
  Tensor loss = ell.masked_select(inliers).mean();
  if (o.loss_type() == "UC") {
    const int64_t bins = o.n_bins();
    Tensor centres;
    if (o.float32_centres()) {
      // As the reference: α from float32 logspace / linspace, and `μ + α·b` promotes to float32
      // (the 1-d float32 α wins over the 0-d μ and b). Autograd of that expression would also
      // round ∂L/∂C to float32; the straight-through form keeps these float32 values and takes
      // the gradient of μ + α·b with the same float α in the input dtype.
      const Tensor alpha32 =
          o.bin_scale() == "log"
              ? torch::logspace(0.0, std::log(1.0 + o.alpha_max()) / std::log(10.0), bins, 10.0,
                                torch::kFloat32) -
                    1.0
              : torch::linspace(0.0, o.alpha_max(), bins, torch::kFloat32);
      const Tensor reference_centres = mu + alpha32 * b;  // float32
      const Tensor exact = mu + alpha32.to(e.scalar_type()) * b;
      centres = exact + (reference_centres.to(e.scalar_type()) - exact).detach();
      if (float32_centre_grad) centres = reference_centres;  // the reference's autograd as is
    } else {
      const Tensor alpha =
          o.bin_scale() == "log"
              ? torch::logspace(0.0, std::log10(1.0 + o.alpha_max()), bins, 10.0, torch::kDouble) -
                    1.0
              : torch::linspace(0.0, o.alpha_max(), bins, torch::kDouble);
      centres = mu + alpha.to(e.scalar_type()) * b;
    }
    if (o.detach_centres()) centres = centres.detach();
    const auto histogram = [&](const Tensor& x) {
      const Tensor w =
          o.lambda1() * torch::exp(-(centres.unsqueeze(0) - x.unsqueeze(1)).pow(2) / o.lambda2());
      return torch::softmax(w, 1).sum(0) / static_cast<double>(n);
    };
    const Tensor h_error = histogram(e);
    const Tensor h_sigma = histogram(torch::exp(log_sigma.masked_select(valid)));
    loss = loss + torch::kl_div(h_sigma.log(), h_error, at::Reduction::Sum);
  }
  return loss + zero;
}

/// Σ_k weights[k]·loss_k.
inline Tensor total_loss(const std::vector<Tensor>& preds, const std::vector<Tensor>& log_sigmas,
                         const Tensor& gt, const Tensor& mask,
                         const sedloss::torch::SEDLossOptions& o,
                         bool float32_centre_grad = false) {
  Tensor total;
  for (std::size_t k = 0; k < preds.size(); ++k) {
    const Tensor s = log_sigmas.empty() ? Tensor() : log_sigmas[k];
    const Tensor l = scale_loss(preds[k], s, gt, mask, o, float32_centre_grad) * o.weights()[k];
    total = k == 0 ? l : total + l;
  }
  return total;
}

/// Stereo-like test data: gt in (0, 60) with ~15% missing (0) and ~5% beyond max_disp;
/// predictions gt + N(0, 0.8²) with ~10% heavy-tailed outliers (×25); log σ ~ N(0, 0.5²).
struct scales {
  std::vector<Tensor> preds, log_sigmas;
  Tensor gt;
};

inline scales make_data(int64_t count, std::vector<int64_t> shape, uint64_t seed,
                        double max_disp = 192.0, torch::Dtype dtype = torch::kDouble) {
  torch::manual_seed(seed);
  const auto opts = torch::TensorOptions().dtype(torch::kDouble);
  scales d;
  d.gt = torch::rand(shape, opts) * 60.0 + 0.5;
  const Tensor u = torch::rand(shape, opts);
  d.gt = torch::where(u < 0.15, torch::zeros_like(d.gt), d.gt);
  d.gt = torch::where(u > 0.95, torch::full_like(d.gt, max_disp + 10.0), d.gt);
  for (int64_t k = 0; k < count; ++k) {
    Tensor noise = torch::randn(shape, opts) * (0.8 + 0.2 * static_cast<double>(k));
    const Tensor outlier = torch::rand(shape, opts) < 0.1;
    noise = torch::where(outlier, noise * 25.0, noise);
    d.preds.push_back((d.gt + noise).to(dtype).set_requires_grad(true));
    d.log_sigmas.push_back((torch::randn(shape, opts) * 0.5).to(dtype).set_requires_grad(true));
  }
  d.gt = d.gt.to(dtype);
  return d;
}

/// max|a − b| / max|b| (0 when both vanish).
inline double relative_error(const Tensor& a, const Tensor& b) {
  const double scale = b.abs().max().item<double>();
  const double diff = (a.to(torch::kDouble) - b.to(torch::kDouble)).abs().max().item<double>();
  return scale > 0.0 ? diff / scale : diff;
}

}  // namespace oracle
