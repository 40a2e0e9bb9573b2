#include "synthetic.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <sedloss/error.hpp>

namespace sednet {
namespace {

/// Uniform in [0, 1) from the top 53 bits (portable, unlike std::uniform_real_distribution).
double unit(std::uint64_t bits) { return static_cast<double>(bits >> 11) * 0x1.0p-53; }

class random_source {
 public:
  explicit random_source(std::uint64_t seed) : engine_(seed) {}
  double uniform(double lo, double hi) { return lo + (hi - lo) * unit(engine_()); }
  int integer(int lo, int hi) {  // inclusive
    return lo + static_cast<int>(unit(engine_()) * (hi - lo + 1));
  }
  std::uint64_t bits() { return engine_(); }

 private:
  std::mt19937_64 engine_;
};

enum class shape { everywhere, ellipse, rectangle };

struct layer {
  shape kind = shape::everywhere;
  double cx = 0, cy = 0, rx = 0, ry = 0;  // centre and half-extents (left-image pixels)
  double a = 0, b = 0, c = 0;             // d(x, y) = a + b x + c y
  std::array<double, 3> colour{};         // base colour
  std::array<double, 3> colour2{};        // second colour mixed in by a coarse noise
  double cell = 1.5;                      // random-dot cell size
  std::uint64_t texture_seed = 0;

