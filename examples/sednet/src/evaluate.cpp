// The inference side of the trainer: model construction, prediction on batches, test-set
// evaluation, `sednet eval` and `sednet infer`.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <numeric>
#include <random>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>

#include <sedloss/error.hpp>
#include <sedloss/metrics/density_curve.hpp>
#include <sedloss/progress.hpp>

#include "checkpoint.hpp"
#include "inference.hpp"
#include "visualize.hpp"

namespace sednet {

namespace fs = std::filesystem;

void configure_threads(int threads, int share) {
  if (threads <= 0) {
    const int hw = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    threads = std::max(1, hw / std::max(1, share));
  }
  torch::set_num_threads(threads);
}

GwcNet make_model(const model_options& net, double zoom) {
  ModelConfig config;
  config.name = net.model;
  config.maxdisp = static_cast<int64_t>(std::floor(net.maxdisp * zoom));
  config.width_divisor = net.width_divisor;
  config.dropout = net.dropout;
  return GwcNet(config);
}

torch::Tensor as_tensor(std::vector<float>& data, std::int64_t b, std::int64_t c, std::int64_t h,
                        std::int64_t w) {
  SEDLOSS_CHECK(static_cast<std::int64_t>(data.size()) == b * c * h * w,
                "as_tensor: buffer has " << data.size() << " values, expected " << b << "x" << c
                                         << "x" << h << "x" << w);
  return torch::from_blob(data.data(), {b, c, h, w}, torch::kFloat32);
}

namespace {

/// Rows [top, H) and columns [0, W − right) of an H×W map.
std::vector<float> crop_back(const float* data, int width, int height, int top, int right) {
  const int w = width - right, h = height - top;
  std::vector<float> out(static_cast<std::size_t>(w) * h);
  for (int y = 0; y < h; ++y)
    std::copy_n(data + static_cast<std::size_t>(y + top) * width, w, &out[static_cast<std::size_t>(y) * w]);
  return out;
}

}  // namespace

std::vector<prediction> predict(GwcNet& model, stereo_batch& batch) {
  torch::NoGradGuard no_grad;
  const bool was_training = model->is_training();
  model->eval();
  auto left = as_tensor(batch.left, batch.batch, 3, batch.height, batch.width);
  auto right = as_tensor(batch.right, batch.batch, 3, batch.height, batch.width);
  ModelOutput out = model->forward(left, right);
  if (was_training) model->train();
  const auto disp = out.disparities.back().to(torch::kFloat32).contiguous();
  torch::Tensor log_sigma;
  if (!out.log_sigmas.empty()) log_sigma = out.log_sigmas.back().to(torch::kFloat32).contiguous();
  const std::size_t n = static_cast<std::size_t>(batch.height) * batch.width;
  std::vector<prediction> result;
  for (int i = 0; i < batch.batch; ++i) {
    const stereo_sample& s = batch.samples[static_cast<std::size_t>(i)];
    prediction p;
    p.width = batch.width - s.right_pad;
    p.height = batch.height - s.top_pad;
    p.disparity = crop_back(disp.data_ptr<float>() + i * n, batch.width, batch.height, s.top_pad, s.right_pad);
    if (log_sigma.defined())
      p.log_sigma = crop_back(log_sigma.data_ptr<float>() + i * n, batch.width, batch.height, s.top_pad,
                              s.right_pad);
    if (batch.has_disparity)
      p.gt = crop_back(batch.disparity.data() + i * n, batch.width, batch.height, s.top_pad, s.right_pad);
    result.push_back(std::move(p));
  }
  return result;
}

void evaluation_accumulator::add(const prediction& p) {
  if (p.gt.empty()) return;
  using sedloss::metrics::uncertainty_kind;
  const auto kind = p.log_sigma.empty() ? uncertainty_kind::none : uncertainty_kind::log_sigma;
  const auto s = sedloss::metrics::gather<float>(p.disparity, p.gt, p.log_sigma, kind, options_);
  per_image_.push_back(sedloss::metrics::evaluate(s, options_));
  pooled_.append(s);
}

evaluation_summary evaluation_accumulator::summarise(std::uint64_t seed) const {
  evaluation_summary r;
  r.images = static_cast<std::int64_t>(per_image_.size());
  r.pooled = sedloss::metrics::evaluate(pooled_, options_);
  r.per_image = sedloss::metrics::average_over_images(per_image_, options_.min_valid_fraction);
  // The baseline of an uninformative uncertainty: a random ranking of the same errors.
  std::vector<double> key(pooled_.size());
  std::mt19937_64 rng(seed + 12345);
  for (double& k : key) k = static_cast<double>(rng() >> 11);
  r.auc_random = pooled_.size() == 0 ? std::nan("")
                                     : sedloss::metrics::curve_auc(sedloss::metrics::density_curve(
                                           key, pooled_.error, options_.curve_points));
  return r;
}

void write_sample_images(const std::string& stem, const prediction& p, double max_disp) {
  write_disparity_png(stem + "_disp.png", p.disparity, p.width, p.height, max_disp);
  if (!p.gt.empty()) {
    write_disparity_png(stem + "_gt.png", p.gt, p.width, p.height, max_disp);
    write_error_png(stem + "_error.png", p.disparity, p.gt, p.width, p.height);
  }
  if (!p.log_sigma.empty()) write_uncertainty_png(stem + "_uncertainty.png", p.log_sigma, p.width, p.height);
}

// ---------------------------------------------------------------- sednet eval

int run_eval(const eval_options& o) {
  configure_threads(o.threads);
  const double zoom = o.zoom > 0 ? o.zoom : (parse_dataset_kind(o.dataset) == dataset_kind::sceneflow ? 0.5 : 1.0);
  const double max_disp = std::floor(o.net.maxdisp * zoom);
  GwcNet model = make_model(o.net, zoom);
  if (!o.loadckpt.empty()) load_model_weights(*model, o.loadckpt);
  model->eval();

  dataset_options d;
  d.kind = parse_dataset_kind(o.dataset);
  d.datapath = o.datapath;
  d.list_file = o.testlist;
  d.training = false;
  d.zoom = zoom;
  d.synthetic.width = o.synthetic_w;
  d.synthetic.height = o.synthetic_h;
  d.synthetic.max_disp = max_disp;
  d.synthetic_count = o.synthetic_test;
  d.synthetic_seed = o.seed * 2 + 1;  // the test stream of `sednet train --seed`
  stereo_dataset test_set(d);
  sampler_options ts;
  ts.shuffle = false;
  ts.drop_last = false;
  batch_loader loader(test_set, ts, 1);
  loader.start_epoch(0);

  fs::create_directories(o.out + "/images");
  evaluation_accumulator acc(max_disp);
  sedloss::progress_bar bar(static_cast<std::size_t>(loader.steps()), "eval", o.progress);
  stereo_batch b;
  int written = 0;
  for (std::int64_t i = 0; loader.next(b); ++i) {
    for (const prediction& p : predict(model, b)) {
      acc.add(p);
      if (written < o.sample_images) {
        const std::string stem = o.out + "/images/" + std::to_string(written++);
        write_sample_images(stem, p, max_disp);
      }
    }
    if (o.progress) bar.update(static_cast<std::size_t>(i + 1), "");
  }
  if (o.progress) bar.finish();
  const evaluation_summary s = acc.summarise(o.seed);
  const auto& r = s.pooled;
  nlohmann::json j;
  auto number = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  j["checkpoint"] = o.loadckpt;
  j["model"] = o.net.model;
  j["images"] = s.images;
  j["pixels"] = r.n_pixels;
  j["epe"] = number(r.epe);
  j["d1"] = number(r.d1);
  for (std::size_t k = 0; k < r.bad.size(); ++k) j["thres" + std::to_string(k + 1)] = number(r.bad[k]);
  j["ape_mean"] = number(r.ape_mean);
  j["ape_median"] = number(r.ape_median);
  j["auc_opt"] = number(r.auc_opt);
  j["auc_est"] = number(r.auc_est);
  j["auc_random"] = number(s.auc_random);
  j["curve_opt"] = r.curve_opt;
  j["curve_est"] = r.curve_est;
  std::ofstream(o.out + "/metrics.json") << j.dump(2) << "\n";
  std::cout << "EPE " << r.epe << "  D1 " << 100 * r.d1 << " %";
  if (r.has_sigma) std::cout << "  AUC opt " << r.auc_opt << "  est " << r.auc_est << "  random " << s.auc_random;
  std::cout << "\nwrote " << o.out << "/metrics.json" << std::endl;
  return 0;
}

// ---------------------------------------------------------------- sednet infer

int run_infer(const infer_options& o) {
  configure_threads(o.threads);
  GwcNet model = make_model(o.net);
  if (!o.loadckpt.empty()) load_model_weights(*model, o.loadckpt);
  model->eval();
  const float_image left = read_rgb(o.left);
  const float_image right = read_rgb(o.right);
  SEDLOSS_CHECK(left.width == right.width && left.height == right.height,
                "infer: '" << o.left << "' is " << left.width << "x" << left.height << " but '" << o.right
                           << "' is " << right.width << "x" << right.height);
  // The test-time protocol of the reference (KITTI): zeros above and to the right.
  stereo_batch b;
  b.batch = 1;
  stereo_sample s;
  s.top_pad = (16 - left.height % 16) % 16;
  s.right_pad = (16 - left.width % 16) % 16;
  b.height = left.height + s.top_pad;
  b.width = left.width + s.right_pad;
  auto pad = [&](const float_image& img) {
    const std::vector<float> chw = normalise_imagenet(img);
    std::vector<float> out(static_cast<std::size_t>(3) * b.height * b.width, 0.0f);
    for (int c = 0; c < 3; ++c)
      for (int y = 0; y < img.height; ++y)
        std::copy_n(&chw[(static_cast<std::size_t>(c) * img.height + y) * img.width], img.width,
                    &out[(static_cast<std::size_t>(c) * b.height + y + s.top_pad) * b.width]);
    return out;
  };
  b.left = pad(left);
  b.right = pad(right);
  b.samples.push_back(s);
  const prediction p = predict(model, b).front();
  fs::create_directories(o.out);
  write_npy_image(o.out + "/disp.npy", p.disparity, p.width, p.height);
  write_disparity_png(o.out + "/disp.png", p.disparity, p.width, p.height, o.net.maxdisp);
  if (!p.log_sigma.empty()) {
    write_npy_image(o.out + "/log_sigma.npy", p.log_sigma, p.width, p.height);
    write_uncertainty_png(o.out + "/uncertainty.png", p.log_sigma, p.width, p.height);
  }
  std::cout << "wrote " << o.out << "/disp.npy" << (p.log_sigma.empty() ? "" : ", log_sigma.npy")
            << " (" << p.height << "x" << p.width << ")" << std::endl;
  return 0;
}

}  // namespace sednet
