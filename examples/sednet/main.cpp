// sednet: train, evaluate and run GwcNet / SEDNet (CVPR 2023) from the command line.
//   sednet train --model gwcnet-gcs --dataset synthetic --logdir runs/demo ...
//   sednet eval  --loadckpt runs/demo/final.ckpt --dataset synthetic --out report
//   sednet infer --loadckpt model.ckpt --left L.png --right R.png --out out/
//   sednet compare --out report        (GwcNet, GwcNet + LAF, KG, SEDNet: the paper's Table 1)
// Flags mirror the reference trainer (lly00412/SEDNet main.py); see examples/sednet/README.md.

#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cstdio>
#include <exception>
#include <iostream>
#include <sedloss/error.hpp>
#include <string>
#include <vector>

#include "compare.hpp"
#include "distributed.hpp"
#include "evaluate.hpp"
#include "infer.hpp"
#include "train.hpp"

namespace {

/// The options add_model_flags made, to tell afterwards which ones the command line set.
struct model_flags {
  sednet::model_options* net = nullptr;
  CLI::Option *model = nullptr, *maxdisp = nullptr, *width = nullptr, *reduced = nullptr;
  void record() const {
    net->given.model = model->count() > 0;
    net->given.maxdisp = maxdisp->count() > 0;
    net->given.width_divisor = width->count() > 0 || reduced->count() > 0;
  }
};

model_flags add_model_flags(CLI::App& app, sednet::model_options& net, bool with_lafnet = false) {
  model_flags flags;
  flags.net = &net;
  if (with_lafnet) {
    flags.model =
        app.add_option("--model", net.model,
                       "network: gwcnet-g, gwcnet-gc, gwcnet-gcs (SEDNet) or lafnet (LAF-Net on a "
                       "frozen --disp_model)")
            ->check(CLI::IsMember({"gwcnet-g", "gwcnet-gc", "gwcnet-gcs", "lafnet"}))
            ->capture_default_str();
  } else {
    flags.model = app.add_option("--model", net.model,
                                 "network: gwcnet-g, gwcnet-gc or gwcnet-gcs (SEDNet); a sednet "
                                 "checkpoint says which it holds")
                      ->check(CLI::IsMember({"gwcnet-g", "gwcnet-gc", "gwcnet-gcs"}))
                      ->capture_default_str();
  }
  flags.maxdisp = app.add_option("--maxdisp", net.maxdisp, "maximum disparity (before --zoom)")
                      ->capture_default_str();
  flags.width =
      app.add_option("--width_divisor", net.width_divisor,
                     "divide every channel width by this (1 = published network, 4 = reduced)")
          ->check(CLI::IsMember({1, 2, 4, 8}))
          ->capture_default_str();
  flags.reduced = app.add_flag_callback(
      "--reduced", [&net] { net.width_divisor = 4; },
      "the reduced-width CPU model (= --width_divisor 4)");
  app.add_option("--dropout", net.dropout, "uncertainty decoder dropout")->capture_default_str();
  app.add_option("--device", net.device,
                 "cpu, cuda or cuda:N (default: cuda when this LibTorch has CUDA and a device is "
                 "present, else cpu)");
  return flags;
}

/// argv without "--launch N" / "--launch=N" (what each launched process gets).
std::vector<std::string> arguments_without_launch(int argc, char** argv) {
  std::vector<std::string> out;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--launch") {
      ++i;
      continue;
    }
    if (a.rfind("--launch=", 0) == 0) continue;
    out.push_back(a);
  }
  return out;
}

/// Levenshtein distance (typos in flag names).
std::size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diagonal = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t above = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = above;
    }
  }
  return row[b.size()];
}

/// The closest of `candidates` to `word`, or "" when none is close enough to be a typo of it.
std::string nearest(const std::string& word, const std::vector<std::string>& candidates) {
  std::string best;
  std::size_t best_distance = std::max<std::size_t>(2, word.size() / 3) + 1;
  for (const std::string& c : candidates) {
    const std::size_t d = edit_distance(word, c);
    if (d < best_distance) {
      best = c;
      best_distance = d;
    }
  }
  return best;
}

