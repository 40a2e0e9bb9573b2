#pragma once
// The per-scale SEDNet loss written the way the reference implementation computes it: LibTorch
// tensor ops with autograd over n×m tensors (boolean-mask gather, mean and unbiased std,
// centres μ + α·b, Gaussian-kernel weights, softmax over the bins, kl_div with reduction sum,
// backward). Compiled in one translation unit (torch_reference.cpp), so that <torch/torch.h>
// is parsed once for the benchmark and the memory tool.

#include <cstddef>
#include <memory>
#include <string>
#include <vector>

#include "bench_data.hpp"

namespace sedloss_bench {

class torch_reference {
 public:
  /// Copies the inputs into leaf tensors (pred and log σ require grad). alpha: the m bin
  /// coefficients; the other settings are the library's defaults (λ1 = 10, λ2 = 5, adaptive
  /// two-sided inliers k = 3, Laplace likelihood, max_disp = 192).
  torch_reference(const loss_inputs& in, const std::vector<double>& alpha);
  ~torch_reference();
  torch_reference(const torch_reference&) = delete;
  torch_reference& operator=(const torch_reference&) = delete;

  /// One forward + backward; returns the loss. Gradients are left in the leaf tensors.
  double forward_backward();
  /// ∂loss/∂pred and ∂loss/∂log σ of the last forward_backward() (n values each).
  std::vector<float> grad_pred() const;
  std::vector<float> grad_log_sigma() const;

 private:
  struct impl;
  std::unique_ptr<impl> impl_;
};

/// The LibTorch adapter's ATen-op path (sedloss::torch::SEDLoss with force_aten, one scale of
/// weight 1, default options, m bins): the path CUDA tensors take, timed on the CPU.
class adapter_aten_path {
 public:
  adapter_aten_path(const loss_inputs& in, int bins);
  ~adapter_aten_path();
  adapter_aten_path(const adapter_aten_path&) = delete;
  adapter_aten_path& operator=(const adapter_aten_path&) = delete;
  /// One forward + backward; returns the loss.
  double forward_backward();

 private:
  struct impl;
  std::unique_ptr<impl> impl_;
};

/// torch::set_num_threads (intra-op threads).
void torch_set_threads(int threads);
/// TORCH_VERSION of the headers compiled against.
std::string torch_version();

}  // namespace sedloss_bench
