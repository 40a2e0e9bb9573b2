#include "train.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <sedloss/error.hpp>
#include <sedloss/progress.hpp>
#include <sedloss/torch/sed_loss.hpp>
#include <sstream>
#include <tuple>

#include "checkpoint.hpp"
#include "distributed.hpp"
#include "inference.hpp"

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
  const auto p = pred.detach().to(torch::kFloat32).contiguous();
  const auto g = gt.to(torch::kFloat32).contiguous();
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
  }
  void evaluation(const json& j) {
    if (!enabled_) return;
    eval_ << j.dump() << '\n';
    eval_.flush();
  }

 private:
  bool enabled_;
  std::ofstream csv_, jsonl_, eval_;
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

int run_train(const train_options& o) {
  SEDLOSS_CHECK(o.batch_size > 0, "train: --batch_size " << o.batch_size << " must be > 0");
  SEDLOSS_CHECK(o.epochs > 0, "train: --epochs " << o.epochs << " must be > 0");
  SEDLOSS_CHECK(o.summary_freq > 0 && o.save_freq > 0,
                "train: --summary_freq and --save_freq must be > 0");
  SEDLOSS_CHECK(o.mask == "soft" || o.mask == "hard" || o.mask == "none",
                "train: --mask '" << o.mask << "' must be soft, hard or none");
  const lr_schedule schedule = parse_lrepochs(o.lrepochs);
  const double zoom = default_zoom(o.dataset, o.zoom);
  const double max_disp = std::floor(o.net.maxdisp * zoom);
  const bool main_rank = o.rank == 0;

  process_group group(o.world_size, o.rank, o.dist_url);
  configure_threads(o.threads, o.world_size);
  if (main_rank) {
    fs::create_directories(o.logdir);
    remove_stale_temporaries(o.logdir);  // left by a kill during an atomic write
  }
  group.barrier();

  // Same initial weights on every rank: same seed, then rank 0's values broadcast.
  torch::manual_seed(o.seed);
  // LAF-Net trains on the outputs of a frozen disparity network (paper §4, the "+LAF" rows).
  const bool train_laf = o.net.model == "lafnet";
  model_options disparity_net = o.net;
  if (train_laf) disparity_net.model = o.disp_model;
  GwcNet model = make_model(disparity_net, zoom);
  LafNet laf{nullptr};
  if (train_laf) {
    SEDLOSS_CHECK(!o.disp_ckpt.empty(),
                  "train: --model lafnet needs the weights of the frozen disparity network "
                  "(--disp_ckpt FILE, a checkpoint of --disp_model "
                      << o.disp_model << ")");
    load_model_weights(*model, o.disp_ckpt);
    model->eval();
    for (auto& p : model->parameters()) p.set_requires_grad(false);
    laf = LafNet();
  } else {
    SEDLOSS_CHECK(model->has_uncertainty() || o.loss_type == "smooth_l1",
                  "train: --loss_type " << o.loss_type
                                        << " needs an uncertainty output; use --model gwcnet-gcs");
  }
  torch::nn::Module& trained = train_laf ? static_cast<torch::nn::Module&>(*laf) : *model;
  if (!o.loadckpt.empty() && !o.resume) load_model_weights(trained, o.loadckpt);
  const auto dtype = o.float64 ? torch::kFloat64 : torch::kFloat32;
  model->to(dtype);  // before the optimizer takes the parameters
  if (train_laf) laf->to(dtype);
  torch::optim::Adam optimizer(trained.parameters(),
                               torch::optim::AdamOptions(o.lr).betas({0.9, 0.999}));

  std::int64_t global_step = 0;
  const std::string state_path = o.logdir + "/state.pt";
  if (o.resume) {
    const std::string path = o.loadckpt.empty() ? state_path : o.loadckpt;
    const TrainingState st = load_training_state(path, trained, optimizer);
    global_step = st.step;
    if (main_rank) std::cout << "resumed from " << path << " at step " << global_step << "\n";
  }
  group.broadcast_from_rank0(trained.parameters());
  group.broadcast_from_rank0(trained.buffers());
  // Dropout masks differ per rank (as with one process they differ per sample). After a resume,
  // rank 0 continues with the restored generator state; the other ranks derive theirs.
  if (!o.resume)
    torch::manual_seed(o.seed + 1000003ULL * static_cast<std::uint64_t>(o.rank));
  else if (o.rank > 0)
    torch::manual_seed(o.seed + 1000003ULL * static_cast<std::uint64_t>(o.rank) +
                       static_cast<std::uint64_t>(global_step));

  auto reducer = std::make_shared<group_reducer>(group);
  const bool global_statistics = o.world_size > 1 && !o.per_rank_statistics;
  sedloss::torch::SEDLoss loss_fn(sedloss::torch::SEDLossOptions()
                                      .loss_type(o.loss_type)
                                      .n_bins(o.n_bins)
                                      .bin_scale(o.bin_scale)
                                      .inliers(o.mask)
                                      .k(o.inliers)
                                      .max_disp(max_disp)
                                      .reducer(global_statistics ? reducer : nullptr));
  // Global statistics: each rank's backward yields its share of the gradient of the one global
  // loss, so the shares are summed. Per-rank losses: the gradients are averaged.
  const double gradient_scale = global_statistics ? 1.0 : 1.0 / o.world_size;

  stereo_dataset train_set(make_dataset_options(o, true, zoom));
  std::unique_ptr<stereo_dataset> test_set;
  if (o.evaluate_each_epoch && (o.dataset == "synthetic" || !o.testlist.empty()))
    test_set = std::make_unique<stereo_dataset>(make_dataset_options(o, false, zoom));

  sampler_options sampler;
  sampler.seed = o.seed;
  sampler.batch_size = o.batch_size;
  sampler.world_size = o.world_size;
  sampler.rank = o.rank;
  batch_loader loader(train_set, sampler, o.workers);
  std::int64_t steps = loader.steps();
  if (o.steps_per_epoch > 0) steps = std::min(steps, o.steps_per_epoch);
  SEDLOSS_CHECK(steps > 0, "train: the training set has "
                               << train_set.size() << " samples, fewer than one global batch of "
                               << o.batch_size * o.world_size);
  const std::int64_t total_steps =
      o.max_steps > 0 ? std::min<std::int64_t>(o.max_steps, steps * o.epochs) : steps * o.epochs;
  // LAF-Net weights are plain state-dict files, as the reference's LAF code writes them.
  auto save_weights = [&](const std::string& path, std::int64_t epoch) {
    if (train_laf)
      save_state_dict_file(path, *laf);
    else
      save_model_checkpoint(path, *model, epoch);
  };
  const std::string final_path = o.logdir + (train_laf ? "/final.pth" : "/final.ckpt");
  if (global_step >= total_steps) {
    // A finished run resumes to nothing. Its final model is written again only when it is
    // missing (the run was killed while writing it); the state holds the same weights.
    if (main_rank) {
      if (!fs::exists(final_path)) save_weights(final_path, global_step / steps);
      std::cout << "nothing to do: the run finished at step " << global_step << " of "
                << total_steps << "; final model " << final_path << std::endl;
    }
    return 0;
  }

  scalar_log log(o.logdir, main_rank);
  signal_guard signals;
  json options_json = {{"model", o.net.model},
                       {"disp_model", train_laf ? o.disp_model : std::string()},
                       {"maxdisp", o.net.maxdisp},
                       {"width_divisor", o.net.width_divisor},
                       {"loss_type", o.loss_type},
                       {"dataset", o.dataset},
                       {"zoom", zoom},
                       {"batch_size", o.batch_size},
                       {"world_size", o.world_size},
                       {"seed", o.seed}};

  auto save_state = [&](std::int64_t epoch_next) {
    if (!main_rank) return;
    TrainingState st;
    st.epoch = epoch_next;
    st.step = global_step;
    st.extra_json = options_json.dump();
    save_training_state(state_path, trained, optimizer, st);
  };

  auto evaluate = [&](std::int64_t epoch) {
    if (!test_set || !main_rank) return;
    evaluation_accumulator acc(max_disp, uncertainty_of(model, train_laf));
    sampler_options ts;
    ts.shuffle = false;
    ts.drop_last = false;
    ts.batch_size = o.test_batch_size;
    batch_loader test_loader(*test_set, ts, o.workers);
    test_loader.start_epoch(0);
    std::int64_t n_batches = test_loader.steps();
    if (o.test_steps > 0) n_batches = std::min(n_batches, o.test_steps);
    sedloss::progress_bar bar(static_cast<std::size_t>(n_batches),
                              "eval epoch " + std::to_string(epoch), o.progress);
    stereo_batch b;
    int written = 0;
    const std::string sample_dir = o.logdir + "/samples";
    fs::create_directories(sample_dir);
    for (std::int64_t i = 0; i < n_batches && test_loader.next(b); ++i) {
      const auto predictions = predict(model, b, 0, train_laf ? &laf : nullptr);
      for (std::size_t k = 0; k < predictions.size(); ++k) {
        acc.add(b.samples[k].name, predictions[k]);
        if (written < o.sample_images) {
          std::ostringstream stem;
          stem << "epoch" << std::setw(3) << std::setfill('0') << epoch << "_" << written++;
          write_sample_images(sample_dir, stem.str(), predictions[k], max_disp);
        }
      }
      if (o.progress) bar.update(static_cast<std::size_t>(i + 1), "");
    }
    if (o.progress) bar.finish();
    const evaluation_summary s = acc.summarise();
    const auto& r = s.report.pooled;
    json j = summary_json(s);
    j["epoch"] = epoch;
    j["step"] = global_step;
    log.evaluation(j);
    std::cout << "eval epoch " << epoch << ": EPE " << std::fixed << std::setprecision(3) << r.epe
              << "  D1 " << 100 * r.d1 << " %  Thres1-3 " << 100 * r.bad[0] << " / "
              << 100 * r.bad[1] << " / " << 100 * r.bad[2] << " %";
    if (r.has_sigma) std::cout << "  APE " << r.ape_mean;
    if (r.has_uncertainty)
      std::cout << "  AUC opt " << r.auc_opt << " est " << r.auc_est << " (random "
                << s.auc_random << ")";
    std::cout << std::defaultfloat << std::endl;
  };

  std::int64_t start_epoch = global_step / steps;
  bool interrupted = false;
  if (main_rank)
    std::cout << "sednet train: " << o.net.model << " (" << count_parameters(trained)
              << " parameters" << (train_laf ? ", BCE on a frozen " + o.disp_model : std::string())
              << "), " << o.dataset << ", maxdisp " << max_disp << ", " << steps
              << " steps/epoch, " << o.world_size << " process(es), " << torch::get_num_threads()
              << " thread(s) each" << std::endl;

  const auto train_start = std::chrono::steady_clock::now();
  std::int64_t steps_this_run = 0;
  for (std::int64_t epoch = start_epoch; epoch < o.epochs && !interrupted; ++epoch) {
    const double lr = schedule.rate(o.lr, static_cast<int>(epoch));
    for (auto& group_options : optimizer.param_groups())
      static_cast<torch::optim::AdamOptions&>(group_options.options()).lr(lr);
    trained.train();
    if (o.bn_eval)
      for (auto& m : trained.modules(false))
        if (m->as<torch::nn::BatchNorm2d>() || m->as<torch::nn::BatchNorm3d>()) m->eval();

    const std::int64_t first = global_step - epoch * steps;
    loader.start_epoch(epoch, first);
    // The bar runs to the end of the epoch, or to --max_steps when that comes first.
    const std::int64_t bar_end = std::min(steps, total_steps - epoch * steps);
    sedloss::progress_bar bar(static_cast<std::size_t>(bar_end), "epoch " + std::to_string(epoch),
                              o.progress && main_rank);
    stereo_batch b;
    for (std::int64_t i = first; i < steps && loader.next(b); ++i) {
      const auto t0 = std::chrono::steady_clock::now();
      auto left = as_tensor(b.left, b.batch, 3, b.height, b.width).to(dtype);
      auto right = as_tensor(b.right, b.batch, 3, b.height, b.width).to(dtype);
      auto gt = as_tensor(b.disparity, b.batch, 1, b.height, b.width).squeeze(1).to(dtype);

      optimizer.zero_grad();
      torch::Tensor disparity;  // the finest prediction, for the training metrics
      sedloss::torch::SEDLossOutput loss;
      if (train_laf) {
        std::tie(loss.total, disparity) = laf_training_loss(model, laf, left, right, gt);
      } else {
        ModelOutput out = model->forward(left, right);
        const auto valid = (gt > 0) & (gt < max_disp);  // the reference trainer's mask
        loss = loss_fn->forward(out.disparities, out.log_sigmas, gt, valid);
        disparity = out.disparities.back();
      }
      loss.total.backward();
      group.all_reduce_gradients(trained.parameters(), gradient_scale);
      if (!o.dump_step.empty() && steps_this_run == 0 && main_rank) {
        std::vector<torch::Tensor> grads;
        for (const auto& p : trained.parameters())
          grads.push_back(p.grad().reshape({-1}).to(torch::kFloat64));
        auto flat = torch::cat(grads).contiguous();
        std::ofstream dump(o.dump_step, std::ios::binary);
        const double total = loss.total.item<double>();
        dump.write(reinterpret_cast<const char*>(&total), sizeof total);
        dump.write(reinterpret_cast<const char*>(flat.data_ptr<double>()),
                   static_cast<std::streamsize>(flat.numel() * sizeof(double)));
      }
      optimizer.step();
      ++global_step;
      ++steps_this_run;
      const double step_time =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

      // All ranks agree on stopping (a signal may reach only some of them).
      double stop = g_signal.load() != 0 ? 1.0 : 0.0;
      group.all_reduce_sum(&stop, 1);
      interrupted = stop > 0;

      const bool summary = global_step % o.summary_freq == 0 || i + 1 == steps;
      if (summary || o.progress) {
        const double loss_value = loss.total.item<double>();
        const batch_metrics m = training_metrics(disparity, gt, max_disp);
        if (summary) {
          json j{{"step", global_step},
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
          log.train(j);
        }
        if (o.progress && main_rank) {
          const double elapsed =
              std::chrono::duration<double>(std::chrono::steady_clock::now() - train_start).count();
          const double eta =
              elapsed / steps_this_run * static_cast<double>(total_steps - global_step);
          std::ostringstream text;
          text << std::fixed << std::setprecision(3) << "loss " << loss_value << "  EPE " << m.epe
               << "  " << std::setprecision(2) << step_time << " s/step  ETA "
               << format_duration(eta);
          bar.update(static_cast<std::size_t>(i + 1), text.str());
        }
      }
      if (o.save_steps > 0 && global_step % o.save_steps == 0) save_state(epoch);
      if (interrupted || (o.max_steps > 0 && global_step >= o.max_steps)) break;
    }
    if (o.progress && main_rank) bar.finish();
    const bool epoch_done = global_step >= (epoch + 1) * steps;
    if (interrupted) break;
    if (epoch_done && (epoch + 1) % o.save_freq == 0 && main_rank)
      save_weights(checkpoint_name(o.logdir, epoch, train_laf ? ".pth" : ".ckpt"), epoch);
    save_state(epoch + 1);
    if (epoch_done || (o.max_steps > 0 && global_step >= o.max_steps)) evaluate(epoch);
    group.barrier();
    if (o.max_steps > 0 && global_step >= o.max_steps) break;
  }
  if (interrupted) {
    save_state(global_step / steps);
    if (main_rank)
      std::cout << "\ninterrupted by signal " << g_signal.load() << ": state saved at step "
                << global_step << " in " << state_path << " (continue with --resume)" << std::endl;
    return 130;
  }
  if (main_rank) {
    save_weights(final_path, global_step / steps);
    std::cout << "done: " << global_step << " steps, final model " << final_path << std::endl;
  }
  return 0;
}

}  // namespace sednet
