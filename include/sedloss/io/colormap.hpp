#pragma once
/// \file colormap.hpp
/// Colour maps that turn float maps into 8-bit RGB images (header-only, standard library only):
/// - colorize_disparity: the KITTI devkit's disparity colours (black → blue → red → magenta →
///   green → cyan → yellow → white as disparity grows); invalid pixels black;
/// - colorize_error: the KITTI devkit's error bands: ε' = min(ε/3, (ε/|gt|)/0.05), ten
///   log-spaced bands from dark blue (ε' < 1/16) over white-ish (≈ 1, the D1 threshold) to dark
///   red (ε' ≥ 16); pixels without ground truth black;
/// - colorize_uncertainty: σ on the "inferno" ramp (black → purple → orange → light yellow).
/// Maps whose values are not finite are black. `max_value` ≤ 0 picks a robust maximum
/// (the 99th percentile of the finite positive values).

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

#include "sedloss/error.hpp"
#include "sedloss/io/image.hpp"

namespace sedloss::io {

using rgb = std::array<std::uint8_t, 3>;

namespace detail {

inline std::uint8_t to_byte(double v) {
  return static_cast<std::uint8_t>(std::lround(std::clamp(v, 0.0, 1.0) * 255.0));
}

/// The 99th percentile of the finite positive values (0 if none).
inline double robust_max(const std::vector<float>& values) {
  std::vector<float> v;
  v.reserve(values.size());
  for (float x : values)
    if (std::isfinite(x) && x > 0.0f) v.push_back(x);
  if (v.empty()) return 0.0;
  const auto k = static_cast<std::size_t>(0.99 * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return static_cast<double>(v[k]);
}

inline image<std::uint8_t> rgb_image(int width, int height) {
  image<std::uint8_t> out;
  out.width = width;
  out.height = height;
  out.channels = 3;
  out.data.assign(static_cast<std::size_t>(width) * static_cast<std::size_t>(height) * 3, 0);
  return out;
}

inline void put(image<std::uint8_t>& img, std::size_t pixel, const rgb& c) {
  std::copy(c.begin(), c.end(), img.data.begin() + static_cast<std::ptrdiff_t>(pixel * 3));
}

/// One-channel map → RGB: color_of(v / max_value) at each pixel whose value v passes `drawn`,
/// black elsewhere; max_value ≤ 0 picks the robust maximum (1 when the map has none).
template <class Drawn, class ColorOf>
image<std::uint8_t> colorize_map(const char* function, const image<float>& map, double max_value,
                                 Drawn drawn, ColorOf color_of) {
  SEDLOSS_CHECK(map.channels == 1,
                function << ": the map has " << map.channels << " channels, need 1");
  if (max_value <= 0.0) max_value = robust_max(map.data);
  if (max_value <= 0.0) max_value = 1.0;
  image<std::uint8_t> out = rgb_image(map.width, map.height);
  for (std::size_t i = 0; i < map.data.size(); ++i)
    if (drawn(map.data[i])) put(out, i, color_of(map.data[i] / max_value));
  return out;
}

}  // namespace detail

/// KITTI devkit disparity colour of t = d / max_disp ∈ [0, 1] (clamped).
inline rgb disparity_color(double t) {
  // colour, relative width of the ramp to the next colour
  static constexpr double map[8][4] = {{0, 0, 0, 114}, {0, 0, 1, 185}, {1, 0, 0, 114},
                                       {1, 0, 1, 174}, {0, 1, 0, 114}, {0, 1, 1, 185},
                                       {1, 1, 0, 114}, {1, 1, 1, 0}};
  double total = 0.0;
  for (int i = 0; i < 7; ++i) total += map[i][3];
  t = std::clamp(std::isfinite(t) ? t : 0.0, 0.0, 1.0);
  double start = 0.0;
  int i = 0;
  for (; i < 6; ++i) {
    const double width = map[i][3] / total;
    if (t <= start + width) break;
    start += width;
  }
  const double u = std::clamp((t - start) / (map[i][3] / total), 0.0, 1.0);
  return {detail::to_byte(map[i][0] * (1 - u) + map[i + 1][0] * u),
          detail::to_byte(map[i][1] * (1 - u) + map[i + 1][1] * u),
          detail::to_byte(map[i][2] * (1 - u) + map[i + 1][2] * u)};
}

/// KITTI devkit error band colour of ε' = min(ε/3, (ε/|gt|)/0.05).
inline rgb error_color(double normalized_error) {
  struct band {
    double upper;
    rgb color;
  };
  static constexpr band bands[10] = {{0.0625, {49, 54, 149}}, {0.125, {69, 117, 180}},
                                     {0.25, {116, 173, 209}}, {0.5, {171, 217, 233}},
                                     {1.0, {224, 243, 248}},  {2.0, {254, 224, 144}},
                                     {4.0, {253, 174, 97}},   {8.0, {244, 109, 67}},
                                     {16.0, {215, 48, 39}},   {INFINITY, {165, 0, 38}}};
  for (const band& b : bands)
    if (normalized_error < b.upper) return b.color;
  return bands[9].color;
}

/// "Inferno"-like perceptual ramp at t ∈ [0, 1] (clamped), 9 control points.
inline rgb inferno_color(double t) {
  static constexpr double points[9][3] = {{0, 0, 4},      {31, 12, 72},   {85, 15, 109},
                                          {136, 34, 106}, {186, 54, 85},  {227, 89, 51},
                                          {249, 140, 10}, {249, 201, 50}, {252, 255, 164}};
  t = std::clamp(std::isfinite(t) ? t : 0.0, 0.0, 1.0) * 8.0;
  const int i = std::min(7, static_cast<int>(t));
  const double u = t - i;
  rgb c;
  for (int k = 0; k < 3; ++k)
    c[static_cast<std::size_t>(k)] =
        static_cast<std::uint8_t>(std::lround(points[i][k] * (1 - u) + points[i + 1][k] * u));
  return c;
}

/// Disparity map → RGB (KITTI colours). Pixels ≤ 0 or not finite are black.
/// \param max_disp  disparity of the brightest colour; ≤ 0: robust maximum of the map.
inline image<std::uint8_t> colorize_disparity(const image<float>& disp, double max_disp = 0.0) {
  return detail::colorize_map(
      "colorize_disparity", disp, max_disp, [](float d) { return std::isfinite(d) && d > 0.0f; },
      disparity_color);
}

/// Error map in the KITTI devkit colours from the prediction and the ground truth; pixels whose
/// ground truth fails 0 < gt < max_disp are black.
inline image<std::uint8_t> colorize_error(const image<float>& disp, const image<float>& gt,
                                          double max_disp = 192.0, double abs_threshold = 3.0,
                                          double rel_threshold = 0.05) {
  SEDLOSS_CHECK(
      disp.width == gt.width && disp.height == gt.height && disp.channels == 1 && gt.channels == 1,
      "colorize_error: disparity is " << disp.width << "x" << disp.height << "x" << disp.channels
                                      << ", ground truth " << gt.width << "x" << gt.height << "x"
                                      << gt.channels);
  image<std::uint8_t> out = detail::rgb_image(disp.width, disp.height);
  for (std::size_t i = 0; i < disp.data.size(); ++i) {
    const double g = gt.data[i], d = disp.data[i];
    if (!(g > 0.0 && g < max_disp) || !std::isfinite(d)) continue;
    const double e = std::fabs(d - g);
    detail::put(out, i, error_color(std::min(e / abs_threshold, e / std::fabs(g) / rel_threshold)));
  }
  return out;
}

/// σ map → RGB on the inferno ramp, linear in σ from 0 to max_sigma (≤ 0: robust maximum).
inline image<std::uint8_t> colorize_uncertainty(const image<float>& sigma, double max_sigma = 0.0) {
  return detail::colorize_map(
      "colorize_uncertainty", sigma, max_sigma, [](float s) { return std::isfinite(s); },
      inferno_color);
}

}  // namespace sedloss::io
