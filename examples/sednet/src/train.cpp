#include "train.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iomanip>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <sedloss/error.hpp>
#include <sedloss/torch/sed_loss.hpp>
#include <sstream>
#include <tuple>
#include <vector>

#include "autograd_loss.hpp"
#include "checkpoint.hpp"
#include "distributed.hpp"
#include "inference.hpp"
#include "sedloss/cli/memory.hpp"
#include "sedloss/cli/progress_bar.hpp"
#include "step_profile.hpp"
#include "tensorboard.hpp"

namespace sednet {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

// ---------------------------------------------------------------- signals
// SIGINT/SIGTERM only raise a flag; the loop finishes the current step, saves and exits.
std::atomic<int> g_signal{0};

extern "C" void on_signal(int sig) {
  if (g_signal.exchange(sig) != 0) std::_Exit(128 + sig);  // a second signal: leave now
}

struct signal_guard {
  struct sigaction old_int {
  }, old_term{};
  signal_guard() {
    g_signal = 0;
    struct sigaction sa {};
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, &old_int);
    sigaction(SIGTERM, &sa, &old_term);
  }
  ~signal_guard() {
    sigaction(SIGINT, &old_int, nullptr);
    sigaction(SIGTERM, &old_term, nullptr);
  }
};

// ---------------------------------------------------------------- helpers

dataset_options make_dataset_options(const train_options& o, bool training, double zoom) {
  dataset_options d;
  d.kind = parse_dataset_kind(o.dataset);
  d.datapath = o.datapath;
  d.list_file = training ? o.trainlist : o.testlist;
  d.training = training;
  d.crop_w = o.crop_w;
  d.crop_h = o.crop_h;
  d.zoom = zoom;
  d.synthetic.max_disp = std::floor(o.net.maxdisp * zoom);
  d.synthetic.width = o.synthetic_test_w > 0 ? o.synthetic_test_w : o.crop_w;
  d.synthetic.height = o.synthetic_test_h > 0 ? o.synthetic_test_h : o.crop_h;
  d.synthetic_count = training ? o.synthetic_train : o.synthetic_test;
  // Separate streams: the test pairs are never training pairs.
  d.synthetic_seed = o.seed * 2 + (training ? 0 : 1);
  return d;
}

std::string checkpoint_name(const std::string& logdir, std::int64_t epoch,
                            const std::string& extension) {
  std::ostringstream s;
  s << logdir << "/checkpoint_" << std::setw(6) << std::setfill('0') << epoch << extension;
  return s.str();
}

double scalar(const torch::Tensor& t) { return t.defined() ? t.item<double>() : 0.0; }

/// EPE, D1 and Thres1–3 of the finest training prediction over the valid pixels (the
/// reference's training-time metrics, averaged over the images of the batch).
struct batch_metrics {
  double epe = 0, d1 = 0, thres1 = 0, thres2 = 0, thres3 = 0;
};

batch_metrics training_metrics(const torch::Tensor& pred, const torch::Tensor& gt,
                               double max_disp) {
  batch_metrics m;
  torch::NoGradGuard no_grad;
  const auto p = pred.detach().to(torch::kCPU, torch::kFloat32).contiguous();
  const auto g = gt.to(torch::kCPU, torch::kFloat32).contiguous();
  const std::int64_t b = g.size(0), n = g.numel() / b;
  int images = 0;
  for (std::int64_t i = 0; i < b; ++i) {
    const float* pi = p.data_ptr<float>() + i * n;
    const float* gi = g.data_ptr<float>() + i * n;
    sedloss::metrics::metric_options mo;
    mo.max_disp = max_disp;
    const auto s = sedloss::metrics::gather<float>({pi, static_cast<std::size_t>(n)},
                                                   {gi, static_cast<std::size_t>(n)}, {},
                                                   sedloss::metrics::uncertainty_kind::none, mo);
    if (s.size() == 0) continue;
    const auto e = sedloss::metrics::compute_disparity_errors(s, mo.bad_thresholds);
    m.epe += e.epe;
    m.d1 += e.d1;
    m.thres1 += e.bad[0];
    m.thres2 += e.bad[1];
    m.thres3 += e.bad[2];
    ++images;
  }
  if (images > 0) {
    m.epe /= images;
    m.d1 /= images;
    m.thres1 /= images;
    m.thres2 /= images;
    m.thres3 /= images;
  }
  return m;
}

