#pragma once
/// \file lafnet.hpp
/// LAF-Net (Kim et al., "LAF-Net: Locally Adaptive Fusion Networks for Stereo Confidence
/// Estimation", CVPR 2019) as the SEDNet paper runs it for its "+LAF" rows (paper §4): a
/// confidence network on a frozen disparity network's cost volume, disparity and left image, all
/// at full resolution, trained with BCE against [|d̂ − d| ≤ 3]. The module tree reproduces the
/// reference's, so that `state_dict` names, order and shapes equal its checkpoints
/// (`tests/data/state_dicts/lafnet_state_dict.tsv`: 191 entries, 539,603 parameters).
///
/// Per pixel, with "conv_k(a→b)" a k×k convolution with bias and padding k/2, each followed by
/// its own BatchNorm:
/// - cost features: the 7 largest values along D of softmax_D(−100·c / sqrt(Σ_D c² + 1e-6)),
///   then conv3(7→64), conv3(64→64), conv1(64→64), each with ReLU; the disparity (1 channel)
///   and the image (3 channels) get the same three layers;
/// - attention: per modality conv3(64→64)+ReLU, conv1(64→1) (no ReLU); softmax over the three
///   maps; the features weighted by their map and concatenated (192 channels); conv3(192→64) +
///   ReLU = feat;
/// - scale s = 2·sigmoid(conv1(64→1) ∘ conv3 ∘ conv3 (feat)), 1 at initialisation;
/// - warp: a 3H × 3W sampling grid whose sample (3y+1+i, 3x+1+j), i, j ∈ {−1, 0, 1}, is at
///   (gx + j·s·2/(W−1), gy + i·s) in grid_sample coordinates (gx, gy the pixel's own position):
///   the vertical offset is not multiplied by a pixel step, as in the reference. grid_sample
///   with bilinear interpolation, zero padding and align_corners = false, then conv3 stride 3
///   (padding 0) + ReLU back to H × W;
/// - three refinement iterations from a constant 0.5: out = sigmoid(conv1(conv3(conv3(
///   [feat, out])))), the convolutions shared and the BatchNorms per iteration.
#include <torch/torch.h>

#include <array>
#include <cstdint>
#include <utility>

#include "model.hpp"

namespace sednet {

/// The three inputs of LAF-Net, at the disparity network's full resolution.
struct LafInput {
  torch::Tensor cost;   ///< [B,D,H,W] pre-softmax cost volume, zeros replaced by its maximum
  torch::Tensor disp;   ///< [B,1,H,W] disparity / maxdisp
  torch::Tensor image;  ///< [B,3,H,W] the left image as the disparity network saw it
};

/// LafInput from a disparity network's outputs: `cost` [B,D,H,W] (GwcNet's ModelOutput::cost),
/// `disparity` [B,H,W] in pixels, `left` [B,3,H,W]. Entries of a sample's volume equal to 0 are
/// replaced by that sample's maximum, as the reference's data generation does.
LafInput make_laf_input(const torch::Tensor& cost, const torch::Tensor& disparity,
                        const torch::Tensor& left, int64_t maxdisp);

class LafNetImpl : public torch::nn::Module {
 public:
  /// Initialised as the reference: convolution weights kaiming-normal (fan_out, ReLU), biases
  /// LibTorch's default; BatchNorm weight 1, bias 0; the last scale BatchNorm's weight and bias
  /// 0, so that the scale starts at 1.
  LafNetImpl();
  /// Confidence [B,1,H,W] in (0, 1), higher = more likely correct. Throws
  /// sedloss::invalid_argument unless the three inputs share B, H, W, the volume has at least 7
  /// disparities and H, W ≥ 2.
  torch::Tensor forward(const LafInput& input);

 private:
  struct Branch {  // three conv + BN + ReLU layers of one modality
    torch::nn::Conv2d conv1{nullptr}, conv2{nullptr}, conv3{nullptr};
    torch::nn::BatchNorm2d bn1{nullptr}, bn2{nullptr}, bn3{nullptr};
  };
  struct Attention {  // one modality's attention map
    torch::nn::Conv2d conv1{nullptr}, conv2{nullptr};
    torch::nn::BatchNorm2d bn1{nullptr}, bn2{nullptr};
  };
  static constexpr int iterations = 3;

  std::array<Branch, 3> branch_;        // cost, disp, imag
  std::array<Attention, 3> attention_;  // cost, disp, imag
  Branch scale_;                        // conv3 is 64→1 here, without ReLU
  torch::nn::Conv2d embed_conv1_{nullptr}, embed_conv2_{nullptr};
  torch::nn::BatchNorm2d embed_bn1_{nullptr}, embed_bn2_{nullptr};
  torch::nn::Conv2d fusion_conv1_{nullptr}, fusion_conv2_{nullptr}, fusion_conv3_{nullptr};
  std::array<torch::nn::BatchNorm2d, iterations> fusion_bn1_{nullptr, nullptr, nullptr},
      fusion_bn2_{nullptr, nullptr, nullptr}, fusion_bn3_{nullptr, nullptr, nullptr};
};
TORCH_MODULE(LafNet);

/// One training forward of LAF-Net on a frozen disparity network: `disparity_model` runs in
/// eval mode without gradients (its weights and BatchNorm statistics never change), LAF-Net on
/// its outputs, then laf_bce_loss. Returns the loss and the frozen network's disparity [B,H,W].
std::pair<torch::Tensor, torch::Tensor> laf_training_loss(GwcNet& disparity_model, LafNet& laf,
                                                          const torch::Tensor& left,
                                                          const torch::Tensor& right,
                                                          const torch::Tensor& gt);

/// Ground-truth confidence [|d̂ − d| ≤ 3] as 0/1 in the dtype of `disparity`.
torch::Tensor laf_target(const torch::Tensor& disparity, const torch::Tensor& gt);

/// The LAF training loss: binary cross-entropy between `confidence` [B,1,H,W] or [B,H,W] and
/// laf_target(disparity, gt), averaged over the pixels with gt > 0. 0 (with a zero gradient)
/// when no pixel has ground truth.
torch::Tensor laf_bce_loss(const torch::Tensor& confidence, const torch::Tensor& disparity,
                           const torch::Tensor& gt);

}  // namespace sednet
