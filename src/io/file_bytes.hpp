#pragma once
// Internal to sedloss_io: whole-file reads with a size bound, and error helpers.

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace sedloss::io::detail {

/// Throws sedloss::io_error("<path>: <what>").
[[noreturn]] void fail(const std::string& path, const std::string& what);

/// The file's bytes; refuses files larger than `max_bytes` before reading them.
std::vector<std::uint8_t> read_file(const std::string& path, std::size_t max_bytes);

/// Writes all bytes (creating / truncating the file).
void write_file(const std::string& path, const std::vector<std::uint8_t>& bytes);

/// Checks width, height and channels against the limits of image.hpp; returns the value count.
std::size_t checked_value_count(const std::string& path, long long width, long long height,
                                long long channels);

/// True on a little-endian host.
bool host_is_little_endian() noexcept;

}  // namespace sedloss::io::detail