std::string format_duration(double seconds) {
  const long s = std::lround(std::max(0.0, seconds));
  std::ostringstream out;
  if (s >= 3600) out << s / 3600 << "h";
  out << std::setw(s >= 3600 ? 2 : 1) << std::setfill('0') << (s / 60) % 60 << "m" << std::setw(2)
      << s % 60 << "s";
  return out.str();
}

/// Appends lines to the CSV and JSON-lines scalar logs (rank 0 only).
class scalar_log {
 public:
  scalar_log(const std::string& logdir, bool enabled) : enabled_(enabled) {
    if (!enabled_) return;
    const std::string csv_path = logdir + "/scalars.csv";
    const bool fresh = !fs::exists(csv_path);
    csv_.open(csv_path, std::ios::app);
    jsonl_.open(logdir + "/scalars.jsonl", std::ios::app);
    eval_.open(logdir + "/eval.jsonl", std::ios::app);
    SEDLOSS_CHECK(csv_ && jsonl_ && eval_, "train: cannot write the logs in '" << logdir << "'");
    events_ = std::make_unique<tensorboard_writer>(logdir);
    csv_ << std::setprecision(9);
    if (fresh) csv_ << "step,epoch,lr,loss,epe,d1,thres1,thres2,thres3,inlier_fraction,step_time\n";
  }
  void train(const json& j) {
    if (!enabled_) return;
    csv_ << j["step"].get<std::int64_t>() << ',' << j["epoch"].get<std::int64_t>() << ','
         << j["lr"].get<double>() << ',' << j["loss"].get<double>() << ',' << j["epe"].get<double>()
         << ',' << j["d1"].get<double>() << ',' << j["thres1"].get<double>() << ','
         << j["thres2"].get<double>() << ',' << j["thres3"].get<double>() << ','
         << j["inlier_fraction"].get<double>() << ',' << j["step_time"].get<double>() << '\n';
    csv_.flush();
    jsonl_ << j.dump() << '\n';
    jsonl_.flush();
    // The reference's TensorBoard tags: train/<scalar>.
    std::vector<std::pair<std::string, double>> scalars;
    for (const char* k : {"loss", "epe", "d1", "thres1", "thres2", "thres3", "lr"})
      scalars.emplace_back(std::string("train/") + k, j[k].get<double>());
    events_->add(j["step"].get<std::int64_t>(), scalars);
  }
  void evaluation(const json& j) {
    if (!enabled_) return;
    eval_ << j.dump() << '\n';
    eval_.flush();
    std::vector<std::pair<std::string, double>> scalars;
    for (const char* k : {"epe", "d1", "thres1", "thres2", "thres3", "auc_opt", "auc_est"})
      if (j.contains(k) && j[k].is_number())
        scalars.emplace_back(std::string("fulltest/") + k, j[k].get<double>());
    events_->add(j["step"].get<std::int64_t>(), scalars);
  }

 private:
  bool enabled_;
  std::ofstream csv_, jsonl_, eval_;
  std::unique_ptr<tensorboard_writer> events_;  ///< the same scalars for TensorBoard
};

json summary_json(const evaluation_summary& s) {
  const auto& r = s.report.pooled;
  auto number = [](double v) { return std::isfinite(v) ? json(v) : json(nullptr); };
  json j;
  j["images"] = s.report.images.size();
  j["pixels"] = r.n_pixels;
  j["epe"] = number(r.epe);
  j["d1"] = number(r.d1);
  for (std::size_t k = 0; k < r.bad.size(); ++k)
    j["thres" + std::to_string(static_cast<int>(r.bad_thresholds[k]))] = number(r.bad[k]);
  j["ape_mean"] = number(r.ape_mean);
  j["ape_median"] = number(r.ape_median);
  j["auc_opt"] = number(r.auc_opt);
  j["auc_est"] = number(r.auc_est);
  j["auc_random"] = number(s.auc_random);
  j["per_image_epe"] = number(s.report.per_image_mean.mean.epe);
  j["per_image_d1"] = number(s.report.per_image_mean.mean.d1);
  return j;
}

}  // namespace

// ---------------------------------------------------------------- LR schedule

lr_schedule parse_lrepochs(const std::string& text) {
  const auto colon = text.find(':');
  SEDLOSS_CHECK(colon != std::string::npos && colon + 1 < text.size(),
                "--lrepochs '" << text << "' must look like '10,12,14,16:2'");
  lr_schedule s;
  try {
    s.divisor = std::stod(text.substr(colon + 1));
    std::stringstream list(text.substr(0, colon));
    for (std::string item; std::getline(list, item, ',');)
      if (!item.empty()) s.epochs.push_back(std::stoi(item));
  } catch (const std::exception&) {
    SEDLOSS_CHECK(false, "--lrepochs '" << text << "' must look like '10,12,14,16:2'");
  }
  SEDLOSS_CHECK(s.divisor > 0, "--lrepochs '" << text << "': the divisor must be > 0");
  return s;
}

