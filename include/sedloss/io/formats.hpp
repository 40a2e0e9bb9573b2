#pragma once
/// \file formats.hpp
/// Readers and writers of the disparity / depth / image formats of the stereo datasets.
/// Compiled library `sedloss::io` (libpng inside one translation unit).
///
/// Every reader throws sedloss::io_error with a message that starts with the file's path and
/// says what is wrong (cannot open, bad magic, truncated, unsupported type, absurd size, ...).
/// Declared sizes are bounded (image.hpp: max_image_side, max_image_pixels, max_image_values;
/// docs/limits.md) and, for PFM and NPY, checked against the file size, before any allocation.
/// Every writer replaces its file atomically (write_file_atomically).

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "sedloss/error.hpp"
#include "sedloss/io/atomic_write.hpp"
#include "sedloss/io/image.hpp"

namespace sedloss::io {

/// A size the caller knows a file must have (width 0: none), e.g. a prediction's from its ground
/// truth. The disparity readers compare the header's declared size with it before decoding or
/// allocating, so that a file of the wrong size costs nothing; the io_error names the file, the
/// declared and the expected size, and `source`.
struct expected_size {
  int width = 0, height = 0;
  std::string source;  ///< what the size is that of, e.g. "the ground truth gt.png"
};

// --------------------------------------------------------------------------------------- PFM
/// Portable float map: "PF" (3 channels) or "Pf" (1 channel), "W H", then a scale whose sign
/// gives the byte order (negative = little endian); float32 rows stored bottom-up.
/// Returned top row first. Non-finite values (e.g. inf for "no ground truth") are kept.
/// The header is read as Python's readline-based readers read it: three lines ("PF" or "Pf",
/// "W H", the scale), each ending in '\n' (a '\r' before it is whitespace, so "\r\n" endings are
/// accepted), split at whitespace; the data starts right after the third '\n'.
image<float> read_pfm(const std::string& path, const expected_size& expected = {});
/// Writes 1 or 3 channels; scale −1 (little endian) or +1 (big endian).
void write_pfm(const std::string& path, const image<float>& img, bool little_endian = true);

// --------------------------------------------------------------------------------------- PNG
/// KITTI 2012/2015 and DrivingStereo: 16-bit grayscale PNG, disparity = value / 256,
/// 0 = no ground truth (stays 0, which the validity rule 0 < gt rejects).
image<float> read_kitti_disparity(const std::string& path, const expected_size& expected = {});
/// Inverse of read_kitti_disparity: round(d·256) clamped to [1, 65535] for d > 0; 0 for d ≤ 0,
/// NaN or inf (no ground truth).
void write_kitti_disparity(const std::string& path, const image<float>& disp);

/// Virtual KITTI 2 depth: 16-bit grayscale PNG in cm; disparity = f·B / depth with
/// f = 725.0087 px and B = 53.2725 cm; depth 0 → 0 (invalid).
image<float> read_vkitti2_disparity(const std::string& path, const expected_size& expected = {});
inline constexpr double vkitti2_focal_px = 725.0087;
inline constexpr double vkitti2_baseline_cm = 53.2725;

/// Raw 16-bit grayscale PNG values (as stored).
image<std::uint16_t> read_png16(const std::string& path, const expected_size& expected = {});
/// Writes a 16-bit grayscale PNG (channels must be 1).
void write_png16(const std::string& path, const image<std::uint16_t>& img);

/// 8-bit PNG: gray, gray+alpha, RGB or RGBA (palette and < 8-bit expanded, 16-bit scaled to 8).
image<std::uint8_t> read_png8(const std::string& path);
/// Writes 1 (gray), 2 (gray+alpha), 3 (RGB) or 4 (RGBA) channels.
void write_png8(const std::string& path, const image<std::uint8_t>& img);

/// Divisors of read_png_scalar: a 16-bit value v reads as v / scale16, an 8-bit one as
/// v / scale8. Defaults: 16-bit as KITTI stores disparities (v / 256), 8-bit as a [0, 1] map
/// (v / 255, e.g. a confidence).
struct png_scalar_scale {
  double scale16 = 256.0;
  double scale8 = 255.0;
};
/// A one-channel gray PNG of 8 or 16 bits (1, 2, 4 bits expanded to 8) as values / scale; the
/// size is checked against `expected` from the header. Colour or alpha PNGs are refused.
image<float> read_png_scalar(const std::string& path, const png_scalar_scale& scale = {},
                             const expected_size& expected = {});

// --------------------------------------------------------------------------------------- NPY
/// Element types NPY files may hold (read); all are converted to double in npy_array.
enum class npy_dtype {
  float32,
  float64,
  uint8,
  int8,
  uint16,
  int16,
  uint32,
  int32,
  uint64,
  int64,
  boolean,
  float16  ///< '<f2' (IEEE binary16), e.g. a half-precision network's output
};

/// An n-dimensional NPY array in C order (a Fortran-order file is transposed on reading).
struct npy_array {
  std::vector<std::size_t> shape;
  npy_dtype dtype = npy_dtype::float64;  ///< the type stored in the file
  std::vector<double> data;              ///< C order, converted to double
};
/// NPY format versions 1.0, 2.0 and 3.0; little- and big-endian numbers.
npy_array read_npy(const std::string& path);
/// An image from an NPY array of shape (H, W), (H, W, C) or (1, H, W) (leading 1s dropped); the
/// shape is checked (limits, `expected`) before any value is converted.
image<float> read_npy_image(const std::string& path, const expected_size& expected = {});
/// float32 little-endian, shape (H, W) when channels == 1, else (H, W, C); format version 1.0.
void write_npy(const std::string& path, const image<float>& img);

// ------------------------------------------------------------------------------ any disparity
/// `png8`: an 8-bit gray PNG, disparity = value / scale (Middlebury's 2001–2006 ground truths;
/// 0 = no ground truth); read_disparity's `png8_scale` gives the scale.
enum class disparity_format { automatic, kitti, pfm, vkitti2, npy, png8 };
/// "auto", "kitti", "pfm", "vkitti2", "npy", "png8" → format. \throws sedloss::invalid_argument.
disparity_format parse_disparity_format(const std::string& name);
/// Reads a one-channel disparity (or σ) map. `automatic` picks by extension: .pfm, .npy, and
/// .png as KITTI — except a file named depth_*.png (Virtual KITTI 2's naming), read as vkitti2.
/// \throws sedloss::io_error also for more than one channel, or a size other than `expected`.
image<float> read_disparity(const std::string& path,
                            disparity_format format = disparity_format::automatic,
                            const expected_size& expected = {}, double png8_scale = 1.0);

}  // namespace sedloss::io
