// PFM reader / writer (SceneFlow disparity): text header, float32 rows bottom-up.
#include <cmath>
#include <cstring>
#include <string>

#include "file_bytes.hpp"
#include "sedloss/io/formats.hpp"

namespace sedloss::io {
namespace {

bool is_space(std::uint8_t c) { return c == ' ' || c == '\n' || c == '\r' || c == '\t'; }

/// Next whitespace-separated header token starting at `at`; at most 64 characters.
std::string next_token(const std::string& path, const std::vector<std::uint8_t>& b, std::size_t& at,
                       const char* what) {
  while (at < b.size() && is_space(b[at])) ++at;
  std::string token;
  while (at < b.size() && !is_space(b[at])) {
    token.push_back(static_cast<char>(b[at++]));
    if (token.size() > 64) detail::fail(path, std::string("PFM header: ") + what + " is not a number");
  }
  if (token.empty()) detail::fail(path, std::string("truncated PFM header: missing ") + what);
  return token;
}

long long parse_int(const std::string& path, const std::string& t, const char* what) {
  if (t.empty() || t.find_first_not_of("0123456789") != std::string::npos || t.size() > 9)
    detail::fail(path, std::string("PFM header: ") + what + " '" + t + "' is not a positive integer");
  return std::stoll(t);
}

std::uint32_t byte_swap(std::uint32_t v) {
  return (v >> 24) | ((v >> 8) & 0xff00u) | ((v << 8) & 0xff0000u) | (v << 24);
}

}  // namespace

image<float> read_pfm(const std::string& path) {
  const std::vector<std::uint8_t> b =
      detail::read_file(path, max_image_values * sizeof(float) + 4096);
  if (b.size() < 2 || b[0] != 'P' || (b[1] != 'F' && b[1] != 'f'))
    detail::fail(path, "not a PFM file (expected 'PF' or 'Pf' magic)");
  const int channels = b[1] == 'F' ? 3 : 1;
  std::size_t at = 2;
  if (at >= b.size() || !is_space(b[at])) detail::fail(path, "not a PFM file (bad magic line)");
  const long long width = parse_int(path, next_token(path, b, at, "width"), "width");
  const long long height = parse_int(path, next_token(path, b, at, "height"), "height");
  const std::string scale_text = next_token(path, b, at, "scale");
  char* end = nullptr;
  const double scale = std::strtod(scale_text.c_str(), &end);
  if (end != scale_text.c_str() + scale_text.size() || !std::isfinite(scale) || scale == 0.0)
    detail::fail(path, "PFM header: scale '" + scale_text + "' is not a finite non-zero number");
  if (at >= b.size()) detail::fail(path, "truncated PFM file: no data after the header");
  ++at;  // exactly one whitespace character ends the header
  const std::size_t values = detail::checked_value_count(path, width, height, channels);
  const std::size_t need = values * sizeof(float);
  if (b.size() - at < need)
    detail::fail(path, "truncated PFM data: " + std::to_string(b.size() - at) + " bytes, expected " +
                           std::to_string(need) + " for " + std::to_string(width) + " x " +
                           std::to_string(height) + " x " + std::to_string(channels));
  const bool file_little = scale < 0.0;
  const bool swap = file_little != detail::host_is_little_endian();
  image<float> img;
  img.width = static_cast<int>(width);
  img.height = static_cast<int>(height);
  img.channels = channels;
  img.data.resize(values);
  const std::size_t row = static_cast<std::size_t>(width) * static_cast<std::size_t>(channels);
  for (std::size_t y = 0; y < static_cast<std::size_t>(height); ++y) {
    // stored bottom-up: file row y is image row height−1−y
    const std::uint8_t* src = b.data() + at + y * row * sizeof(float);
    float* dst = img.data.data() + (static_cast<std::size_t>(height) - 1 - y) * row;
    for (std::size_t i = 0; i < row; ++i) {
      std::uint32_t v;
      std::memcpy(&v, src + i * sizeof(float), sizeof v);
      if (swap) v = byte_swap(v);
      std::memcpy(dst + i, &v, sizeof v);
    }
  }
  return img;
}

void write_pfm(const std::string& path, const image<float>& img, bool little_endian) {
  if (img.channels != 1 && img.channels != 3)
    detail::fail(path, "PFM holds 1 or 3 channels, the image has " + std::to_string(img.channels));
  const std::size_t values = detail::checked_value_count(path, img.width, img.height, img.channels);
  if (img.data.size() != values)
    detail::fail(path, "image data has " + std::to_string(img.data.size()) + " values, expected " +
                           std::to_string(values));
  const std::string header = std::string(img.channels == 3 ? "PF" : "Pf") + "\n" +
                             std::to_string(img.width) + " " + std::to_string(img.height) + "\n" +
                             (little_endian ? "-1.0" : "1.0") + "\n";
  std::vector<std::uint8_t> out(header.begin(), header.end());
  const bool swap = little_endian != detail::host_is_little_endian();
  const std::size_t row = static_cast<std::size_t>(img.width) * static_cast<std::size_t>(img.channels);
  out.reserve(out.size() + values * sizeof(float));
  for (std::size_t y = static_cast<std::size_t>(img.height); y-- > 0;) {
    for (std::size_t i = 0; i < row; ++i) {
      std::uint32_t v;
      std::memcpy(&v, &img.data[y * row + i], sizeof v);
      if (swap) v = byte_swap(v);
      const auto* p = reinterpret_cast<const std::uint8_t*>(&v);
      out.insert(out.end(), p, p + 4);
    }
  }
  detail::write_file(path, out);
}

}  // namespace sedloss::io
