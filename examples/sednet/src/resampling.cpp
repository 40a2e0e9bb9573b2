#include "resampling.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <sedloss/error.hpp>
#include <vector>

namespace sednet {
namespace {

/// One axis of PIL's antialiased bilinear resampling: for output i the input centre is
/// (i + 0.5)·scale and the triangle filter spans max(scale, 1) input pixels each side.
struct axis_weights {
  std::vector<int> first;
  std::vector<std::vector<float>> weights;
};

axis_weights bilinear_axis(int in_size, int out_size) {
  const double scale = static_cast<double>(in_size) / out_size;
  const double support = std::max(scale, 1.0);
  axis_weights a;
  a.first.resize(out_size);
  a.weights.resize(out_size);
  for (int i = 0; i < out_size; ++i) {
    const double centre = (i + 0.5) * scale;
    const int lo = std::max(0, static_cast<int>(std::floor(centre - support)));
    const int hi = std::min(in_size, static_cast<int>(std::ceil(centre + support)));
    double total = 0;
    std::vector<float> w;
    for (int j = lo; j < hi; ++j) {
      const double t = std::abs((j + 0.5 - centre) / support);
      const double v = t < 1.0 ? 1.0 - t : 0.0;
      w.push_back(static_cast<float>(v));
      total += v;
    }
    for (auto& v : w) v = static_cast<float>(v / total);
    a.first[i] = lo;
    a.weights[i] = std::move(w);
  }
  return a;
}

/// Cubic B-spline coefficients of a signal (in place), mirror boundary (Unser's recursive
/// filter, pole z = √3 − 2, gain 6).
void cubic_spline_coefficients(std::vector<double>& c) {
  const std::size_t n = c.size();
  if (n < 2) return;
  const double z = std::sqrt(3.0) - 2.0;
  for (auto& v : c) v *= 6.0;
  // causal initialisation for the mirror-symmetric extension d c b | a b c d:
  // c+(0) = (x0 + z^(n-1) x(n-1) + sum_{k=1}^{n-2} (z^k + z^(2n-2-k)) x(k)) / (1 - z^(2n-2))
  const double z2n = std::pow(z, static_cast<double>(2 * n - 2));
  double sum = c[0] + std::pow(z, static_cast<double>(n - 1)) * c[n - 1];
  for (std::size_t k = 1; k + 1 < n; ++k)
    sum += (std::pow(z, static_cast<double>(k)) + std::pow(z, static_cast<double>(2 * n - 2 - k))) *
           c[k];
  c[0] = sum / (1.0 - z2n);
  for (std::size_t k = 1; k < n; ++k) c[k] += z * c[k - 1];
  c[n - 1] = (z / (z * z - 1.0)) * (c[n - 1] + z * c[n - 2]);
  for (std::size_t k = n - 1; k-- > 0;) c[k] = z * (c[k + 1] - c[k]);
}

/// Mirror index (d c b | a b c d) into [0, n).
int mirror_index(int i, int n) {
  if (n == 1) return 0;
  const int period = 2 * n - 2;
  i %= period;
  if (i < 0) i += period;
  return i < n ? i : period - i;
}

/// Cubic B-spline weights for the 4 coefficients floor(x)−1 .. floor(x)+2.
void cubic_bspline_weights(double t, double w[4]) {
  const double s = 1.0 - t;
  w[0] = s * s * s / 6.0;
  w[1] = (4.0 - 6.0 * t * t + 3.0 * t * t * t) / 6.0;
  w[2] = (4.0 - 6.0 * s * s + 3.0 * s * s * s) / 6.0;
  w[3] = t * t * t / 6.0;
}

/// Resamples one line of spline coefficients at out_size corner-aligned points.
std::vector<double> sample_spline(const std::vector<double>& coeff, int out_size) {
  const int n = static_cast<int>(coeff.size());
  std::vector<double> out(out_size);
  const double step = out_size > 1 ? static_cast<double>(n - 1) / (out_size - 1) : 0.0;
  for (int i = 0; i < out_size; ++i) {
    const double x = i * step;
    const int k = static_cast<int>(std::floor(x));
    double w[4];
    cubic_bspline_weights(x - k, w);
    double v = 0;
    for (int j = 0; j < 4; ++j) v += w[j] * coeff[mirror_index(k - 1 + j, n)];
    out[i] = v;
  }
  return out;
}

}  // namespace

float_image resize_bilinear(const float_image& image, int width, int height) {
  SEDLOSS_CHECK(width > 0 && height > 0 && image.width > 0 && image.height > 0,
                "resize_bilinear: cannot resize " << image.width << "x" << image.height << " to "
                                                  << width << "x" << height);
  const int c = image.channels;
  const axis_weights ax = bilinear_axis(image.width, width);
  const axis_weights ay = bilinear_axis(image.height, height);
  // horizontal pass
  float_image tmp{width, image.height, c,
                  std::vector<float>(static_cast<std::size_t>(width) * image.height * c)};
  for (int y = 0; y < image.height; ++y)
    for (int x = 0; x < width; ++x)
      for (int k = 0; k < c; ++k) {
        float v = 0;
        for (std::size_t j = 0; j < ax.weights[x].size(); ++j)
          v += ax.weights[x][j] * image.at(y, ax.first[x] + static_cast<int>(j), k);
        tmp.at(y, x, k) = v;
      }
  float_image out{width, height, c,
                  std::vector<float>(static_cast<std::size_t>(width) * height * c)};
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x)
      for (int k = 0; k < c; ++k) {
        float v = 0;
        for (std::size_t j = 0; j < ay.weights[y].size(); ++j)
          v += ay.weights[y][j] * tmp.at(ay.first[y] + static_cast<int>(j), x, k);
        out.at(y, x, k) = v;
      }
  return out;
}

float_image zoom_cubic_spline(const float_image& image, double zoom) {
  SEDLOSS_CHECK(image.channels == 1,
                "zoom_cubic_spline: image has " << image.channels << " channels, expected 1");
  SEDLOSS_CHECK(zoom > 0, "zoom_cubic_spline: zoom = " << zoom << " must be > 0");
  const int w2 = std::max(1, static_cast<int>(std::lround(image.width * zoom)));
  const int h2 = std::max(1, static_cast<int>(std::lround(image.height * zoom)));
  // Separable: filter + sample the rows, then the columns of the result.
  std::vector<std::vector<double>> rows(image.height);
  for (int y = 0; y < image.height; ++y) {
    std::vector<double> line(image.width);
    for (int x = 0; x < image.width; ++x) line[x] = image.at(y, x);
    cubic_spline_coefficients(line);
    rows[y] = sample_spline(line, w2);
  }
  float_image out{w2, h2, 1, std::vector<float>(static_cast<std::size_t>(w2) * h2)};
  for (int x = 0; x < w2; ++x) {
    std::vector<double> column(image.height);
    for (int y = 0; y < image.height; ++y) column[y] = rows[y][x];
    cubic_spline_coefficients(column);
    const auto sampled = sample_spline(column, h2);
    for (int y = 0; y < h2; ++y) out.at(y, x) = static_cast<float>(sampled[y]);
  }
  return out;
}

}  // namespace sednet
