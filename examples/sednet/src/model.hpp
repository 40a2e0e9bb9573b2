#pragma once
/// \file model.hpp
/// GwcNet-g, GwcNet-gc (Guo et al., CVPR 2019) and SEDNet (= GwcNet-gc + the uncertainty decoder
/// over the pairwise differences vector, paper §3.3) in LibTorch, with the reference
/// implementation's module tree so that `state_dict` names and shapes are identical to the
/// reference checkpoints (`tests/data/state_dicts/gwcnet_gc_state_dict.tsv`,
/// `gwcnet_gcs_state_dict.tsv`).

#include <torch/torch.h>

#include <cstddef>
#include <cstdint>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

namespace sednet {

/// Which network and how wide.
struct ModelConfig {
  /// "gwcnet-g" (group-wise correlation volume only), "gwcnet-gc" (+ concatenation volume) or
  /// "gwcnet-gcs" (= SEDNet: gwcnet-gc + uncertainty decoder).
  std::string name = "gwcnet-gcs";
  /// Disparities covered by the cost volume, [0, maxdisp). maxdisp / 4 must be a positive
  /// multiple of 4 (the hourglasses halve the quarter-resolution volume twice).
  int64_t maxdisp = 192;
  /// 1 = the published network. d in {2, 4, 8} divides every 2-D and 3-D channel width by d
  /// (groups stay 40, the concatenation features stay 12 channels): a reduced-width variant for
  /// CPU demos; d = 4 has ~0.4 M parameters. Its state dict has the reference names, with
  /// smaller shapes.
  int64_t width_divisor = 1;
  /// Dropout probability after both hidden layers of the uncertainty decoder (training only).
  double dropout = 0.2;
};

/// The documented reduced-width configuration for CPU demos: width_divisor = 4 (~0.4 M parameters).
ModelConfig reduced_config(const std::string& name, int64_t maxdisp);

/// Network output. Training mode: four maps, coarsest head first (pred0..pred3); eval mode: only
/// the finest, {pred3}, as the reference returns at test time.
struct ModelOutput {
  std::vector<torch::Tensor> disparities;  ///< each [B,H,W], in pixels, in [0, maxdisp - 1]
  std::vector<torch::Tensor> log_sigmas;   ///< same count as disparities when the model has
                                           ///< uncertainty (log σ per pixel, [B,H,W]), else empty
  /// Eval mode only: the finest head's cost volume upsampled to [B,maxdisp,H,W], before the
  /// softmax (the reference's `cost3`, what LAF-Net reads); undefined in training mode.
  torch::Tensor cost;
};

/// convbn / convbn_3d: Conv2d or Conv3d (D = 2, 3; no bias) followed by BatchNorm, children named
/// "0" and "1" as the reference's nn.Sequential. Padding = dilation when dilation > 1, else `pad`
/// (reference `convbn`; `convbn_3d` has no dilation, i.e. dilation = 1).
template <std::size_t D>
class ConvBnImpl : public torch::nn::Module {
  static_assert(D == 2 || D == 3, "ConvBnImpl: 2-D or 3-D");
  using Conv = std::conditional_t<D == 2, torch::nn::Conv2d, torch::nn::Conv3d>;
  using BatchNorm = std::conditional_t<D == 2, torch::nn::BatchNorm2d, torch::nn::BatchNorm3d>;

 public:
  ConvBnImpl(int64_t in, int64_t out, int64_t kernel, int64_t stride, int64_t pad,
             int64_t dilation = 1);
  torch::Tensor forward(torch::Tensor x);

 private:
  Conv conv_{nullptr};
  BatchNorm bn_{nullptr};
};
extern template class ConvBnImpl<2>;  // instantiated in model.cpp
extern template class ConvBnImpl<3>;
using ConvBn2dImpl = ConvBnImpl<2>;
TORCH_MODULE(ConvBn2d);
using ConvBn3dImpl = ConvBnImpl<3>;
TORCH_MODULE(ConvBn3d);

/// ResNet basic block of the feature extractor. As in GwcNet (and PSMNet) there is no ReLU after
/// the residual sum: out = convbn(relu(convbn(x))) + downsample(x).
class BasicBlockImpl : public torch::nn::Module {
 public:
  BasicBlockImpl(int64_t in, int64_t planes, int64_t stride, int64_t pad, int64_t dilation);
  torch::Tensor forward(torch::Tensor x);

 private:
  torch::nn::Sequential conv1_{nullptr};
  ConvBn2d conv2_{nullptr};
  torch::nn::Sequential downsample_{nullptr};  // null when the shapes already agree
};
TORCH_MODULE(BasicBlock);

/// 2-D feature extractor: firstconv (stride 2), layer1 (32×3), layer2 (64×16, stride 2),
/// layer3 (128×3), layer4 (128×3, dilation 2); gwc features = cat(layer2, layer3, layer4)
/// (320 channels at 1/4 resolution); with concat features, lastconv 320→128→12.
class FeatureExtractionImpl : public torch::nn::Module {
 public:
  FeatureExtractionImpl(bool concat_feature, int64_t concat_channels, int64_t width_divisor);
  /// Returns {gwc_feature, concat_feature (undefined without concat features)}.
  std::pair<torch::Tensor, torch::Tensor> forward(torch::Tensor x);