double lr_schedule::rate(double base, int epoch) const {
  // As the reference's adjust_learning_rate: divide once for every listed epoch ≤ epoch.
  double lr = base;
  for (int e : epochs)
    if (epoch >= e) lr /= divisor;
  return lr;
}

// ---------------------------------------------------------------- training
namespace {

/// --device; with several processes, plain `cuda` means one GPU per process (rank modulo the
/// devices present).
torch::Device training_device(const train_options& o) {
  const torch::Device device = resolve_device(o.net.device);
  if (!device.is_cuda() || o.world_size == 1 || o.net.device.rfind("cuda:", 0) == 0) return device;
  const auto count = static_cast<int>(torch::cuda::device_count());
  const int index = o.local_rank >= 0 ? o.local_rank : o.rank % count;
  SEDLOSS_CHECK(index < count, "train: LOCAL_RANK " << index << " but only " << count
                                                    << " CUDA device(s) present");
  return torch::Device(torch::kCUDA, static_cast<c10::DeviceIndex>(index));
}

void check_train_options(const train_options& o) {
  SEDLOSS_CHECK(o.batch_size > 0, "train: --batch_size " << o.batch_size << " must be > 0");
  SEDLOSS_CHECK(o.epochs > 0, "train: --epochs " << o.epochs << " must be > 0");
  SEDLOSS_CHECK(o.summary_freq > 0 && o.save_freq > 0,
                "train: --summary_freq and --save_freq must be > 0");
  SEDLOSS_CHECK(o.inlier_rule == "soft" || o.inlier_rule == "hard" || o.inlier_rule == "none",
                "train: --mask '" << o.inlier_rule << "' must be soft, hard or none");
  SEDLOSS_CHECK(o.loss_impl == "fused" || o.loss_impl == "autograd",
                "train: --loss_impl '" << o.loss_impl << "' must be fused or autograd");
}

/// What --profile calls before each clock reading: CUDA kernels run asynchronously.
std::function<void()> device_synchronizer(const torch::Device& device) {
  if (!device.is_cuda()) return {};
  const auto index = device.index();
  return [index] { torch::cuda::synchronize(index); };
}

/// What the functions of one training run share: the process group, the networks, the
/// optimizer, the loss, the data, the logs, the paths and the step counters.
struct training_run {
  explicit training_run(const train_options& options)
      : o(options),
        schedule(parse_lrepochs(options.lrepochs)),
        zoom(default_zoom(options.dataset, options.zoom)),
        max_disp(std::floor(options.net.maxdisp * zoom)),
        main_rank(options.rank == 0),
        train_laf(options.net.model == "lafnet"),
        device(training_device(options)),
        group(options.world_size, options.rank, options.dist_url, 300.0,
              device.is_cuda() ? device.index() : -1),
        state_path(options.logdir + "/state.pt"),
        final_path(options.logdir + (train_laf ? "/final.pth" : "/final.ckpt")) {}

  const train_options& o;
  const lr_schedule schedule;
  const double zoom, max_disp;
  const bool main_rank;
  /// LAF-Net trains on the outputs of a frozen disparity network (paper §4, the "+LAF" rows).
  const bool train_laf;
  const torch::Device device;  ///< model, batches and loss; the data loads on the CPU
  process_group group;

  GwcNet model{nullptr};  ///< the disparity network (frozen when train_laf)
  LafNet laf{nullptr};
  torch::nn::Module* trained = nullptr;  ///< the network the optimizer updates: model or laf
  torch::Dtype dtype = torch::kFloat32;
  std::unique_ptr<torch::optim::Adam> optimizer;
  sedloss::torch::SEDLoss loss_fn{nullptr};  ///< its options also drive --loss_impl autograd
  bool autograd_loss = false;                ///< --loss_impl autograd
  double gradient_scale = 1.0;               ///< applied to the summed gradients of the ranks

  std::unique_ptr<stereo_dataset> train_set, test_set;  ///< test_set: null without evaluation
  std::unique_ptr<batch_loader> loader;
  std::int64_t steps = 0;        ///< per epoch
  std::int64_t total_steps = 0;  ///< of the whole run (--epochs, capped by --max_steps)
  std::int64_t global_step = 0;  ///< optimizer steps so far, resumed ones included
  std::int64_t steps_this_run = 0;