/// After a usage error: for every unknown subcommand or --flag of the command line, the valid
/// one it is nearest to.
void suggest_flags(CLI::App& app, int argc, char** argv) {
  if (argc < 2) return;
  std::vector<std::string> commands;
  for (const CLI::App* sub : app.get_subcommands({})) commands.push_back(sub->get_name());
  const std::string command = argv[1];
  CLI::App* sub = nullptr;
  for (CLI::App* s : app.get_subcommands({}))
    if (s->get_name() == command) sub = s;
  if (sub == nullptr) {
    const std::string guess = nearest(command, commands);
    if (!guess.empty())
      std::cerr << "sednet: unknown command '" << command << "'; did you mean '" << guess << "'?"
                << std::endl;
    return;
  }
  std::vector<std::string> flags;
  for (const CLI::Option* o : sub->get_options())
    for (const std::string& name : o->get_lnames()) flags.push_back("--" + name);
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (a.rfind("--", 0) != 0 || a == "--") continue;
    const std::string flag = a.substr(0, a.find('='));
    if (std::find(flags.begin(), flags.end(), flag) != flags.end()) continue;
    const std::string guess = nearest(flag, flags);
    std::cerr << "sednet " << command << ": unknown flag " << flag
              << (guess.empty() ? std::string("; see --help") : "; did you mean " + guess + "?")
              << std::endl;
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"sednet: GwcNet / SEDNet stereo training with the sedloss uncertainty losses"};
  app.require_subcommand(1);
  // Every option's default in --help, the subcommands included (they copy these defaults).
  app.option_defaults()->always_capture_default();

  // ------------------------------------------------------------ train
  sednet::train_options t;
  int launch = 0;
  auto* train = app.add_subcommand("train", "train a network (reference main.py --training)");
  const model_flags train_net = add_model_flags(*train, t.net, /*with_lafnet=*/true);
  train
      ->add_option("--disp_model", t.disp_model,
                   "lafnet: the frozen disparity network (maxdisp, width as given)")
      ->check(CLI::IsMember({"gwcnet-g", "gwcnet-gc", "gwcnet-gcs"}))
      ->capture_default_str();
  train->add_option("--disp_ckpt", t.disp_ckpt, "lafnet: the frozen disparity network's weights");
  train->add_option("--loss_type", t.loss_type, "smooth_l1 (GwcNet), KG (L_log) or UC (SEDNet)")
      ->check(CLI::IsMember({"smooth_l1", "KG", "UC"}))
      ->capture_default_str();
  train
      ->add_option("--inliers", t.inlier_k,
                   "k of the inlier rule (std units for soft, px for hard)")
      ->capture_default_str();
  train
      ->add_option("--mask", t.inlier_rule,
                   "inlier rule: soft (|e - mean| < k std), hard (e < k) or none (all pixels)")
      ->check(CLI::IsMember({"soft", "hard", "none"}))
      ->capture_default_str();
  train->add_option("--bin_scale", t.bin_scale, "histogram bin schedule: line or log")
      ->check(CLI::IsMember({"line", "log"}))
      ->capture_default_str();
  train->add_option("--n_bins", t.n_bins, "histogram bins")->capture_default_str();
  train
      ->add_option("--lambda_auc", t.lambda_auc,
                   "weight of the soft density-EPE AUC term (0 = the published loss)")
      ->capture_default_str();
  train->add_flag("--per_rank_statistics", t.per_rank_statistics,
                  "distributed: loss statistics per process instead of over the global batch");
  train
      ->add_option("--loss_impl", t.loss_impl,
                   "fused (the sedloss kernels) or autograd (the reference's tensor ops under "
                   "autograd, for comparisons)")
      ->check(CLI::IsMember({"fused", "autograd"}))
      ->capture_default_str();
  train->add_option("--dataset", t.dataset, "synthetic, sceneflow, kitti, vkitti2 or drivingstereo")
      ->capture_default_str();
  train->add_option("--datapath", t.datapath, "data root of the split files");
  train->add_option("--trainlist", t.trainlist, "training split file");
  train->add_option("--testlist", t.testlist, "test split file (per-epoch evaluation)");
  train
      ->add_option("--zoom", t.zoom,
                   "resize factor (0 = dataset default: 0.5 for sceneflow, else 1)")
      ->capture_default_str();
  train->add_option("--crop_w", t.crop_w, "training crop width (network input)")
      ->capture_default_str();
  train->add_option("--crop_h", t.crop_h, "training crop height (network input)")
      ->capture_default_str();
  train->add_option("--synthetic_train", t.synthetic_train, "synthetic: training pairs")
      ->capture_default_str();
  train->add_option("--synthetic_test", t.synthetic_test, "synthetic: test pairs")
      ->capture_default_str();
  train->add_option("--test_w", t.synthetic_test_w, "synthetic: test image width (0 = crop_w)");
  train->add_option("--test_h", t.synthetic_test_h, "synthetic: test image height (0 = crop_h)");
  train->add_option("--workers", t.workers, "data loading threads")->capture_default_str();
  train->add_option("--batch_size", t.batch_size, "batch size per process")->capture_default_str();
  train->add_option("--test_batch_size", t.test_batch_size, "test batch size")
      ->capture_default_str();
  train->add_option("--epochs", t.epochs, "epochs")->capture_default_str();
  train->add_option("--lr", t.lr, "base learning rate (Adam, betas 0.9, 0.999)")
      ->capture_default_str();
  train
      ->add_option("--lrepochs", t.lrepochs,
                   "epochs to divide the lr at, and by how much: 'e1,e2,...:d'")
      ->capture_default_str();
  train->add_option("--steps_per_epoch", t.steps_per_epoch, "cap the steps of an epoch (0 = all)");
  train->add_option("--max_steps", t.max_steps, "stop at this global step (0 = no limit)");
  train->add_option("--test_steps", t.test_steps, "cap the test batches per evaluation (0 = all)");
  train->add_option("--seed", t.seed, "random seed")->capture_default_str();
  train->add_flag("--bn_eval", t.bn_eval, "BatchNorm uses running statistics while training");
  train->add_flag("--float64", t.float64, "train in float64 (numerical checks)");
  train->add_option("--logdir", t.logdir, "logs, samples and checkpoints")->capture_default_str();
  train->add_flag("--resume", t.resume,
                  "continue from <logdir>/state.pt (or --loadckpt, a state file)");
  train->add_option("--loadckpt", t.loadckpt, "initial weights (reference or sednet checkpoint)");
  train->add_option("--summary_freq", t.summary_freq, "steps between scalar log lines")
      ->capture_default_str();
  train->add_option("--save_freq", t.save_freq, "epochs between checkpoint_XXXXXX.ckpt")
      ->capture_default_str();
  train->add_option("--save_steps", t.save_steps,
                    "steps between resume-state saves (0 = epoch ends)");
  train->add_option("--sample_images", t.sample_images, "test images written per evaluation")
      ->capture_default_str();
  train->add_option("--threads", t.threads, "intra-op threads per process (0 = cores / processes)");
  train->add_flag("!--no_progress", t.progress, "no progress bar");
  train->add_flag("--profile", t.profile,
                  "print the time of each step's stages (data, forward, loss, backward, "
                  "optimizer, other) and a summary table");
  train->add_flag("!--no_eval", t.evaluate_each_epoch, "skip the per-epoch evaluation");
  train->add_option("--world_size", t.world_size, "processes in the group")->capture_default_str();
  train->add_option("--rank", t.rank, "this process's rank")->capture_default_str();
  train->add_option("--dist_url", t.dist_url,
                    "rendezvous: file:///path, tcp://host:port, or env:// (MASTER_ADDR, "
                    "MASTER_PORT, RANK, WORLD_SIZE, LOCAL_RANK from the environment)");
  train->add_option("--launch", launch,
                    "spawn this many local processes (sets world_size/rank/dist_url)");
  train->add_option("--dump_step", t.dump_step,
                    "testing: write the first step's loss and gradients here");

  // ------------------------------------------------------------ eval
  sednet::eval_options e;
  auto* eval = app.add_subcommand("eval", "evaluate a checkpoint on a test set");
  const model_flags eval_net = add_model_flags(*eval, e.net);
  eval->add_option("--loadckpt", e.loadckpt,
                   "checkpoint; its network (model, width, maxdisp) comes from the file");
  eval->add_flag("--random_weights", e.random_weights,
                 "no checkpoint: evaluate the untrained network (a baseline)");
  eval->add_option("--laf_ckpt", e.laf_ckpt,
                   "LAF-Net weights: evaluate its confidence on the model's outputs");
  eval->add_option("--dataset", e.dataset, "dataset")->capture_default_str();
  eval->add_option("--datapath", e.datapath, "data root");
  eval->add_option("--testlist", e.testlist, "test split file");
  eval->add_option("--zoom", e.zoom, "resize factor (0 = dataset default)");
  eval->add_option("--synthetic_test", e.synthetic_test, "synthetic: test pairs")
      ->capture_default_str();
  eval->add_option("--test_w", e.synthetic_w, "synthetic: image width")->capture_default_str();
  eval->add_option("--test_h", e.synthetic_h, "synthetic: image height")->capture_default_str();
  eval->add_option("--seed", e.seed, "seed (synthetic: the test stream of train --seed)")
      ->capture_default_str();
  eval->add_option("--out", e.out, "output folder")->capture_default_str();
  eval->add_option("--report", e.report,
                   "also write the reference's statistic.txt tables (sedloss-eval --report)");
  eval->add_option("--sample_images", e.sample_images, "images to write")->capture_default_str();
  eval->add_option("--save_test", e.save_test,
                   "also write every prediction (disp/, gt/, log_sigma/ or confidence/, list.txt) "
                   "here, for sedloss-eval");
  eval->add_option("--threads", e.threads, "intra-op threads (0 = all cores)");
  eval->add_flag("!--no_progress", e.progress, "no progress bar");
  eval->add_option("--max_memory_gb", e.max_memory_gb,
                   "refuse batches estimated to need more (0 = the memory available)");

  // ------------------------------------------------------------ infer
  sednet::infer_options f;
  auto* infer = app.add_subcommand(
      "infer", "disparity and uncertainty of stereo pairs (one pair, two folders or a split file)");
  const model_flags infer_net = add_model_flags(*infer, f.net);
  infer->add_option("--loadckpt", f.loadckpt,
                    "checkpoint; its network (model, width, maxdisp) comes from the file");
  infer->add_flag("--random_weights", f.random_weights,
                  "no checkpoint: run an untrained network (smoke tests)");
  infer->add_option("--laf_ckpt", f.laf_ckpt,
                    "LAF-Net weights: also write the confidence (confidence.npy, .png)");
  infer->add_option("--left", f.left,
                    "left image (PNG, JPEG, PPM), or a folder of them (one output folder each)");
  infer->add_option("--right", f.right, "right image, or the folder with the same file names");
  infer->add_option("--list", f.list,
                    "split file 'left right [disparity]' instead of --left/--right");
  infer->add_option("--datapath", f.datapath, "root of the --list paths");
  infer->add_option("--out", f.out, "output folder")->capture_default_str();
  infer
      ->add_option("--formats", f.formats,
                   "arrays to write, comma-separated: npy, pfm, kitti (16-bit PNG, d*256)")
      ->capture_default_str();
  infer->add_option("--kitti_submission", f.kitti_submission,
                    "also write DIR/disp_0/<name>_10.png (KITTI benchmark layout, full size)");
  infer->add_flag("!--no_colour", f.colour, "no colour-mapped PNGs");
  infer->add_option("--threads", f.threads, "intra-op threads (0 = all cores)");
  infer->add_option("--max_memory_gb", f.max_memory_gb,
                    "refuse pairs estimated to need more (0 = the memory available)");

  // ------------------------------------------------------------ compare
  sednet::compare_options c;
  // Defaults: the reduced-width networks on 128x64 synthetic pairs with disparities below 32 px,
  // 600 steps each: the four systems train and evaluate in about 13 minutes on two cores.
  c.train.net.width_divisor = 4;
  c.train.net.maxdisp = 32;
  c.train.crop_w = 128;
  c.train.crop_h = 64;
  c.train.synthetic_train = 4000;
  c.train.synthetic_test = 16;
  c.train.epochs = 1;
  c.train.lrepochs = "100:2";
  c.train.seed = 1;
  c.train.summary_freq = 25;
  auto* compare = app.add_subcommand(
      "compare", "train GwcNet, GwcNet + LAF, KG and SEDNet alike and compare them (Table 1)");
  compare->add_option("--out", c.out, "report folder")->capture_default_str();
  compare->add_option("--steps", c.steps, "training steps per system")->capture_default_str();
  compare
      ->add_option("--ablation", c.ablations,
                   "extra SEDNet rows: bins (20, 50), scale (the other bin scale), inliers (none, "
                   "fixed 3 px), auc (+ the soft AUC term, --lambda_auc); repeatable")
      ->check(CLI::IsMember({"bins", "scale", "inliers", "auc"}));
  compare
      ->add_option(
          "--lambda_auc", c.lambda_auc,
          "the soft-AUC row's weight (chosen on a validation split: examples/sednet/README.md)")
      ->capture_default_str();
  compare->add_option("--maxdisp", c.train.net.maxdisp, "maximum disparity (before --zoom)")
      ->capture_default_str();
  compare
      ->add_option("--width_divisor", c.train.net.width_divisor,
                   "divide every channel width by this (1 = published network)")
      ->check(CLI::IsMember({1, 2, 4, 8}))
      ->capture_default_str();
  compare
      ->add_option("--dataset", c.train.dataset,
                   "synthetic, sceneflow, kitti, vkitti2 or drivingstereo")
      ->capture_default_str();
  compare->add_option("--datapath", c.train.datapath, "data root of the split files");
  compare->add_option("--trainlist", c.train.trainlist, "training split file");
  compare->add_option("--testlist", c.train.testlist, "test split file (the evaluation)");
  compare->add_option("--zoom", c.train.zoom, "resize factor (0 = dataset default)");
  compare->add_option("--crop_w", c.train.crop_w, "training crop width")->capture_default_str();
  compare->add_option("--crop_h", c.train.crop_h, "training crop height")->capture_default_str();
  compare->add_option("--synthetic_train", c.train.synthetic_train, "synthetic: training pairs")
      ->capture_default_str();
  compare->add_option("--synthetic_test", c.train.synthetic_test, "synthetic: test pairs")
      ->capture_default_str();
  compare->add_option("--test_w", c.train.synthetic_test_w, "synthetic: test width (0 = crop_w)");
  compare->add_option("--test_h", c.train.synthetic_test_h, "synthetic: test height (0 = crop_h)");
  compare->add_option("--batch_size", c.train.batch_size, "batch size")->capture_default_str();
  compare->add_option("--lr", c.train.lr, "base learning rate")->capture_default_str();
  compare->add_option("--lrepochs", c.train.lrepochs, "lr schedule 'e1,e2,...:d'")
      ->capture_default_str();
  compare->add_option("--seed", c.train.seed, "random seed of every run")->capture_default_str();
  compare->add_option("--n_bins", c.train.n_bins, "SEDNet: histogram bins")->capture_default_str();
  compare->add_option("--bin_scale", c.train.bin_scale, "SEDNet: line or log")
      ->check(CLI::IsMember({"line", "log"}))
      ->capture_default_str();
  compare->add_option("--mask", c.train.inlier_rule, "SEDNet: inlier rule soft, hard or none")
      ->check(CLI::IsMember({"soft", "hard", "none"}))
      ->capture_default_str();
  compare->add_option("--inliers", c.train.inlier_k, "SEDNet: k of the inlier rule")
      ->capture_default_str();
  compare->add_option("--threads", c.train.threads, "intra-op threads (0 = all cores)");
  compare->add_option("--workers", c.train.workers, "data loading threads")->capture_default_str();
  compare->add_flag("!--no_progress", c.train.progress, "no progress bars");

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help exits 0; every usage error exits 2, as the reference's argparse does.
    const int rc = app.exit(e);
    if (rc == 0) return 0;
    suggest_flags(app, argc, argv);
    return 2;
  }
  for (const model_flags* flags : {&train_net, &eval_net, &infer_net}) flags->record();
  try {
    if (*train) {
      if (launch > 0) {
        std::string url = t.dist_url;
        std::string store_file;
        if (url.empty()) {
          store_file = "/tmp/sednet-launch-" + std::to_string(getpid()) + ".store";
          std::remove(store_file.c_str());
          url = "file://" + store_file;
        }
        const int rc = sednet::launch_local(launch, arguments_without_launch(argc, argv), url);
        if (!store_file.empty()) std::remove(store_file.c_str());
        return rc;
      }
      return sednet::run_train(t);
    }
    if (*eval) return sednet::run_eval(e);
    if (*infer) return sednet::run_infer(f);
    if (*compare) return sednet::run_compare(c);
  } catch (const std::exception& ex) {
    std::cerr << "sednet: " << ex.what() << std::endl;
    return 1;
  }
  return 0;
}
