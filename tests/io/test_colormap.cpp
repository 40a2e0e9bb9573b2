// Colour maps (header-only, std-only).
#include <doctest/doctest.h>

#include <cmath>

#include "sedloss/io/colormap.hpp"

using namespace sedloss::io;

TEST_CASE("KITTI error colours: bands of min(ε/3, (ε/gt)/0.05)") {
  // gt 100: ε = 0.1 -> min(0.033, 0.02) = 0.02 < 1/16: dark blue
  const image<float> gt{4, 1, 1, {100, 100, 100, 0}};
  const image<float> disp{4, 1, 1, {100.1f, 103.5f, 160, 50}};
  const image<std::uint8_t> e = colorize_error(disp, gt);
  CHECK(e.channels == 3);
  CHECK((rgb{e.data[0], e.data[1], e.data[2]}) == rgb{49, 54, 149});
  // ε = 3.5: min(1.17, 0.7) = 0.7 -> band [0.5, 1): light blue-white
  CHECK((rgb{e.data[3], e.data[4], e.data[5]}) == rgb{224, 243, 248});
  // ε = 60: min(20, 12) = 12 -> band [8, 16)
  CHECK((rgb{e.data[6], e.data[7], e.data[8]}) == rgb{215, 48, 39});
  CHECK((rgb{e.data[9], e.data[10], e.data[11]}) == rgb{0, 0, 0});  // no ground truth: black
  CHECK(error_color(1e9) == rgb{165, 0, 38});
}

TEST_CASE("disparity and uncertainty colour maps: ends, monotone brightness, invalid black") {
  CHECK(disparity_color(0.0) == rgb{0, 0, 0});
  CHECK(disparity_color(1.0) == rgb{255, 255, 255});
  CHECK(inferno_color(0.0) == rgb{0, 0, 4});
  CHECK(inferno_color(1.0) == rgb{252, 255, 164});
  double last = -1.0;
  for (int i = 0; i <= 100; ++i) {
    const rgb c = inferno_color(i / 100.0);
    const double luma = 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
    CHECK(luma >= last - 1.0);  // perceptual ramp: brightness never drops
    last = luma;
  }
  const image<float> d{3, 1, 1, {0.0f, NAN, 96.0f}};
  const image<std::uint8_t> c = colorize_disparity(d, 192.0);
  CHECK(c.data[0] == 0);
  CHECK(c.data[3] == 0);
  CHECK((rgb{c.data[6], c.data[7], c.data[8]}) == disparity_color(0.5));
  CHECK_THROWS_AS(colorize_disparity(image<float>{1, 1, 3, {1, 2, 3}}), sedloss::invalid_argument);
  const image<std::uint8_t> u = colorize_uncertainty(image<float>{2, 1, 1, {0.0f, 2.0f}}, 2.0);
  CHECK((rgb{u.data[3], u.data[4], u.data[5]}) == inferno_color(1.0));
}