  const std::string state_path, final_path;
  nlohmann::json options_json;  ///< stored with the resume state
  std::unique_ptr<scalar_log> log;
  std::chrono::steady_clock::time_point start;
  /// --profile; with CUDA the device is synchronised before each clock reading.
  step_profile profile{o.profile && main_rank, device_synchronizer(device)};

  bool max_steps_reached() const { return o.max_steps > 0 && global_step >= o.max_steps; }
};

/// The log directory (rank 0), without the temporaries a kill during an atomic write left.
void prepare_logdir(training_run& run) {
  if (run.main_rank) {
    fs::create_directories(run.o.logdir);
    sedloss::io::remove_stale_temporaries(run.o.logdir);
  }
  run.group.barrier();
}

/// The networks and the optimizer; the seed makes the initial weights the same on every rank.
void create_networks(training_run& run) {
  const train_options& o = run.o;
  torch::manual_seed(o.seed);
  model_options disparity_net = o.net;
  if (run.train_laf) disparity_net.model = o.disp_model;
  run.model = make_model(disparity_net, run.zoom);
  if (run.train_laf) {
    SEDLOSS_CHECK(!o.disp_ckpt.empty(),
                  "train: --model lafnet needs the weights of the frozen disparity network "
                  "(--disp_ckpt FILE, a checkpoint of --disp_model "
                      << o.disp_model << ")");
    load_model_weights(*run.model, o.disp_ckpt);
    run.model->eval();
    for (auto& p : run.model->parameters()) p.set_requires_grad(false);
    run.laf = LafNet();
    run.trained = run.laf.get();
  } else {
    SEDLOSS_CHECK(run.model->has_uncertainty() || o.loss_type == "smooth_l1",
                  "train: --loss_type " << o.loss_type
                                        << " needs an uncertainty output; use --model gwcnet-gcs");
    run.trained = run.model.get();
  }
  if (!o.loadckpt.empty() && !o.resume) load_model_weights(*run.trained, o.loadckpt);
  run.dtype = o.float64 ? torch::kFloat64 : torch::kFloat32;
  run.model->to(run.device, run.dtype);  // before the optimizer takes the parameters
  if (run.train_laf) run.laf->to(run.device, run.dtype);
  run.optimizer = std::make_unique<torch::optim::Adam>(
      run.trained->parameters(), torch::optim::AdamOptions(o.lr).betas({0.9, 0.999}));
}

/// --resume: the weights, optimizer and step of a state file; then every rank continues from
/// rank 0's weights, with its own dropout stream.
void restore_state(training_run& run) {
  const train_options& o = run.o;
  if (o.resume) {
    const std::string path = o.loadckpt.empty() ? run.state_path : o.loadckpt;
    const TrainingState st = load_training_state(path, *run.trained, *run.optimizer);
    run.global_step = st.step;
    if (run.main_rank)
      std::cout << "resumed from " << path << " at step " << run.global_step << "\n";
  }
  run.group.broadcast_from_rank0(run.trained->parameters());
  run.group.broadcast_from_rank0(run.trained->buffers());
  // Dropout masks differ per rank (as with one process they differ per sample). After a resume,
  // rank 0 continues with the restored generator state; the other ranks derive theirs.
  if (!o.resume)
    torch::manual_seed(o.seed + 1000003ULL * static_cast<std::uint64_t>(o.rank));
  else if (o.rank > 0)
    torch::manual_seed(o.seed + 1000003ULL * static_cast<std::uint64_t>(o.rank) +
                       static_cast<std::uint64_t>(run.global_step));
}

void create_loss(training_run& run) {
  const train_options& o = run.o;
  const bool global_statistics = o.world_size > 1 && !o.per_rank_statistics;
  auto reducer = std::make_shared<group_reducer>(run.group);
  run.loss_fn = sedloss::torch::SEDLoss(sedloss::torch::SEDLossOptions()
                                            .loss_type(o.loss_type)
                                            .n_bins(o.n_bins)
                                            .bin_scale(o.bin_scale)
                                            .inliers(o.inlier_rule)
                                            .k(o.inlier_k)
                                            .max_disp(run.max_disp)
                                            .lambda_auc(o.lambda_auc)
                                            .reducer(global_statistics ? reducer : nullptr));
  // Global statistics: each rank's backward yields its share of the gradient of the one global
  // loss, so the shares are summed. Per-rank losses: the gradients are averaged.
  run.gradient_scale = global_statistics ? 1.0 : 1.0 / o.world_size;
  run.autograd_loss = o.loss_impl == "autograd" && !run.train_laf;
  if (run.autograd_loss) check_autograd_loss_options(run.loss_fn->options);
}

void create_data(training_run& run) {
  const train_options& o = run.o;
  run.train_set = std::make_unique<stereo_dataset>(make_dataset_options(o, true, run.zoom));
  if (o.evaluate_each_epoch && (o.dataset == "synthetic" || !o.testlist.empty()))
    run.test_set = std::make_unique<stereo_dataset>(make_dataset_options(o, false, run.zoom));
  sampler_options sampler;
  sampler.seed = o.seed;
  sampler.batch_size = o.batch_size;
  sampler.world_size = o.world_size;
  sampler.rank = o.rank;
  run.loader = std::make_unique<batch_loader>(*run.train_set, sampler, o.workers);
  run.steps = run.loader->steps();
  if (o.steps_per_epoch > 0) run.steps = std::min(run.steps, o.steps_per_epoch);
  SEDLOSS_CHECK(run.steps > 0, "train: the training set has "
                                   << run.train_set->size()
                                   << " samples, fewer than one global batch of "
                                   << o.batch_size * o.world_size);
  run.total_steps = o.max_steps > 0 ? std::min<std::int64_t>(o.max_steps, run.steps * o.epochs)
                                    : run.steps * o.epochs;
}

/// The trained weights: a sednet checkpoint, or for LAF-Net a plain state-dict file (as the
/// reference's LAF code writes them).
void save_weights(training_run& run, const std::string& path, std::int64_t epoch) {
  if (run.train_laf) {
    save_state_dict_file(path, *run.laf);
    return;
  }
  // The architecture travels with the weights: eval and infer read it back.
  const ModelConfig& c = run.model->config();
  checkpoint_info info;
  info.model = c.name;
  info.width_divisor = c.width_divisor;
  info.maxdisp = c.maxdisp;
  info.dropout = c.dropout;
  info.loss_type = run.o.loss_type;
  info.n_bins = run.o.n_bins;
  info.bin_scale = run.o.bin_scale;
  info.inliers = run.o.inlier_k;
  info.mask = run.o.inlier_rule;
  save_model_checkpoint(path, *run.model, epoch, info);
}

/// The resume state (rank 0): weights, optimizer, generator, step.
void save_state(training_run& run, std::int64_t epoch_next) {
  if (!run.main_rank) return;
  TrainingState st;
  st.epoch = epoch_next;
  st.step = run.global_step;
  st.extra_json = run.options_json.dump();
  save_training_state(run.state_path, *run.trained, *run.optimizer, st);
}

/// Learning rate of the epoch; train mode (BatchNorm in eval mode with --bn_eval).
void start_epoch(training_run& run, double lr) {
  for (auto& group_options : run.optimizer->param_groups())
    static_cast<torch::optim::AdamOptions&>(group_options.options()).lr(lr);
  run.trained->train();
  if (run.o.bn_eval)
    for (auto& m : run.trained->modules(false))
      if (m->as<torch::nn::BatchNorm2d>() || m->as<torch::nn::BatchNorm3d>()) m->eval();
}

/// The loss of one batch and the finest disparity (for the training metrics).
struct step_output {
  sedloss::torch::SEDLossOutput loss;
  torch::Tensor disparity;
};

/// The forward and the loss are profiled apart (LAF-Net's BCE counts as its forward).
step_output forward_loss(training_run& run, const torch::Tensor& left, const torch::Tensor& right,
                         const torch::Tensor& gt) {
  step_output out;
  if (run.train_laf) {
    std::tie(out.loss.total, out.disparity) =
        laf_training_loss(run.model, run.laf, left, right, gt);
    run.profile.mark(step_stage::forward);
  } else {
    ModelOutput net = run.model->forward(left, right);
    run.profile.mark(step_stage::forward);
    const auto valid = (gt > 0) & (gt < run.max_disp);  // the reference trainer's mask
    out.loss = run.autograd_loss ? autograd_sed_loss(net.disparities, net.log_sigmas, gt, valid,
                                                     run.loss_fn->options)
                                 : run.loss_fn->forward(net.disparities, net.log_sigmas, gt, valid);
    out.disparity = net.disparities.back();
    run.profile.mark(step_stage::loss);
  }
  return out;
}

/// --dump_step (tests): the loss and the gradients of the step just taken, in float64.
void write_step_dump(const std::string& path, double loss,
                     const std::vector<torch::Tensor>& parameters) {
  std::vector<torch::Tensor> grads;
  for (const auto& p : parameters)
    grads.push_back(p.grad().reshape({-1}).to(torch::kCPU, torch::kFloat64));
  auto flat = torch::cat(grads).contiguous();
  std::ofstream dump(path, std::ios::binary);
  dump.write(reinterpret_cast<const char*>(&loss), sizeof loss);
  dump.write(reinterpret_cast<const char*>(flat.data_ptr<double>()),
             static_cast<std::streamsize>(flat.numel() * sizeof(double)));
}

/// The scalar log line (every --summary_freq steps and at the epoch's end) and the progress
/// bar's status.
void log_step(training_run& run, std::int64_t epoch, std::int64_t step_in_epoch, double lr,
              const step_output& out, const torch::Tensor& gt, double step_time,
              sedloss::cli::progress_bar& bar) {
  const train_options& o = run.o;
  const bool summary = run.global_step % o.summary_freq == 0 || step_in_epoch + 1 == run.steps;
  if (!summary && !o.progress) return;
  const auto& loss = out.loss;
  const double loss_value = loss.total.item<double>();
  const batch_metrics m = training_metrics(out.disparity, gt, run.max_disp);
  if (summary) {
    json j{{"step", run.global_step},
           {"epoch", epoch},
           {"lr", lr},
           {"loss", loss_value},
           {"epe", m.epe},
           {"d1", m.d1},
           {"thres1", m.thres1},
           {"thres2", m.thres2},
           {"thres3", m.thres3},
           {"step_time", step_time},
           {"inlier_fraction",
            loss.scales.empty() ? 0.0 : scalar(loss.scales.back().inlier_fraction)}};
    json per_scale = json::array();
    for (const auto& s : loss.scales)
      per_scale.push_back({{"loss", scalar(s.loss)},
                           {"nll", scalar(s.nll)},
                           {"kl", scalar(s.kl)},
                           {"inlier_fraction", scalar(s.inlier_fraction)},
                           {"mean", scalar(s.mean)},
                           {"std", scalar(s.std)}});
    j["scales"] = per_scale;
    run.log->train(j);
  }
  if (o.progress && run.main_rank) {
    const double elapsed =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - run.start).count();
    const double eta =
        elapsed / run.steps_this_run * static_cast<double>(run.total_steps - run.global_step);
    // The bar shows the rate and the epoch's ETA itself; the status adds what it cannot know:
    // the time left for the whole run when that has more than this epoch.
    std::ostringstream text;
    text << std::fixed << std::setprecision(3) << "loss " << loss_value << "  EPE " << m.epe;
    if (run.total_steps > run.steps) text << "  run: " << format_duration(eta) << " left";
    bar.update(static_cast<std::size_t>(step_in_epoch + 1), text.str());
  }
}

