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
    return data[(static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
                 static_cast<std::size_t>(x)) *
                    static_cast<std::size_t>(channels) +
                static_cast<std::size_t>(c)];
  }
  const T& at(int x, int y, int c = 0) const {
    return data[(static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
                 static_cast<std::size_t>(x)) *
                    static_cast<std::size_t>(channels) +
                static_cast<std::size_t>(c)];
  }
};

/// Limits of every reader, checked on the header's declared size before anything is allocated
/// or decoded (docs/limits.md): a corrupt or hostile header, or a small PNG declaring a huge
/// image, can never make them allocate gigabytes. The largest stereo datasets hold ≈ 12 Mpx
/// images (4112 × 3008); the limits leave a wide margin.
inline constexpr int max_image_side = 1 << 15;                         ///< 32768 per side
inline constexpr std::size_t max_image_pixels = std::size_t{1} << 26;  ///< 64 Mi px (8192²)
inline constexpr std::size_t max_image_values = std::size_t{1} << 28;  ///< w·h·c: 1 GiB of float

}  // namespace sedloss::io
