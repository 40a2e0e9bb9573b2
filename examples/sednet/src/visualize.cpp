#include "visualize.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <sedloss/error.hpp>
#include <sedloss/io/colormap.hpp>
#include <sedloss/io/formats.hpp>

namespace sednet {
namespace {

using sedloss::io::rgb;
using rgb_image = sedloss::io::image<std::uint8_t>;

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

// A 3x5 pixel font for the bar's numbers: one row per 3 bits, top row first.
const std::uint8_t* glyph(char c) {
  static const std::uint8_t digits[10][5] = {
      {7, 5, 5, 5, 7}, {2, 6, 2, 2, 7}, {7, 1, 7, 4, 7}, {7, 1, 7, 1, 7}, {5, 5, 7, 1, 1},
      {7, 4, 7, 1, 7}, {7, 4, 7, 5, 7}, {7, 1, 1, 1, 1}, {7, 5, 7, 5, 7}, {7, 5, 7, 1, 7}};
  static const std::uint8_t dot[5] = {0, 0, 0, 0, 2}, minus[5] = {0, 0, 7, 0, 0},
                            e[5] = {7, 4, 7, 4, 7}, plus[5] = {0, 2, 7, 2, 0};
  if (c >= '0' && c <= '9') return digits[c - '0'];
  if (c == '.') return dot;
  if (c == '-') return minus;
  if (c == 'e') return e;
  if (c == '+') return plus;
  return nullptr;
}

constexpr int glyph_scale = 2;                   // pixels per font pixel
constexpr int glyph_advance = 4 * glyph_scale;   // 3 columns and a gap
constexpr int strip_height = 12, text_top = 16;  // rows below the image

int text_width(const std::string& text) { return static_cast<int>(text.size()) * glyph_advance; }

void draw_text(rgb_image& img, int x0, int y0, const std::string& text) {
  for (std::size_t k = 0; k < text.size(); ++k) {
    const std::uint8_t* rows = glyph(text[k]);
    if (rows == nullptr) continue;
    for (int r = 0; r < 5; ++r)
      for (int col = 0; col < 3; ++col) {
        if (((rows[r] >> (2 - col)) & 1) == 0) continue;
        for (int dy = 0; dy < glyph_scale; ++dy)
          for (int dx = 0; dx < glyph_scale; ++dx) {
            const int x = x0 + static_cast<int>(k) * glyph_advance + col * glyph_scale + dx;
            const int y = y0 + r * glyph_scale + dy;
            if (x < 0 || x >= img.width || y < 0 || y >= img.height) continue;
            const std::size_t p = (static_cast<std::size_t>(y) * img.width + x) * 3;
            img.data[p] = img.data[p + 1] = img.data[p + 2] = 255;
          }
      }
  }
}

std::string number(double v) {
  char buffer[32];
  const double a = std::fabs(v);
  if (a != 0.0 && (a < 0.01 || a >= 100000.0))
    std::snprintf(buffer, sizeof buffer, "%.1e", v);
  else
    std::snprintf(buffer, sizeof buffer, a < 10.0 ? "%.2f" : "%.1f", v);
  return buffer;
}

// The image with colour_bar_height rows below it: colour(t) for t from 0 (left) to 1 (right),
// and the labels of both ends where they fit side by side.
rgb_image with_colour_bar(const rgb_image& map, const std::function<rgb(double)>& colour,
                          const std::string& low, const std::string& high) {
  rgb_image out = map;
  out.height = map.height + colour_bar_height;
  out.data.resize(static_cast<std::size_t>(out.width) * out.height * 3, 0);
  for (int y = map.height + 2; y < map.height + 2 + strip_height; ++y)
    for (int x = 0; x < out.width; ++x) {
      const rgb c = colour(out.width > 1 ? static_cast<double>(x) / (out.width - 1) : 0.0);
      std::copy(c.begin(), c.end(),
                out.data.begin() +
                    static_cast<std::ptrdiff_t>((static_cast<std::size_t>(y) * out.width + x) * 3));
    }
  if (text_width(low) + text_width(high) + glyph_advance <= out.width) {
    draw_text(out, 0, map.height + text_top, low);
    draw_text(out, out.width - text_width(high) + glyph_scale, map.height + text_top, high);
  }
  return out;
}

}  // namespace

void write_npy_image(const std::string& path, const std::vector<float>& data, int width,
                     int height) {
  sedloss::io::write_npy(path, as_image(data, width, height));
}

void write_pfm_image(const std::string& path, const std::vector<float>& data, int width,
                     int height) {
  sedloss::io::write_pfm(path, as_image(data, width, height));
}

void write_kitti_png(const std::string& path, const std::vector<float>& disparity, int width,
                     int height) {
  sedloss::io::write_kitti_disparity(path, as_image(disparity, width, height));
}

std::vector<double> quantiles(const std::vector<float>& data, const std::vector<double>& q) {
  std::vector<float> v;
  v.reserve(data.size());
  for (float x : data)
    if (std::isfinite(x)) v.push_back(x);
  std::vector<double> out;
  if (v.empty()) return std::vector<double>(q.size(), 0.0);
  std::sort(v.begin(), v.end());
  for (double p : q) {
    const auto k = static_cast<std::size_t>(std::lround(std::clamp(p, 0.0, 1.0) * (v.size() - 1)));
    out.push_back(v[k]);
  }
  return out;
}

void write_disparity_png(const std::string& path, const std::vector<float>& disparity, int width,
                         int height, double max_disp) {
  const rgb_image map =
      sedloss::io::colorize_disparity(as_image(disparity, width, height), max_disp);
  sedloss::io::write_png8(
      path, with_colour_bar(map, sedloss::io::disparity_color, number(0.0), number(max_disp)));
}

void write_uncertainty_png(const std::string& path, const std::vector<float>& log_sigma, int width,
                           int height) {
  // log σ between its 1st and 99th percentile: σ spans orders of magnitude between flat
  // regions and edges, and a few extreme pixels would otherwise take the whole ramp.
  const std::vector<double> range = quantiles(log_sigma, {0.01, 0.99});
  const double lo = range[0], hi = range[1] > range[0] ? range[1] : range[0] + 1.0;
  rgb_image map;
  map.width = width;
  map.height = height;
  map.channels = 3;
  map.data.assign(static_cast<std::size_t>(width) * height * 3, 0);
  const auto in = as_image(log_sigma, width, height);
  for (std::size_t i = 0; i < in.data.size(); ++i) {
    if (!std::isfinite(in.data[i])) continue;
    const rgb c = sedloss::io::inferno_color((in.data[i] - lo) / (hi - lo));
    std::copy(c.begin(), c.end(), map.data.begin() + static_cast<std::ptrdiff_t>(i * 3));
  }
  sedloss::io::write_png8(path, with_colour_bar(map, sedloss::io::inferno_color,
                                                number(std::exp(lo)), number(std::exp(hi))));
}

void write_confidence_png(const std::string& path, const std::vector<float>& confidence, int width,
                          int height) {
  auto doubt = as_image(confidence, width, height);
  for (float& v : doubt.data) v = 1.0f - v;
  const std::vector<double> range = quantiles(doubt.data, {0.01, 0.99});
  const double lo = range[0], hi = range[1] > range[0] ? range[1] : range[0] + 1e-6;
  rgb_image map;
  map.width = width;
  map.height = height;
  map.channels = 3;
  map.data.assign(static_cast<std::size_t>(width) * height * 3, 0);
  for (std::size_t i = 0; i < doubt.data.size(); ++i) {
    if (!std::isfinite(doubt.data[i])) continue;
    const rgb c = sedloss::io::inferno_color((doubt.data[i] - lo) / (hi - lo));
    std::copy(c.begin(), c.end(), map.data.begin() + static_cast<std::ptrdiff_t>(i * 3));
  }
  sedloss::io::write_png8(path,
                          with_colour_bar(map, sedloss::io::inferno_color, number(lo), number(hi)));
}

}  // namespace sednet
