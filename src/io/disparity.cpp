// Dataset disparity conventions on top of the raw readers.
#include <algorithm>
#include <cmath>
#include <string>

#include "file_bytes.hpp"
#include "sedloss/io/formats.hpp"

namespace sedloss::io {

image<float> read_kitti_disparity(const std::string& path, const expected_size& expected) {
  const image<std::uint16_t> raw = read_png16(path, expected);
  image<float> d{raw.width, raw.height, 1, std::vector<float>(raw.data.size())};
  for (std::size_t i = 0; i < raw.data.size(); ++i)
    d.data[i] = static_cast<float>(raw.data[i]) / 256.0f;
  return d;
}

void write_kitti_disparity(const std::string& path, const image<float>& disp) {
  if (disp.channels != 1)
    detail::fail(path, "a KITTI disparity PNG has 1 channel, the image has " +
                           std::to_string(disp.channels));
  image<std::uint16_t> raw{disp.width, disp.height, 1,
                           std::vector<std::uint16_t>(disp.data.size())};
  for (std::size_t i = 0; i < disp.data.size(); ++i) {
    const float v = disp.data[i];
    if (!(v > 0.0f) || !std::isfinite(v)) continue;  // no ground truth
    const double q = std::round(static_cast<double>(v) * 256.0);
    raw.data[i] = static_cast<std::uint16_t>(std::clamp(q, 1.0, 65535.0));
  }
  write_png16(path, raw);
}

image<float> read_vkitti2_disparity(const std::string& path, const expected_size& expected) {
  const image<std::uint16_t> raw = read_png16(path, expected);
  image<float> d{raw.width, raw.height, 1, std::vector<float>(raw.data.size())};
  const double fb = vkitti2_focal_px * vkitti2_baseline_cm;
  for (std::size_t i = 0; i < raw.data.size(); ++i)
    d.data[i] = raw.data[i] == 0 ? 0.0f : static_cast<float>(fb / static_cast<double>(raw.data[i]));
  return d;
}

disparity_format parse_disparity_format(const std::string& name) {
  if (name == "auto" || name == "automatic") return disparity_format::automatic;
  if (name == "kitti") return disparity_format::kitti;
  if (name == "pfm") return disparity_format::pfm;
  if (name == "vkitti2") return disparity_format::vkitti2;
  if (name == "npy") return disparity_format::npy;
  if (name == "png8") return disparity_format::png8;
  SEDLOSS_CHECK(false, "disparity format '"
                           << name << "' is not one of auto, kitti, pfm, vkitti2, npy, png8");
  return disparity_format::automatic;
}

namespace {
std::string lower_extension(const std::string& path) {
  const std::size_t slash = path.find_last_of("/\\");
  const std::size_t dot = path.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
  std::string e = path.substr(dot + 1);
  std::transform(e.begin(), e.end(), e.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return e;
}
std::string base_name(const std::string& path) {
  const std::size_t slash = path.find_last_of("/\\");
  return slash == std::string::npos ? path : path.substr(slash + 1);
}
}  // namespace

image<float> read_disparity(const std::string& path, disparity_format format,
                            const expected_size& expected, double png8_scale) {
  if (format == disparity_format::automatic) {
    const std::string e = lower_extension(path);
    if (e == "pfm")
      format = disparity_format::pfm;
    else if (e == "npy")
      format = disparity_format::npy;
    else if (e == "png")
      format = base_name(path).rfind("depth_", 0) == 0 ? disparity_format::vkitti2
                                                       : disparity_format::kitti;
    else
      detail::fail(path, "cannot tell the disparity format from the extension '." + e +
                             "' (use .pfm, .npy or .png, or name the format)");
  }
  image<float> d;
  switch (format) {
    case disparity_format::pfm:
      d = read_pfm(path, expected);
      break;
    case disparity_format::npy:
      d = read_npy_image(path, expected);
      break;
    case disparity_format::kitti:
      d = read_kitti_disparity(path, expected);
      break;
    case disparity_format::vkitti2:
      d = read_vkitti2_disparity(path, expected);
      break;
    case disparity_format::png8: {
      SEDLOSS_CHECK(png8_scale > 0.0 && std::isfinite(png8_scale),
                    path << ": the png8 disparity scale must be positive, got " << png8_scale);
      png_scalar_scale s;
      s.scale8 = png8_scale;
      s.scale16 = png8_scale;
      d = read_png_scalar(path, s, expected);
      break;
    }
    case disparity_format::automatic:
      break;
  }
  if (d.channels != 1)
    detail::fail(path,
                 "a disparity map has 1 channel, this file has " + std::to_string(d.channels));
  return d;
}

}  // namespace sedloss::io
