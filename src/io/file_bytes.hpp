#pragma once
// Internal to sedloss_io: whole-file reads with a size bound, and error helpers.

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "sedloss/io/formats.hpp"

namespace sedloss::io::detail {

/// Throws sedloss::io_error("<path>: <what>").
[[noreturn]] void fail(const std::string& path, const std::string& what);

/// Opens `path` for binary reading. Refuses, without blocking, anything that is not a regular
/// file (a FIFO, a directory, a device): a reader must never wait for a writer.
std::FILE* open_for_reading(const std::string& path);

/// The file's bytes; refuses files larger than `max_bytes` before reading them.
std::vector<std::uint8_t> read_file(const std::string& path, std::size_t max_bytes);

/// Writes all bytes (write_file_atomically).
void write_file(const std::string& path, const std::vector<std::uint8_t>& bytes);

/// Checks a declared width, height and channels against the limits of image.hpp (sides, pixels,
/// values); returns the value count. The messages name the declared size.
std::size_t checked_value_count(const std::string& path, long long width, long long height,
                                long long channels);

/// Checks a declared width × height against `expected` (nothing when expected.width is 0).
void check_expected_size(const std::string& path, long long width, long long height,
                         const expected_size& expected);

/// True on a little-endian host.
bool host_is_little_endian() noexcept;

}  // namespace sedloss::io::detail
