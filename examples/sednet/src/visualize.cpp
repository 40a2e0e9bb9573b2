#include "visualize.hpp"

#include <cmath>
#include <cstdint>
#include <sedloss/error.hpp>
#include <sedloss/io/colormap.hpp>
#include <sedloss/io/formats.hpp>

namespace sednet {
namespace {

sedloss::io::image<float> as_image(const std::vector<float>& data, int width, int height) {
  SEDLOSS_CHECK(
      data.size() == static_cast<std::size_t>(width) * height,
      "visualize: map has " << data.size() << " values, expected " << width << "x" << height);
  sedloss::io::image<float> img;
  img.width = width;
  img.height = height;
  img.channels = 1;
  img.data = data;
  return img;
}

}  // namespace

void write_npy_image(const std::string& path, const std::vector<float>& data, int width,
                     int height) {
  sedloss::io::write_npy(path, as_image(data, width, height));
}

void write_disparity_png(const std::string& path, const std::vector<float>& disparity, int width,
                         int height, double max_disp) {
  sedloss::io::write_png8(
      path, sedloss::io::colorize_disparity(as_image(disparity, width, height), max_disp));
}

void write_uncertainty_png(const std::string& path, const std::vector<float>& log_sigma, int width,
                           int height) {
  auto sigma = as_image(log_sigma, width, height);
  for (float& v : sigma.data) v = std::exp(v);
  sedloss::io::write_png8(path, sedloss::io::colorize_uncertainty(sigma));
}

void write_confidence_png(const std::string& path, const std::vector<float>& confidence, int width,
                          int height) {
  auto doubt = as_image(confidence, width, height);
  for (float& v : doubt.data) v = 1.0f - v;
  sedloss::io::write_png8(path, sedloss::io::colorize_uncertainty(doubt, 1.0));
}

}  // namespace sednet
