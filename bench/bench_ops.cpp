// One benchmark pair per operation: BM_<Op>/<n> runs the forward, BM_<Op>_JAC/<n> the forward
// and every gradient, one thread, float32 inputs of bench_data.hpp. items/s = pixels/s.

#include <benchmark/benchmark.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <vector>

#include "bench_data.hpp"
#include "sedloss/losses/ape.hpp"
#include "sedloss/losses/bins.hpp"
#include "sedloss/losses/moments.hpp"
#include "sedloss/losses/nll.hpp"
#include "sedloss/losses/sed_loss.hpp"
#include "sedloss/losses/soft_auc.hpp"
#include "sedloss/losses/soft_histogram.hpp"

namespace {

using sedloss_bench::loss_inputs;
using sedloss_bench::loss_inputs_of_size;

constexpr int bins = 11;  // m, log schedule (the library's default)
const std::vector<long> sizes = {1L << 16, 1L << 20};

void set_pixel_counters(benchmark::State& state, std::size_t n) {
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()) *
                          static_cast<std::int64_t>(n));
}

/// ε = |pred − gt| of every pixel (the inputs of the error-only operations), and the centres
/// μ + α_j b of their moments.
struct error_inputs {
  std::vector<float> error;
  std::vector<double> centres;
};

const error_inputs& error_inputs_of_size(std::size_t n) {
  static std::map<std::size_t, std::unique_ptr<error_inputs>> cache;
  auto& slot = cache[n];
  if (slot) return *slot;
  const loss_inputs& in = loss_inputs_of_size(n);
  slot = std::make_unique<error_inputs>();
  slot->error.resize(n);
  for (std::size_t i = 0; i < n; ++i) slot->error[i] = std::fabs(in.pred[i] - in.gt[i]);
  const sedloss::moments m = sedloss::compute_moments<float>(slot->error);
  sedloss::bin_options bin_opts;
  bin_opts.count = bins;
  slot->centres.resize(bins);
  sedloss::bin_centres(sedloss::bin_coefficients(bin_opts), m.mean, m.std, slot->centres);
  return *slot;
}

// ---------------------------------------------------------------- moments (μ, b)
void BM_Moments(benchmark::State& state) {
  const error_inputs& e = error_inputs_of_size(static_cast<std::size_t>(state.range(0)));
  for (auto _ : state) benchmark::DoNotOptimize(sedloss::compute_moments<float>(e.error, {}, 1));
  set_pixel_counters(state, e.error.size());
}
void BM_Moments_JAC(benchmark::State& state) {
  const error_inputs& e = error_inputs_of_size(static_cast<std::size_t>(state.range(0)));
  std::vector<float> grad(e.error.size());
  for (auto _ : state) {
    const sedloss::moments m = sedloss::compute_moments<float>(e.error, {}, 1);
    sedloss::moments_backward<float>(e.error, m, 0.3, -0.7, grad);
    benchmark::DoNotOptimize(grad.data());
    benchmark::ClobberMemory();
  }
  set_pixel_counters(state, e.error.size());
}

// ---------------------------------------------------------------- soft histogram (eq. 4–5)
void BM_SoftHistogram(benchmark::State& state) {
  const error_inputs& e = error_inputs_of_size(static_cast<std::size_t>(state.range(0)));
  std::vector<double> hist(bins);
  for (auto _ : state) {
    sedloss::soft_histogram<float>(e.error, e.centres, {}, hist, {}, 1);
    benchmark::DoNotOptimize(hist.data());
    benchmark::ClobberMemory();
  }
  set_pixel_counters(state, e.error.size());
}
void BM_SoftHistogram_JAC(benchmark::State& state) {
  const error_inputs& e = error_inputs_of_size(static_cast<std::size_t>(state.range(0)));
  std::vector<double> hist(bins), grad_hist(bins), grad_centres(bins);
  for (int j = 0; j < bins; ++j) grad_hist[static_cast<std::size_t>(j)] = std::cos(j);
  std::vector<float> grad_x(e.error.size());
  for (auto _ : state) {
    sedloss::soft_histogram<float>(e.error, e.centres, {}, hist, {}, 1);
    sedloss::soft_histogram_backward<float>(e.error, e.centres, {}, grad_hist, grad_x, grad_centres,
                                            {}, 1);
    benchmark::DoNotOptimize(grad_x.data());
    benchmark::ClobberMemory();
  }
  set_pixel_counters(state, e.error.size());
}