/// The training steps of `epoch` from where the run stands, up to the epoch's end, --max_steps
/// or a signal. Returns true when a signal stopped it.
bool train_one_epoch(training_run& run, std::int64_t epoch, double lr) {
  const train_options& o = run.o;
  const std::int64_t first = run.global_step - epoch * run.steps;
  run.loader->start_epoch(epoch, first);
  // The bar runs to the end of the epoch, or to --max_steps when that comes first.
  const std::int64_t bar_end = std::min(run.steps, run.total_steps - epoch * run.steps);
  sedloss::cli::progress_bar bar(static_cast<std::size_t>(bar_end),
                                 "epoch " + std::to_string(epoch), o.progress && run.main_rank);
  bool interrupted = false;
  stereo_batch b;
  for (std::int64_t i = first; i < run.steps; ++i) {
    run.profile.start();  // the data stage includes waiting for the loader
    if (!run.loader->next(b)) {
      run.profile.cancel();
      break;
    }
    const auto t0 = std::chrono::steady_clock::now();
    auto left = to_device(as_tensor(b.left, b.batch, 3, b.height, b.width), run.device, run.dtype);
    auto right =
        to_device(as_tensor(b.right, b.batch, 3, b.height, b.width), run.device, run.dtype);
    auto gt = to_device(as_tensor(b.disparity, b.batch, 1, b.height, b.width).squeeze(1),
                        run.device, run.dtype);
    run.profile.mark(step_stage::data);

    run.optimizer->zero_grad();
    run.profile.mark(step_stage::optimizer);
    const step_output out = forward_loss(run, left, right, gt);
    out.loss.total.backward();
    run.group.all_reduce_gradients(run.trained->parameters(), run.gradient_scale);
    run.profile.mark(step_stage::backward);
    run.optimizer->step();
    run.profile.mark(step_stage::optimizer);

    if (!o.dump_step.empty() && run.steps_this_run == 0 && run.main_rank)
      write_step_dump(o.dump_step, out.loss.total.item<double>(), run.trained->parameters());
    ++run.global_step;
    ++run.steps_this_run;
    const double step_time =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

    // All ranks agree on stopping (a signal may reach only some of them).
    double stop = g_signal.load() != 0 ? 1.0 : 0.0;
    run.group.all_reduce_sum(&stop, 1);
    interrupted = stop > 0;

    log_step(run, epoch, i, lr, out, gt, step_time, bar);
    if (o.save_steps > 0 && run.global_step % o.save_steps == 0) save_state(run, epoch);
    run.profile.finish(run.global_step, true, std::cout);
    if (interrupted || run.max_steps_reached()) break;
  }
  if (o.progress && run.main_rank) bar.finish();
  return interrupted;
}

