#include "inference.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <nlohmann/json.hpp>
#include <numeric>
#include <random>
#include <sedloss/error.hpp>
#include <sedloss/io/formats.hpp>
#include <sedloss/metrics/density_curve.hpp>
#include <sstream>
#include <thread>

#include "checkpoint.hpp"
#include "sedloss/cli/memory.hpp"
#include "sedloss/cli/progress_bar.hpp"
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

ModelConfig model_config(const model_options& net, double zoom) {
  ModelConfig config;
  config.name = net.model;
  config.maxdisp = static_cast<int64_t>(std::floor(net.maxdisp * zoom));
  config.width_divisor = net.width_divisor;
  config.dropout = net.dropout;
  return config;
}

GwcNet make_model(const model_options& net, double zoom) { return GwcNet(model_config(net, zoom)); }

GwcNet load_network(const model_options& net, double zoom, const std::string& loadckpt,
                    bool random_weights, const std::string& command) {
  if (loadckpt.empty()) {
    SEDLOSS_CHECK(random_weights,
                  command << ": no --loadckpt given; pass the checkpoint to run (final.ckpt or "
                             "checkpoint_XXXXXX.ckpt of a training run), or --random_weights "
                             "for an untrained network");
    torch::manual_seed(0);  // the same untrained network in every run
    GwcNet model = make_model(net, zoom);
    model->eval();
    return model;
  }
  SEDLOSS_CHECK(!random_weights, command << ": --random_weights and --loadckpt '" << loadckpt
                                         << "' exclude each other");
  const model_checkpoint ckpt = read_model_checkpoint(loadckpt);
  ModelConfig config = model_config(net, zoom);
  const checkpoint_info& info = ckpt.info;
  if (info.known()) {
    const std::string file = "the checkpoint '" + loadckpt + "'";
    SEDLOSS_CHECK(!net.given.model || net.model == info.model,
                  command << ": --model " << net.model << " contradicts " << file
                          << ", which holds a " << info.model
                          << " (drop the flag: the file says which network it is)");
    SEDLOSS_CHECK(!net.given.width_divisor || net.width_divisor == info.width_divisor,
                  command << ": --width_divisor " << net.width_divisor
                          << (net.width_divisor == 4 ? " (--reduced)" : "") << " contradicts "
                          << file << ", which holds width_divisor " << info.width_divisor
                          << " (drop the flag: the file says which network it is)");
    SEDLOSS_CHECK(!net.given.maxdisp || config.maxdisp == info.maxdisp,
                  command << ": --maxdisp " << net.maxdisp
                          << (zoom != 1.0 ? " (" + std::to_string(config.maxdisp) +
                                                " after the zoom of the data)"
                                          : std::string())
                          << " contradicts " << file << ", which holds maxdisp " << info.maxdisp
                          << " (drop the flag: the file says which network it is)");
    config.name = info.model;
    config.width_divisor = info.width_divisor;
    config.maxdisp = info.maxdisp;
    config.dropout = info.dropout;
  }
  GwcNet model(config);
  assign_state_dict(*model, ckpt.tensors, command + ": " + "file '" + loadckpt + "'");
  model->eval();
  return model;
}

std::string describe(const ModelConfig& config) {
  return config.name + " (width_divisor " + std::to_string(config.width_divisor) + ", maxdisp " +
         std::to_string(config.maxdisp) + ")";
}

torch::Device resolve_device(const std::string& requested) {
  const bool has_cuda = torch::cuda::is_available();
  if (requested.empty()) return has_cuda ? torch::Device(torch::kCUDA, 0) : torch::Device("cpu");
  SEDLOSS_CHECK(requested == "cpu" || requested == "cuda" || requested.rfind("cuda:", 0) == 0,
                "--device '" << requested << "' must be cpu, cuda or cuda:N");
  if (requested == "cpu") return torch::Device(torch::kCPU);
  SEDLOSS_CHECK(has_cuda, "--device " << requested
                                      << ": this sednet's LibTorch has no CUDA, or no CUDA device "
                                         "is present; use --device cpu");
  int index = 0;
  if (requested != "cuda") {
    const std::string digits = requested.substr(5);
    SEDLOSS_CHECK(!digits.empty() && digits.size() < 4 &&
                      digits.find_first_not_of("0123456789") == std::string::npos,
                  "--device '" << requested << "' must be cpu, cuda or cuda:N");
    index = std::stoi(digits);
  }
  const auto count = static_cast<int>(torch::cuda::device_count());
  SEDLOSS_CHECK(index < count,
                "--device " << requested << ": only " << count
                            << " CUDA device(s) present (cuda:0 to cuda:" << count - 1 << ")");
  return torch::Device(torch::kCUDA, static_cast<c10::DeviceIndex>(index));
}