 private:
  torch::nn::Sequential firstconv_{nullptr}, layer1_{nullptr}, layer2_{nullptr}, layer3_{nullptr},
      layer4_{nullptr}, lastconv_{nullptr};
};
TORCH_MODULE(FeatureExtraction);

/// 3-D stacked hourglass: two stride-2 encoders, two transposed-conv decoders with 1×1×1 "redir"
/// skip connections, ReLU after each sum.
class HourglassImpl : public torch::nn::Module {
 public:
  explicit HourglassImpl(int64_t channels);
  torch::Tensor forward(torch::Tensor x);

 private:
  torch::nn::Sequential conv1_{nullptr}, conv2_{nullptr}, conv3_{nullptr}, conv4_{nullptr},
      conv5_{nullptr}, conv6_{nullptr};
  ConvBn3d redir1_{nullptr}, redir2_{nullptr};
};
TORCH_MODULE(Hourglass);

/// SEDNet uncertainty decoder (paper §3.3): per pixel, the pairwise differences vector
/// PDV = (((d_i − d_j)/maxdisp)²) for (i,j) = (0,1),(0,2),(0,3),(1,2),(1,3),(2,3) feeds
/// Linear(6,12)–ELU–Dropout–Linear(12,6)–ELU–Dropout–Linear(6,4); output k is log σ of map k.
/// 190 parameters.
class UncertaintyDecoderImpl : public torch::nn::Module {
 public:
  UncertaintyDecoderImpl(int64_t maxdisp, double dropout);
  /// disparities: the 4 maps [B,H,W], coarsest first. Returns 4 log σ maps [B,H,W].
  std::vector<torch::Tensor> forward(const std::vector<torch::Tensor>& disparities);

 private:
  int64_t maxdisp_;
  double dropout_;
  torch::nn::Linear fc1_{nullptr}, fc2_{nullptr}, fc3_{nullptr};
};
TORCH_MODULE(UncertaintyDecoder);

/// GwcNet / SEDNet. Module names follow the reference (feature_extraction, dres0..dres4,
/// classif0..classif3, uncertdec). Weights are initialised as the reference: Conv2d/Conv3d weights
/// ~ N(0, sqrt(2/n)), n = kernel volume × out_channels; BatchNorm weight 1, bias 0; Linear bias 0;
/// ConvTranspose3d and Linear weights keep the framework default (the reference's init loop skips
/// them).
class GwcNetImpl : public torch::nn::Module {
 public:
  /// Throws sedloss::invalid_argument for an unknown name, a maxdisp with maxdisp/4 not a
  /// positive multiple of 4, an unsupported width_divisor or a dropout outside [0, 1).
  explicit GwcNetImpl(ModelConfig config);

  /// left, right: [B,3,H,W] float images (ImageNet-normalised), H and W multiples of 16.
  /// Cost volume over maxdisp/4 disparities at 1/4 resolution; each of the four cost volumes is
  /// trilinearly upsampled (align_corners = false) to (maxdisp, H, W), soft-maxed over disparity
  /// and regressed: d = Σ_k k·softmax(c)_k.
  ModelOutput forward(torch::Tensor left, torch::Tensor right);

  bool has_uncertainty() const { return !uncertdec_.is_empty(); }
  const ModelConfig& config() const { return config_; }

 private:
  ModelConfig config_;
  int64_t num_groups_ = 40;
  int64_t concat_channels_ = 0;
  FeatureExtraction feature_extraction_{nullptr};
  torch::nn::Sequential dres0_{nullptr}, dres1_{nullptr};
  Hourglass dres2_{nullptr}, dres3_{nullptr}, dres4_{nullptr};
  torch::nn::Sequential classif0_{nullptr}, classif1_{nullptr}, classif2_{nullptr},
      classif3_{nullptr};
  UncertaintyDecoder uncertdec_{nullptr};
};
TORCH_MODULE(GwcNet);

/// Number of scalar parameters (BatchNorm running statistics excluded), as the reference's
/// `sum(p.numel() for p in model.parameters())`.
int64_t count_parameters(const torch::nn::Module& module);

/// Group-wise correlation volume (GwcNet eq. 1): for d in [0, maxdisp), the mean over each of
/// `num_groups` channel groups of left(x)·right(x − d); zero where x < d. Returns [B,G,D,H,W].
torch::Tensor build_gwc_volume(const torch::Tensor& left, const torch::Tensor& right,
                               int64_t maxdisp, int64_t num_groups);

/// Concatenation volume: channels [left(x), right(x − d)], zero where x < d. Returns [B,2C,D,H,W].
torch::Tensor build_concat_volume(const torch::Tensor& left, const torch::Tensor& right,
                                  int64_t maxdisp);

}  // namespace sednet
