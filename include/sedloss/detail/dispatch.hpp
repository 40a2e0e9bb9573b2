#pragma once
/// \file dispatch.hpp
/// The library's run-time instruction-set dispatch: `dispatch<Kernel>(args...)` runs
/// Kernel::template run<Bytes>(args...) compiled for AVX-512 (Bytes = 64), AVX2 + FMA (32) or
/// the compile-time baseline (native_vector_bytes), the widest the CPU runs, or lower if the
/// environment variable SEDLOSS_VECTOR_LEVEL says so (vector_level). Every vector kernel of the
/// library (the exponentials, the loss's tile kernels, the accumulator's first pass) goes
/// through it, so the per-level test reruns reach them all.

#include <algorithm>
#include <cstddef>
#include <cstdlib>
#include <utility>

#include "sedloss/detail/config.hpp"

namespace sedloss::detail {

/// Widest vector, in bytes, that the compiler flags of this translation unit enable (0 without
/// vector extensions: the kernels' scalar loops).
#if defined(SEDLOSS_VECTOR_EXTENSIONS) && defined(__AVX512F__)
inline constexpr std::size_t native_vector_bytes = 64;
#elif defined(SEDLOSS_VECTOR_EXTENSIONS) && defined(__AVX2__)
inline constexpr std::size_t native_vector_bytes = 32;
#elif defined(SEDLOSS_VECTOR_EXTENSIONS)
inline constexpr std::size_t native_vector_bytes = 16;
#else
inline constexpr std::size_t native_vector_bytes = 0;
#endif

#if defined(SEDLOSS_RUNTIME_DISPATCH)
/// 2 = AVX-512 (x86-64-v4), 1 = AVX2 + FMA, 0 = the compile-time baseline: the widest the CPU
/// runs, or lower if the environment variable SEDLOSS_VECTOR_LEVEL (0, 1 or 2) says so (the
/// tests run every level this way; it is read once per process).
inline int vector_level() noexcept {
  static const int value = [] {
    __builtin_cpu_init();
    int cpu = 0;
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
        __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl") &&
        __builtin_cpu_supports("avx512cd") && __builtin_cpu_supports("fma")) {
      cpu = 2;
    } else if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
      cpu = 1;
    }
    const char* requested = std::getenv("SEDLOSS_VECTOR_LEVEL");
    if (requested != nullptr && requested[0] >= '0' && requested[0] <= '2' && requested[1] == 0)
      cpu = std::min(cpu, requested[0] - '0');
    return cpu;
  }();
  return value;
}

namespace dispatch_targets {
template <class Kernel, class... Args>
__attribute__((target(SEDLOSS_AVX512_TARGET))) void run_avx512(Args&&... args) {
  Kernel::template run<64>(std::forward<Args>(args)...);
}
template <class Kernel, class... Args>
__attribute__((target(SEDLOSS_AVX2_TARGET))) void run_avx2(Args&&... args) {
  Kernel::template run<32>(std::forward<Args>(args)...);
}
}  // namespace dispatch_targets
#endif

namespace dispatch_targets {
/// The compile-time target's variant, also a function of its own: inlined into its caller (an
/// OpenMP region, say), the histogram kernels measured 1.3× slower with -march=native.
template <class Kernel, class... Args>
SEDLOSS_NOINLINE void run_native(Args&&... args) {
  Kernel::template run<native_vector_bytes>(std::forward<Args>(args)...);
}
}  // namespace dispatch_targets

/// Calls Kernel::template run<Bytes>(args...) with Bytes = the widest vectors the CPU runs
/// (64 = AVX-512, 32 = AVX2 + FMA, else the compile-time baseline): on x86-64 builds without
/// AVX-512 flags, Kernel::run (which must be SEDLOSS_ALWAYS_INLINE, with no lambdas inside,
/// as those do not inherit a target) is compiled three times and the CPU picks one per process,
/// so an ordinary -O2 build gets the wide vectors too.
template <class Kernel, class... Args>
SEDLOSS_ALWAYS_INLINE void dispatch(Args&&... args) {
#if defined(SEDLOSS_RUNTIME_DISPATCH)
  switch (vector_level()) {
    case 2:
      return dispatch_targets::run_avx512<Kernel>(std::forward<Args>(args)...);
    case 1:
      return dispatch_targets::run_avx2<Kernel>(std::forward<Args>(args)...);
    default:
      break;
  }
#endif
  dispatch_targets::run_native<Kernel>(std::forward<Args>(args)...);
}

}  // namespace sedloss::detail
