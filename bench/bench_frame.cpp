// The whole per-frame path of sedloss-eval on a KITTI-size frame (1242 x 375): decode the
// 16-bit PNG prediction and ground truth and the float32 NPY σ, the per-image metrics, and the
// pooled accumulation (evaluation::evaluator::add_files). items/s = frames/s.
//   BM_Frame/0: exact accumulator (sedloss-eval's default; stores the pixels)
//   BM_Frame/1: histogram accumulator (bounded memory)
//   BM_PooledReport/<frames>: the exact accumulator's report over that many frames pooled (every
//     metric and the reference's statistic.txt values, evaluation::evaluator::report), the part
//     of a whole directory's run that is not per frame; items/s = frames/s of that part alone
// The frame is written once to a temporary folder; 40 % of its pixels have ground truth.

#include <benchmark/benchmark.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <random>
#include <string>

#include "sedloss/evaluation/evaluation.hpp"
#include "sedloss/io/formats.hpp"

namespace {

namespace fs = std::filesystem;

struct frame_files {
  fs::path dir;
  std::string pred, gt, sigma;
  frame_files() {
    dir = fs::temp_directory_path() / ("sedloss_bench_frame_" + std::to_string(::getpid()));
    fs::create_directories(dir);
    const int w = 1242, h = 375;
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> u(-0.5f, 0.5f), keep(0.0f, 1.0f);
    std::normal_distribution<float> nd(-0.5f, 0.7f);
    sedloss::io::image<float> p{w, h, 1, {}}, g{w, h, 1, {}}, s{w, h, 1, {}};
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const float d = 5.0f + 60.0f * static_cast<float>(y) / h +
                        10.0f * std::sin(static_cast<float>(x) / 50.0f);
        const float scale = std::exp(nd(rng)), a = u(rng);
        const float noise = -scale * std::copysign(std::log(1.0f - 2.0f * std::fabs(a)), a);
        g.data.push_back(keep(rng) < 0.4f ? d : 0.0f);
        p.data.push_back(std::max(0.01f, d + noise));
        s.data.push_back(scale);
      }
    pred = (dir / "pred.png").string();
    gt = (dir / "gt.png").string();
    sigma = (dir / "sigma.npy").string();
    sedloss::io::write_kitti_disparity(pred, p);
    sedloss::io::write_kitti_disparity(gt, g);
    sedloss::io::write_npy(sigma, s);
  }
  ~frame_files() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
};

const frame_files& files() {
  static const frame_files f;
  return f;
}

void BM_Frame(benchmark::State& state) {
  const frame_files& f = files();
  sedloss::evaluation::evaluation_options o;
  o.accumulator.kind = sedloss::metrics::uncertainty_kind::sigma;
  o.accumulator.mode = state.range(0) == 0 ? sedloss::metrics::accumulator_mode::exact
                                           : sedloss::metrics::accumulator_mode::histogram;
  auto ev = std::make_unique<sedloss::evaluation::evaluator>(o);
  int added = 0;
  for (auto _ : state) {
    if (++added > 16) {  // the exact accumulator keeps every pixel: a fresh one now and then
      state.PauseTiming();
      ev = std::make_unique<sedloss::evaluation::evaluator>(o);
      added = 1;
      state.ResumeTiming();
    }
    const auto& r = ev->add_files("frame", f.pred, f.gt, f.sigma);
    benchmark::DoNotOptimize(r.auc_est);
  }
  state.SetItemsProcessed(state.iterations());
  state.counters["frames_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Frame)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_PooledReport(benchmark::State& state) {
  const frame_files& f = files();
  sedloss::evaluation::evaluation_options o;
  o.accumulator.kind = sedloss::metrics::uncertainty_kind::sigma;
  const auto frames = static_cast<std::size_t>(state.range(0));
  o.expected_images = frames;
  sedloss::evaluation::evaluator ev(o);
  for (std::size_t i = 0; i < frames; ++i) ev.add_files("frame", f.pred, f.gt, f.sigma);
  for (auto _ : state) {
    const sedloss::evaluation::evaluation_report r = ev.report();
    benchmark::DoNotOptimize(r.pooled.auc_est);
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_PooledReport)->Arg(40)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);

}  // namespace
