// The synthetic stereo generator: determinism, valid disparities, and geometric consistency
// (the right image warped by the disparity reproduces the left one where nothing is occluded).
#include <doctest/doctest.h>

#include <cmath>
#include <cstdint>
#include <sedloss/error.hpp>
#include <vector>

#include "synthetic.hpp"

using sednet::make_synthetic_pair;
using sednet::synthetic_options;
using sednet::synthetic_pair;

namespace {

/// Mean |left(x, y) − right(x − d − offset, y)| (right linearly interpolated) over the
/// non-occluded pixels whose horizontal neighbours are non-occluded on the same surface
/// (|Δd| < 0.5), so that the linear interpolation stays on one surface.
double warp_error(const synthetic_pair& p, double offset, int* count) {
  double sum = 0;
  int n = 0;
  for (int y = 0; y < p.height; ++y)
    for (int x = 1; x + 1 < p.width; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * p.width + x;
      if (!p.non_occluded[i] || !p.non_occluded[i - 1] || !p.non_occluded[i + 1]) continue;
      if (std::fabs(p.disparity[i - 1] - p.disparity[i]) > 0.5 ||
          std::fabs(p.disparity[i + 1] - p.disparity[i]) > 0.5)
        continue;
      const double xr = x - static_cast<double>(p.disparity[i]) - offset;
      const int x0 = static_cast<int>(std::floor(xr));
      const double t = xr - x0;
      if (x0 < 0 || x0 + 1 >= p.width) continue;
      for (int c = 0; c < 3; ++c) {
        const std::size_t r0 = (static_cast<std::size_t>(y) * p.width + x0) * 3 + c;
        const double right = (1 - t) * p.right[r0] + t * p.right[r0 + 3];
        sum += std::fabs(right - p.left[3 * i + c]);
      }
      ++n;
    }
  *count = n;
  return n > 0 ? sum / (3.0 * n) : 0.0;
}

/// 128×64 scenes with disparities below 32, spelled out because the checks use these numbers.
synthetic_options scene_128x64() {
  synthetic_options o;
  o.width = 128;
  o.height = 64;
  o.max_disp = 32;
  return o;
}

}  // namespace

TEST_CASE("synthetic pairs are deterministic by (seed, index) and differ otherwise") {
  synthetic_options o;
  o.width = 64;
  o.height = 32;
  const auto a = make_synthetic_pair(o, 5, 3);
  const auto b = make_synthetic_pair(o, 5, 3);
  CHECK(a.left == b.left);
  CHECK(a.right == b.right);
  CHECK(a.disparity == b.disparity);
  CHECK(a.non_occluded == b.non_occluded);
  CHECK(make_synthetic_pair(o, 5, 4).disparity != a.disparity);
  CHECK(make_synthetic_pair(o, 6, 3).disparity != a.disparity);
}

TEST_CASE("synthetic disparities are dense, in (0, max_disp), with occlusions") {
  const synthetic_options o = scene_128x64();
  for (std::uint64_t index = 0; index < 6; ++index) {
    const auto p = make_synthetic_pair(o, 11, index);
    REQUIRE(p.disparity.size() == static_cast<std::size_t>(128 * 64));
    REQUIRE(p.left.size() == 3 * p.disparity.size());
    int occluded = 0;
    for (std::size_t i = 0; i < p.disparity.size(); ++i) {
      CHECK(p.disparity[i] > 0.0f);
      CHECK(p.disparity[i] < 32.0f);
      occluded += p.non_occluded[i] == 0;
    }
    for (float v : p.left) CHECK((v >= 0.0f && v <= 1.0f));
    // Every scene has a band on the left that the right camera cannot see, and object edges.
    CHECK(occluded > 0);
    CHECK(occluded < static_cast<int>(p.disparity.size()) / 2);
  }
}

TEST_CASE("warping the right image by the exact disparity reproduces the left image") {
  const synthetic_options o = scene_128x64();
  for (std::uint64_t index = 0; index < 4; ++index) {
    const auto p = make_synthetic_pair(o, 21, index);
    int n = 0, n_off = 0;
    const double exact = warp_error(p, 0.0, &n);
    const double off_by_one = warp_error(p, 1.0, &n_off);
    CAPTURE(index);
    REQUIRE(n > 2000);
    // The residual is the linear interpolation of a texture with ~1.5 px dots; one pixel of
    // disparity error costs ten times more.
    CHECK(exact < 0.012);
    CHECK(off_by_one > 5 * exact);
  }
}

TEST_CASE("synthetic pairs of any size; bad options are rejected") {
  synthetic_options o;
  o.width = 97;
  o.height = 33;
  const auto p = make_synthetic_pair(o, 1, 0);
  CHECK(p.width == 97);
  CHECK(p.height == 33);
  CHECK(p.disparity.size() == static_cast<std::size_t>(97 * 33));
  o.width = 4;
  CHECK_THROWS_AS(make_synthetic_pair(o, 1, 0), sedloss::invalid_argument);
  o.width = 64;
  o.max_disp = 0.5;
  CHECK_THROWS_AS(make_synthetic_pair(o, 1, 0), sedloss::invalid_argument);
  o.max_disp = 32;
  o.min_objects = 5;
  o.max_objects = 2;
  CHECK_THROWS_AS(make_synthetic_pair(o, 1, 0), sedloss::invalid_argument);
}
