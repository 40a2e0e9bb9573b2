#pragma once
/// \file infer.hpp
/// `sednet infer`. Torch-free header (the CLI includes it); the implementation is in infer.cpp.

#include <string>

#include "model_options.hpp"

namespace sednet {

/// `sednet infer`: stereo pairs → disparity and log σ (SEDNet) or confidence (with LAF-Net) as
/// NPY / PFM / KITTI PNG files and colour-mapped PNGs. The network is loaded once for all pairs.
/// Inputs: one pair (`left`, `right` files), two folders of equally named images, or a split
/// file (`list`, paths relative to `datapath`).
struct infer_options {
  model_options net;
  std::string loadckpt;
  bool random_weights = false;  ///< no checkpoint: an untrained network (tests, smoke runs)
  std::string laf_ckpt;         ///< LAF-Net weights: also write confidence.npy / confidence.png
  std::string left, right;      ///< image files, or folders of images with the same names
  std::string list, datapath;   ///< a split file and the root of its paths (instead of left/right)
  std::string out = "infer";
  std::string formats = "npy";   ///< comma-separated: npy, pfm, kitti (16-bit PNG)
  std::string kitti_submission;  ///< also DIR/disp_0/<name>_10.png at full image size
  bool colour = true;            ///< colour-mapped PNGs with a colour bar
  int threads = 0;
  double max_memory_gb = 0;  ///< refuse pairs estimated above this (0 = the memory available)
};
int run_infer(const infer_options& options);

}  // namespace sednet
