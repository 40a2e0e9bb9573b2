#pragma once
/// \file train.hpp
/// `sednet train`: the SEDNet / GwcNet / LAF-Net training loop (reference `main.py`), with
/// per-epoch evaluation, scalar logs, checkpoints, resume and data-parallel training over c10d.
/// Torch-free header (the CLI includes it); the implementation is in train.cpp.

#include <cstdint>
#include <string>
#include <vector>

#include "model_options.hpp"

namespace sednet {

/// Everything `sednet train` takes. Defaults follow the reference trainer where it has one.
struct train_options {
  model_options net;
  // loss (reference flags)
  std::string loss_type = "UC";  ///< smooth_l1 | KG | UC
  double inlier_k = 3.0;         ///< k of the inlier rule (--inliers)
  /// The inlier rule (--mask): soft (|ε−μ| < k·b) | hard (ε < k) | none (every pixel)
  std::string inlier_rule = "soft";
  std::string bin_scale = "log";  ///< line | log
  int n_bins = 11;
  /// Weight λ of the soft density–EPE AUC term (sedloss/losses/soft_auc.hpp); 0 = the paper's
  double lambda_auc = 0.0;
  bool per_rank_statistics = false;  ///< distributed: loss statistics per process (not global)
  /// fused (sedloss::torch::SEDLoss) | autograd (the reference's tensor ops under autograd,
  /// autograd_loss.hpp: for comparisons)
  std::string loss_impl = "fused";
  // LAF-Net (model "lafnet"): the frozen disparity network it reads
  std::string disp_model = "gwcnet-gc";
  std::string disp_ckpt;
  // data
  std::string dataset = "synthetic";
  std::string datapath, trainlist, testlist;
  double zoom = 0.0;                    ///< 0 = the dataset's default (0.5 SceneFlow, else 1)
  int crop_w = 256, crop_h = 128;       ///< network-input crop (after zoom)
  std::int64_t synthetic_train = 2000;  ///< synthetic: training pairs per epoch
  std::int64_t synthetic_test = 8;      ///< synthetic: test pairs
  int synthetic_test_w = 0, synthetic_test_h = 0;  ///< 0 = crop size
  int workers = 1;                                 ///< data loading threads
  // schedule
  int batch_size = 2;  ///< per process
  int test_batch_size = 1;
  int epochs = 16;
  double lr = 1e-3;
  std::string lrepochs = "10,12,14,16:2";
  std::int64_t steps_per_epoch = 0;  ///< 0 = the whole training set
  std::int64_t max_steps = 0;   ///< 0 = no limit; stops (with a checkpoint) at this global step
  std::int64_t test_steps = 0;  ///< 0 = the whole test set
  std::uint64_t seed = 999;
  bool bn_eval = false;  ///< BatchNorm uses its running statistics while training
  /// Weights, activations and loss in float64 (checks: an untrained --bn_eval network has
  /// exploding activations, so its float32 gradients below the heads are rounding noise).
  bool float64 = false;
  // output
  std::string logdir = "logs";
  bool resume = false;
  std::string loadckpt;
  int summary_freq = 20;
  int save_freq = 1;  ///< epochs between checkpoint_XXXXXX.ckpt files
  std::int64_t save_steps =
      0;  ///< also write the resume state every this many steps (0 = epoch ends only)
  int sample_images = 2;  ///< test images written per evaluation
  int threads = 0;        ///< intra-op threads (0 = hardware concurrency / world size)
  bool progress = true;
  bool profile = false;  ///< per-step stage times and a summary table (step_profile.hpp)
  // distributed
  int world_size = 1, rank = 0;
  /// file:///path, tcp://host:port, or env:// (MASTER_ADDR, MASTER_PORT, RANK, WORLD_SIZE and
  /// LOCAL_RANK from the environment, as torchrun sets them)
  std::string dist_url;
  int local_rank = -1;    ///< GPU of this process among the node's (env://); -1: rank modulo GPUs
  std::string dump_step;  ///< testing: write loss and gradients of the first step (rank 0)
  bool evaluate_each_epoch = true;
};

/// `options` with an env:// rendezvous resolved: world size, rank, local rank and a tcp:// URL
/// from the environment. Other URLs pass unchanged. \throws sedloss::invalid_argument naming a
/// missing or malformed variable.
train_options with_env_rendezvous(const train_options& options);

/// Runs training. Returns 0, or 130 after SIGINT/SIGTERM (state saved).
/// \throws sedloss::invalid_argument / sedloss::io_error for bad options or data.
int run_train(const train_options& options);

/// Parses "10,12,14,16:2" into the epochs and the divisor. \throws sedloss::invalid_argument.
struct lr_schedule {
  std::vector<int> epochs;
  double divisor = 1.0;
  double rate(double base, int epoch) const;  ///< base / divisor^(number of listed epochs ≤ epoch)
};
lr_schedule parse_lrepochs(const std::string& text);

}  // namespace sednet