/// The test set through the network (rank 0): eval.jsonl, sample images, a summary line.
void evaluate(training_run& run, std::int64_t epoch) {
  const train_options& o = run.o;
  if (!run.test_set || !run.main_rank) return;
  evaluation_accumulator acc(run.max_disp, uncertainty_of(run.model, run.train_laf));
  sampler_options ts;
  ts.shuffle = false;
  ts.drop_last = false;
  ts.batch_size = o.test_batch_size;
  batch_loader test_loader(*run.test_set, ts, o.workers);
  test_loader.start_epoch(0);
  std::int64_t n_batches = test_loader.steps();
  if (o.test_steps > 0) n_batches = std::min(n_batches, o.test_steps);
  sedloss::cli::progress_bar bar(static_cast<std::size_t>(n_batches),
                                 "eval epoch " + std::to_string(epoch), o.progress);
  stereo_batch b;
  int written = 0;
  const std::string sample_dir = o.logdir + "/samples";
  fs::create_directories(sample_dir);
  for (std::int64_t i = 0; i < n_batches && test_loader.next(b); ++i) {
    const auto predictions = predict(run.model, b, 0, run.train_laf ? &run.laf : nullptr);
    for (std::size_t k = 0; k < predictions.size(); ++k) {
      acc.add(b.samples[k].name, predictions[k]);
      if (written < o.sample_images) {
        std::ostringstream stem;
        stem << "epoch" << std::setw(3) << std::setfill('0') << epoch << "_" << written++;
        write_sample_images(sample_dir, stem.str(), predictions[k], run.max_disp);
      }
    }
    if (o.progress) bar.update(static_cast<std::size_t>(i + 1), "");
  }
  if (o.progress) bar.finish();
  const evaluation_summary s = acc.summarise();
  const auto& r = s.report.pooled;
  json j = summary_json(s);
  j["epoch"] = epoch;
  j["step"] = run.global_step;
  run.log->evaluation(j);
  std::cout << "eval epoch " << epoch << ": EPE " << std::fixed << std::setprecision(3) << r.epe
            << "  D1 " << 100 * r.d1 << " %  Thres1-3 " << 100 * r.bad[0] << " / " << 100 * r.bad[1]
            << " / " << 100 * r.bad[2] << " %";
  if (r.has_sigma) std::cout << "  APE " << r.ape_mean;
  if (r.has_uncertainty)
    std::cout << "  AUC opt " << r.auc_opt << " est " << r.auc_est << " (random " << s.auc_random
              << ")";
  std::cout << std::defaultfloat << std::endl;
}

