#pragma once
/// \file config.hpp
/// The library's compiler and target macros, in one place:
/// - SEDLOSS_VECTOR_EXTENSIONS: GCC/Clang generic vector extensions (`vector_size`) are
///   available; the vector kernels use them, else plain loops.
/// - SEDLOSS_RUNTIME_DISPATCH: x86-64 without AVX-512 in the compiler flags: kernels are also
///   compiled for SEDLOSS_AVX512_TARGET and SEDLOSS_AVX2_TARGET and the CPU picks one per
///   process (dispatch.hpp). With AVX-512 flags the dispatch is compiled away.
/// - SEDLOSS_ALWAYS_INLINE: a kernel body that must be inlined into the function compiled for
///   each target (a function that is not inlined does not inherit its caller's target).
/// - SEDLOSS_NOINLINE: a function of its own.

#if defined(__GNUC__) || defined(__clang__)
#define SEDLOSS_VECTOR_EXTENSIONS 1
#if defined(__x86_64__) && !defined(__AVX512F__)
#define SEDLOSS_RUNTIME_DISPATCH 1
// The AVX-512 level of the dispatch is x86-64-v4's set (F, DQ, BW, VL, CD): with F alone,
// conversions between float and double vectors take extra shuffles.
#define SEDLOSS_AVX512_TARGET "avx512f,avx512dq,avx512bw,avx512vl,avx512cd,fma"
#define SEDLOSS_AVX2_TARGET "avx2,fma"
#endif
#define SEDLOSS_ALWAYS_INLINE __attribute__((always_inline)) inline
#define SEDLOSS_NOINLINE __attribute__((noinline))
#else
#define SEDLOSS_ALWAYS_INLINE inline
#define SEDLOSS_NOINLINE
#endif
