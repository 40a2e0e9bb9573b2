#pragma once
/// \file image.hpp
/// The in-memory image of sedloss::io: row-major, interleaved channels (HWC), top row first.

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace sedloss::io {

/// A width × height image with `channels` interleaved values per pixel, top row first:
/// value (x, y, c) is data[(y·width + x)·channels + c].
template <class T>
struct image {
  int width = 0, height = 0, channels = 1;
  std::vector<T> data;

  std::size_t pixel_count() const noexcept {
    return static_cast<std::size_t>(width) * static_cast<std::size_t>(height);
  }
  T& at(int x, int y, int c = 0) {
    return data[(static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x)) *
                    static_cast<std::size_t>(channels) + static_cast<std::size_t>(c)];
  }
  const T& at(int x, int y, int c = 0) const {
    return data[(static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x)) *
                    static_cast<std::size_t>(channels) + static_cast<std::size_t>(c)];
  }
};

/// Readers refuse images larger than this many values (width · height · channels) before
/// allocating anything, and any side longer than max_image_side: a corrupt header can never
/// make them allocate gigabytes.
inline constexpr std::size_t max_image_values = std::size_t{1} << 28;  // 256 Mi values (1 GiB of float)
inline constexpr int max_image_side = 1 << 16;

}  // namespace sedloss::io
