#include "model.hpp"

#include <cmath>
#include <sedloss/error.hpp>

namespace sednet {

namespace F = torch::nn::functional;

ModelConfig reduced_config(const std::string& name, int64_t maxdisp) {
  ModelConfig config;
  config.name = name;
  config.maxdisp = maxdisp;
  config.width_divisor = 4;
  return config;
}

// ---------------------------------------------------------------- building blocks

template <std::size_t D>
ConvBnImpl<D>::ConvBnImpl(int64_t in, int64_t out, int64_t kernel, int64_t stride, int64_t pad,
                          int64_t dilation) {
  // Reference convbn: a dilated conv pads by its dilation so that the size is kept.
  const int64_t padding = dilation > 1 ? dilation : pad;
  conv_ = register_module("0", Conv(torch::nn::ConvOptions<D>(in, out, kernel)
                                        .stride(stride)
                                        .padding(padding)
                                        .dilation(dilation)
                                        .bias(false)));
  bn_ = register_module("1", BatchNorm(out));
}

template <std::size_t D>
torch::Tensor ConvBnImpl<D>::forward(torch::Tensor x) {
  return bn_(conv_(x));
}

template class ConvBnImpl<2>;
template class ConvBnImpl<3>;

BasicBlockImpl::BasicBlockImpl(int64_t in, int64_t planes, int64_t stride, int64_t pad,
                               int64_t dilation) {
  conv1_ = register_module(
      "conv1",
      torch::nn::Sequential(ConvBn2d(in, planes, 3, stride, pad, dilation), torch::nn::ReLU()));
  conv2_ = register_module("conv2", ConvBn2d(planes, planes, 3, 1, pad, dilation));
  if (stride != 1 || in != planes) {
    downsample_ = register_module(
        "downsample",
        torch::nn::Sequential(
            torch::nn::Conv2d(torch::nn::Conv2dOptions(in, planes, 1).stride(stride).bias(false)),
            torch::nn::BatchNorm2d(planes)));
  }
}

torch::Tensor BasicBlockImpl::forward(torch::Tensor x) {
  torch::Tensor out = conv2_(conv1_->forward(x));
  return out + (downsample_ ? downsample_->forward(x) : x);
}

namespace {

// Reference _make_layer: the first block may change stride/width, the rest keep it.
torch::nn::Sequential make_layer(int64_t& inplanes, int64_t planes, int64_t blocks, int64_t stride,
                                 int64_t pad, int64_t dilation) {
  torch::nn::Sequential layer;
  layer->push_back(BasicBlock(inplanes, planes, stride, pad, dilation));
  inplanes = planes;
  for (int64_t i = 1; i < blocks; ++i)
    layer->push_back(BasicBlock(inplanes, planes, 1, pad, dilation));
  return layer;
}

}  // namespace

FeatureExtractionImpl::FeatureExtractionImpl(bool concat_feature, int64_t concat_channels,
                                             int64_t width_divisor) {
  const int64_t c32 = 32 / width_divisor, c64 = 64 / width_divisor, c128 = 128 / width_divisor;
  firstconv_ = register_module(
      "firstconv", torch::nn::Sequential(ConvBn2d(3, c32, 3, 2, 1, 1), torch::nn::ReLU(),
                                         ConvBn2d(c32, c32, 3, 1, 1, 1), torch::nn::ReLU(),
                                         ConvBn2d(c32, c32, 3, 1, 1, 1), torch::nn::ReLU()));
  int64_t inplanes = c32;
  layer1_ = register_module("layer1", make_layer(inplanes, c32, 3, 1, 1, 1));
  layer2_ = register_module("layer2", make_layer(inplanes, c64, 16, 2, 1, 1));
  layer3_ = register_module("layer3", make_layer(inplanes, c128, 3, 1, 1, 1));
  layer4_ = register_module("layer4", make_layer(inplanes, c128, 3, 1, 1, 2));
  if (concat_feature) {
    lastconv_ = register_module(
        "lastconv",
        torch::nn::Sequential(
            ConvBn2d(c64 + 2 * c128, c128, 3, 1, 1, 1), torch::nn::ReLU(),
            torch::nn::Conv2d(torch::nn::Conv2dOptions(c128, concat_channels, 1).bias(false))));
  }
}

std::pair<torch::Tensor, torch::Tensor> FeatureExtractionImpl::forward(torch::Tensor x) {
  x = layer1_->forward(firstconv_->forward(x));
  torch::Tensor l2 = layer2_->forward(x);
  torch::Tensor l3 = layer3_->forward(l2);
  torch::Tensor l4 = layer4_->forward(l3);
  torch::Tensor gwc_feature = torch::cat({l2, l3, l4}, 1);
  torch::Tensor concat_feature;
  if (lastconv_) concat_feature = lastconv_->forward(gwc_feature);
  return {gwc_feature, concat_feature};
}

HourglassImpl::HourglassImpl(int64_t c) {
  using torch::nn::ReLU;
  using torch::nn::Sequential;
  conv1_ = register_module("conv1", Sequential(ConvBn3d(c, 2 * c, 3, 2, 1), ReLU()));
  conv2_ = register_module("conv2", Sequential(ConvBn3d(2 * c, 2 * c, 3, 1, 1), ReLU()));
  conv3_ = register_module("conv3", Sequential(ConvBn3d(2 * c, 4 * c, 3, 2, 1), ReLU()));
  conv4_ = register_module("conv4", Sequential(ConvBn3d(4 * c, 4 * c, 3, 1, 1), ReLU()));
  auto deconv = [](int64_t in, int64_t out) {
    return torch::nn::ConvTranspose3d(torch::nn::ConvTranspose3dOptions(in, out, 3)
                                          .padding(1)
                                          .output_padding(1)
                                          .stride(2)
                                          .bias(false));
  };
  conv5_ =
      register_module("conv5", Sequential(deconv(4 * c, 2 * c), torch::nn::BatchNorm3d(2 * c)));
  conv6_ = register_module("conv6", Sequential(deconv(2 * c, c), torch::nn::BatchNorm3d(c)));
  redir1_ = register_module("redir1", ConvBn3d(c, c, 1, 1, 0));
  redir2_ = register_module("redir2", ConvBn3d(2 * c, 2 * c, 1, 1, 0));
}

torch::Tensor HourglassImpl::forward(torch::Tensor x) {
  torch::Tensor conv2 = conv2_->forward(conv1_->forward(x));
  torch::Tensor conv4 = conv4_->forward(conv3_->forward(conv2));
  torch::Tensor conv5 = torch::relu(conv5_->forward(conv4) + redir2_(conv2));
  return torch::relu(conv6_->forward(conv5) + redir1_(x));
}

UncertaintyDecoderImpl::UncertaintyDecoderImpl(int64_t maxdisp, double dropout)
    : maxdisp_(maxdisp), dropout_(dropout) {
  fc1_ = register_module("fc1", torch::nn::Linear(6, 12));
  fc2_ = register_module("fc2", torch::nn::Linear(12, 6));
  fc3_ = register_module("fc3", torch::nn::Linear(6, 4));
}

std::vector<torch::Tensor> UncertaintyDecoderImpl::forward(
    const std::vector<torch::Tensor>& disparities) {
  SEDLOSS_CHECK(disparities.size() == 4,
                "UncertaintyDecoder: expected the 4 disparity maps, got " << disparities.size());
  // PDV in the reference order (i < j); each map is divided by maxdisp before the difference.
  std::vector<torch::Tensor> pdv;
  for (std::size_t i = 0; i < 4; ++i) {
    for (std::size_t j = i + 1; j < 4; ++j) {
      pdv.push_back((disparities[i] / static_cast<double>(maxdisp_) -
                     disparities[j] / static_cast<double>(maxdisp_))
                        .pow(2));
    }
  }
  torch::Tensor x = torch::stack(pdv, 0).permute({1, 2, 3, 0});  // [B,H,W,6]
  x = torch::dropout(torch::elu(fc1_(x)), dropout_, is_training());
  x = torch::dropout(torch::elu(fc2_(x)), dropout_, is_training());
  x = fc3_(x).permute({3, 0, 1, 2});  // [4,B,H,W]
  return x.unbind(0);
}

// ---------------------------------------------------------------- cost volumes

torch::Tensor build_gwc_volume(const torch::Tensor& left, const torch::Tensor& right,
                               int64_t maxdisp, int64_t num_groups) {
  SEDLOSS_CHECK(left.dim() == 4 && left.sizes() == right.sizes(),
                "build_gwc_volume: left " << left.sizes() << " and right " << right.sizes()
                                          << " must be equal [B,C,H,W] shapes");
  const int64_t B = left.size(0), C = left.size(1), H = left.size(2), W = left.size(3);
  SEDLOSS_CHECK(
      num_groups > 0 && C % num_groups == 0,
      "build_gwc_volume: " << C << " channels do not split into " << num_groups << " groups");
  auto correlation = [&](const torch::Tensor& a, const torch::Tensor& b) {
    return (a * b).view({B, num_groups, C / num_groups, H, a.size(3)}).mean(2);
  };
  std::vector<torch::Tensor> slices;
  slices.reserve(static_cast<std::size_t>(maxdisp));
  for (int64_t d = 0; d < maxdisp; ++d) {
    if (d >= W) {
      slices.push_back(left.new_zeros({B, num_groups, H, W}));
    } else if (d == 0) {
      slices.push_back(correlation(left, right));
    } else {
      // Columns x < d have no match in the right image: zero, as the reference's zero-initialised
      // volume.
      torch::Tensor cost = correlation(left.narrow(3, d, W - d), right.narrow(3, 0, W - d));
      slices.push_back(torch::constant_pad_nd(cost, {d, 0}));
    }
  }
  return torch::stack(slices, 2);
}

torch::Tensor build_concat_volume(const torch::Tensor& left, const torch::Tensor& right,
                                  int64_t maxdisp) {
  SEDLOSS_CHECK(left.dim() == 4 && left.sizes() == right.sizes(),
                "build_concat_volume: left " << left.sizes() << " and right " << right.sizes()
                                             << " must be equal [B,C,H,W] shapes");
  const int64_t B = left.size(0), C = left.size(1), H = left.size(2), W = left.size(3);
  std::vector<torch::Tensor> slices;
  slices.reserve(static_cast<std::size_t>(maxdisp));
  for (int64_t d = 0; d < maxdisp; ++d) {
    if (d >= W) {
      slices.push_back(left.new_zeros({B, 2 * C, H, W}));
    } else if (d == 0) {
      slices.push_back(torch::cat({left, right}, 1));
    } else {
      torch::Tensor pair = torch::cat({left.narrow(3, d, W - d), right.narrow(3, 0, W - d)}, 1);
      slices.push_back(torch::constant_pad_nd(pair, {d, 0}));
    }
  }
  return torch::stack(slices, 2);
}

// ---------------------------------------------------------------- the network

namespace {

torch::nn::Sequential classification_head(int64_t c) {
  return torch::nn::Sequential(
      ConvBn3d(c, c, 3, 1, 1), torch::nn::ReLU(),
      torch::nn::Conv3d(torch::nn::Conv3dOptions(c, 1, 3).padding(1).stride(1).bias(false)));
}

// Reference init loop: only exact Conv2d/Conv3d, BatchNorm2d/3d and Linear modules are touched.
void initialise_weights(torch::nn::Module& root) {
  torch::NoGradGuard no_grad;
  for (const auto& module : root.modules(/*include_self=*/false)) {
    if (auto* conv = module->as<torch::nn::Conv2d>()) {
      const auto& k = conv->options.kernel_size();
      const double n = static_cast<double>(k->at(0) * k->at(1) * conv->options.out_channels());
      conv->weight.normal_(0.0, std::sqrt(2.0 / n));
    } else if (auto* conv3 = module->as<torch::nn::Conv3d>()) {
      const auto& k = conv3->options.kernel_size();
      const double n =
          static_cast<double>(k->at(0) * k->at(1) * k->at(2) * conv3->options.out_channels());
      conv3->weight.normal_(0.0, std::sqrt(2.0 / n));
    } else if (auto* bn2 = module->as<torch::nn::BatchNorm2d>()) {
      bn2->weight.fill_(1.0);
      bn2->bias.zero_();
    } else if (auto* bn3 = module->as<torch::nn::BatchNorm3d>()) {
      bn3->weight.fill_(1.0);
      bn3->bias.zero_();
    } else if (auto* linear = module->as<torch::nn::Linear>()) {
      linear->bias.zero_();
    }
  }
}

// Soft-argmax of one head: upsample (D/4,H/4,W/4) -> (maxdisp,H,W), softmax over disparity,
// regress.
torch::Tensor upsample_cost(const torch::Tensor& cost, int64_t maxdisp, int64_t height,
                            int64_t width) {
  return F::interpolate(cost, F::InterpolateFuncOptions()
                                  .size(std::vector<int64_t>{maxdisp, height, width})
                                  .mode(torch::kTrilinear)
                                  .align_corners(false))
      .squeeze(1);
}

torch::Tensor soft_argmax(const torch::Tensor& up) {
  torch::Tensor probability = torch::softmax(up, 1);
  torch::Tensor values =
      torch::arange(0, up.size(1), probability.options()).view({1, up.size(1), 1, 1});
  return torch::sum(probability * values, 1);
}

torch::Tensor regress_disparity(const torch::Tensor& cost, int64_t maxdisp, int64_t height,
                                int64_t width) {
  return soft_argmax(upsample_cost(cost, maxdisp, height, width));
}

}  // namespace

GwcNetImpl::GwcNetImpl(ModelConfig config) : config_(std::move(config)) {
  const std::string& name = config_.name;
  SEDLOSS_CHECK(
      name == "gwcnet-g" || name == "gwcnet-gc" || name == "gwcnet-gcs",
      "GwcNet: unknown model name '" << name << "' (expected gwcnet-g, gwcnet-gc or gwcnet-gcs)");
  SEDLOSS_CHECK(config_.maxdisp >= 16 && (config_.maxdisp / 4) % 4 == 0,
                "GwcNet: maxdisp = "
                    << config_.maxdisp
                    << ", but maxdisp / 4 must be a positive multiple of 4 (e.g. 192, 96, 48)");
  const int64_t d = config_.width_divisor;
  SEDLOSS_CHECK(d == 1 || d == 2 || d == 4 || d == 8,
                "GwcNet: width_divisor = " << d << ", expected 1, 2, 4 or 8");
  SEDLOSS_CHECK(config_.dropout >= 0.0 && config_.dropout < 1.0,
                "GwcNet: dropout = " << config_.dropout << ", expected a probability in [0, 1)");

  const bool concat = name != "gwcnet-g";
  concat_channels_ = concat ? 12 : 0;
  const int64_t c = 32 / d;
  feature_extraction_ =
      register_module("feature_extraction", FeatureExtraction(concat, concat_channels_, d));
  dres0_ = register_module(
      "dres0",
      torch::nn::Sequential(ConvBn3d(num_groups_ + 2 * concat_channels_, c, 3, 1, 1),
                            torch::nn::ReLU(), ConvBn3d(c, c, 3, 1, 1), torch::nn::ReLU()));
  dres1_ = register_module(
      "dres1",
      torch::nn::Sequential(ConvBn3d(c, c, 3, 1, 1), torch::nn::ReLU(), ConvBn3d(c, c, 3, 1, 1)));
  dres2_ = register_module("dres2", Hourglass(c));
  dres3_ = register_module("dres3", Hourglass(c));
  dres4_ = register_module("dres4", Hourglass(c));
  classif0_ = register_module("classif0", classification_head(c));
  classif1_ = register_module("classif1", classification_head(c));
  classif2_ = register_module("classif2", classification_head(c));
  classif3_ = register_module("classif3", classification_head(c));
  if (name == "gwcnet-gcs") {
    uncertdec_ = register_module("uncertdec", UncertaintyDecoder(config_.maxdisp, config_.dropout));
  }
  initialise_weights(*this);
}

ModelOutput GwcNetImpl::forward(torch::Tensor left, torch::Tensor right) {
  SEDLOSS_CHECK(left.dim() == 4 && left.size(1) == 3 && left.sizes() == right.sizes(),
                "GwcNet::forward: left " << left.sizes() << " and right " << right.sizes()
                                         << " must be equal [B,3,H,W] shapes");
  const int64_t height = left.size(2), width = left.size(3);
  SEDLOSS_CHECK(height % 16 == 0 && width % 16 == 0 && height > 0 && width > 0,
                "GwcNet::forward: image size "
                    << height << "x" << width
                    << " (HxW) must be a positive multiple of 16 (pad the input)");
  const int64_t maxdisp = config_.maxdisp;

  auto [gwc_left, concat_left] = feature_extraction_->forward(left);
  auto [gwc_right, concat_right] = feature_extraction_->forward(right);
  torch::Tensor volume = build_gwc_volume(gwc_left, gwc_right, maxdisp / 4, num_groups_);
  if (concat_channels_ > 0) {
    volume = torch::cat({volume, build_concat_volume(concat_left, concat_right, maxdisp / 4)}, 1);
  }

  torch::Tensor cost0 = dres0_->forward(volume);
  cost0 = dres1_->forward(cost0) + cost0;
  torch::Tensor out1 = dres2_(cost0);
  torch::Tensor out2 = dres3_(out1);
  torch::Tensor out3 = dres4_(out2);

  ModelOutput output;
  if (is_training() || uncertdec_) {
    // The decoder needs all four maps even at test time.
    output.disparities = {regress_disparity(classif0_->forward(cost0), maxdisp, height, width),
                          regress_disparity(classif1_->forward(out1), maxdisp, height, width),
                          regress_disparity(classif2_->forward(out2), maxdisp, height, width)};
  }
  torch::Tensor cost3 = upsample_cost(classif3_->forward(out3), maxdisp, height, width);
  output.disparities.push_back(soft_argmax(cost3));
  if (!is_training()) output.cost = std::move(cost3);
  if (uncertdec_) output.log_sigmas = uncertdec_->forward(output.disparities);
  if (!is_training()) {
    output.disparities = {output.disparities.back()};
    if (uncertdec_) output.log_sigmas = {output.log_sigmas.back()};
  }
  return output;
}

int64_t count_parameters(const torch::nn::Module& module) {
  int64_t total = 0;
  for (const auto& parameter : module.parameters()) {
    if (parameter.defined()) total += parameter.numel();
  }
  return total;
}

}  // namespace sednet
