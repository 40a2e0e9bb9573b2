#pragma once
/// \file evaluate.hpp
/// `sednet eval`. Torch-free header (the CLI includes it); the implementation is in
/// evaluate.cpp, the test-set evaluation it runs in inference.hpp.

#include <cstdint>
#include <string>

#include "model_options.hpp"

namespace sednet {

/// `sednet eval`: a checkpoint on a test list → sedloss-eval JSON, plots, images in `out`.
struct eval_options {
  model_options net;
  std::string loadckpt;
  bool random_weights = false;  ///< no checkpoint: an untrained network (a baseline)
  std::string laf_ckpt;         ///< LAF-Net weights: evaluate its confidence instead of log σ
  std::string dataset = "synthetic";
  std::string datapath, testlist;
  double zoom = 0.0;
  std::int64_t synthetic_test = 8;
  int synthetic_w = 256, synthetic_h = 128;
  std::uint64_t seed = 999;
  std::string out = "eval";
  int sample_images = 4;
  int threads = 0;
  bool progress = true;
  double max_memory_gb = 0;  ///< refuse batches estimated above this (0 = the memory available)
  /// Also write every prediction here, for sedloss-eval: disp/, gt/ and log_sigma/ (or
  /// confidence/) hold <index>_<name>.npy; list.txt lists them.
  std::string save_test;
  std::string report;  ///< non-empty: write the reference's statistic.txt tables here
};
int run_eval(const eval_options& options);

}  // namespace sednet
