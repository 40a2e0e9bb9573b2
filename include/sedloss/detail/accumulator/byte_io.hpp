#pragma once
/// \file byte_io.hpp
/// The accumulator's byte format: a writer and a bounds-checked reader with one interface, so
/// that one list of fields (accumulator::visit_options, accumulator::visit_state) serves
/// serialize() and deserialize() alike. Values are stored little-endian-native, in the order
/// of the visit.

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "sedloss/error.hpp"
#include "sedloss/view.hpp"

namespace sedloss::metrics::detail {

constexpr char accumulator_magic[8] = {'S', 'E', 'D', 'L', 'A', 'C', 'C', '1'};
// 2: compact buckets (error_bucket, key_bucket); 3: signed-error moments, calibration sums;
// 4: an exact sample is (ε, D1 outlier flag, key) instead of (ε, d, key, σ) (3 is still read)
constexpr std::uint32_t accumulator_version = 4;

/// Writes the fields of a visit.
struct byte_writer {
  std::vector<std::uint8_t> bytes;
  template <class T>
  void put(const T& v) {
    const auto* p = reinterpret_cast<const std::uint8_t*>(&v);
    bytes.insert(bytes.end(), p, p + sizeof(T));
  }
  /// A field stored as Stored.
  template <class Stored, class T>
  void field(const T& value, const char*) {
    put(static_cast<Stored>(value));
  }
  /// A list of doubles: its length (uint64), then the values.
  void list(const std::vector<double>& values, const char*, const char*, const char*) {
    put(static_cast<std::uint64_t>(values.size()));
    for (double v : values) put(v);
  }
  /// Elements of a length the options fix.
  template <class T>
  void items(const std::vector<T>& values, const char*) {
    for (const T& v : values) put(v);
  }
  /// A condition the reader checks (written data satisfies it).
  void require(bool, const char*) const noexcept {}
};

/// Reads the fields of a visit; every failure throws sedloss::io_error naming what is wrong.
struct byte_reader {
  span<const std::uint8_t> bytes;
  std::size_t at = 0;
  template <class T>
  T get(const char* what) {
    if (bytes.size() - at < sizeof(T))
      ::sedloss::detail::throw_io_error(
          std::string("accumulator::deserialize: truncated data while reading ") + what +
          " at byte " + std::to_string(at) + " of " + std::to_string(bytes.size()));
    T v;
    std::memcpy(&v, bytes.data() + at, sizeof(T));
    at += sizeof(T);
    return v;
  }
  /// Checks that `count` records of `record_size` bytes can still follow.
  void expect(std::uint64_t count, std::size_t record_size, const char* what) const {
    if (count > (bytes.size() - at) / record_size)
      ::sedloss::detail::throw_io_error(std::string("accumulator::deserialize: ") + what +
                                        " claims " + std::to_string(count) + " records but only " +
                                        std::to_string(bytes.size() - at) + " bytes remain");
  }
  template <class Stored, class T>
  void field(T& value, const char* what) {
    value = static_cast<T>(get<Stored>(what));
  }
  void list(std::vector<double>& values, const char* count_what, const char* list_what,
            const char* what) {
    const auto n = get<std::uint64_t>(count_what);
    expect(n, sizeof(double), list_what);
    values.clear();
    for (std::uint64_t i = 0; i < n; ++i) values.push_back(get<double>(what));
  }
  template <class T>
  void items(std::vector<T>& values, const char* what) {
    for (T& v : values) v = get<T>(what);
  }
  /// \throws io_error "accumulator::deserialize: <what>" unless `condition`.
  void require(bool condition, const char* what) const {
    if (!condition)
      ::sedloss::detail::throw_io_error(std::string("accumulator::deserialize: ") + what);
  }
};

}  // namespace sedloss::metrics::detail
