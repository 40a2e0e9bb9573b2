#pragma once
/// \file inference.hpp
/// Pieces shared by train, eval and infer: building the network from the CLI options, running
/// it on a batch in eval mode, and the per-image evaluation (metrics + sample images).
/// Includes LibTorch: for the torch translation units only (train.cpp, evaluate.cpp).

#include <torch/torch.h>

#include <cstdint>
#include <sedloss/metrics/report.hpp>
#include <string>
#include <vector>

#include "datasets.hpp"
#include "evaluation.hpp"  // tools/sedloss_eval (sedloss::evaluation)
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

/// Test-set evaluation through the sedloss-eval library (sedloss::evaluation): pooled and
/// per-image metrics, and the AUC an uninformative uncertainty would get.
struct evaluation_summary {
  sedloss::evaluation::evaluation_report report;
  /// Expected density–EPE AUC of a random ranking: every density keeps a random subset whose
  /// expected mean error is the EPE, so the curve is (0, EPE, ..., EPE) and the AUC 97.5·EPE.
  double auc_random = 0.0;
};

/// Accumulates predictions (kind log σ when the model has an uncertainty output).
class evaluation_accumulator {
 public:
  evaluation_accumulator(double max_disp, bool has_uncertainty);
  /// Adds one prediction with ground truth (predictions without ground truth are ignored).
  void add(const std::string& name, const prediction& p);
  evaluation_summary summarise() const;
  double max_disp() const { return max_disp_; }

 private:
  double max_disp_;
  sedloss::metrics::uncertainty_kind kind_;
  sedloss::evaluation::evaluator evaluator_;
};

/// `metrics.json` (the sedloss-eval JSON plus "auc_random"), `metrics.csv` and `plots/`.
void write_evaluation(const std::string& dir, const evaluation_summary& summary);

/// Disparity, ground truth, error and uncertainty images of one prediction (sedloss-eval's
/// write_image_maps: DIR/<name>_{disp,gt,error,uncertainty,overview}.png).
void write_sample_images(const std::string& dir, const std::string& name, const prediction& p,
                         double max_disp);

}  // namespace sednet
