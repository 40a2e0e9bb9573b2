// sedloss_bench_memory: extra heap of one per-scale loss forward + backward (float32, m bins),
// beyond its inputs and gradient outputs, for the fused loss and (when built with LibTorch) the
// autograd baseline and the adapter's ATen path.
//
// Every heap byte of the process is counted (tests/support/counting_malloc.hpp); the peak of
// live heap bytes during a call minus the live bytes before it is the call's extra heap.
//
// Usage: sedloss_bench_memory [fused] [n = 4194304] [threads = 1] [bins = 11]
//        sedloss_bench_memory_torch [fused|torch|aten|all] [n] [threads] [bins]   (LibTorch)
// The fused-only binary does not load LibTorch, so its RSS measured from outside (e.g.
// /usr/bin/time -v) is inputs + gradients + the loss's own memory. glibc only (Linux).

#include <sys/resource.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "bench_data.hpp"
#include "sedloss/losses/sed_loss.hpp"
#include "support/counting_malloc.hpp"
#ifdef SEDLOSS_BENCH_HAS_TORCH
#include "torch_reference.hpp"
#endif

namespace {

long max_rss_kib() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss;
}

double mib(long long bytes) { return static_cast<double>(bytes) / (1024.0 * 1024.0); }

void measure_fused(std::size_t n, int threads, int bins) {
  const sedloss_bench::loss_inputs in = sedloss_bench::make_loss_inputs(n);
  std::vector<float> grad_pred(n), grad_log_sigma(n);
  sedloss::sed_loss_options options;
  options.threads = threads;
  options.bins.count = bins;
  double loss = 0.0;
  auto call = [&] {
    loss = sedloss::sed_loss_scale<float>(in.pred, in.gt, in.log_sigma, options, grad_pred,
                                          grad_log_sigma)
               .loss;
  };
  const long long first =
      counting_malloc::extra_heap_of(call);  // includes the OpenMP thread pool's start
  const long long steady = counting_malloc::extra_heap_of(call);
  std::printf(
      "fused  n=%zu threads=%d bins=%d  inputs+gradients %.1f MiB  extra heap: first call "
      "%lld B (%.3f MiB), next call %lld B (%.3f MiB)  loss %.9g  max RSS %.1f MiB\n",
      n, threads, bins, mib(static_cast<long long>(5 * n * sizeof(float))), first, mib(first),
      steady, mib(steady), loss, static_cast<double>(max_rss_kib()) / 1024.0);
}

#ifdef SEDLOSS_BENCH_HAS_TORCH
void measure_torch(std::size_t n, int threads, int bin_count) {
  const sedloss_bench::loss_inputs in = sedloss_bench::make_loss_inputs(n);
  sedloss::bin_options bins;
  bins.count = bin_count;
  sedloss_bench::torch_set_threads(threads);
  // The leaf tensors (inputs) are allocated here, outside the measured calls; the gradient
  // tensors are allocated by backward(), so they are inside and subtracted below.
  sedloss_bench::torch_reference reference(in, sedloss::bin_coefficients(bins));
  double loss = 0.0;
  const long long first =
      counting_malloc::extra_heap_of([&] { loss = reference.forward_backward(); });
  const long long steady =
      counting_malloc::extra_heap_of([&] { loss = reference.forward_backward(); });
  const long long gradients = static_cast<long long>(2 * n * sizeof(float));
  std::printf(
      "torch  n=%zu threads=%d bins=%d  extra heap beyond the 2 gradient tensors: first call "
      "%.1f MiB, next call %.1f MiB  loss %.9g  max RSS %.1f MiB\n",
      n, threads, bin_count, mib(first - gradients), mib(steady - gradients), loss,
      static_cast<double>(max_rss_kib()) / 1024.0);
}

// The ATen path (force_aten) through the autograd Function: its pred and log σ .grad tensors
// (8 bytes per pixel) are allocated inside the call and subtracted, like the baseline's.
void measure_aten(std::size_t n, int threads, int bins) {
  const sedloss_bench::loss_inputs in = sedloss_bench::make_loss_inputs(n);
  sedloss_bench::torch_set_threads(threads);
  sedloss_bench::adapter_aten_path aten(in, bins);
  double loss = 0.0;
  const long long first = counting_malloc::extra_heap_of([&] { loss = aten.forward_backward(); });
  const long long steady = counting_malloc::extra_heap_of([&] { loss = aten.forward_backward(); });
  const long long gradients = static_cast<long long>(2 * n * sizeof(float));
  std::printf(
      "aten   n=%zu threads=%d bins=%d  extra heap beyond the 2 gradient tensors: first call "
      "%.1f MiB, next call %.1f MiB = %.2f floats per pixel  loss %.9g  max RSS %.1f MiB\n",
      n, threads, bins, mib(first - gradients), mib(steady - gradients),
      static_cast<double>(steady - gradients) / (4.0 * static_cast<double>(n)), loss,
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
  const int bins = argc > 4 ? std::atoi(argv[4]) : 11;
  if ((what != "fused" && what != "torch" && what != "aten" && what != "all") || bins < 2) {
    std::fprintf(stderr, "usage: %s [fused|torch|aten|all] [n] [threads] [bins >= 2]\n", argv[0]);
    return 2;
  }
  if (what == "fused" || what == "all") measure_fused(n, threads, bins);
#ifdef SEDLOSS_BENCH_HAS_TORCH
  if (what == "torch" || what == "all") measure_torch(n, threads, bins);
  if (what == "aten" || what == "all") measure_aten(n, threads, bins);
#else
  if (what != "fused") {
    std::fprintf(stderr, "%s: built without LibTorch (see sedloss_bench_memory_torch)\n", argv[0]);
    return 1;
  }
#endif
  return 0;
}
