#pragma once
/// \file inference.hpp
/// Pieces shared by train, eval, infer and compare: building the network from the CLI options,
/// running it on a batch in eval mode, and the evaluation of a test set through the evaluation
/// library (metrics + sample images). Includes LibTorch: for the torch translation units only;
/// the implementation is in inference.cpp.

#include <torch/torch.h>

#include <cstdint>
#include <sedloss/metrics/report.hpp>
#include <string>
#include <vector>

#include "datasets.hpp"
#include "evaluate.hpp"
#include "lafnet.hpp"
#include "model.hpp"
#include "model_options.hpp"
#include "sedloss/evaluation/evaluation.hpp"

namespace sednet {

/// Sets LibTorch's intra-op threads: `threads` > 0 as given, else hardware threads / `share`.
/// (Debian's LibTorch starts with one thread.)
void configure_threads(int threads, int share = 1);

/// The network of `net` with the effective maxdisp int(maxdisp·zoom).
ModelConfig model_config(const model_options& net, double zoom = 1.0);
GwcNet make_model(const model_options& net, double zoom = 1.0);

/// The network `sednet eval` / `infer` run, in eval mode. With a checkpoint: its architecture
/// entries (checkpoint_info) where it has them, else the flags of `net`; a flag set on the
/// command line that contradicts the file is an error naming both values. Without one: random
/// weights (seed 0: the same in every run), only when `random_weights` says so. `command` ("eval",
/// "infer") starts the errors.
GwcNet load_network(const model_options& net, double zoom, const std::string& loadckpt,
                    bool random_weights, const std::string& command);

/// "gwcnet-gcs (width_divisor 4, maxdisp 32)": the network a command runs, for its first line.
std::string describe(const ModelConfig& config);

/// The device of `requested` (--device: cpu, cuda, cuda:N; empty = cuda when available, else
/// cpu). Throws sedloss::invalid_argument naming --device when it cannot be used.
torch::Device resolve_device(const std::string& requested);

/// LAF-Net with the weights of `path` (a plain state-dict file), in eval mode.
LafNet load_lafnet(const std::string& path);

/// [B,C,H,W] float tensor viewing (not copying) `data`.
torch::Tensor as_tensor(std::vector<float>& data, std::int64_t b, std::int64_t c, std::int64_t h,
                        std::int64_t w);

/// `host` (a CPU tensor) on `device` in `dtype`; through pinned memory when it is a GPU.
torch::Tensor to_device(const torch::Tensor& host, const torch::Device& device, torch::Dtype dtype);

/// Finest disparity and its uncertainty (SEDNet's log σ or LAF-Net's confidence) of one image,
/// cropped back to the unpadded size.
struct prediction {
  int width = 0, height = 0;
  std::vector<float> disparity;   ///< H·W
  std::vector<float> log_sigma;   ///< H·W, empty without an uncertainty output
  std::vector<float> confidence;  ///< H·W, in (0, 1), empty without a confidence network
  std::vector<float> gt;          ///< H·W, empty without ground truth
};

/// What the evaluation ranks pixels by for a network: its confidence when a LAF-Net is on top,
/// else its log σ, else nothing.
sedloss::metrics::uncertainty_kind uncertainty_of(const GwcNet& model, bool with_confidence);

/// Upper estimate of the host memory the network needs in eval mode for a batch of
/// `batch` × `height` × `width` (padded) images: 256 MiB + 32 bytes per pixel and disparity of
/// the cost volume. Measured peaks (full-width SEDNet, maxdisp 96–192, 256×128 to 512×512) stay
/// below it; the volumes at maxdisp × H × W dominate.
std::uint64_t estimated_inference_bytes(std::int64_t maxdisp, std::int64_t batch,
                                        std::int64_t height, std::int64_t width);

/// Runs the model in eval mode (no grad) on a batch; one prediction per sample, with the
/// sample's top/right padding removed. Refuses (sedloss::invalid_argument, with the estimate)
/// a batch whose estimated memory exceeds `max_memory_gib` GiB, or, when that is 0, the memory
/// the system has available now: a pair too large is refused at once instead of swapping.
/// With `laf`, the confidence network also runs on the model's cost volume, disparity and left
/// image (make_laf_input).
std::vector<prediction> predict(GwcNet& model, stereo_batch& batch, double max_memory_gib = 0,
                                LafNet* laf = nullptr);

/// Test-set evaluation through the evaluation library (sedloss::evaluation): pooled and
/// per-image metrics, and the AUC an uninformative uncertainty would get.
struct evaluation_summary {
  sedloss::evaluation::evaluation_report report;
  /// Expected density–EPE AUC of a random ranking: every density keeps a random subset whose
  /// expected mean error is the EPE, so the curve is (0, EPE, ..., EPE) and the AUC 97.5·EPE.
  double auc_random = 0.0;
};

/// Accumulates predictions with the uncertainty `kind` (see uncertainty_of).
class evaluation_accumulator {
 public:
  evaluation_accumulator(double max_disp, sedloss::metrics::uncertainty_kind kind);
  /// Adds one prediction with ground truth (predictions without ground truth are ignored).
  void add(const std::string& name, const prediction& p);
  evaluation_summary summarise() const;
  double max_disp() const { return max_disp_; }

 private:
  double max_disp_;
  sedloss::metrics::uncertainty_kind kind_;
  sedloss::evaluation::evaluator evaluator_;
};

/// The test set of `o` (dataset, split or synthetic stream, zoom) through `model` (and `laf`
/// when given): pooled and per-image metrics, the first o.sample_images maps in `o.out/images`.
evaluation_summary evaluate_test_set(const eval_options& o, GwcNet& model, LafNet* laf = nullptr);

/// `metrics.json` (the sedloss-eval JSON plus "auc_random"), `metrics.csv` and `plots/`.
void write_evaluation(const std::string& dir, const evaluation_summary& summary);

/// Disparity, ground truth, error and uncertainty images of one prediction (sedloss-eval's
/// write_image_maps: DIR/<name>_{disp,gt,error,uncertainty,overview}.png).
void write_sample_images(const std::string& dir, const std::string& name, const prediction& p,
                         double max_disp);

}  // namespace sednet
