#include "visualize.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include <sedloss/error.hpp>
#include <sedloss/io/colormap.hpp>
#include <sedloss/io/formats.hpp>

namespace sednet {
namespace {

sedloss::io::image<float> as_image(const std::vector<float>& data, int width, int height) {
  SEDLOSS_CHECK(data.size() == static_cast<std::size_t>(width) * height,
                "visualize: map has " << data.size() << " values, expected " << width << "x" << height);
  sedloss::io::image<float> img;
  img.width = width;
  img.height = height;
  img.channels = 1;
  img.data = data;
  return img;
}

}  // namespace

void write_npy_image(const std::string& path, const std::vector<float>& data, int width, int height) {
  sedloss::io::write_npy(path, as_image(data, width, height));
}

void write_disparity_png(const std::string& path, const std::vector<float>& disparity, int width,
                         int height, double max_disp) {
  sedloss::io::write_png8(path, sedloss::io::colorize_disparity(as_image(disparity, width, height), max_disp));
}

void write_error_png(const std::string& path, const std::vector<float>& disparity,
                     const std::vector<float>& gt, int width, int height) {
  sedloss::io::write_png8(path, sedloss::io::colorize_error(as_image(disparity, width, height),
                                                            as_image(gt, width, height),
                                                            std::numeric_limits<double>::infinity()));
}

void write_uncertainty_png(const std::string& path, const std::vector<float>& log_sigma, int width,
                           int height) {
  auto sigma = as_image(log_sigma, width, height);
  for (float& v : sigma.data) v = std::exp(v);
  sedloss::io::write_png8(path, sedloss::io::colorize_uncertainty(sigma));
}

void write_input_png(const std::string& path, const std::vector<float>& chw, int width, int height) {
  static constexpr float mean[3] = {0.485f, 0.456f, 0.406f};
  static constexpr float std[3] = {0.229f, 0.224f, 0.225f};
  const std::size_t n = static_cast<std::size_t>(width) * height;
  SEDLOSS_CHECK(chw.size() == 3 * n, "write_input_png: image has " << chw.size() << " values, expected 3x"
                                                                   << height << "x" << width);
  sedloss::io::image<std::uint8_t> img;
  img.width = width;
  img.height = height;
  img.channels = 3;
  img.data.resize(3 * n);
  for (std::size_t i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) {
      const float v = (chw[c * n + i] * std[c] + mean[c]) * 255.0f;
      img.data[3 * i + c] = static_cast<std::uint8_t>(std::clamp(std::lround(v), 0L, 255L));
    }
  sedloss::io::write_png8(path, img);
}

}  // namespace sednet
