#pragma once
/// \file synthetic.hpp
/// Procedural stereo pairs with exact dense disparity: the `synthetic` dataset, which needs no
/// download. Torch-free (plain C++), so it compiles fast and can be tested on its own.
///
/// A scene is a stack of planar layers seen by a rectified camera pair: a slanted background
/// plane that covers the whole view and a few closer objects (ellipses and rectangles, each a
/// slanted plane of its own). A layer's disparity is `d(x, y) = a + b·x + c·y` in left-image
/// pixel coordinates, and its texture (random-dot value noise in colour) is attached to the
/// surface, parametrised by the left-image coordinate. A left pixel (x, y) on a layer appears
/// in the right image at (x − d, y); each view shows, per pixel, the covering layer with the
/// largest disparity (the closest). Hence the left image, the right image and the disparity are
/// exactly consistent, including occlusions, which are reported as a mask.

#include <cstdint>
#include <vector>

namespace sednet {

/// splitmix64: a well-mixed 64-bit hash, used to derive seeds (data order, crops, textures).
inline std::uint64_t mix(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

/// Scene parameters. All disparities lie in (0.05·max_disp, 0.92·max_disp).
struct synthetic_options {
  int width = 128;         ///< image width in pixels (any size ≥ 8)
  int height = 64;         ///< image height in pixels (any size ≥ 8)
  double max_disp = 32.0;  ///< the largest disparity a scene may contain is below this
  int min_objects = 2;     ///< number of foreground objects, drawn uniformly in [min, max]
  int max_objects = 6;
  double dot_size = 1.5;  ///< cell size of the random-dot texture in pixels (> 0)
};

/// One rendered stereo pair. Images are RGB, height × width × 3 row-major (HWC), in [0, 1].
struct synthetic_pair {
  int width = 0;
  int height = 0;
  std::vector<float> left;       ///< H·W·3
  std::vector<float> right;      ///< H·W·3
  std::vector<float> disparity;  ///< H·W, exact left-view disparity, every pixel > 0
  std::vector<std::uint8_t>
      non_occluded;  ///< H·W, 1 where the left pixel is visible in the right view
};

/// Renders pair number `index` of the stream selected by `seed`. Deterministic: the same
/// (options, seed, index) gives bit-identical output on every run and thread count (the
/// random numbers come from std::mt19937_64, whose sequence the C++ standard fixes, mapped to
/// [0, 1) by this file, not by an implementation-defined distribution).
/// \throws sedloss::invalid_argument for sizes < 8, max_disp ≤ 1, dot_size ≤ 0 or
///         min_objects > max_objects.
synthetic_pair make_synthetic_pair(const synthetic_options& options, std::uint64_t seed,
                                   std::uint64_t index);

}  // namespace sednet
