#include "tensorboard.hpp"

#include <unistd.h>

#include <array>
#include <chrono>
#include <cstring>
#include <sedloss/error.hpp>

namespace sednet {

namespace {

const std::array<std::uint32_t, 256>& crc32c_table() {
  static const std::array<std::uint32_t, 256> table = [] {
    std::array<std::uint32_t, 256> t{};
    for (std::uint32_t i = 0; i < 256; ++i) {
      std::uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? (c >> 1) ^ 0x82F63B78u : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  return table;
}

// Protocol buffer wire format: varints, and keys (field number << 3 | wire type).
void varint(std::string& out, std::uint64_t v) {
  while (v >= 0x80) {
    out += static_cast<char>((v & 0x7f) | 0x80);
    v >>= 7;
  }
  out += static_cast<char>(v);
}
void key(std::string& out, int field, int wire_type) {
  varint(out, static_cast<std::uint64_t>(field) << 3 | static_cast<std::uint64_t>(wire_type));
}
// Fixed-width fields and the record framing are little-endian: the bytes of an x86 / ARM host.
void fixed(std::string& out, const void* value, std::size_t bytes) {
  out.append(static_cast<const char*>(value), bytes);
}
void length_delimited(std::string& out, int field, const std::string& payload) {
  key(out, field, 2);
  varint(out, payload.size());
  out += payload;
}

double wall_time() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::string event_header(std::int64_t step) {
  std::string e;
  const double t = wall_time();
  key(e, 1, 1);  // wall_time: double
  fixed(e, &t, 8);
  key(e, 2, 0);  // step: int64
  varint(e, static_cast<std::uint64_t>(step));
  return e;
}

}  // namespace

std::uint32_t crc32c(const void* data, std::size_t size) {
  const auto& table = crc32c_table();
  const auto* p = static_cast<const unsigned char*>(data);
  std::uint32_t c = 0xFFFFFFFFu;
  for (std::size_t i = 0; i < size; ++i) c = table[(c ^ p[i]) & 0xff] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

std::uint32_t masked_crc32c(const void* data, std::size_t size) {
  const std::uint32_t c = crc32c(data, size);
  return ((c >> 15) | (c << 17)) + 0xa282ead8u;
}

tensorboard_writer::tensorboard_writer(const std::string& dir) {
  char host[256] = {0};
  if (gethostname(host, sizeof host - 1) != 0) std::strcpy(host, "localhost");
  const auto seconds = static_cast<long long>(wall_time());
  path_ = dir + "/events.out.tfevents." + std::to_string(seconds) + "." + host + "." +
          std::to_string(getpid());
  out_.open(path_, std::ios::binary | std::ios::app);
  if (!out_.good()) throw sedloss::io_error("tensorboard: cannot create '" + path_ + "'");
  std::string e = event_header(0);
  length_delimited(e, 3, "brain.Event:2");  // file_version
  write_record(e);
}

void tensorboard_writer::add(std::int64_t step,
                             const std::vector<std::pair<std::string, double>>& scalars) {
  std::string summary;
  for (const auto& [tag, value] : scalars) {
    std::string v;
    length_delimited(v, 1, tag);  // tag
    const float f = static_cast<float>(value);
    key(v, 2, 5);  // simple_value: float
    fixed(v, &f, 4);
    length_delimited(summary, 1, v);  // value
  }
  std::string e = event_header(step);
  length_delimited(e, 5, summary);  // summary
  write_record(e);
}

void tensorboard_writer::write_record(const std::string& data) {
  const std::uint64_t length = data.size();
  const std::uint32_t length_crc = masked_crc32c(&length, 8);
  const std::uint32_t data_crc = masked_crc32c(data.data(), data.size());
  out_.write(reinterpret_cast<const char*>(&length), 8);
  out_.write(reinterpret_cast<const char*>(&length_crc), 4);
  out_.write(data.data(), static_cast<std::streamsize>(data.size()));
  out_.write(reinterpret_cast<const char*>(&data_crc), 4);
  out_.flush();
  if (!out_.good()) throw sedloss::io_error("tensorboard: cannot write '" + path_ + "'");
}

}  // namespace sednet
