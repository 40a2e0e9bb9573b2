#pragma once
/// \file inference.hpp
/// Pieces shared by train, eval and infer: building the network from the CLI options, running
/// it on a batch in eval mode, and the per-image evaluation (metrics + sample images).
/// Includes LibTorch: for the torch translation units only (train.cpp, evaluate.cpp).

#include <cstdint>
#include <string>
#include <vector>

#include <torch/torch.h>

#include <sedloss/metrics/report.hpp>

#include "datasets.hpp"
#include "model.hpp"
#include "train.hpp"

namespace sednet {

/// Sets LibTorch's intra-op threads: `threads` > 0 as given, else hardware threads / `share`.
/// (Debian's LibTorch starts with one thread.)
void configure_threads(int threads, int share = 1);

/// The network of `net` with the effective maxdisp int(maxdisp·zoom).
GwcNet make_model(const model_options& net, double zoom = 1.0);

/// [B,C,H,W] float tensor viewing (not copying) `data`.
torch::Tensor as_tensor(std::vector<float>& data, std::int64_t b, std::int64_t c, std::int64_t h,
                        std::int64_t w);

/// Finest disparity and log σ of one image, cropped back to the unpadded size.
struct prediction {
  int width = 0, height = 0;
  std::vector<float> disparity;  ///< H·W
  std::vector<float> log_sigma;  ///< H·W, empty without uncertainty
  std::vector<float> gt;         ///< H·W, empty without ground truth
};

/// Runs the model in eval mode (no grad) on a batch; one prediction per sample, with the
/// sample's top/right padding removed.
std::vector<prediction> predict(GwcNet& model, stereo_batch& batch);

/// Pooled and per-image evaluation over a test set, plus the AUC of a random uncertainty
/// (the density–EPE curve of a random ranking, the baseline an uncertainty must beat).
struct evaluation_summary {
  sedloss::metrics::metrics_report pooled;
  sedloss::metrics::image_average per_image;
  double auc_random = 0.0;
  std::int64_t images = 0;
};

/// Accumulates predictions and evaluates them.
class evaluation_accumulator {
 public:
  explicit evaluation_accumulator(double max_disp) { options_.max_disp = max_disp; }
  void add(const prediction& p);
  evaluation_summary summarise(std::uint64_t seed = 0) const;
  const sedloss::metrics::metric_options& options() const { return options_; }

 private:
  sedloss::metrics::metric_options options_;
  sedloss::metrics::sample_set pooled_;
  std::vector<sedloss::metrics::metrics_report> per_image_;
};

/// Writes `<stem>_disp.png`, `<stem>_error.png` (with gt), `<stem>_uncertainty.png`
/// (with log σ) for one prediction.
void write_sample_images(const std::string& stem, const prediction& p, double max_disp);

}  // namespace sednet
