#pragma once
/// \file model_options.hpp
/// Which network the CLI builds (model.hpp builds it). Torch-free: the CLI includes it.

#include <string>

namespace sednet {

/// The network of every subcommand (train, eval, infer, compare).
struct model_options {
  /// gwcnet-g | gwcnet-gc | gwcnet-gcs (SEDNet); `train` also takes lafnet (LAF-Net on a frozen
  /// disparity network: then maxdisp and width_divisor describe that network)
  std::string model = "gwcnet-gcs";
  int maxdisp = 192;      ///< before zoom (the effective value is int(maxdisp·zoom))
  int width_divisor = 1;  ///< 1 = published width; 4 = the reduced CPU model
  double dropout = 0.2;   ///< uncertainty decoder dropout
  /// Which of the fields above the command line set. eval and infer take the others from the
  /// checkpoint, and refuse a set one that contradicts it.
  struct given_flags {
    bool model = false, maxdisp = false, width_divisor = false;
  } given;
  /// cpu, cuda or cuda:N; empty: cuda when LibTorch has CUDA and a device is present, else cpu.
  std::string device;
};

}  // namespace sednet