LafNet load_lafnet(const std::string& path) {
  LafNet laf;
  load_model_weights(*laf, path);
  laf->eval();
  return laf;
}

torch::Tensor as_tensor(std::vector<float>& data, std::int64_t b, std::int64_t c, std::int64_t h,
                        std::int64_t w) {
  SEDLOSS_CHECK(static_cast<std::int64_t>(data.size()) == b * c * h * w,
                "as_tensor: buffer has " << data.size() << " values, expected " << b << "x" << c
                                         << "x" << h << "x" << w);
  return torch::from_blob(data.data(), {b, c, h, w}, torch::kFloat32);
}

torch::Tensor to_device(const torch::Tensor& host, const torch::Device& device,
                        torch::Dtype dtype) {
  if (!device.is_cuda()) return host.to(dtype);
  // A pinned staging copy lets the transfer run asynchronously; the loader's buffer is reused.
  return host.pin_memory().to(device, dtype, /*non_blocking=*/true);
}

namespace {

/// Rows [top, H) and columns [0, W − right) of an H×W map.
std::vector<float> crop_back(const float* data, int width, int height, int top, int right) {
  const int w = width - right, h = height - top;
  std::vector<float> out(static_cast<std::size_t>(w) * h);
  for (int y = 0; y < h; ++y)
    std::copy_n(data + static_cast<std::size_t>(y + top) * width, w,
                &out[static_cast<std::size_t>(y) * w]);
  return out;
}

}  // namespace

std::uint64_t estimated_inference_bytes(std::int64_t maxdisp, std::int64_t batch,
                                        std::int64_t height, std::int64_t width) {
  const double cells = static_cast<double>(maxdisp) * static_cast<double>(batch) *
                       static_cast<double>(height) * static_cast<double>(width);
  return static_cast<std::uint64_t>(std::min(256.0 * (1 << 20) + 32.0 * cells, 1.8e19));
}

namespace {

void check_memory(const GwcNet& model, const stereo_batch& batch, double max_memory_gib) {
  const std::uint64_t needed =
      estimated_inference_bytes(model->config().maxdisp, batch.batch, batch.height, batch.width);
  const std::uint64_t limit = max_memory_gib > 0
                                  ? static_cast<std::uint64_t>(max_memory_gib * (1ull << 30))
                                  : sedloss::cli::available_memory_bytes();
  if (limit == 0 || needed <= limit) return;
  auto gib = [](std::uint64_t bytes) {
    std::ostringstream s;
    s << std::fixed << std::setprecision(1) << static_cast<double>(bytes) / (1ull << 30);
    return s.str();
  };
  SEDLOSS_CHECK(false, "a batch of " << batch.batch << " x " << batch.width << "x" << batch.height
                                     << " (padded) at maxdisp " << model->config().maxdisp
                                     << " needs about " << gib(needed)
                                     << " GiB (estimate: 256 MiB + 32 bytes per pixel and "
                                        "disparity), more than the "
                                     << gib(limit)
                                     << (max_memory_gib > 0 ? " GiB of --max_memory_gb"
                                                            : " GiB available now")
                                     << "; crop or downscale the images, lower --maxdisp, or "
                                        "raise --max_memory_gb");
}

}  // namespace

sedloss::metrics::uncertainty_kind uncertainty_of(const GwcNet& model, bool with_confidence) {
  using sedloss::metrics::uncertainty_kind;
  if (with_confidence) return uncertainty_kind::confidence;
  return model->has_uncertainty() ? uncertainty_kind::log_sigma : uncertainty_kind::none;
}

