#include "file_bytes.hpp"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <memory>

#include "sedloss/error.hpp"
#include "sedloss/io/image.hpp"

namespace sedloss::io::detail {

void fail(const std::string& path, const std::string& what) {
  throw ::sedloss::io_error(path + ": " + what);
}

namespace {
struct file_closer {
  void operator()(std::FILE* f) const noexcept { std::fclose(f); }
};
}  // namespace

std::vector<std::uint8_t> read_file(const std::string& path, std::size_t max_bytes) {
  std::unique_ptr<std::FILE, file_closer> f(std::fopen(path.c_str(), "rb"));
  if (!f) fail(path, std::string("cannot open for reading (") + std::strerror(errno) + ")");
  if (std::fseek(f.get(), 0, SEEK_END) != 0) fail(path, "cannot seek (not a regular file?)");
  const long size = std::ftell(f.get());
  if (size < 0) fail(path, "cannot determine the file size (not a regular file?)");
  if (static_cast<unsigned long>(size) > max_bytes)
    fail(path, "file of " + std::to_string(size) + " bytes exceeds the limit of " +
                   std::to_string(max_bytes) + " bytes");
  std::rewind(f.get());
  std::vector<std::uint8_t> bytes(static_cast<std::size_t>(size));
  if (!bytes.empty() && std::fread(bytes.data(), 1, bytes.size(), f.get()) != bytes.size())
    fail(path, "read error");
  return bytes;
}

void write_file(const std::string& path, const std::vector<std::uint8_t>& bytes) {
  std::unique_ptr<std::FILE, file_closer> f(std::fopen(path.c_str(), "wb"));
  if (!f) fail(path, std::string("cannot open for writing (") + std::strerror(errno) + ")");
  if (!bytes.empty() && std::fwrite(bytes.data(), 1, bytes.size(), f.get()) != bytes.size())
    fail(path, "write error");
  if (std::fclose(f.release()) != 0) fail(path, "write error on close");
}

std::size_t checked_value_count(const std::string& path, long long width, long long height,
                                long long channels) {
  if (width <= 0 || height <= 0 || channels <= 0)
    fail(path, "invalid image size " + std::to_string(width) + " x " + std::to_string(height) + " x " +
                   std::to_string(channels));
  if (width > max_image_side || height > max_image_side)
    fail(path, "image size " + std::to_string(width) + " x " + std::to_string(height) +
                   " exceeds the limit of " + std::to_string(max_image_side) + " per side");
  const auto values = static_cast<unsigned long long>(width) * static_cast<unsigned long long>(height) *
                      static_cast<unsigned long long>(channels);
  if (values > max_image_values)
    fail(path, "image of " + std::to_string(values) + " values exceeds the limit of " +
                   std::to_string(max_image_values));
  return static_cast<std::size_t>(values);
}

bool host_is_little_endian() noexcept {
  const std::uint16_t one = 1;
  std::uint8_t first;
  std::memcpy(&first, &one, 1);
  return first == 1;
}

}  // namespace sedloss::io::detail