// ---------------------------------------------------------------- Laplace NLL mean (eq. 2)
void BM_NllMean(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const error_inputs& e = error_inputs_of_size(n);
  const loss_inputs& in = loss_inputs_of_size(n);
  for (auto _ : state)
    benchmark::DoNotOptimize(
        sedloss::nll_mean<float>(sedloss::likelihood::laplace, e.error, in.log_sigma));
  set_pixel_counters(state, n);
}
void BM_NllMean_JAC(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const error_inputs& e = error_inputs_of_size(n);
  const loss_inputs& in = loss_inputs_of_size(n);
  std::vector<float> ge(n), gs(n);
  for (auto _ : state) {
    benchmark::DoNotOptimize(
        sedloss::nll_mean<float>(sedloss::likelihood::laplace, e.error, in.log_sigma, {}, ge, gs));
    benchmark::ClobberMemory();
  }
  set_pixel_counters(state, n);
}

// ---------------------------------------------------------------- the terms of pred, gt, log σ
/// BM_<Op> and BM_<Op>_JAC of an operation f(in, grad_pred, grad_log_sigma) (spans empty in
/// the forward-only run).
template <class F>
void term_benchmark(benchmark::State& state, bool jacobian, F&& f) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const loss_inputs& in = loss_inputs_of_size(n);
  std::vector<float> grad_pred(jacobian ? n : 0), grad_log_sigma(jacobian ? n : 0);
  for (auto _ : state) {
    f(in, sedloss::span<float>(grad_pred), sedloss::span<float>(grad_log_sigma));
    benchmark::DoNotOptimize(grad_pred.data());
    benchmark::ClobberMemory();
  }
  set_pixel_counters(state, n);
}

void sed_loss_term(const loss_inputs& in, sedloss::span<float> gp, sedloss::span<float> gs) {
  sedloss::sed_loss_options o;
  o.bins.count = bins;
  o.threads = 1;
  benchmark::DoNotOptimize(
      sedloss::sed_loss_scale<float>(in.pred, in.gt, in.log_sigma, o, gp, gs).loss);
}
void ape_term(const loss_inputs& in, sedloss::span<float> gp, sedloss::span<float> gs) {
  sedloss::ape_options o;
  o.threads = 1;
  benchmark::DoNotOptimize(sedloss::ape_loss<float>(in.pred, in.gt, in.log_sigma, o, gp, gs).loss);
}
void soft_auc_term(const loss_inputs& in, sedloss::span<float> gp, sedloss::span<float> gs) {
  sedloss::soft_auc_options o;  // P = 21 points: 19 inner cuts
  o.threads = 1;
  benchmark::DoNotOptimize(sedloss::soft_auc<float>(in.pred, in.gt, in.log_sigma, o, gp, gs).auc);
}

void BM_SedLoss(benchmark::State& s) { term_benchmark(s, false, sed_loss_term); }
void BM_SedLoss_JAC(benchmark::State& s) { term_benchmark(s, true, sed_loss_term); }
void BM_APELoss(benchmark::State& s) { term_benchmark(s, false, ape_term); }
void BM_APELoss_JAC(benchmark::State& s) { term_benchmark(s, true, ape_term); }
void BM_SoftAUC(benchmark::State& s) { term_benchmark(s, false, soft_auc_term); }
void BM_SoftAUC_JAC(benchmark::State& s) { term_benchmark(s, true, soft_auc_term); }

#define SEDLOSS_BENCH_PAIR(op)                                                       \
  BENCHMARK(op)->ArgsProduct({sizes})->Unit(benchmark::kMillisecond)->UseRealTime(); \
  BENCHMARK(op##_JAC)->ArgsProduct({sizes})->Unit(benchmark::kMillisecond)->UseRealTime()

SEDLOSS_BENCH_PAIR(BM_Moments);
SEDLOSS_BENCH_PAIR(BM_SoftHistogram);
SEDLOSS_BENCH_PAIR(BM_NllMean);
SEDLOSS_BENCH_PAIR(BM_SedLoss);
SEDLOSS_BENCH_PAIR(BM_APELoss);
SEDLOSS_BENCH_PAIR(BM_SoftAUC);

}  // namespace
