// PNG reading and writing with libpng: the only translation unit that includes <png.h>.
// libpng reports errors by longjmp; every call into it happens below a setjmp in this file, the
// message is kept in a plain struct and turned into sedloss::io_error after the png structs are
// destroyed, so no C++ exception ever crosses C frames.
#include <png.h>

#include <cmath>
#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>

#include "file_bytes.hpp"
#include "sedloss/io/formats.hpp"

namespace sedloss::io {
namespace {

struct png_error_state {
  char message[256] = {0};
};

extern "C" void on_png_error(png_structp png, png_const_charp message) {
  auto* state = static_cast<png_error_state*>(png_get_error_ptr(png));
  std::snprintf(state->message, sizeof state->message, "%s", message ? message : "libpng error");
  png_longjmp(png, 1);
}
extern "C" void on_png_warning(png_structp, png_const_charp) {}

/// Writes go to the vector of png_get_io_ptr (the file is written whole afterwards, atomically);
/// a failed allocation becomes a libpng error, so no exception crosses libpng's frames.
extern "C" void on_png_write(png_structp png, png_bytep data, png_size_t length) {
  auto* out = static_cast<std::vector<std::uint8_t>*>(png_get_io_ptr(png));
  try {
    out->insert(out->end(), data, data + length);
  } catch (...) {
    png_error(png, "out of memory");
  }
}
extern "C" void on_png_flush(png_structp) {}

struct file_closer {
  void operator()(std::FILE* f) const noexcept { std::fclose(f); }
};
using file_ptr = std::unique_ptr<std::FILE, file_closer>;

enum class png_direction { read, write };

/// The png and info structs of one read or write, created with this file's error handlers and
/// destroyed however the function is left.
template <png_direction Direction>
struct png_structs {
  png_structp png = nullptr;
  png_infop info = nullptr;
  png_structs(const std::string& path, png_error_state& state) {
    if constexpr (Direction == png_direction::read)
      png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &state, on_png_error, on_png_warning);
    else
      png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &state, on_png_error, on_png_warning);
    if (png) info = png_create_info_struct(png);
    if (!info) {
      destroy();  // the destructor does not run when the constructor throws
      detail::fail(path, "libpng: out of memory");
    }
  }
  png_structs(const png_structs&) = delete;
  png_structs& operator=(const png_structs&) = delete;
  ~png_structs() { destroy(); }
  void destroy() {
    if constexpr (Direction == png_direction::read)
      png_destroy_read_struct(&png, info ? &info : nullptr, nullptr);
    else
      png_destroy_write_struct(&png, info ? &info : nullptr);
  }
};

/// What a reader wants libpng to deliver.
enum class png_target { gray16, any8, gray_any };

/// Reads into `bytes` (row-major, top row first); returns channels and bit depth.
struct png_result {
  int width = 0, height = 0, channels = 0, bit_depth = 0;
  std::vector<std::uint8_t> bytes;
};

