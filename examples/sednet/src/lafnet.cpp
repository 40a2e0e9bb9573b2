#include "lafnet.hpp"

#include <sedloss/error.hpp>
#include <string>

namespace sednet {

namespace F = torch::nn::functional;

namespace {

constexpr int64_t channels = 64;
constexpr int64_t cost_channels = 7;  // the largest matching probabilities kept per pixel
const char* const modality[] = {"cost", "disp", "imag"};

torch::Tensor conv_bn_relu(torch::nn::Conv2d& conv, torch::nn::BatchNorm2d& bn,
                           const torch::Tensor& x) {
  return torch::relu(bn->forward(conv->forward(x)));
}

}  // namespace

LafInput make_laf_input(const torch::Tensor& cost, const torch::Tensor& disparity,
                        const torch::Tensor& left, int64_t maxdisp) {
  SEDLOSS_CHECK(cost.dim() == 4 && disparity.dim() == 3 && left.dim() == 4,
                "make_laf_input: cost " << cost.sizes() << ", disparity " << disparity.sizes()
                                        << " and left " << left.sizes()
                                        << " must be [B,D,H,W], [B,H,W] and [B,3,H,W]");
  SEDLOSS_CHECK(maxdisp > 0, "make_laf_input: maxdisp " << maxdisp << " must be > 0");
  const torch::Tensor per_sample_max = std::get<0>(cost.flatten(1).max(1)).view({-1, 1, 1, 1});
  return {torch::where(cost == 0, per_sample_max.expand_as(cost), cost),
          (disparity / static_cast<double>(maxdisp)).unsqueeze(1), left};
}

LafNetImpl::LafNetImpl() {
  auto conv = [this](const std::string& name, int64_t in, int64_t out, int64_t kernel,
                     int64_t stride = 1) {
    const int64_t padding = stride == 1 ? kernel / 2 : 0;
    return register_module(
        name, torch::nn::Conv2d(
                  torch::nn::Conv2dOptions(in, out, kernel).stride(stride).padding(padding)));
  };
  auto bn = [this](const std::string& name, int64_t c) {
    return register_module(name, torch::nn::BatchNorm2d(c));
  };
  // Registration order = the reference's attribute order = its state_dict order.
  const int64_t inputs[] = {cost_channels, 1, 3};
  for (int m = 0; m < 3; ++m) {
    const std::string p = modality[m];
    Branch& b = branch_[m];
    b.conv1 = conv(p + "_conv1", inputs[m], channels, 3);
    b.bn1 = bn(p + "_bn1", channels);
    b.conv2 = conv(p + "_conv2", channels, channels, 3);
    b.bn2 = bn(p + "_bn2", channels);
    b.conv3 = conv(p + "_conv3", channels, channels, 1);
    b.bn3 = bn(p + "_bn3", channels);
  }
  for (int m = 0; m < 3; ++m) {
    const std::string p = std::string(modality[m]) + "_att";
    Attention& a = attention_[m];
    a.conv1 = conv(p + "_conv1", channels, channels, 3);
    a.bn1 = bn(p + "_bn1", channels);
    a.conv2 = conv(p + "_conv2", channels, 1, 1);
    a.bn2 = bn(p + "_bn2", 1);
  }
  scale_.conv1 = conv("scale_conv1", channels, channels, 3);
  scale_.bn1 = bn("scale_bn1", channels);
  scale_.conv2 = conv("scale_conv2", channels, channels, 3);
  scale_.bn2 = bn("scale_bn2", channels);
  scale_.conv3 = conv("scale_conv3", channels, 1, 1);
  scale_.bn3 = bn("scale_bn3", 1);
  embed_conv1_ = conv("embed_conv1", 3 * channels, channels, 3);
  embed_bn1_ = bn("embed_bn1", channels);
  embed_conv2_ = conv("embed_conv2", channels, channels, 3, /*stride=*/3);
  embed_bn2_ = bn("embed_bn2", channels);
  fusion_conv1_ = conv("fusion_conv1", channels + 1, channels, 3);
  for (int k = 0; k < iterations; ++k)
    fusion_bn1_[k] = bn("fusion_bn1_iter" + std::to_string(k + 1), channels);
  fusion_conv2_ = conv("fusion_conv2", channels, channels, 3);
  for (int k = 0; k < iterations; ++k)
    fusion_bn2_[k] = bn("fusion_bn2_iter" + std::to_string(k + 1), channels);
  fusion_conv3_ = conv("fusion_conv3", channels, 1, 1);
  for (int k = 0; k < iterations; ++k)
    fusion_bn3_[k] = bn("fusion_bn3_iter" + std::to_string(k + 1), 1);

  torch::NoGradGuard no_grad;
  for (auto& m : modules(/*include_self=*/false)) {
    if (auto* c = m->as<torch::nn::Conv2d>()) {
      torch::nn::init::kaiming_normal_(c->weight, 0.0, torch::kFanOut, torch::kReLU);
    } else if (auto* b = m->as<torch::nn::BatchNorm2d>()) {
      b->weight.fill_(1.0);
      b->bias.zero_();
    }
  }
  scale_.bn3->weight.zero_();  // 2·sigmoid(0) = 1: the warp starts at one-pixel offsets
  scale_.bn3->bias.zero_();
}

torch::Tensor LafNetImpl::forward(const LafInput& input) {
  const torch::Tensor& cost = input.cost;
  SEDLOSS_CHECK(cost.dim() == 4 && input.disp.dim() == 4 && input.image.dim() == 4 &&
                    input.disp.size(1) == 1 && input.image.size(1) == 3,
                "LafNet::forward: cost " << cost.sizes() << ", disp " << input.disp.sizes()
                                         << " and image " << input.image.sizes()
                                         << " must be [B,D,H,W], [B,1,H,W] and [B,3,H,W]");
  const int64_t batch = cost.size(0), height = cost.size(2), width = cost.size(3);
  SEDLOSS_CHECK(input.disp.size(0) == batch && input.image.size(0) == batch &&
                    input.disp.size(2) == height && input.image.size(2) == height &&
                    input.disp.size(3) == width && input.image.size(3) == width,
                "LafNet::forward: cost " << cost.sizes() << ", disp " << input.disp.sizes()
                                         << " and image " << input.image.sizes()
                                         << " must share batch, height and width");
  SEDLOSS_CHECK(cost.size(1) >= cost_channels && height >= 2 && width >= 2,
                "LafNet::forward: cost " << cost.sizes() << " needs at least " << cost_channels
                                         << " disparities and H, W >= 2");

  // Matching probabilities of a scale-free volume; the 7 largest, descending.
  const torch::Tensor normalised = cost / torch::sqrt((cost * cost).sum(1, true) + 1e-6);
  const torch::Tensor top =
      std::get<0>(torch::softmax(-100.0 * normalised, 1).topk(cost_channels, 1, true, true));

  const torch::Tensor inputs[] = {top, input.disp, input.image};
  std::vector<torch::Tensor> features, attention;
  for (int m = 0; m < 3; ++m) {
    Branch& b = branch_[m];
    torch::Tensor f = conv_bn_relu(b.conv1, b.bn1, inputs[m]);
    f = conv_bn_relu(b.conv2, b.bn2, f);
    features.push_back(conv_bn_relu(b.conv3, b.bn3, f));
    Attention& a = attention_[m];
    attention.push_back(
        a.bn2->forward(a.conv2->forward(conv_bn_relu(a.conv1, a.bn1, features.back()))));
  }
  const torch::Tensor weights = torch::softmax(torch::cat(attention, 1), 1);
  for (int m = 0; m < 3; ++m) features[m] = features[m] * weights.slice(1, m, m + 1);
  torch::Tensor feat = conv_bn_relu(embed_conv1_, embed_bn1_, torch::cat(features, 1));

  torch::Tensor s = conv_bn_relu(scale_.conv1, scale_.bn1, feat);
  s = conv_bn_relu(scale_.conv2, scale_.bn2, s);
  s = 2.0 * torch::sigmoid(scale_.bn3->forward(scale_.conv3->forward(s)));  // [B,1,H,W]

  // The 3×3 sampling grid of every pixel, laid out as a [B,3H,3W,2] image (x first).
  const auto options = feat.options();
  const torch::Tensor offsets = torch::arange(-1, 2, options);  // i or j in {-1, 0, 1}
  const torch::Tensor gx = torch::linspace(-1.0, 1.0, width, options).view({1, 1, 1, width, 1});
  const torch::Tensor gy = torch::linspace(-1.0, 1.0, height, options).view({1, height, 1, 1, 1});
  const torch::Tensor scale = s.view({batch, height, 1, width, 1});
  const double step = 2.0 / static_cast<double>(width - 1);
  const std::vector<int64_t> grid_shape{batch, height, 3, width, 3};
  const torch::Tensor x = (gx + offsets.view({1, 1, 1, 1, 3}) * step * scale).expand(grid_shape);
  const torch::Tensor y = (gy + offsets.view({1, 1, 3, 1, 1}) * scale).expand(grid_shape);
  const torch::Tensor grid = torch::stack({x, y}, -1).reshape({batch, 3 * height, 3 * width, 2});
  const torch::Tensor warped = F::grid_sample(feat, grid,
                                              F::GridSampleFuncOptions()
                                                  .mode(torch::kBilinear)
                                                  .padding_mode(torch::kZeros)
                                                  .align_corners(false));
  feat = conv_bn_relu(embed_conv2_, embed_bn2_, warped);

  torch::Tensor out = torch::full({batch, 1, height, width}, 0.5, options);
  for (int k = 0; k < iterations; ++k) {
    torch::Tensor h = conv_bn_relu(fusion_conv1_, fusion_bn1_[k], torch::cat({feat, out}, 1));
    h = conv_bn_relu(fusion_conv2_, fusion_bn2_[k], h);
    out = torch::sigmoid(fusion_bn3_[k]->forward(fusion_conv3_->forward(h)));
  }
  return out;
}

std::pair<torch::Tensor, torch::Tensor> laf_training_loss(GwcNet& disparity_model, LafNet& laf,
                                                          const torch::Tensor& left,
                                                          const torch::Tensor& right,
                                                          const torch::Tensor& gt) {
  LafInput input;
  torch::Tensor disparity;
  {
    torch::NoGradGuard frozen;
    disparity_model->eval();
    ModelOutput out = disparity_model->forward(left, right);
    disparity = out.disparities.back();
    input = make_laf_input(out.cost, disparity, left, disparity_model->config().maxdisp);
  }
  return {laf_bce_loss(laf->forward(input), disparity, gt), disparity};
}

torch::Tensor laf_target(const torch::Tensor& disparity, const torch::Tensor& gt) {
  return ((disparity - gt).abs() <= 3.0).to(disparity.scalar_type());
}

torch::Tensor laf_bce_loss(const torch::Tensor& confidence, const torch::Tensor& disparity,
                           const torch::Tensor& gt) {
  const torch::Tensor c = confidence.dim() == 4 ? confidence.squeeze(1) : confidence;
  SEDLOSS_CHECK(c.sizes() == disparity.sizes() && c.sizes() == gt.sizes(),
                "laf_bce_loss: confidence " << confidence.sizes() << ", disparity "
                                            << disparity.sizes() << " and gt " << gt.sizes()
                                            << " must have the same [B,H,W] shape");
  const torch::Tensor valid = gt > 0;
  if (valid.sum().item<int64_t>() == 0) return (c * 0).sum();
  const torch::Tensor target = laf_target(disparity, gt).detach();
  return F::binary_cross_entropy(c.masked_select(valid), target.masked_select(valid));
}

}  // namespace sednet
