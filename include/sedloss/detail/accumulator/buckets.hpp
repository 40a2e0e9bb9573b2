#pragma once
/// \file buckets.hpp
/// The accumulator's histogram buckets (serialised as bytes) and the log-spaced buckets of its
/// APE grid.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <utility>

namespace sedloss::metrics::detail {

/// Bucket of the ranking by ε (32 bytes). The ranked key is ε itself, so its key range is the ε
/// range. `range` = {min ε, −max ε} as floats rounded outwards (exact for float input): one
/// two-lane min updates both ends.
struct error_bucket {
  std::uint64_t count = 0;
  std::uint64_t outliers = 0;
  double sum_error = 0.0;
  float range[2] = {std::numeric_limits<float>::infinity(), std::numeric_limits<float>::infinity()};

  double error_range() const noexcept { return -static_cast<double>(range[1]) - range[0]; }
  /// A bucket of one key value is an exact tie group: no approximation at all.
  bool single_key() const noexcept { return range[0] == -range[1]; }
  void merge(const error_bucket& o) noexcept {
    count += o.count;
    outliers += o.outliers;
    sum_error += o.sum_error;
    for (int k = 0; k < 2; ++k) range[k] = std::min(range[k], o.range[k]);
  }
  bool valid() const noexcept {  // for deserialize()
    return count > 0 && outliers <= count && range[0] <= -range[1];
  }
};

/// Bucket of the ranking by the uncertainty key (48 bytes). `range` = {min ε, −max ε, min key,
/// −max key} as floats rounded outwards (exact for float input): one four-lane min.
struct key_bucket {
  std::uint64_t count = 0;
  std::uint64_t outliers = 0;
  double sum_error = 0.0;
  double sum_key = 0.0;
  float range[4] = {std::numeric_limits<float>::infinity(), std::numeric_limits<float>::infinity(),
                    std::numeric_limits<float>::infinity(), std::numeric_limits<float>::infinity()};

  double error_range() const noexcept { return -static_cast<double>(range[1]) - range[0]; }
  bool single_key() const noexcept { return range[2] == -range[3]; }
  void merge(const key_bucket& o) noexcept {
    count += o.count;
    outliers += o.outliers;
    sum_error += o.sum_error;
    sum_key += o.sum_key;
    for (int k = 0; k < 4; ++k) range[k] = std::min(range[k], o.range[k]);
  }
  bool valid() const noexcept {
    return count > 0 && outliers <= count && range[0] <= -range[1] && range[2] <= -range[3];
  }
};
static_assert(sizeof(error_bucket) == 32 && sizeof(key_bucket) == 48,
              "buckets are serialised as bytes");

/// Log-spaced bucket index of x ≥ 0 on [2^-16, 2^16) with 16 buckets per octave; 0 below,
/// log_buckets − 1 above.
constexpr int log_sub_bits = 4;
constexpr std::uint32_t log_buckets = 32u * (1u << log_sub_bits) + 2u;
inline std::uint32_t log_bucket(float f) noexcept {
  std::uint32_t b;
  std::memcpy(&b, &f, sizeof b);
  constexpr std::uint32_t base = (127u - 16u) << log_sub_bits;  // 2^-16
  const std::uint32_t inside = (b >> (23 - log_sub_bits)) - base + 1u;
  // selects, not branches: this runs in the vectorised pass of add()
  return f >= 65536.0f             ? log_buckets - 1
         : f >= 1.52587890625e-05f ? inside
                                   : 0u;  // < 2^-16, NaN: 0
}
inline std::uint32_t log_bucket(double x) noexcept { return log_bucket(static_cast<float>(x)); }
/// [lower, upper) value range of a log bucket.
inline std::pair<double, double> log_bucket_range(std::uint32_t i) noexcept {
  if (i == 0) return {0.0, std::ldexp(1.0, -16)};
  if (i >= log_buckets - 1) return {65536.0, 65536.0};
  const std::uint32_t k = i - 1;
  const int octave = static_cast<int>(k >> log_sub_bits) - 16;
  const double sub = static_cast<double>(k & ((1u << log_sub_bits) - 1u));
  const double step = 1.0 / static_cast<double>(1u << log_sub_bits);
  return {std::ldexp(1.0 + sub * step, octave), std::ldexp(1.0 + (sub + 1.0) * step, octave)};
}

}  // namespace sedloss::metrics::detail