  bool covers(double x, double y) const {
    const double u = (x - cx) / rx, v = (y - cy) / ry;
    switch (kind) {
      case shape::everywhere:
        return true;
      case shape::ellipse:
        return u * u + v * v <= 1.0;
      case shape::rectangle:
        return std::abs(u) <= 1.0 && std::abs(v) <= 1.0;
    }
    return false;
  }
  double disparity(double x, double y) const { return a + b * x + c * y; }
};

/// Value noise: i.i.d. lattice values in [0, 1) every `cell` pixels, bilinearly interpolated,
/// so the texture is a continuous function of the surface coordinate.
double value_noise(std::uint64_t seed, double x, double y, double cell) {
  const double gx = x / cell, gy = y / cell;
  const double fx = std::floor(gx), fy = std::floor(gy);
  const double tx = gx - fx, ty = gy - fy;
  const auto ix = static_cast<std::int64_t>(fx), iy = static_cast<std::int64_t>(fy);
  auto lattice = [&](std::int64_t i, std::int64_t j) {
    return unit(mix(seed ^ mix(static_cast<std::uint64_t>(i) * 0x100000001b3ULL +
                               mix(static_cast<std::uint64_t>(j)))));
  };
  const double v00 = lattice(ix, iy), v10 = lattice(ix + 1, iy);
  const double v01 = lattice(ix, iy + 1), v11 = lattice(ix + 1, iy + 1);
  return (1 - ty) * ((1 - tx) * v00 + tx * v10) + ty * ((1 - tx) * v01 + tx * v11);
}

std::array<double, 3> texture(const layer& l, double x, double y) {
  const double fine = value_noise(l.texture_seed, x, y, l.cell);
  const double coarse = value_noise(l.texture_seed ^ 0x5bd1e995ULL, x, y, 8.0 * l.cell);
  std::array<double, 3> rgb{};
  for (int k = 0; k < 3; ++k) {
    const double base = (1 - coarse) * l.colour[k] + coarse * l.colour2[k];
    rgb[k] = std::clamp(base * (0.25 + 0.75 * fine), 0.0, 1.0);
  }
  return rgb;
}

std::vector<layer> make_scene(const synthetic_options& o, random_source& rng) {
  const double w = o.width, h = o.height, m = o.max_disp;
  auto random_colour = [&] {
    return std::array<double, 3>{rng.uniform(0.2, 1.0), rng.uniform(0.2, 1.0),
                                 rng.uniform(0.2, 1.0)};
  };
  // A plane through (cx, cy) with disparity `centre` whose disparity changes by at most
  // `spread` over the image (so the bounds in synthetic_options hold everywhere).
  auto plane = [&](layer& l, double centre, double spread) {
    l.b = rng.uniform(-spread, spread) / w;
    l.c = rng.uniform(-spread, spread) / h;
    l.a = centre - l.b * l.cx - l.c * l.cy;
  };
  std::vector<layer> layers;
  layer background;
  background.cx = w / 2;
  background.cy = h / 2;
  plane(background, rng.uniform(0.15, 0.40) * m, 0.10 * m);
  layers.push_back(background);

  const int objects = rng.integer(o.min_objects, o.max_objects);
  for (int i = 0; i < objects; ++i) {
    layer l;
    l.kind = rng.uniform(0, 1) < 0.5 ? shape::ellipse : shape::rectangle;
    l.cx = rng.uniform(0, w);
    l.cy = rng.uniform(0, h);
    l.rx = rng.uniform(0.06, 0.25) * w;
    l.ry = rng.uniform(0.08, 0.35) * h;
    // Disparity measured from the layer's own centre; the slope bound keeps it in range
    // over the whole image, not only inside the shape.
    const double centre = rng.uniform(0.35, 0.85) * m;
    l.b = rng.uniform(-0.03, 0.03) * m / w;
    l.c = rng.uniform(-0.03, 0.03) * m / h;
    l.a = centre - l.b * l.cx - l.c * l.cy;
    layers.push_back(l);
  }
  for (auto& l : layers) {
    l.colour = random_colour();
    l.colour2 = random_colour();
    l.cell = o.dot_size * rng.uniform(0.8, 1.6);
    l.texture_seed = rng.bits();
  }
  return layers;
}

/// Index of the visible (largest-disparity) layer at left-image point (x, y).
int visible_in_left(const std::vector<layer>& layers, double x, double y) {
  int best = 0;
  double best_d = -1e300;
  for (std::size_t i = 0; i < layers.size(); ++i) {
    if (!layers[i].covers(x, y)) continue;
    const double d = layers[i].disparity(x, y);
    if (d > best_d) {
      best_d = d;
      best = static_cast<int>(i);
    }
  }
  return best;
}

/// Visible layer at right-image point (xr, y), and the left-image x of that surface point.
/// A layer's point with left coordinate x lands at xr = x − d(x, y) = x(1 − b) − a − c·y.
int visible_in_right(const std::vector<layer>& layers, double xr, double y, double* x_left) {
  int best = 0;
  double best_d = -1e300, best_x = xr;
  for (std::size_t i = 0; i < layers.size(); ++i) {
    const layer& l = layers[i];
    const double x = (xr + l.a + l.c * y) / (1.0 - l.b);
    if (!l.covers(x, y)) continue;
    const double d = l.disparity(x, y);
    if (d > best_d) {
      best_d = d;
      best = static_cast<int>(i);
      best_x = x;
    }
  }
  *x_left = best_x;
  return best;
}

}  // namespace

synthetic_pair make_synthetic_pair(const synthetic_options& options, std::uint64_t seed,
                                   std::uint64_t index) {
  SEDLOSS_CHECK(options.width >= 8 && options.height >= 8,
                "make_synthetic_pair: size " << options.width << "x" << options.height
                                             << " is too small (need at least 8x8)");
  SEDLOSS_CHECK(options.max_disp > 1.0,
                "make_synthetic_pair: max_disp = " << options.max_disp << " must be > 1");
  SEDLOSS_CHECK(options.dot_size > 0.0,
                "make_synthetic_pair: dot_size = " << options.dot_size << " must be > 0");
  SEDLOSS_CHECK(options.min_objects >= 0 && options.min_objects <= options.max_objects,
                "make_synthetic_pair: min_objects = " << options.min_objects
                                                      << " must be in [0, max_objects = "
                                                      << options.max_objects << "]");
  random_source rng(mix(mix(seed) ^ (index * 0xd6e8feb86659fd93ULL)));
  const std::vector<layer> layers = make_scene(options, rng);

  synthetic_pair p;
  p.width = options.width;
  p.height = options.height;
  const std::size_t n = static_cast<std::size_t>(p.width) * p.height;
  p.left.resize(3 * n);
  p.right.resize(3 * n);
  p.disparity.resize(n);
  p.non_occluded.resize(n);
  for (int y = 0; y < p.height; ++y) {
    for (int x = 0; x < p.width; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * p.width + x;
      // Left view.
      const int l = visible_in_left(layers, x, y);
      const double d = layers[l].disparity(x, y);
      p.disparity[i] = static_cast<float>(d);
      const auto left_rgb = texture(layers[l], x, y);
      // Right view at the same pixel.
      double xl = 0;
      const int r = visible_in_right(layers, x, y, &xl);
      const auto right_rgb = texture(layers[r], xl, y);
      for (int k = 0; k < 3; ++k) {
        p.left[3 * i + k] = static_cast<float>(left_rgb[k]);
        p.right[3 * i + k] = static_cast<float>(right_rgb[k]);
      }
      // Occlusion: the left pixel's surface point must be the visible one in the right view,
      // and inside the right image.
      const double xr = x - d;
      double unused = 0;
      p.non_occluded[i] = xr >= 0.0 && visible_in_right(layers, xr, y, &unused) == l ? 1 : 0;
    }
  }
  return p;
}

}  // namespace sednet