/// After a complete epoch (or at --max_steps): the epoch's checkpoint every --save_freq epochs,
/// the resume state, the evaluation.
void end_epoch(training_run& run, std::int64_t epoch) {
  const train_options& o = run.o;
  const bool epoch_done = run.global_step >= (epoch + 1) * run.steps;
  if (epoch_done && (epoch + 1) % o.save_freq == 0 && run.main_rank)
    save_weights(run, checkpoint_name(o.logdir, epoch, run.train_laf ? ".pth" : ".ckpt"), epoch);
  save_state(run, epoch + 1);
  if (epoch_done || run.max_steps_reached()) evaluate(run, epoch);
  run.group.barrier();
}

/// The options stored with the resume state.
json options_summary(const training_run& run) {
  const train_options& o = run.o;
  json j;
  j["model"] = o.net.model;
  j["disp_model"] = run.train_laf ? o.disp_model : std::string();
  j["maxdisp"] = o.net.maxdisp;
  j["width_divisor"] = o.net.width_divisor;
  j["loss_type"] = o.loss_type;
  j["lambda_auc"] = o.lambda_auc;
  j["dataset"] = o.dataset;
  j["zoom"] = run.zoom;
  j["batch_size"] = o.batch_size;
  j["world_size"] = o.world_size;
  j["seed"] = o.seed;
  return j;
}

