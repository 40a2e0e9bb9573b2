// Benchmarks of the per-scale loss (fused forward + backward vs LibTorch autograd) and the
// exp() floor. Args: /<n pixels>[/<threads>]; items/s = pixels/s. The parts one by one are
// in bench_ops.cpp.

#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

#include "bench_data.hpp"
#include "sedloss/detail/dispatch.hpp"
#include "sedloss/detail/vector_math.hpp"
#include "sedloss/losses/bins.hpp"
#include "sedloss/losses/sed_loss.hpp"
#ifdef SEDLOSS_BENCH_HAS_TORCH
#include "torch_reference.hpp"
#endif

namespace {

using sedloss_bench::loss_inputs;
using sedloss_bench::loss_inputs_of_size;

constexpr int bins = 11;  // m, log schedule (the library's default)

const std::vector<long> sizes = {1L << 16, 1L << 20, 1L << 22};

void set_pixel_counters(benchmark::State& state, std::size_t n) {
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()) *
                          static_cast<std::int64_t>(n));
}

// ---------------------------------------------------------------- per-scale loss, fused
void BM_SedLoss_Fused(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const loss_inputs& in = loss_inputs_of_size(n);
  std::vector<float> grad_pred(n), grad_log_sigma(n);  // zero-filled: pages touched here
  sedloss::sed_loss_options options;
  options.bins.count = bins;
  options.threads = static_cast<int>(state.range(1));
  double loss = 0.0;
  for (auto _ : state) {
    const sedloss::scale_breakdown b = sedloss::sed_loss_scale<float>(
        in.pred, in.gt, in.log_sigma, options, grad_pred, grad_log_sigma);
    loss = b.loss;
    benchmark::DoNotOptimize(grad_pred.data());
    benchmark::DoNotOptimize(grad_log_sigma.data());
    benchmark::ClobberMemory();
  }
  set_pixel_counters(state, n);
  state.counters["loss"] = loss;
}
BENCHMARK(BM_SedLoss_Fused)
    ->ArgsProduct({sizes, {1, 2}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// ---------------------------------------------------------------- scaling in n and m
// Time per pixel from 2^16 to 2^24 pixels and its growth with the bin count, one thread.
void BM_SedLoss_Scaling(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const loss_inputs& in = loss_inputs_of_size(n);
  std::vector<float> grad_pred(n), grad_log_sigma(n);
  sedloss::sed_loss_options options;
  options.bins.count = static_cast<int>(state.range(1));
  options.threads = 1;
  for (auto _ : state) {
    benchmark::DoNotOptimize(sedloss::sed_loss_scale<float>(in.pred, in.gt, in.log_sigma, options,
                                                            grad_pred, grad_log_sigma)
                                 .loss);
    benchmark::ClobberMemory();
  }
  set_pixel_counters(state, n);
  state.counters["ns_per_pixel"] =
      benchmark::Counter(static_cast<double>(n) * static_cast<double>(state.iterations()),
                         benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_SedLoss_Scaling)
    ->ArgsProduct({{1L << 16, 1L << 18, 1L << 20, 1L << 22, 1L << 24}, {11, 20, 50, 100}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// ---------------------------------------------------------------- the same with LibTorch
#ifdef SEDLOSS_BENCH_HAS_TORCH
void BM_SedLoss_TorchAutograd(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const loss_inputs& in = loss_inputs_of_size(n);
  sedloss::bin_options bin_opts;
  bin_opts.count = bins;
  sedloss_bench::torch_set_threads(static_cast<int>(state.range(1)));
  sedloss_bench::torch_reference reference(in, sedloss::bin_coefficients(bin_opts));

  // Same formula, same inputs: the two implementations must agree before one is timed.
  sedloss::sed_loss_options options;
  options.bins = bin_opts;
  const double fused = sedloss::sed_loss_scale<float>(in.pred, in.gt, in.log_sigma, options).loss;
  const double torch_loss = reference.forward_backward();
  const double rel = std::fabs(torch_loss - fused) / std::fabs(fused);
  if (!(rel < 1e-4)) {
    state.SkipWithError("LibTorch loss differs from the fused loss by more than 1e-4 relative");
    return;
  }
  double loss = 0.0;
  for (auto _ : state) {
    loss = reference.forward_backward();
    benchmark::ClobberMemory();
  }
  set_pixel_counters(state, n);
  state.counters["loss"] = loss;
  state.counters["rel_diff_vs_fused"] = rel;
}
BENCHMARK(BM_SedLoss_TorchAutograd)
    ->ArgsProduct({sizes, {1, 2}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// ---------------------------------------------------------------- the adapter's ATen path
void BM_SedLoss_Aten(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const loss_inputs& in = loss_inputs_of_size(n);
  sedloss_bench::torch_set_threads(static_cast<int>(state.range(1)));
  sedloss_bench::adapter_aten_path aten(in, bins);
  sedloss::sed_loss_options options;
  options.bins.count = bins;
  const double fused = sedloss::sed_loss_scale<float>(in.pred, in.gt, in.log_sigma, options).loss;
  const double rel = std::fabs(aten.forward_backward() - fused) / std::fabs(fused);
  if (!(rel < 1e-4)) {
    state.SkipWithError("the ATen path's loss differs from the fused loss by more than 1e-4");
    return;
  }
  double loss = 0.0;
  for (auto _ : state) {
    loss = aten.forward_backward();
    benchmark::ClobberMemory();
  }
  set_pixel_counters(state, n);
  state.counters["loss"] = loss;
  state.counters["rel_diff_vs_fused"] = rel;
}
BENCHMARK(BM_SedLoss_Aten)
    ->ArgsProduct({sizes, {1, 2}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
#endif

// ---------------------------------------------------------------- exp() floor
// The fused forward + backward needs 8m + 2 exponentials per pixel: per histogram (error and
// σ) and per pass (forward, backward recomputation) m kernel weights and m softmax terms, plus
// σ = e^s once per pass. This is a tight loop over that many float exps through the kernels'
// own exponential (detail::vexp2_nonpositive, the fastest exp the library has), on an
// L1-resident buffer of arguments in the range the kernels see.
void BM_ExpFloor(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const std::size_t total = (8 * bins + 2) * n;
  constexpr std::size_t chunk = 4096;
  std::vector<float> x(chunk), y(chunk);
  sedloss_bench::random_source rng(7);
  for (auto& v : x) v = static_cast<float>(-20.0 * rng.uniform());
  for (auto _ : state) {
    for (std::size_t done = 0; done < total; done += chunk)
      sedloss::detail::vexp2_nonpositive(x.data(), y.data(), std::min(chunk, total - done));
    benchmark::DoNotOptimize(y.data());
    benchmark::ClobberMemory();
  }
  set_pixel_counters(state, n);
  state.counters["exp_per_second"] =
      benchmark::Counter(static_cast<double>(total) * static_cast<double>(state.iterations()),
                         benchmark::Counter::kIsRate);
}
BENCHMARK(BM_ExpFloor)->ArgsProduct({sizes})->Unit(benchmark::kMillisecond)->UseRealTime();

// ---------------------------------------------------------------- memory-stream floor
// The least any fused loss must move: read pred, gt and log σ, write the two gradient arrays
// (20 bytes per pixel), in one pass at the library's vector level (detail::dispatch), with
// the arithmetic kept trivial so that only memory traffic remains.
struct stream_kernel {
  template <std::size_t Bytes>
  SEDLOSS_ALWAYS_INLINE static void run(const float* __restrict pred, const float* __restrict gt,
                                        const float* __restrict log_sigma, std::size_t n,
                                        float* __restrict grad_pred,
                                        float* __restrict grad_log_sigma) {
    for (std::size_t i = 0; i < n; ++i) {
      grad_pred[i] = pred[i] - gt[i];
      grad_log_sigma[i] = 0.5f * log_sigma[i];
    }
  }
};

void BM_StreamFloor(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const loss_inputs& in = loss_inputs_of_size(n);
  std::vector<float> grad_pred(n), grad_log_sigma(n);
  for (auto _ : state) {
    sedloss::detail::dispatch<stream_kernel>(in.pred.data(), in.gt.data(), in.log_sigma.data(), n,
                                             grad_pred.data(), grad_log_sigma.data());
    benchmark::DoNotOptimize(grad_pred.data());
    benchmark::ClobberMemory();
  }
  set_pixel_counters(state, n);
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) *
                          static_cast<std::int64_t>(20 * n));
}
BENCHMARK(BM_StreamFloor)->ArgsProduct({sizes})->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
