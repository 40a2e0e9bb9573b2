// No n×m allocation on the CPU path, measured.
//
// How: every byte this process allocates is counted while the loss runs —
//  * tensor storage: a counting c10::Allocator wraps LibTorch's CPU allocator
//    (c10::SetCPUAllocator with the highest priority), so every CPU tensor's memory is seen;
//  * everything else on the heap (std::vector inside the core, autograd nodes, ...): this
//    executable replaces the global operator new / delete with counting versions.
// The peak of live bytes above the level before the call is compared with the size of one n×m
// double buffer. The same meter run on the ATen-op path (which does materialise n×m soft
// assignments) must exceed that size, which shows the measurement can fail.

#include <c10/core/CPUAllocator.h>
#include <torch/torch.h>

#include <atomic>
#include <cstdlib>
#include <new>

#include "sedloss/torch/sed_loss.hpp"

// LibTorch pulls in glog, whose CHECK macros would shadow doctest's: include torch first,
// drop glog's names, then doctest.
#undef CHECK
#undef CHECK_EQ
#undef CHECK_NE
#undef CHECK_LE
#undef CHECK_LT
#undef CHECK_GE
#undef CHECK_GT
#include <doctest/doctest.h>

namespace {

std::atomic<long long> live_bytes{0};
std::atomic<long long> peak_bytes{0};

void record(long long delta) {
  const long long now = live_bytes.fetch_add(delta) + delta;
  long long peak = peak_bytes.load();
  while (now > peak && !peak_bytes.compare_exchange_weak(peak, now)) {
  }
}

/// Counts tensor storage; delegates the memory itself to LibTorch's own CPU allocator.
struct counting_allocator final : c10::Allocator {
  c10::Allocator* base = nullptr;
  struct context {
    c10::DataPtr inner;
    std::size_t bytes;
  };
  static void release(void* ctx) {
    auto* c = static_cast<context*>(ctx);
    record(-static_cast<long long>(c->bytes));
    delete c;
  }
  c10::DataPtr allocate(std::size_t bytes) const override {
    c10::DataPtr inner = base->allocate(bytes);
    void* data = inner.get();
    const c10::Device device = inner.device();
    record(static_cast<long long>(bytes));
    return {data, new context{std::move(inner), bytes}, &release, device};
  }
};

counting_allocator tensor_counter;

/// Peak of live bytes above the starting level while f runs.
template <class F>
long long peak_extra_bytes(F&& f) {
  const long long start = live_bytes.load();
  peak_bytes.store(start);
  f();
  return peak_bytes.load() - start;
}

}  // namespace

// Heap counter: a size header in front of every block from the global operator new.
namespace {
constexpr std::size_t header = alignof(std::max_align_t);
void* counted_new(std::size_t size) {
  void* raw = std::malloc(size + header);
  if (raw == nullptr) throw std::bad_alloc();
  *static_cast<std::size_t*>(raw) = size;
  record(static_cast<long long>(size));
  return static_cast<char*>(raw) + header;
}
void counted_delete(void* p) noexcept {
  if (p == nullptr) return;
  void* raw = static_cast<char*>(p) - header;
  record(-static_cast<long long>(*static_cast<std::size_t*>(raw)));
  std::free(raw);
}
}  // namespace

void* operator new(std::size_t size) { return counted_new(size); }
void* operator new[](std::size_t size) { return counted_new(size); }
void operator delete(void* p) noexcept { counted_delete(p); }
void operator delete[](void* p) noexcept { counted_delete(p); }
void operator delete(void* p, std::size_t) noexcept { counted_delete(p); }
void operator delete[](void* p, std::size_t) noexcept { counted_delete(p); }

TEST_CASE("CPU path: no n×m allocation in forward + backward (ATen path as the control)") {
  tensor_counter.base = c10::GetCPUAllocator();
  c10::SetCPUAllocator(&tensor_counter, /*priority=*/255);
  REQUIRE(c10::GetCPUAllocator() == &tensor_counter);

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
    const long long peak = peak_extra_bytes([&] {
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
