#pragma once
/// \file infer.hpp
/// `sednet infer`. Torch-free header (the CLI includes it); the implementation is in infer.cpp.

#include <string>

#include "model_options.hpp"

namespace sednet {

/// `sednet infer`: one stereo pair → disp.npy, log_sigma.npy (SEDNet) or confidence.npy (with
/// LAF-Net), colour-mapped PNGs in `out`.
struct infer_options {
  model_options net;
  std::string loadckpt;  ///< empty: an untrained network (for tests)
  std::string laf_ckpt;  ///< LAF-Net weights: also write confidence.npy / confidence.png
  std::string left, right, out = "infer";
  int threads = 0;
  double max_memory_gb = 0;  ///< refuse pairs estimated above this (0 = the memory available)
};
int run_infer(const infer_options& options);

}  // namespace sednet
