#pragma once
/// \file blocks.hpp
/// Deterministic block decomposition and the OpenMP loop over blocks.
///
/// Why: reductions are summed within a block in index order and the per-block partials are
/// summed in block order. The block size depends only on n, never on the thread count, so a
/// result is bitwise identical for any number of threads (or without OpenMP at all).

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <type_traits>
#include <vector>

#ifdef _OPENMP
#include <omp.h>
#endif

namespace sedloss::detail {

/// Pixels handled together by one tile kernel (the exponent batches are tile_size × m).
inline constexpr std::size_t tile_size = 128;

/// Split of [0, n) into `count` contiguous blocks of `block_size` pixels (the last may be shorter).
struct block_partition {
  std::size_t n = 0;
  std::size_t block_size = 1;
  std::size_t count = 0;
  std::size_t begin(std::size_t block) const noexcept { return block * block_size; }
  std::size_t end(std::size_t block) const noexcept {
    return std::min(n, (block + 1) * block_size);
  }
};

/// At most 1024 blocks of at least 4096 pixels, sizes a multiple of the tile size.
inline block_partition partition_blocks(std::size_t n) noexcept {
  constexpr std::size_t min_block = 4096;
  constexpr std::size_t max_blocks = 1024;
  std::size_t size = (n + max_blocks - 1) / max_blocks;
  size = (size + tile_size - 1) / tile_size * tile_size;
  size = std::max(size, min_block);
  return {n, size, (n + size - 1) / size};
}

/// Threads for_each_block runs with: `threads` > 0 fixes it, 0 is the OpenMP default (1 without
/// OpenMP).
inline int thread_count(int threads) noexcept {
#ifdef _OPENMP
  return threads > 0 ? threads : omp_get_max_threads();
#else
  (void)threads;
  return 1;
#endif
}

/// Runs body(block, workspace) for every block, in parallel when OpenMP is enabled.
/// `make_workspace()` is called once per thread (no allocation inside the block loop).
/// `threads` > 0 fixes the thread count; 0 uses the OpenMP default. `body` must not throw.
template <class MakeWorkspace, class Body>
void for_each_block(const block_partition& blocks, int threads, MakeWorkspace make_workspace,
                    Body body) {
#ifdef _OPENMP
  const auto count = static_cast<std::ptrdiff_t>(blocks.count);
#pragma omp parallel num_threads(thread_count(threads)) if (count > 1)
  {
    auto workspace = make_workspace();
#pragma omp for schedule(static)
    for (std::ptrdiff_t b = 0; b < count; ++b) body(static_cast<std::size_t>(b), workspace);
  }
#else
  (void)threads;
  auto workspace = make_workspace();
  for (std::size_t b = 0; b < blocks.count; ++b) body(b, workspace);
#endif
}

/// out[k] = Σ_b partials[b·width + k], summed in block order (deterministic).
inline void sum_partials(const std::vector<double>& partials, std::size_t block_count,
                         std::size_t width, double* out) noexcept {
  for (std::size_t k = 0; k < width; ++k) out[k] = 0.0;
  for (std::size_t b = 0; b < block_count; ++b)
    for (std::size_t k = 0; k < width; ++k) out[k] += partials[b * width + k];
}

/// Gradient store: values beyond the range of T are saturated to ±max (documented clamp: only
/// reachable with extreme log σ, e.g. ∂/∂s of ε·e^{−s} at s = −100 in float).
template <class T>
inline T saturate(double value) noexcept {
  constexpr double hi = static_cast<double>(std::numeric_limits<T>::max());
  value = value < -hi ? -hi : value;  // selects, not std::clamp: vectorises
  value = value > hi ? hi : value;
  return static_cast<T>(value);
}

/// out[t] = saturate<T>(values[t]) for t < len; `values` is clamped in place. Two loops: GCC
/// (with the default -ftrapping-math) vectorises a clamp and a conversion apart, not together.
template <class T>
inline void saturate_into(double* __restrict values, std::size_t len, T* __restrict out) noexcept {
  constexpr double hi = static_cast<double>(std::numeric_limits<T>::max());
  for (std::size_t t = 0; t < len; ++t) {
    const double v = values[t] < -hi ? -hi : values[t];
    values[t] = v > hi ? hi : v;
  }
  for (std::size_t t = 0; t < len; ++t) out[t] = static_cast<T>(values[t]);
}

/// Whether every element of x[begin, end) is finite: by the exponent bits (all ones for ±∞ and
/// NaN), so that it vectorises and holds under -ffinite-math-only too.
template <class T>
inline bool all_finite(const T* x, std::size_t begin, std::size_t end) noexcept {
  static_assert(sizeof(T) == 4 || sizeof(T) == 8, "float or double");
  using bits = std::conditional_t<sizeof(T) == 4, std::uint32_t, std::uint64_t>;
  constexpr bits exponent =
      static_cast<bits>(sizeof(T) == 4 ? 0x7f800000ull : 0x7ff0000000000000ull);
  bits any = 0;
  for (std::size_t i = begin; i < end; ++i) {
    bits b;
    std::memcpy(&b, x + i, sizeof b);
    any |= (b & exponent) == exponent ? bits{1} : bits{0};
  }
  return any == 0;
}

/// Index of the first non-finite element of x[begin, end), or `end`.
template <class T>
inline std::size_t first_non_finite(const T* x, std::size_t begin, std::size_t end) noexcept {
  for (std::size_t i = begin; i < end; ++i)
    if (!std::isfinite(x[i])) return i;
  return end;
}

}  // namespace sedloss::detail