std::vector<prediction> predict(GwcNet& model, stereo_batch& batch, double max_memory_gib,
                                LafNet* laf) {
  // Host memory matters on the CPU; on a GPU only an explicit limit is checked.
  const torch::Tensor first = model->parameters().front();
  if (first.is_cpu() || max_memory_gib > 0) check_memory(model, batch, max_memory_gib);
  torch::NoGradGuard no_grad;
  const bool was_training = model->is_training();
  model->eval();
  // On the model's device and in its dtype (float64 after `train --float64`).
  const auto dtype = first.scalar_type();
  auto left = to_device(as_tensor(batch.left, batch.batch, 3, batch.height, batch.width),
                        first.device(), dtype);
  auto right = to_device(as_tensor(batch.right, batch.batch, 3, batch.height, batch.width),
                         first.device(), dtype);
  ModelOutput out = model->forward(left, right);
  if (was_training) model->train();
  torch::Tensor confidence;
  if (laf != nullptr) {
    const bool laf_was_training = (*laf)->is_training();
    (*laf)->eval();
    confidence = (*laf)
                     ->forward(make_laf_input(out.cost, out.disparities.back(), left,
                                              model->config().maxdisp))
                     .squeeze(1)
                     .to(torch::kCPU, torch::kFloat32)
                     .contiguous();
    if (laf_was_training) (*laf)->train();
  }
  out.cost = torch::Tensor();  // the volume is the largest tensor: free it before the copies
  const auto disp = out.disparities.back().to(torch::kCPU, torch::kFloat32).contiguous();
  torch::Tensor log_sigma;
  if (!out.log_sigmas.empty())
    log_sigma = out.log_sigmas.back().to(torch::kCPU, torch::kFloat32).contiguous();
  const std::size_t n = static_cast<std::size_t>(batch.height) * batch.width;
  std::vector<prediction> result;
  for (int i = 0; i < batch.batch; ++i) {
    const stereo_sample& s = batch.samples[static_cast<std::size_t>(i)];
    prediction p;
    p.width = batch.width - s.right_pad;
    p.height = batch.height - s.top_pad;
    p.disparity = crop_back(disp.data_ptr<float>() + i * n, batch.width, batch.height, s.top_pad,
                            s.right_pad);
    if (log_sigma.defined())
      p.log_sigma = crop_back(log_sigma.data_ptr<float>() + i * n, batch.width, batch.height,
                              s.top_pad, s.right_pad);
    if (confidence.defined())
      p.confidence = crop_back(confidence.data_ptr<float>() + i * n, batch.width, batch.height,
                               s.top_pad, s.right_pad);
    if (batch.has_disparity)
      p.gt = crop_back(batch.disparity.data() + i * n, batch.width, batch.height, s.top_pad,
                       s.right_pad);
    result.push_back(std::move(p));
  }
  return result;
}

namespace {

sedloss::io::image<float> as_map(const std::vector<float>& data, int width, int height) {
  sedloss::io::image<float> img;
  img.width = data.empty() ? 0 : width;
  img.height = data.empty() ? 0 : height;
  img.channels = 1;
  img.data = data;
  return img;
}

sedloss::evaluation::evaluation_options evaluator_options(double max_disp,
                                                          sedloss::metrics::uncertainty_kind kind) {
  sedloss::evaluation::evaluation_options o;
  o.accumulator.kind = kind;
  o.accumulator.metrics.max_disp = max_disp;
  return o;
}

/// The map of `p` that `kind` names (empty for none).
const std::vector<float>& uncertainty_map(const prediction& p,
                                          sedloss::metrics::uncertainty_kind kind) {
  static const std::vector<float> none;
  switch (kind) {
    case sedloss::metrics::uncertainty_kind::confidence:
      return p.confidence;
    case sedloss::metrics::uncertainty_kind::log_sigma:
      return p.log_sigma;
    default:
      return none;
  }
}

}  // namespace

evaluation_accumulator::evaluation_accumulator(double max_disp,
                                               sedloss::metrics::uncertainty_kind kind)
    : max_disp_(max_disp), kind_(kind), evaluator_(evaluator_options(max_disp, kind)) {}

void evaluation_accumulator::add(const std::string& name, const prediction& p) {
  if (p.gt.empty()) return;
  evaluator_.add(name, as_map(p.disparity, p.width, p.height), as_map(p.gt, p.width, p.height),
                 as_map(uncertainty_map(p, kind_), p.width, p.height));
}

evaluation_summary evaluation_accumulator::summarise() const {
  evaluation_summary s;
  s.report = evaluator_.report();
  const double epe = s.report.pooled.epe;
  std::vector<double> random_curve(static_cast<std::size_t>(s.report.pooled.curve_opt.size()), epe);
  if (!random_curve.empty()) random_curve[0] = 0.0;
  s.auc_random = random_curve.empty() ? std::nan("") : sedloss::metrics::curve_auc(random_curve);
  return s;
}

