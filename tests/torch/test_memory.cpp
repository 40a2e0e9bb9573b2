// No n×m allocation on the CPU path, measured.
//
// How: every heap byte this process allocates is counted while the loss runs, tensor storage
// (LibTorch's CPU allocator) and everything else (std::vector inside the core, autograd nodes,
// ...) alike: this executable replaces malloc and its relatives (support/counting_malloc.hpp).
// The peak of live bytes above the level before the call is compared with the size of one n×m
// double buffer. The same meter run on the ATen-op path (which does materialise n×m soft
// assignments) must exceed that size, which shows the measurement can fail.

#include <string>
#include <vector>

#include "sedloss/torch/sed_loss.hpp"
#include "support/counting_malloc.hpp"
#include "support/torch_doctest.hpp"

TEST_CASE("CPU path: no n×m allocation in forward + backward (ATen path as the control)") {
  const int64_t m = 50;
  const std::vector<int64_t> shape{2, 96, 128};
  const long long n = 2 * 96 * 128;
  const long long nm_bytes = n * m * static_cast<long long>(sizeof(double));
  torch::manual_seed(3);
  const auto opts = torch::TensorOptions().dtype(torch::kDouble);
  const torch::Tensor gt = torch::rand(shape, opts) * 50.0 + 1.0;
  const torch::Tensor pred = (gt + torch::randn(shape, opts)).requires_grad_(true);
  const torch::Tensor log_sigma = (torch::randn(shape, opts) * 0.3).requires_grad_(true);

  for (const bool aten : {false, true}) {
    CAPTURE(aten);
    sedloss::torch::SEDLoss loss(
        sedloss::torch::SEDLossOptions().n_bins(m).weights({0.5}).force_aten(aten));
    {  // warm-up: LibTorch's one-time allocations (thread pools, dispatch tables) are not ours
      const auto out = loss->forward({pred}, {log_sigma}, gt);
      out.total.backward();
      pred.mutable_grad().reset();
      log_sigma.mutable_grad().reset();
    }
    const long long peak = counting_malloc::extra_heap_of([&] {
      const auto out = loss->forward({pred}, {log_sigma}, gt);
      out.total.backward();
    });
    const long long per_pixel = n * static_cast<long long>(sizeof(double));
    MESSAGE(std::string(aten ? "ATen path" : "fused CPU path")
            << ": peak extra bytes " << peak << " = " << static_cast<double>(peak) / per_pixel
            << " doubles per pixel; one n×m buffer = " << nm_bytes);
    if (aten) {
      CHECK(peak > nm_bytes);  // the meter sees n×m buffers when there are some
    } else {
      // Expected: the two gradient tensors written by the kernel, their scaled copies in
      // backward (weight 0.5) and the two accumulated .grad tensors: ≤ 6 doubles per pixel.
      CHECK(peak <= 6 * per_pixel + 256 * 1024);
      CHECK(peak < nm_bytes / 5);
    }
    pred.mutable_grad().reset();
    log_sigma.mutable_grad().reset();
  }
}