png_result read_png_file(const std::string& path, png_target target,
                         const expected_size& expected) {
  file_ptr f(detail::open_for_reading(path));
  png_byte signature[8] = {0};
  if (std::fread(signature, 1, 8, f.get()) != 8 || png_sig_cmp(signature, 0, 8) != 0)
    detail::fail(path, "not a PNG file (bad signature)");
  png_error_state state;
  png_structs<png_direction::read> g(path, state);
  png_result r;
  std::vector<png_bytep> rows;
  // Objects with heap memory live above the setjmp: a longjmp from libpng skips the destructors
  // of anything declared below it.
  std::string problem;  // a check of ours that failed (set before leaving normally)
  std::string found;    // the file's pixel format, for the messages
  if (setjmp(png_jmpbuf(g.png))) {
    detail::fail(path, std::string("corrupt or truncated PNG: ") + state.message);
  }
  // libpng's own size limit off: the header's size is checked below, before libpng allocates
  // rows (png_read_update_info) or decodes anything, with a message that names it.
  png_set_user_limits(g.png, PNG_UINT_31_MAX, PNG_UINT_31_MAX);
  png_set_chunk_malloc_max(g.png, 64u << 20);
  png_init_io(g.png, f.get());
  png_set_sig_bytes(g.png, 8);
  png_read_info(g.png, g.info);
  const png_uint_32 width = png_get_image_width(g.png, g.info);
  const png_uint_32 height = png_get_image_height(g.png, g.info);
  detail::checked_value_count(path, width, height, 1);
  detail::check_expected_size(path, width, height, expected);
  const int color = png_get_color_type(g.png, g.info);
  const int depth = png_get_bit_depth(g.png, g.info);
  found = std::to_string(depth) + "-bit " +
          (color == PNG_COLOR_TYPE_GRAY      ? "gray"
           : color == PNG_COLOR_TYPE_RGB     ? "RGB"
           : color == PNG_COLOR_TYPE_PALETTE ? "palette"
                                             : "gray/RGB with alpha");
  if (target == png_target::gray16) {
    if (color != PNG_COLOR_TYPE_GRAY || depth != 16) {
      problem = "expected a 16-bit grayscale PNG, found " + found;
      if (color == PNG_COLOR_TYPE_GRAY && depth == 8)
        problem +=
            " (an 8-bit disparity PNG, e.g. Middlebury's, is the png8 format: value / scale)";
    } else if (detail::host_is_little_endian()) {
      png_set_swap(g.png);
    }
  } else if (target == png_target::gray_any) {
    if (color != PNG_COLOR_TYPE_GRAY)
      problem = "expected a one-channel gray PNG (8 or 16 bits), found " + found;
    else if (depth < 8)
      png_set_expand_gray_1_2_4_to_8(g.png);
    else if (depth == 16 && detail::host_is_little_endian())
      png_set_swap(g.png);
  } else {
    if (color == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(g.png);
    if (color == PNG_COLOR_TYPE_GRAY && depth < 8) png_set_expand_gray_1_2_4_to_8(g.png);
    if (png_get_valid(g.png, g.info, PNG_INFO_tRNS)) png_set_tRNS_to_alpha(g.png);
    if (depth == 16) png_set_scale_16(g.png);
  }
  if (!problem.empty()) detail::fail(path, problem);
  const int passes = png_set_interlace_handling(g.png);
  (void)passes;
  png_read_update_info(g.png, g.info);
  r.width = static_cast<int>(width);
  r.height = static_cast<int>(height);
  r.channels = png_get_channels(g.png, g.info);
  r.bit_depth = png_get_bit_depth(g.png, g.info);
  const std::size_t values = detail::checked_value_count(path, width, height, r.channels);
  const std::size_t rowbytes = png_get_rowbytes(g.png, g.info);
  const std::size_t bytes_per_value = r.bit_depth == 16 ? 2 : 1;
  if (rowbytes !=
      static_cast<std::size_t>(width) * static_cast<std::size_t>(r.channels) * bytes_per_value)
    detail::fail(path, "unsupported PNG layout after conversion");
  r.bytes.resize(values * bytes_per_value);
  rows.resize(height);
  for (png_uint_32 y = 0; y < height; ++y) rows[y] = r.bytes.data() + y * rowbytes;
  png_read_image(g.png, rows.data());
  png_read_end(g.png, nullptr);
  return r;
}

void write_png_file(const std::string& path, int width, int height, int channels, int bit_depth,
                    const std::uint8_t* data) {
  static const int color_of[5] = {0, PNG_COLOR_TYPE_GRAY, PNG_COLOR_TYPE_GRAY_ALPHA,
                                  PNG_COLOR_TYPE_RGB, PNG_COLOR_TYPE_RGB_ALPHA};
  png_error_state state;
  png_structs<png_direction::write> g(path, state);
  std::vector<std::uint8_t> encoded;  // the whole file, then written atomically
  std::vector<png_bytep> rows(static_cast<std::size_t>(height));
  const std::size_t rowbytes = static_cast<std::size_t>(width) *
                               static_cast<std::size_t>(channels) * (bit_depth == 16 ? 2 : 1);
  for (std::size_t y = 0; y < rows.size(); ++y)
    rows[y] = const_cast<png_bytep>(data + y * rowbytes);
  if (setjmp(png_jmpbuf(g.png)))
    detail::fail(path, std::string("PNG write failed: ") + state.message);
  png_set_write_fn(g.png, &encoded, on_png_write, on_png_flush);
  png_set_IHDR(g.png, g.info, static_cast<png_uint_32>(width), static_cast<png_uint_32>(height),
               bit_depth, color_of[channels], PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  png_write_info(g.png, g.info);
  if (bit_depth == 16 && detail::host_is_little_endian()) png_set_swap(g.png);
  png_write_image(g.png, rows.data());
  png_write_end(g.png, nullptr);
  write_file_atomically(path, encoded.data(), encoded.size());
}

}  // namespace

image<std::uint16_t> read_png16(const std::string& path, const expected_size& expected) {
  png_result r = read_png_file(path, png_target::gray16, expected);
  image<std::uint16_t> img;
  img.width = r.width;
  img.height = r.height;
  img.channels = 1;
  img.data.resize(r.bytes.size() / 2);
  std::memcpy(img.data.data(), r.bytes.data(), r.bytes.size());
  return img;
}

void write_png16(const std::string& path, const image<std::uint16_t>& img) {
  if (img.channels != 1)
    detail::fail(
        path, "16-bit PNG output needs 1 channel, the image has " + std::to_string(img.channels));
  const std::size_t values = detail::checked_value_count(path, img.width, img.height, 1);
  if (img.data.size() != values)
    detail::fail(path, "image data has " + std::to_string(img.data.size()) + " values, expected " +
                           std::to_string(values));
  write_png_file(path, img.width, img.height, 1, 16,
                 reinterpret_cast<const std::uint8_t*>(img.data.data()));
}

image<float> read_png_scalar(const std::string& path, const png_scalar_scale& scale,
                             const expected_size& expected) {
  if (!(scale.scale16 > 0.0) || !(scale.scale8 > 0.0) || !std::isfinite(scale.scale16) ||
      !std::isfinite(scale.scale8))
    detail::fail(path, "PNG value scales must be positive and finite");
  png_result r = read_png_file(path, png_target::gray_any, expected);
  image<float> img{r.width, r.height, 1, {}};
  img.data.resize(static_cast<std::size_t>(r.width) * static_cast<std::size_t>(r.height));
  if (r.bit_depth == 16) {
    for (std::size_t i = 0; i < img.data.size(); ++i) {
      std::uint16_t v;
      std::memcpy(&v, r.bytes.data() + 2 * i, 2);
      img.data[i] = static_cast<float>(v / scale.scale16);
    }
  } else {
    for (std::size_t i = 0; i < img.data.size(); ++i)
      img.data[i] = static_cast<float>(r.bytes[i] / scale.scale8);
  }
  return img;
}

image<std::uint8_t> read_png8(const std::string& path) {
  png_result r = read_png_file(path, png_target::any8, {});
  image<std::uint8_t> img;
  img.width = r.width;
  img.height = r.height;
  img.channels = r.channels;
  img.data = std::move(r.bytes);
  return img;
}

void write_png8(const std::string& path, const image<std::uint8_t>& img) {
  if (img.channels < 1 || img.channels > 4)
    detail::fail(path, "8-bit PNG output needs 1 to 4 channels, the image has " +
                           std::to_string(img.channels));
  const std::size_t values = detail::checked_value_count(path, img.width, img.height, img.channels);
  if (img.data.size() != values)
    detail::fail(path, "image data has " + std::to_string(img.data.size()) + " values, expected " +
                           std::to_string(values));
  write_png_file(path, img.width, img.height, img.channels, 8, img.data.data());
}

}  // namespace sedloss::io
