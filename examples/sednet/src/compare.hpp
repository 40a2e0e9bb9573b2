#pragma once
/// \file compare.hpp
/// `sednet compare`. Torch-free header (the CLI includes it); the implementation is in
/// compare.cpp.

#include <cstdint>
#include <string>
#include <vector>

#include "train.hpp"

namespace sednet {

/// `sednet compare`: the paper's comparison (Table 1) — GwcNet (smooth-L1), GwcNet + LAF-Net,
/// KG and SEDNet trained on identical data, seeds and step budgets, evaluated on the same test
/// pairs; `out` gets table.md / table.csv / results.json, density_epe.png and
/// distributions.png, and one folder per system (its training logs, weights and evaluation).
/// Rerunning it continues where it stopped. Returns 0, or 130 when interrupted.
struct compare_options {
  train_options train;  ///< shared by every system (SEDNet's loss settings included)
  std::string out = "compare";
  std::int64_t steps = 600;            ///< training steps per system
  std::vector<std::string> ablations;  ///< extra SEDNet rows: "bins", "scale", "inliers", "auc"
  double lambda_auc = 0.002;           ///< the "auc" row's soft-AUC weight (validation-chosen)
};
int run_compare(const compare_options& options);

}  // namespace sednet
