#include "image.hpp"

#if defined(SEDNET_WITH_STB)
#include <stb_image.h>
#endif

#include <algorithm>
#include <cctype>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <sedloss/error.hpp>
#include <sedloss/io/formats.hpp>

namespace sednet {

namespace {

std::string lower_extension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext;
}

#if defined(SEDNET_WITH_STB)
// Largest non-PNG input read into memory: 1 GiB.
constexpr std::uintmax_t max_encoded_bytes = std::uintmax_t{1} << 30;

float_image read_with_stb(const std::string& path) {
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(status))
    throw sedloss::io_error(path + ": cannot be opened (no such file)");
  // Refused before opening: a FIFO would block the open itself.
  if (!std::filesystem::is_regular_file(status))
    throw sedloss::io_error(path + ": is not a regular file (a FIFO, socket or device)");
  const std::uintmax_t size = std::filesystem::file_size(path, ec);
  if (ec || size > max_encoded_bytes)
    throw sedloss::io_error(path + ": larger than the 1 GiB an input image may have");
  std::ifstream in(path, std::ios::binary);
  std::vector<unsigned char> bytes(static_cast<std::size_t>(size));
  if (!in.read(reinterpret_cast<char*>(bytes.data()), static_cast<std::streamsize>(size)))
    throw sedloss::io_error(path + ": cannot be read");
  int width = 0, height = 0, channels = 0;
  unsigned char* pixels = stbi_load_from_memory(bytes.data(), static_cast<int>(bytes.size()),
                                                &width, &height, &channels, 3);
  if (pixels == nullptr)
    throw sedloss::io_error(path + ": cannot be decoded (" + stbi_failure_reason() + ")");
  float_image out{width, height, 3, {}};
  out.data.resize(static_cast<std::size_t>(width) * height * 3);
  for (std::size_t i = 0; i < out.data.size(); ++i) out.data[i] = pixels[i] / 255.0f;
  stbi_image_free(pixels);
  return out;
}
#endif

}  // namespace

bool reads_jpeg_and_ppm() {
#if defined(SEDNET_WITH_STB)
  return true;
#else
  return false;
#endif
}

float_image read_rgb(const std::string& path) {
  if (lower_extension(path) != ".png") {
#if defined(SEDNET_WITH_STB)
    return read_with_stb(path);
#else
    throw sedloss::io_error(path +
                            ": only PNG images can be read (this sednet was built without "
                            "stb_image, Debian's libstb-dev)");
#endif
  }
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
