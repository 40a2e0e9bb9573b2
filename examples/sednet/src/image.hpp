#pragma once
/// \file image.hpp
/// The trainer's float image (HWC), the 8-bit image reader and the ImageNet normalisation the
/// networks take (reference `datasets/data_io.py`: mean (0.485, 0.456, 0.406), std (0.229,
/// 0.224, 0.225), CHW).

#include <cstddef>
#include <string>
#include <vector>

namespace sednet {

/// A float image, row-major height × width × channels (HWC).
struct float_image {
  int width = 0;
  int height = 0;
  int channels = 0;
  std::vector<float> data;
  float& at(int y, int x, int c = 0) {
    return data[(static_cast<std::size_t>(y) * width + x) * channels + c];
  }
  float at(int y, int x, int c = 0) const {
    return data[(static_cast<std::size_t>(y) * width + x) * channels + c];
  }
};

/// Reads an 8-bit image file as RGB floats in [0, 1] (grey is replicated, alpha dropped): PNG
/// (libpng); JPEG, PPM/PGM and BMP through stb_image when the build found it (libstb-dev).
/// Throws sedloss::io_error naming the file: missing, not a regular file, undecodable.
float_image read_rgb(const std::string& path);

/// True when read_rgb reads formats other than PNG (the build found stb_image).
bool reads_jpeg_and_ppm();

/// Turns an RGB [0,1] HWC image into ImageNet-normalised CHW floats.
std::vector<float> normalise_imagenet(const float_image& rgb);

}  // namespace sednet
