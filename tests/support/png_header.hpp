#pragma once
// PNG files whose header declares another size than their data: what a corrupt or hostile file
// looks like to a reader that trusts the header.

#include <cstddef>
#include <cstdint>
#include <vector>

namespace png_header {

/// CRC-32 (ISO 3309, as the PNG chunks use it) of bytes [begin, end).
inline std::uint32_t crc32(const std::uint8_t* begin, const std::uint8_t* end) {
  std::uint32_t crc = 0xffffffffu;
  for (const std::uint8_t* p = begin; p != end; ++p) {
    crc ^= *p;
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xedb88320u & (0u - (crc & 1u)));
  }
  return crc ^ 0xffffffffu;
}

/// `png` (a whole file: the signature, then IHDR first) with the IHDR's width and height set
/// and its CRC recomputed; the image data is left as it was.
inline std::vector<std::uint8_t> with_declared_size(std::vector<std::uint8_t> png,
                                                    std::uint32_t width, std::uint32_t height) {
  const auto put = [&](std::size_t at, std::uint32_t v) {
    for (int k = 0; k < 4; ++k)
      png[at + static_cast<std::size_t>(k)] = static_cast<std::uint8_t>(v >> (24 - 8 * k));
  };
  // 8 signature bytes, then IHDR: length (4), type (4), width (4), height (4), 5 more, CRC (4)
  put(16, width);
  put(20, height);
  put(29, crc32(png.data() + 12, png.data() + 29));
  return png;
}

}  // namespace png_header
