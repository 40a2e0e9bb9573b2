// sedloss_bench_memory: extra heap of one per-scale loss forward + backward (float32, m = 11),
// beyond its inputs and gradient outputs, for the fused loss and (when built with LibTorch) the
// autograd baseline.
//
// Counting allocator: this executable defines malloc, free, calloc, realloc, posix_memalign,
// aligned_alloc and memalign, forwarding to glibc's __libc_* entry points. Definitions in the
// executable take precedence for every shared library too (libstdc++'s operator new, libgomp,
// LibTorch's CPU allocator), so all heap traffic of the process is counted, by
// malloc_usable_size. The peak of live heap bytes during a call minus the live bytes before
// it is the call's extra heap.
//
// Usage: sedloss_bench_memory [fused] [n = 4194304] [threads = 1]
//        sedloss_bench_memory_torch [fused|torch|all] [n] [threads]   (built with LibTorch)
// The fused-only binary does not load LibTorch, so its RSS measured from outside (e.g.
// /usr/bin/time -v) is inputs + gradients + the loss's own memory. glibc only (Linux).

#include <malloc.h>
#include <sys/resource.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "bench_data.hpp"
#include "sedloss/losses/sed_loss.hpp"
#ifdef SEDLOSS_BENCH_HAS_TORCH
#include "torch_reference.hpp"
#endif

extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);
}

namespace {

std::atomic<long long> live_bytes{0};
std::atomic<long long> peak_bytes{0};

void count_allocation(void* p) {
  if (p == nullptr) return;
  const long long now = live_bytes.fetch_add(static_cast<long long>(malloc_usable_size(p))) +
                        static_cast<long long>(malloc_usable_size(p));
  long long peak = peak_bytes.load();
  while (now > peak && !peak_bytes.compare_exchange_weak(peak, now)) {
  }
}

void count_free(void* p) {
  if (p != nullptr) live_bytes.fetch_sub(static_cast<long long>(malloc_usable_size(p)));
}

}  // namespace

extern "C" {
void* malloc(std::size_t size) {
  void* p = __libc_malloc(size);
  count_allocation(p);
  return p;
}
void free(void* p) {
  count_free(p);
  __libc_free(p);
}
void* calloc(std::size_t count, std::size_t size) {
  void* p = __libc_calloc(count, size);
  count_allocation(p);
  return p;
}
void* realloc(void* old, std::size_t size) {
  count_free(old);
  void* p = __libc_realloc(old, size);
  if (p == nullptr && old != nullptr && size != 0) count_allocation(old);  // old block kept
  count_allocation(p);
  return p;
}
void* memalign(std::size_t alignment, std::size_t size) {
  void* p = __libc_memalign(alignment, size);
  count_allocation(p);
  return p;
}
void* aligned_alloc(std::size_t alignment, std::size_t size) { return memalign(alignment, size); }
int posix_memalign(void** out, std::size_t alignment, std::size_t size) {
  void* p = memalign(alignment, size);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
}

namespace {

struct measurement {
  long long extra_bytes;
  double loss;
};

/// Runs f() and returns the peak of live heap bytes above the level before it.
template <class F>
long long extra_heap_of(F&& f) {
  const long long before = live_bytes.load();
  peak_bytes.store(before);
  f();
  return peak_bytes.load() - before;
}

long max_rss_kib() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss;
}

double mib(long long bytes) { return static_cast<double>(bytes) / (1024.0 * 1024.0); }

void measure_fused(std::size_t n, int threads) {
  const sedloss_bench::loss_inputs in = sedloss_bench::make_loss_inputs(n);
  std::vector<float> grad_pred(n), grad_log_sigma(n);
  sedloss::sed_loss_options options;
  options.threads = threads;
  double loss = 0.0;
  auto call = [&] {
    loss = sedloss::sed_loss_scale<float>(in.pred, in.gt, in.log_sigma, options, grad_pred,
                                          grad_log_sigma)
               .loss;
  };
  const long long first = extra_heap_of(call);  // includes the OpenMP thread pool's start
  const long long steady = extra_heap_of(call);
  std::printf(
      "fused  n=%zu threads=%d  inputs+gradients %.1f MiB  extra heap: first call "
      "%lld B (%.3f MiB), next call %lld B (%.3f MiB)  loss %.9g  max RSS %.1f MiB\n",
      n, threads, mib(static_cast<long long>(5 * n * sizeof(float))), first, mib(first), steady,
      mib(steady), loss, static_cast<double>(max_rss_kib()) / 1024.0);
}

#ifdef SEDLOSS_BENCH_HAS_TORCH
void measure_torch(std::size_t n, int threads) {
  const sedloss_bench::loss_inputs in = sedloss_bench::make_loss_inputs(n);
  sedloss::bin_options bins;
  sedloss_bench::torch_set_threads(threads);
  // The leaf tensors (inputs) are allocated here, outside the measured calls; the gradient
  // tensors are allocated by backward(), so they are inside and subtracted below.
  sedloss_bench::torch_reference reference(in, sedloss::bin_coefficients(bins));
  double loss = 0.0;
  const long long first = extra_heap_of([&] { loss = reference.forward_backward(); });
  const long long steady = extra_heap_of([&] { loss = reference.forward_backward(); });
  const long long gradients = static_cast<long long>(2 * n * sizeof(float));
  std::printf(
      "torch  n=%zu threads=%d  extra heap beyond the 2 gradient tensors: first call "
      "%.1f MiB, next call %.1f MiB  loss %.9g  max RSS %.1f MiB\n",
      n, threads, mib(first - gradients), mib(steady - gradients), loss,
      static_cast<double>(max_rss_kib()) / 1024.0);
}
#endif

}  // namespace

int main(int argc, char** argv) {
#ifdef SEDLOSS_BENCH_HAS_TORCH
  const std::string what = argc > 1 ? argv[1] : "all";
#else
  const std::string what = argc > 1 ? argv[1] : "fused";
#endif
  const std::size_t n = argc > 2 ? std::strtoull(argv[2], nullptr, 10) : (std::size_t{1} << 22);
  const int threads = argc > 3 ? std::atoi(argv[3]) : 1;
  if (what != "fused" && what != "torch" && what != "all") {
    std::fprintf(stderr, "usage: %s [fused|torch|all] [n] [threads]\n", argv[0]);
    return 2;
  }
  if (what == "fused" || what == "all") measure_fused(n, threads);
#ifdef SEDLOSS_BENCH_HAS_TORCH
  if (what == "torch" || what == "all") measure_torch(n, threads);
#else
  if (what != "fused") {
    std::fprintf(stderr, "%s: built without LibTorch (see sedloss_bench_memory_torch)\n", argv[0]);
    return 1;
  }
#endif
  return 0;
}
