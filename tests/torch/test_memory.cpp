// No n×m allocation on the CPU path, measured.
//
// How: every heap byte this process allocates is counted while the loss runs, tensor storage
// (LibTorch's CPU allocator) and everything else (std::vector inside the core, autograd nodes,
// ...) alike: this executable replaces malloc and its relatives (support/counting_malloc.hpp).
// The peak of live bytes above the level before the call is compared with the size of one n×m
// double buffer, and the ATen-op path (which makes the soft assignments chunk by chunk) with
// its per-pixel tensors plus the bounded chunk workspace.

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
      // The control: its chunk workspace (at this small n larger than one n×m buffer; its
      // bound is the next test's) shows that the meter sees tensor allocations.
      CHECK(peak > nm_bytes);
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

TEST_CASE("ATen path (float32, 50 bins): at most 16 floats per pixel and a bounded workspace") {
  const int64_t m = 50;
  const std::vector<int64_t> shape{2, 512, 512};
  const long long n = 2 * 512 * 512;
  torch::manual_seed(5);
  const auto opts = torch::TensorOptions().dtype(torch::kFloat);
  const torch::Tensor gt = torch::rand(shape, opts) * 50.0 + 1.0;
  const torch::Tensor pred = (gt + torch::randn(shape, opts)).requires_grad_(true);
  const torch::Tensor log_sigma = (torch::randn(shape, opts) * 0.3).requires_grad_(true);
  sedloss::torch::SEDLoss loss(
      sedloss::torch::SEDLossOptions().n_bins(m).weights({1.0}).force_aten(true));
  {  // warm-up
    loss->forward({pred}, {log_sigma}, gt).total.backward();
    pred.mutable_grad().reset();
    log_sigma.mutable_grad().reset();
  }
  const long long peak = counting_malloc::extra_heap_of(
      [&] { loss->forward({pred}, {log_sigma}, gt).total.backward(); });
  // The chunk workspace: a few (pixel, bin) matrices of at most 2^18 floats each.
  const long long workspace = 8LL * (1LL << 18) * static_cast<long long>(sizeof(float));
  const double floats_per_pixel =
      static_cast<double>(peak - workspace) / static_cast<double>(n * sizeof(float));
  MESSAGE("ATen path float32: peak extra bytes " << peak << "; above an 8-matrix workspace "
                                                 << floats_per_pixel << " floats per pixel");
  CHECK(peak <= 16 * n * static_cast<long long>(sizeof(float)) + workspace);
  CHECK(peak < n * m * static_cast<long long>(sizeof(float)));  // no n×m matrix
}
