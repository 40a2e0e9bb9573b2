#include "image.hpp"

#include <cstddef>
#include <sedloss/error.hpp>
#include <sedloss/io/formats.hpp>

namespace sednet {

float_image read_rgb(const std::string& path) {
  const auto png = sedloss::io::read_png8(path);
  const int channels = static_cast<int>(png.channels);
  float_image out{static_cast<int>(png.width), static_cast<int>(png.height), 3, {}};
  out.data.resize(static_cast<std::size_t>(out.width) * out.height * 3);
  for (std::size_t i = 0; i < static_cast<std::size_t>(out.width) * out.height; ++i)
    for (int c = 0; c < 3; ++c) {
      const int source = channels >= 3 ? c : 0;
      out.data[3 * i + c] = png.data[i * channels + source] / 255.0f;
    }
  return out;
}

std::vector<float> normalise_imagenet(const float_image& rgb) {
  SEDLOSS_CHECK(rgb.channels == 3,
                "normalise_imagenet: image has " << rgb.channels << " channels, expected 3");
  static constexpr float mean[3] = {0.485f, 0.456f, 0.406f};
  static constexpr float std[3] = {0.229f, 0.224f, 0.225f};
  const std::size_t n = static_cast<std::size_t>(rgb.width) * rgb.height;
  std::vector<float> chw(3 * n);
  for (std::size_t i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) chw[c * n + i] = (rgb.data[3 * i + c] - mean[c]) / std[c];
  return chw;
}

}  // namespace sednet
