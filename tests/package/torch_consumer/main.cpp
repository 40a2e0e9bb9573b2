// Links sedloss::torch from an installed (and moved) package: one SEDNet loss and its gradient.
#include <torch/torch.h>

#include <cmath>
#include <iostream>
#include <sedloss/torch/sed_loss.hpp>

int main() {
  torch::manual_seed(0);
  const auto gt = torch::rand({1, 8, 16}) * 20 + 1;
  const auto disp = (gt + torch::randn({1, 8, 16})).requires_grad_(true);
  const auto log_sigma = torch::zeros({1, 8, 16}).requires_grad_(true);
  sedloss::torch::SEDLoss loss(
      sedloss::torch::SEDLossOptions().loss_type("UC").weights({1.0}).max_disp(32));
  const auto out = loss->forward({disp}, {log_sigma}, gt);
  out.total.backward();
  const double value = out.total.item<double>();
  const bool ok = std::isfinite(value) && disp.grad().defined() && log_sigma.grad().defined();
  std::cout << "loss " << value << (ok ? " ok" : " FAILED") << std::endl;
  return ok ? 0 : 1;
}