void print_banner(const training_run& run) {
  const train_options& o = run.o;
  if (!run.main_rank) return;
  std::cout << "sednet train: " << o.net.model << " (" << count_parameters(*run.trained)
            << " parameters"
            << (run.train_laf ? ", BCE on a frozen " + o.disp_model : std::string()) << "), "
            << o.dataset << ", maxdisp " << run.max_disp << ", " << run.steps << " steps/epoch, "
            << o.world_size << " process(es), " << torch::get_num_threads()
            << " thread(s) each, on " << run.device.str() << std::endl;
}

}  // namespace

train_options with_env_rendezvous(const train_options& options) {
  if (options.dist_url != "env://") return options;
  auto variable = [](const char* name, bool required) -> std::string {
    const char* value = std::getenv(name);
    SEDLOSS_CHECK(value != nullptr || !required,
                  "train: --dist_url env:// needs the environment variable " << name);
    return value == nullptr ? std::string() : std::string(value);
  };
  auto integer = [&](const char* name, bool required, int fallback) {
    const std::string text = variable(name, required);
    if (text.empty()) return fallback;
    SEDLOSS_CHECK(
        text.find_first_not_of("0123456789") == std::string::npos && text.size() < 10,
        "train: --dist_url env://: " << name << "='" << text << "' is not a non-negative integer");
    return std::stoi(text);
  };
  train_options o = options;
  o.world_size = integer("WORLD_SIZE", true, 1);
  o.rank = integer("RANK", true, 0);
  o.local_rank = integer("LOCAL_RANK", false, -1);
  const std::string port = variable("MASTER_PORT", true);
  SEDLOSS_CHECK(!port.empty() && port.find_first_not_of("0123456789") == std::string::npos,
                "train: --dist_url env://: MASTER_PORT='" << port << "' is not a port number");
  o.dist_url = "tcp://" + variable("MASTER_ADDR", true) + ":" + port;
  return o;
}

int run_train(const train_options& given) {
  const train_options o = with_env_rendezvous(given);
  check_train_options(o);
  training_run run(o);
  configure_threads(o.threads, o.world_size);
  sedloss::cli::keep_freed_memory();  // each step's activations reused, not faulted again
  prepare_logdir(run);
  create_networks(run);
  restore_state(run);
  create_loss(run);
  create_data(run);
  if (run.global_step >= run.total_steps) {
    // A finished run resumes to nothing. Its final model is written again only when it is
    // missing (the run was killed while writing it); the state holds the same weights.
    if (run.main_rank) {
      if (!fs::exists(run.final_path))
        save_weights(run, run.final_path, run.global_step / run.steps);
      std::cout << "nothing to do: the run finished at step " << run.global_step << " of "
                << run.total_steps << "; final model " << run.final_path << std::endl;
    }
    return 0;
  }

  run.log = std::make_unique<scalar_log>(o.logdir, run.main_rank);
  signal_guard signals;
  run.options_json = options_summary(run);
  print_banner(run);

  run.start = std::chrono::steady_clock::now();
  bool interrupted = false;
  for (std::int64_t epoch = run.global_step / run.steps; epoch < o.epochs; ++epoch) {
    const double lr = run.schedule.rate(o.lr, static_cast<int>(epoch));
    start_epoch(run, lr);
    interrupted = train_one_epoch(run, epoch, lr);
    if (interrupted) break;
    end_epoch(run, epoch);
    if (run.max_steps_reached()) break;
  }
  run.profile.summary(std::cout);
  if (interrupted) {
    save_state(run, run.global_step / run.steps);
    if (run.main_rank)
      std::cout << "\ninterrupted by signal " << g_signal.load() << ": state saved at step "
                << run.global_step << " in " << run.state_path << " (continue with --resume)"
                << std::endl;
    return 130;
  }
  if (run.main_rank) {
    save_weights(run, run.final_path, run.global_step / run.steps);
    std::cout << "done: " << run.global_step << " steps, final model " << run.final_path
              << std::endl;
  }
  return 0;
}

}  // namespace sednet
