#include "torch_reference.hpp"

#include <torch/torch.h>
#include <torch/version.h>

#include "sedloss/torch/sed_loss.hpp"

namespace sedloss_bench {

struct torch_reference::impl {
  torch::Tensor pred, gt, log_sigma, alpha;
};

namespace {

torch::Tensor vector_tensor(const std::vector<float>& v) {
  return torch::from_blob(const_cast<float*>(v.data()), {static_cast<long>(v.size())},
                          torch::kFloat32)
      .clone();
}

/// H_j = mean_i softmax_j(λ1·exp(−(C_j − x_i)²/λ2)): an n×m tensor, as in the reference.
torch::Tensor soft_histogram(const torch::Tensor& x, const torch::Tensor& centres) {
  constexpr double lambda1 = 10.0, lambda2 = 5.0;
  const torch::Tensor d = centres.unsqueeze(0) - x.unsqueeze(1);
  const torch::Tensor w = lambda1 * torch::exp(-(d * d) / lambda2);
  return torch::softmax(w, 1).mean(0);
}

}  // namespace

torch_reference::torch_reference(const loss_inputs& in, const std::vector<double>& alpha)
    : impl_(std::make_unique<impl>()) {
  impl_->pred = vector_tensor(in.pred).requires_grad_(true);
  impl_->gt = vector_tensor(in.gt);
  impl_->log_sigma = vector_tensor(in.log_sigma).requires_grad_(true);
  std::vector<float> a(alpha.begin(), alpha.end());
  impl_->alpha = vector_tensor(a);
}

torch_reference::~torch_reference() = default;

double torch_reference::forward_backward() {
  constexpr double max_disp = 192.0, k = 3.0;
  impl& t = *impl_;
  t.pred.mutable_grad() = torch::Tensor();
  t.log_sigma.mutable_grad() = torch::Tensor();

  const torch::Tensor mask = (t.gt > 0) & (t.gt < max_disp);
  const torch::Tensor error = (t.pred.index({mask}) - t.gt.index({mask})).abs();
  const torch::Tensor s = t.log_sigma.index({mask});
  const torch::Tensor mu = error.mean();
  const torch::Tensor b = error.std();  // unbiased, as torch.std's default
  const torch::Tensor centres = mu + t.alpha * b;
  const torch::Tensor inlier = ((error - mu).abs() < k * b).detach();
  const torch::Tensor e_in = error.index({inlier}), s_in = s.index({inlier});
  const torch::Tensor nll = (e_in * torch::exp(-s_in) + s_in).mean();
  const torch::Tensor h_error = soft_histogram(error, centres);
  const torch::Tensor h_sigma = soft_histogram(torch::exp(s), centres);
  const torch::Tensor kl = torch::kl_div(h_sigma.log(), h_error, at::Reduction::Sum);
  const torch::Tensor loss = nll + kl;
  loss.backward();
  return loss.item<double>();
}

std::vector<float> torch_reference::grad_pred() const {
  const torch::Tensor g = impl_->pred.grad().contiguous();
  return std::vector<float>(g.data_ptr<float>(), g.data_ptr<float>() + g.numel());
}

std::vector<float> torch_reference::grad_log_sigma() const {
  const torch::Tensor g = impl_->log_sigma.grad().contiguous();
  return std::vector<float>(g.data_ptr<float>(), g.data_ptr<float>() + g.numel());
}

struct adapter_aten_path::impl {
  torch::Tensor pred, gt, log_sigma;
  sedloss::torch::SEDLoss loss{nullptr};
};

adapter_aten_path::adapter_aten_path(const loss_inputs& in, int bins)
    : impl_(std::make_unique<impl>()) {
  impl_->pred = vector_tensor(in.pred).requires_grad_(true);
  impl_->gt = vector_tensor(in.gt);
  impl_->log_sigma = vector_tensor(in.log_sigma).requires_grad_(true);
  impl_->loss = sedloss::torch::SEDLoss(sedloss::torch::SEDLossOptions()
                                            .n_bins(bins)
                                            .weights({1.0})
                                            .float32_centres(false)
                                            .force_aten(true));
}

adapter_aten_path::~adapter_aten_path() = default;

double adapter_aten_path::forward_backward() {
  impl& t = *impl_;
  t.pred.mutable_grad() = torch::Tensor();
  t.log_sigma.mutable_grad() = torch::Tensor();
  const torch::Tensor total = t.loss->forward({t.pred}, {t.log_sigma}, t.gt).total;
  total.backward();
  return total.item<double>();
}

void torch_set_threads(int threads) { torch::set_num_threads(threads); }

std::string torch_version() { return TORCH_VERSION; }

}  // namespace sedloss_bench
