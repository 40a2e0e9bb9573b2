// PFM reader / writer (SceneFlow disparity): text header, float32 rows bottom-up.
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "file_bytes.hpp"
#include "sedloss/io/formats.hpp"

namespace sedloss::io {
namespace {

/// Whitespace as Python's str.split() and rstrip() see it in an ASCII header.
bool is_space(std::uint8_t c) {
  return c == ' ' || c == '\n' || c == '\r' || c == '\t' || c == '\v' || c == '\f';
}

/// Header lines longer than this are refused (a header line holds at most two numbers).
constexpr std::size_t max_header_line = 256;

/// The header line that starts at `at`, split at whitespace, as Python's
/// readline().split(); `at` moves past its '\n' (so a '\r' before it is whitespace).
std::vector<std::string> header_line(const std::string& path, const std::vector<std::uint8_t>& b,
                                     std::size_t& at, const char* what) {
  const std::size_t start = at;
  while (at < b.size() && b[at] != '\n') {
    if (at - start >= max_header_line)
      detail::fail(path, std::string("PFM header: the ") + what + " line is longer than " +
                             std::to_string(max_header_line) + " bytes");
    ++at;
  }
  if (at >= b.size())
    detail::fail(path, std::string("truncated PFM header: the ") + what + " line has no end");
  std::vector<std::string> fields;
  for (std::size_t i = start; i < at; ++i) {
    if (is_space(b[i])) continue;
    if (i == start || is_space(b[i - 1])) fields.emplace_back();
    fields.back().push_back(static_cast<char>(b[i]));
  }
  ++at;  // the '\n'
  return fields;
}

/// A header field for a message: printable ASCII, others as '?', at most 32 characters.
std::string printable(const std::string& field) {
  std::string out;
  for (char c : field.substr(0, 32)) out.push_back(c >= 0x20 && c < 0x7f ? c : '?');
  return field.size() > 32 ? out + "..." : out;
}

long long parse_int(const std::string& path, const std::string& t, const char* what) {
  if (t.empty() || t.find_first_not_of("0123456789") != std::string::npos || t.size() > 9)
    detail::fail(path, std::string("PFM header: ") + what + " '" + printable(t) +
                           "' is not a positive integer");
  return std::stoll(t);
}

std::uint32_t byte_swap(std::uint32_t v) {
  return (v >> 24) | ((v >> 8) & 0xff00u) | ((v << 8) & 0xff0000u) | (v << 24);
}

}  // namespace

image<float> read_pfm(const std::string& path, const expected_size& expected) {
  const std::vector<std::uint8_t> b =
      detail::read_file(path, max_image_values * sizeof(float) + 3 * max_header_line);
  if (b.size() < 2 || b[0] != 'P' || (b[1] != 'F' && b[1] != 'f'))
    detail::fail(path, "not a PFM file (expected 'PF' or 'Pf' magic)");
  // Three lines, as Python's readline-based readers take them: "PF" or "Pf", "W H", the
  // scale; the data starts right after the third '\n'.
  std::size_t at = 0;
  const std::vector<std::string> magic = header_line(path, b, at, "magic");
  if (magic.size() != 1 || (magic[0] != "PF" && magic[0] != "Pf"))
    detail::fail(path, "not a PFM file (bad magic line)");
  const int channels = magic[0] == "PF" ? 3 : 1;
  const std::vector<std::string> size = header_line(path, b, at, "size");
  if (size.size() != 2)
    detail::fail(path, "PFM header: the size line has " + std::to_string(size.size()) +
                           " fields, expected 'width height'");
  const long long width = parse_int(path, size[0], "width");
  const long long height = parse_int(path, size[1], "height");
  const std::vector<std::string> scale_line = header_line(path, b, at, "scale");
  if (scale_line.size() != 1)
    detail::fail(path, "PFM header: the scale line has " + std::to_string(scale_line.size()) +
                           " fields, expected one number");
  const std::string& scale_text = scale_line[0];
  char* end = nullptr;
  const double scale = std::strtod(scale_text.c_str(), &end);
  if (end != scale_text.c_str() + scale_text.size() || !std::isfinite(scale) || scale == 0.0)
    detail::fail(
        path, "PFM header: scale '" + printable(scale_text) + "' is not a finite non-zero number");
  const std::size_t values = detail::checked_value_count(path, width, height, channels);
  detail::check_expected_size(path, width, height, expected);
  const std::size_t need = values * sizeof(float);
  if (b.size() - at < need)
    detail::fail(path, "truncated PFM data: " + std::to_string(b.size() - at) +
                           " bytes, expected " + std::to_string(need) + " for " +
                           std::to_string(width) + " x " + std::to_string(height) + " x " +
                           std::to_string(channels));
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
  const std::size_t row =
      static_cast<std::size_t>(img.width) * static_cast<std::size_t>(img.channels);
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