void write_evaluation(const std::string& dir, const evaluation_summary& summary) {
  fs::create_directories(dir);
  nlohmann::ordered_json j =
      nlohmann::ordered_json::parse(sedloss::evaluation::to_json(summary.report, true));
  j["auc_random"] = summary.auc_random;
  sedloss::io::write_file_atomically(
      dir + "/metrics.json",
      j.dump(2, ' ', false, nlohmann::ordered_json::error_handler_t::replace) + "\n");
  sedloss::evaluation::write_csv(dir + "/metrics.csv", summary.report);
  if (!sedloss::evaluation::write_plots(dir + "/plots", summary.report))
    std::cerr << "note: gnuplot not found; plot data and scripts are in " << dir << "/plots"
              << std::endl;
}

void write_sample_images(const std::string& dir, const std::string& name, const prediction& p,
                         double max_disp) {
  using sedloss::metrics::uncertainty_kind;
  const auto kind = !p.confidence.empty()  ? uncertainty_kind::confidence
                    : !p.log_sigma.empty() ? uncertainty_kind::log_sigma
                                           : uncertainty_kind::none;
  sedloss::evaluation::write_image_maps(
      dir, name, as_map(p.disparity, p.width, p.height), as_map(p.gt, p.width, p.height),
      as_map(uncertainty_map(p, kind), p.width, p.height), kind, max_disp);
}

// ---------------------------------------------------------------- test sets

evaluation_summary evaluate_test_set(const eval_options& o, GwcNet& model, LafNet* laf) {
  const double zoom = default_zoom(o.dataset, o.zoom);
  // The network's own maxdisp: it may come from the checkpoint rather than the flags.
  const double max_disp = static_cast<double>(model->config().maxdisp);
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
  const auto kind = uncertainty_of(model, laf != nullptr);
  evaluation_accumulator acc(max_disp, kind);
  const std::string uncertainty_dir =
      kind == sedloss::metrics::uncertainty_kind::confidence  ? "confidence"
      : kind == sedloss::metrics::uncertainty_kind::log_sigma ? "log_sigma"
                                                              : "";
  std::ofstream save_list;
  if (!o.save_test.empty()) {
    for (const std::string sub : {std::string("disp"), std::string("gt"), uncertainty_dir})
      if (!sub.empty()) fs::create_directories(o.save_test + "/" + sub);
    save_list.open(o.save_test + "/list.txt");
    SEDLOSS_CHECK(save_list.good(), "eval: cannot write '" << o.save_test << "/list.txt'");
  }
  int saved = 0;
  sedloss::cli::progress_bar bar(static_cast<std::size_t>(loader.steps()), "eval", o.progress);
  stereo_batch b;
  int written = 0;
  for (std::int64_t i = 0; loader.next(b); ++i) {
    const auto predictions = predict(model, b, o.max_memory_gb, laf);
    for (std::size_t k = 0; k < predictions.size(); ++k) {
      const prediction& p = predictions[k];
      acc.add(b.samples[k].name, p);
      if (save_list.is_open() && !p.gt.empty()) {
        // <index>_<name>: unique, in test order, a file name whatever the sample's path
        std::string name = fs::path(b.samples[k].name).replace_extension().string();
        std::replace(name.begin(), name.end(), '/', '_');
        std::ostringstream stem;
        stem << std::setw(6) << std::setfill('0') << saved++ << (name.empty() ? "" : "_") << name;
        const std::string file = stem.str() + ".npy";
        write_npy_image(o.save_test + "/disp/" + file, p.disparity, p.width, p.height);
        write_npy_image(o.save_test + "/gt/" + file, p.gt, p.width, p.height);
        save_list << "disp/" << file << " gt/" << file;
        if (!uncertainty_dir.empty()) {
          write_npy_image(o.save_test + "/" + uncertainty_dir + "/" + file,
                          uncertainty_map(p, kind), p.width, p.height);
          save_list << " " << uncertainty_dir << "/" << file;
        }
        save_list << "\n";
      }
      if (written < o.sample_images && !p.gt.empty()) {
        write_sample_images(o.out + "/images", std::to_string(written++), p, max_disp);
      }
    }
    if (o.progress) bar.update(static_cast<std::size_t>(i + 1), "");
  }
  if (o.progress) bar.finish();
  return acc.summarise();
}

}  // namespace sednet
