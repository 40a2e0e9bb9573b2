// Benchmarks of the metrics: the density–EPE AUC by multi-selection (the library) against a
// std::sort-based computation of the same curve, and the dataset accumulator's add().
// Args: /<n pixels>; items/s = pixels/s.

#include <benchmark/benchmark.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <utility>
#include <vector>

#include "bench_data.hpp"
#include "sedloss/metrics/accumulator.hpp"
#include "sedloss/metrics/density_curve.hpp"

namespace {

using sedloss_bench::metric_inputs;
using sedloss_bench::metric_inputs_of_size;

constexpr int curve_points = 21;

/// The straightforward way: sort (key, value) pairs by key, then prefix sums at the cuts.
/// `pairs` is the caller's buffer, reused across calls (no first-touch page faults timed).
double auc_by_sort(const std::vector<double>& key, const std::vector<double>& value,
                   std::vector<std::pair<double, double>>& pairs) {
  const std::size_t n = key.size();
  pairs.resize(n);
  for (std::size_t i = 0; i < n; ++i) pairs[i] = {key[i], value[i]};
  std::sort(pairs.begin(), pairs.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  const std::size_t steps = curve_points - 1;
  std::vector<double> curve(curve_points, 0.0);
  double prefix = 0.0;
  std::size_t taken = 0;
  for (std::size_t i = 1; i <= steps; ++i) {
    const std::size_t cut = i * n / steps;
    for (; taken < cut; ++taken) prefix += pairs[taken].second;
    curve[i] = cut > 0 ? prefix / static_cast<double>(cut) : 0.0;
  }
  return sedloss::metrics::curve_auc(curve);
}

double auc_exact(const std::vector<double>& key, const std::vector<double>& value) {
  return sedloss::metrics::curve_auc(sedloss::metrics::density_curve(key, value, curve_points));
}

/// 10^8 pixels need ≈ 1.6 GB of inputs and as much again inside each call.
bool enough_memory(std::size_t n) {
  const double available =
      static_cast<double>(sysconf(_SC_AVPHYS_PAGES)) * static_cast<double>(sysconf(_SC_PAGESIZE));
  return available > 64.0 * static_cast<double>(n);
}

void BM_Auc_Exact(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  if (!enough_memory(n)) return state.SkipWithError("not enough free memory");
  const metric_inputs& in = metric_inputs_of_size(n);
  double auc = 0.0;
  for (auto _ : state) {
    auc = auc_exact(in.sigma, in.error);
    benchmark::DoNotOptimize(auc);
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations() * n));
  state.counters["auc_est"] = auc;
}

void BM_Auc_Sort(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  if (!enough_memory(n)) return state.SkipWithError("not enough free memory");
  const metric_inputs& in = metric_inputs_of_size(n);
  std::vector<std::pair<double, double>> pairs(n);
  double auc = 0.0;
  for (auto _ : state) {
    auc = auc_by_sort(in.sigma, in.error, pairs);
    benchmark::DoNotOptimize(auc);
  }
  // Same curve (the inputs have no ties, so both are exact).
  const double exact = auc_exact(in.sigma, in.error);
  if (std::fabs(auc - exact) > 1e-9 * std::fabs(exact))
    return state.SkipWithError("sort-based AUC differs from the library's exact AUC");
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations() * n));
  state.counters["auc_est"] = auc;
}

const std::vector<long> auc_sizes = {1L << 16, 1L << 20, 1L << 22, 100000000L};
BENCHMARK(BM_Auc_Exact)->ArgsProduct({auc_sizes})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Auc_Sort)->ArgsProduct({auc_sizes})->Unit(benchmark::kMillisecond)->UseRealTime();

// One image after the other into a dataset accumulator (default: histogram mode, σ keys).
void BM_Accumulator_Add(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const sedloss_bench::loss_inputs& in = sedloss_bench::loss_inputs_of_size(n);
  std::vector<float> sigma(n);
  for (std::size_t i = 0; i < n; ++i) sigma[i] = std::exp(in.log_sigma[i]);
  sedloss::metrics::accumulator acc;
  for (auto _ : state) {
    acc.add<float>(in.pred, in.gt, sigma);
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations() * n));
  state.counters["pixels_added"] = static_cast<double>(acc.pixel_count());
}
BENCHMARK(BM_Accumulator_Add)
    ->ArgsProduct({{1L << 16, 1L << 20, 1L << 22}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
