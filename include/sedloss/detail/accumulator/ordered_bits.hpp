#pragma once
/// \file ordered_bits.hpp
/// Bit tricks of the accumulator: order-preserving integer keys of floats (the bucket index is
/// their top bits) and float bounds of doubles (bucket ranges rounded outwards).

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <type_traits>

namespace sedloss::metrics::detail {

/// Order-preserving map of a float to uint32 (−0 folded onto +0; NaN rejected earlier).
inline std::uint32_t ordered_bits(float f) noexcept {
  if (f == 0.0f) f = 0.0f;
  std::uint32_t b;
  std::memcpy(&b, &f, sizeof b);
  return (b & 0x80000000u) ? ~b : (b | 0x80000000u);
}
/// ordered_bits() of an f ≥ +0 (ε = |d̂ − d|): the sign bit set.
inline std::uint32_t ordered_bits_of_magnitude(float f) noexcept {
  std::uint32_t b;
  std::memcpy(&b, &f, sizeof b);
  return b | 0x80000000u;
}
inline float from_ordered_bits(std::uint32_t u) noexcept {
  const std::uint32_t b = (u & 0x80000000u) ? (u & 0x7fffffffu) : ~u;
  float f;
  std::memcpy(&f, &b, sizeof f);
  return f;
}

/// Float bounds of a value: the largest float ≤ x and the smallest float ≥ x (both x for a
/// float; NaN for NaN). A float v compares with a double x as v > x ⇔ v > float_below(x) and
/// v < x ⇔ v < float_above(x), and [float_below, float_above] of a double ε range contains it.
inline float float_below(double x) noexcept {
  constexpr double top = std::numeric_limits<float>::max(),
                   inf = std::numeric_limits<double>::infinity();
  if (x > top)
    return x == inf ? std::numeric_limits<float>::infinity() : std::numeric_limits<float>::max();
  if (x < -top) return -std::numeric_limits<float>::infinity();
  float f = static_cast<float>(x);
  if (static_cast<double>(f) > x) f = std::nextafter(f, -std::numeric_limits<float>::infinity());
  return f;
}
inline float float_above(double x) noexcept { return -float_below(-x); }
inline float float_below(float x) noexcept { return x; }
inline float float_above(float x) noexcept { return x; }
/// x as a bound in precision T: v > x ⇔ v > bound_below<T>(x), v < x ⇔ v < bound_above<T>(x).
template <class T>
T bound_below(double x) noexcept {
  if constexpr (std::is_same_v<T, float>)
    return float_below(x);
  else
    return x;
}
template <class T>
T bound_above(double x) noexcept {
  if constexpr (std::is_same_v<T, float>)
    return float_above(x);
  else
    return x;
}

}  // namespace sedloss::metrics::detail
