#pragma once
/// \file tensorboard.hpp
/// TensorBoard event files for scalars, without TensorFlow or protobuf (torch-free). A file is
/// a sequence of TFRecords (uint64 length, its masked CRC-32C, the data, the data's masked
/// CRC-32C; little-endian); each record is a serialised `tensorflow.Event`: wall_time (field 1,
/// double), step (2, int64), file_version (3, string; the first event, "brain.Event:2") or
/// summary (5: `Summary`, whose repeated `value` (1) holds tag (1, string) and simple_value (2,
/// float)). TensorBoard reads the files of a log folder as they are appended.

#include <cstdint>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

namespace sednet {

/// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78) of `size` bytes.
std::uint32_t crc32c(const void* data, std::size_t size);

/// The TFRecord mask of a CRC: rotate right by 15 bits, add 0xa282ead8.
std::uint32_t masked_crc32c(const void* data, std::size_t size);

/// Appends scalar summaries to `<dir>/events.out.tfevents.<seconds>.<host>` (a new file per
/// writer, as TensorBoard expects). Every add() is flushed.
class tensorboard_writer {
 public:
  /// \throws sedloss::io_error when the file cannot be created.
  explicit tensorboard_writer(const std::string& dir);
  /// One event at `step` with a scalar per (tag, value).
  void add(std::int64_t step, const std::vector<std::pair<std::string, double>>& scalars);
  const std::string& path() const { return path_; }

 private:
  void write_record(const std::string& data);
  std::string path_;
  std::ofstream out_;
};

}  // namespace sednet
