#pragma once
/// \file vector_math.hpp
/// The vector exponentials of the library:
/// - `vexp`: exp over the whole range with IEEE edge cases (σ = e^s, and any caller);
/// - `exp2_nonpositive_vectors` / `vexp2_nonpositive`: 2^v for v ∈ [exp2_floor, 0] only, the
///   two exponentials of the soft-histogram kernels (a third fewer operations than vexp).
/// They run on the widest vectors the CPU runs through the library's dispatch (dispatch.hpp).
///
/// Implementations of vexp, same contract (see vexp), chosen at compile time:
/// - default with GCC/Clang: a branch-free exp written with the compilers' generic vector
///   extensions (`vector_size`; no intrinsics, so it is portable to every target they
///   support). On x86-64 it is compiled for AVX-512, AVX2+FMA and the baseline, and the widest
///   one the CPU runs is picked once at run time, so an ordinary -O2 build gets the wide
///   vectors too. When the compiler flags already enable AVX-512 the dispatch is compiled away.
/// - SEDLOSS_HAS_EIGEN_SIMD defined (CMake option SEDLOSS_WITH_EIGEN_SIMD, off by default):
///   Eigen's packet `pexp` on the widest packet the compiler flags enable, plus a fix-up of the
///   lanes outside the range where Eigen 3.4's result is right (it clamps its argument:
///   exp(−1000) ≈ 3e-39, and exp(88.5f) = ∞ on AVX-512). Measured here (float, one core,
///   arguments in [−20, 0]): 0.46 G/s with plain -O2 (SSE2 packets; the kernel below gets
///   4.0 G/s there through its run-time dispatch), 6.7 G/s with -march=native (the kernel
///   below: 4.2 G/s). Hence off by default: the default flags are what most users build with;
///   with -march=native it is the faster choice, at ≤ 5 ulp instead of ≤ 1 ulp.
/// - neither: a plain std::exp loop.
/// All TUs of one program must agree on SEDLOSS_HAS_EIGEN_SIMD (it is an INTERFACE definition
/// of the sedloss target).
///
/// Why not the compiler's vector `expf` (glibc libmvec under -ffast-math): it needs fast-math
/// flags the library must not impose on its users, and it drops to a scalar path ≈16× slower
/// for arguments below ≈ −87, which are common here (far outliers of the soft histogram).
///
/// Algorithm of the vector-extension kernel: k = ⌊x·log2(e) + ½⌋, r = x − k·ln2 (Cody–Waite,
/// two constants, the first product exact), exp(r) by its Taylor polynomial (degree 7 for
/// float, 13 for double: truncation error < 0.05 ulp on |r| ≤ ln2/2), times 2^k as the two
/// factors 2^⌊k/2⌋·2^(k−⌊k/2⌋), so that results near overflow and subnormal results are formed
/// with a single rounding and no integer overflow.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <type_traits>
#include <utility>

#if defined(SEDLOSS_HAS_EIGEN_SIMD)
#include <Eigen/Core>
#endif
#include "sedloss/detail/config.hpp"
#include "sedloss/detail/dispatch.hpp"

namespace sedloss::detail {

/// Constants of exp for one floating-point type.
template <class T>
struct exp_constants;

template <>
struct exp_constants<float> {
  using bits_type = std::int32_t;
  static constexpr int mantissa_bits = 23;
  static constexpr int exponent_bias = 127;
  static constexpr float underflow = -103.97207641601562f;  ///< x below: exp(x) rounds to 0
  static constexpr float overflow = 88.72283172607422f;     ///< x above: exp(x) rounds to +∞
  static constexpr float log2e = 1.44269504088896341f;
  static constexpr float ln2_hi = 0.693115234375f;  ///< 12 significant bits: k·ln2_hi is exact
  static constexpr float ln2_lo = 3.194618329871446e-05f;
  static constexpr int degree = 7;
  static constexpr float round_offset = 256.0f;  ///< makes x·log2e + ½ positive before truncation
};

template <>
struct exp_constants<double> {
  using bits_type = std::int64_t;
  static constexpr int mantissa_bits = 52;
  static constexpr int exponent_bias = 1023;
  static constexpr double underflow = -745.1332191019411;
  static constexpr double overflow = 709.782712893384;
  static constexpr double log2e = 1.4426950408889634;
  static constexpr double ln2_hi = 0.6931471803691238;  ///< 32 significant bits
  static constexpr double ln2_lo = 1.9082149292705877e-10;
  static constexpr int degree = 13;
  static constexpr double round_offset = 2048.0;
};

/// Taylor coefficients 1/k!, k = 0..Degree, rounded to T.
template <class T, int Degree>
struct taylor_exp_coefficients {
  static constexpr std::array<T, Degree + 1> make() {
    std::array<T, Degree + 1> c{};
    double factorial = 1.0;
    for (int k = 0; k <= Degree; ++k) {
      if (k > 1) factorial *= k;
      c[static_cast<std::size_t>(k)] = static_cast<T>(1.0 / factorial);
    }
    return c;
  }
  static constexpr std::array<T, Degree + 1> value = make();
};

/// Lowest argument of exp2_nonpositive_vector: 2^y is a normal number for y ≥ this.
template <class T>
inline constexpr T exp2_floor = sizeof(T) == sizeof(float) ? T(-125) : T(-1021);

/// Coefficients of 2^f ≈ Σ_k c_k f^k on f ∈ [−½, ½]. Float: degree 6, minimax relative error
/// with the coefficients rounded to float one at a time (3.0e-9 in exact arithmetic, no
/// systematic error left that sums over millions of samples; scripts/fit_exp2_polynomial.py
/// computes them); double: the Taylor series (ln 2)^k/k! to degree 12 (truncation < 2e-16).
template <class T>
struct exp2_polynomial;
template <>
struct exp2_polynomial<float> {
  static constexpr std::array<float, 7> value = {
      1.000000000e+00f, 6.931471825e-01f, 2.402264774e-01f, 5.550359935e-02f,
      9.618505836e-03f, 1.339080743e-03f, 1.532647148e-04f};
};
constexpr std::array<double, 13> exp2_taylor_coefficients() {
  std::array<double, 13> c{};
  double term = 1.0;
  for (std::size_t k = 0; k < c.size(); ++k) {
    c[k] = term;
    term *= 0.6931471805599453 / static_cast<double>(k + 1);
  }
  return c;
}
template <>
struct exp2_polynomial<double> {
  static constexpr std::array<double, 13> value = exp2_taylor_coefficients();
};

#if defined(SEDLOSS_VECTOR_EXTENSIONS)
namespace vexp_kernel {

/// Vector types of `Bytes` bytes (16 = SSE2/NEON, 32 = AVX2, 64 = AVX-512). Each
/// instantiation must match the native width of the code it is compiled for: GCC splits wider
/// vectors, and turns their lane selections into scalar code.
template <class T, std::size_t Bytes>
struct vector_types {
  static constexpr std::size_t lanes = Bytes / sizeof(T);
  typedef T real __attribute__((vector_size(Bytes)));
  typedef std::make_unsigned_t<typename exp_constants<T>::bits_type> bits
      __attribute__((vector_size(Bytes)));
  typedef std::int32_t index __attribute__((vector_size(lanes * sizeof(std::int32_t))));
};

/// v = exp(v) on one vector; branch-free and free of undefined conversions. In place by
/// reference, because passing vectors by value changes the ABI between instruction sets.
template <class T, std::size_t Bytes>
__attribute__((always_inline)) inline void exp_vector(typename vector_types<T, Bytes>::real& v) {
  using C = exp_constants<T>;
  using types = vector_types<T, Bytes>;
  using real = typename types::real;
  using bits = typename types::bits;
  using index = typename types::index;
  const real x = v;
  // Clamp to [underflow − 1, overflow + 1]: outside, the result is 0 or ∞ anyway, and k stays
  // in range. NaN lanes fail `x >= ...` and are clamped too (no NaN reaches the conversion);
  // they are restored at the end.
  real xc = x >= C::underflow - 1 ? x : real{} + (C::underflow - 1);
  xc = xc > C::overflow + 1 ? real{} + (C::overflow + 1) : xc;

  // k = floor(x·log2e + ½), as the truncation of a positive number.
  const index k = __builtin_convertvector(xc * C::log2e + (T(0.5) + C::round_offset), index) -
                  static_cast<std::int32_t>(C::round_offset);
  const real kr = __builtin_convertvector(k, real);
  const real r = (xc - kr * C::ln2_hi) - kr * C::ln2_lo;

  constexpr auto& coef = taylor_exp_coefficients<T, C::degree>::value;
  real p = real{} + coef[C::degree];
#pragma GCC unroll 16
  for (int power = C::degree - 1; power >= 0; --power)
    p = p * r + coef[static_cast<std::size_t>(power)];

  // 2^k = 2^k1 · 2^k2 with k1 = floor(k/2): both factors are normal numbers for every k in
  // range, so results near overflow and subnormal results get a single rounding.
  const index k1 = k >> 1;
  const index k2 = k - k1;
  bits b1 = __builtin_convertvector(k1 + C::exponent_bias, bits) << C::mantissa_bits;
  bits b2 = __builtin_convertvector(k2 + C::exponent_bias, bits) << C::mantissa_bits;
  // Where exp(x) rounds to 0, multiply by an exact 0 instead of underflowing: subnormal
  // arithmetic costs a micro-code assist on many CPUs, and far outliers are common.
  b2 = x < C::underflow ? bits{} : b2;
  real s1, s2;
  std::memcpy(&s1, &b1, sizeof s1);
  std::memcpy(&s2, &b2, sizeof s2);
  const real y = (p * s1) * s2;
  v = x == x ? y : x;
}

/// Applies `kernel` (in place on one vector of T) to x[0..n) → y; the tail goes through a
/// zero-padded vector, so that it gets the same values as the body.
template <class T, std::size_t Bytes, class Kernel>
__attribute__((always_inline)) inline void for_each_vector(const T* x, T* y, std::size_t n,
                                                           Kernel kernel) {
  using real = typename vector_types<T, Bytes>::real;
  constexpr std::size_t w = vector_types<T, Bytes>::lanes;
  std::size_t i = 0;
  for (; i + w <= n; i += w) {
    real v;
    std::memcpy(&v, x + i, sizeof v);
    kernel(v);
    std::memcpy(y + i, &v, sizeof v);
  }
  if (i < n) {
    real v{};
    const std::size_t rest = n - i;
    std::memcpy(&v, x + i, rest * sizeof(T));
    kernel(v);
    std::memcpy(y + i, &v, rest * sizeof(T));
  }
}

template <class T, std::size_t Bytes>
__attribute__((always_inline)) inline void vexp_body(const T* x, T* y, std::size_t n) {
  for_each_vector<T, Bytes>(
      x, y, n, [](typename vector_types<T, Bytes>::real & v) __attribute__((always_inline)) {
        exp_vector<T, Bytes>(v);
      });
}

/// v = 2^v for v in [exp2_floor<T>, 0] only (the soft-histogram kernels guarantee it): no
/// special values, no subnormal results, so no clamping or NaN handling. k = round(v) by a
/// truncating conversion of ½ − v > 0 (robust under -ffast-math, unlike a magic-number add),
/// f = v − k ∈ [−½, ½] exactly, 2^f by exp2_polynomial, and 2^k added to the exponent field.
/// Float ≤ 2 ulp, double ≤ 1e-15 relative (tested). In place by reference (see exp_vector).
/// The same on N vectors at once, one step of the algorithm for all N before the next: N
/// independent dependency chains in program order, which the out-of-order core overlaps.
/// Negated: v holds a = −v ∈ [0, −exp2_floor] and becomes 2^{−a} (the negation folds into the
/// reduction: k = trunc(a + ½), f = k − a).
template <class T, std::size_t Bytes, std::size_t N, bool Negated = false>
__attribute__((always_inline)) inline void exp2_nonpositive_vectors(
    typename vector_types<T, Bytes>::real (&v)[N]) {
  using C = exp_constants<T>;
  using types = vector_types<T, Bytes>;
  using real = typename types::real;
  using bits = typename types::bits;
  using index = typename types::index;
  index neg_k[N];
  real f[N], p[N];
  constexpr auto& coef = exp2_polynomial<T>::value;
  constexpr int degree = static_cast<int>(coef.size()) - 1;
#pragma GCC unroll 8
  for (std::size_t i = 0; i < N; ++i)
    neg_k[i] = __builtin_convertvector(Negated ? v[i] + T(0.5) : T(0.5) - v[i], index);
#pragma GCC unroll 8
  for (std::size_t i = 0; i < N; ++i) {
    const real k = __builtin_convertvector(neg_k[i], real);
    f[i] = Negated ? k - v[i] : v[i] + k;
  }
#pragma GCC unroll 8
  for (std::size_t i = 0; i < N; ++i) p[i] = f[i] * coef[degree] + coef[degree - 1];
#pragma GCC unroll 16
  for (int power = degree - 2; power >= 0; --power)
#pragma GCC unroll 8
    for (std::size_t i = 0; i < N; ++i) p[i] = p[i] * f[i] + coef[static_cast<std::size_t>(power)];
#pragma GCC unroll 8
  for (std::size_t i = 0; i < N; ++i) {
    bits b;
    std::memcpy(&b, &p[i], sizeof b);
    b -= __builtin_convertvector(neg_k[i], bits) << C::mantissa_bits;
    std::memcpy(&v[i], &b, sizeof b);
  }
}

template <class T, std::size_t Bytes>
__attribute__((always_inline)) inline void exp2_nonpositive_vector(
    typename vector_types<T, Bytes>::real& v) {
  typename vector_types<T, Bytes>::real one[1] = {v};
  exp2_nonpositive_vectors<T, Bytes, 1>(one);
  v = one[0];
}

#if defined(SEDLOSS_RUNTIME_DISPATCH)
// Compiled for AVX-512 and AVX2 in addition to the baseline; vector_level() picks one per
// process.
template <class T>
__attribute__((target(SEDLOSS_AVX512_TARGET))) inline void vexp_avx512(const T* x, T* y,
                                                                       std::size_t n) {
  vexp_body<T, 64>(x, y, n);
}
template <class T>
__attribute__((target(SEDLOSS_AVX2_TARGET))) inline void vexp_avx2(const T* x, T* y,
                                                                   std::size_t n) {
  vexp_body<T, 32>(x, y, n);
}
#endif

}  // namespace vexp_kernel
#endif
#if defined(SEDLOSS_HAS_EIGEN_SIMD)
namespace eigen_simd {

template <class T>
using packet = typename Eigen::internal::packet_traits<T>::type;

/// Where Eigen 3.4's pexp gives a normal, finite result as it is: it clamps its argument, and
/// its 2^k factor overflows for k = 128 / 1024 on AVX-512.
template <class T>
struct eigen_range;
template <>
struct eigen_range<float> {
  static constexpr float lo = -87.33654f, hi = 88.0f;
};
template <>
struct eigen_range<double> {
  static constexpr double lo = -708.3964185322641, hi = 709.0;
};

/// Eigen's pexp, with IEEE results outside eigen_range: exact 0 / ∞ / NaN where exp(x) rounds
/// to those, std::exp for the lanes in the narrow bands between (subnormal results, and
/// results near overflow), which are rare.
template <class T>
inline packet<T> exp_packet(const packet<T>& x) {
  namespace ei = Eigen::internal;
  using P = packet<T>;
  using C = exp_constants<T>;
  P y = ei::pexp(x);
  const P outside = ei::por(ei::pcmp_lt_or_nan(x, ei::pset1<P>(eigen_range<T>::lo)),
                            ei::pcmp_lt(ei::pset1<P>(eigen_range<T>::hi), x));
  if (ei::predux_any(outside)) {  // rare: two compares and one test in the common case
    const P zero = ei::pcmp_lt(x, ei::pset1<P>(C::underflow));
    const P infinite = ei::pcmp_lt(ei::pset1<P>(C::overflow), x);
    const P nan = ei::pandnot(ei::ptrue(x), ei::pcmp_eq(x, x));
    const P band = ei::pandnot(outside, ei::por(ei::por(zero, infinite), nan));
    y = ei::pselect(zero, ei::pzero(x), y);
    y = ei::pselect(infinite, ei::pset1<P>(std::numeric_limits<T>::infinity()), y);
    y = ei::pselect(nan, x, y);
    if (ei::predux_any(band)) {
      constexpr int w = Eigen::internal::packet_traits<T>::size;
      T xs[w], ys[w], in_band[w];
      ei::pstoreu(xs, x);
      ei::pstoreu(ys, y);
      ei::pstoreu(in_band, band);
      for (int k = 0; k < w; ++k) {
        std::uint64_t mask_bits = 0;
        std::memcpy(&mask_bits, &in_band[k], sizeof(T));
        if (mask_bits != 0) ys[k] = std::exp(xs[k]);
      }
      y = ei::ploadu<P>(ys);
    }
  }
  return y;
}

}  // namespace eigen_simd
#endif

template <class T>
inline void vexp(const T* x, T* y, std::size_t n);

/// vexp on `Bytes`-byte vectors, for kernels that are themselves compiled once per instruction
/// set (fused_kernels.hpp): inlined into them, so no second dispatch. Bytes = 0: vexp.
template <std::size_t Bytes, class T>
SEDLOSS_ALWAYS_INLINE void vexp_for(const T* x, T* y, std::size_t n) {
#if defined(SEDLOSS_VECTOR_EXTENSIONS) && !defined(SEDLOSS_HAS_EIGEN_SIMD)
  if constexpr (Bytes > 0 && (std::is_same_v<T, float> || std::is_same_v<T, double>)) {
    vexp_kernel::vexp_body<T, Bytes>(x, y, n);
    return;
  }
#endif
  vexp(x, y, n);
}

/// y[i] = 2^x[i] for x[i] in [exp2_floor<T>, 0] only (see exp2_nonpositive_vector), on
/// `Bytes`-byte vectors like vexp_for; the tail goes through a zero-padded vector. x == y
/// allowed. The exponentials of the soft-histogram kernels (fused_kernels.hpp) are these.
template <std::size_t Bytes, class T>
SEDLOSS_ALWAYS_INLINE void vexp2_nonpositive_for(const T* x, T* y, std::size_t n) {
#if defined(SEDLOSS_VECTOR_EXTENSIONS)
  if constexpr (Bytes > 0 && (std::is_same_v<T, float> || std::is_same_v<T, double>)) {
    vexp_kernel::for_each_vector<T, Bytes>(
        x, y, n,
        [](typename vexp_kernel::vector_types<T, Bytes>::real & v)
            __attribute__((always_inline)) { vexp_kernel::exp2_nonpositive_vector<T, Bytes>(v); });
    return;
  }
#endif
  for (std::size_t i = 0; i < n; ++i) y[i] = std::exp2(x[i]);
}

/// vexp2_nonpositive_for on the widest vectors the CPU runs (the exponentials of the
/// soft-histogram kernels, as one batch: BM_ExpFloor times these).
struct vexp2_nonpositive_kernel {
  template <std::size_t Bytes, class T>
  SEDLOSS_ALWAYS_INLINE static void run(const T* x, T* y, std::size_t n) {
    vexp2_nonpositive_for<Bytes>(x, y, n);
  }
};
template <class T>
inline void vexp2_nonpositive(const T* x, T* y, std::size_t n) {
  dispatch<vexp2_nonpositive_kernel>(x, y, n);
}

/// Name of the vexp implementation this translation unit uses (printed by the benchmarks).
inline const char* vexp_implementation() noexcept {
#if defined(SEDLOSS_HAS_EIGEN_SIMD)
  return "eigen-packet (compile-time target)";
#elif defined(SEDLOSS_RUNTIME_DISPATCH)
  static const char* const names[] = {"vector-extensions (run-time: baseline)",
                                      "vector-extensions (run-time: avx2+fma)",
                                      "vector-extensions (run-time: avx512 f/dq/bw/vl/cd + fma)"};
  return names[vector_level()];
#elif defined(SEDLOSS_VECTOR_EXTENSIONS)
  return "vector-extensions (compile-time target)";
#else
  return "scalar std::exp";
#endif
}

/// y[i] = exp(x[i]) for i < n. `x` and `y` may alias exactly (x == y); partial overlap is not
/// allowed. Each y[i] depends only on x[i] (not on n or the position).
///
/// Accuracy (tested over the whole range in tests/detail): ≤ 2 ulp of T where exp(x) is a
/// normal number (Eigen path: ≤ 5 ulp, Eigen 3.4's AVX-512 exp loses up to 4.5 ulp for
/// |x| > 60); subnormal results within 2 units of the smallest subnormal; exactly 0 where
/// exp(x) rounds to 0 (x < −103.972 in float, < −745.133 in double), exactly +∞ where it
/// overflows (x > 88.7228 / 709.7827); exp(−∞) = 0, exp(+∞) = +∞, exp(NaN) = NaN.
/// Results are bitwise reproducible within one process; they may differ in the last bit
/// between instruction sets (FMA contraction).
template <class T>
inline void vexp(const T* x, T* y, std::size_t n) {
  if constexpr (std::is_same_v<T, float> || std::is_same_v<T, double>) {
#if defined(SEDLOSS_HAS_EIGEN_SIMD)
    namespace ei = Eigen::internal;
    using P = eigen_simd::packet<T>;
    constexpr std::size_t w = Eigen::internal::packet_traits<T>::size;
    if constexpr (w > 1) {
      std::size_t i = 0;
      for (; i + w <= n; i += w)
        ei::pstoreu(y + i, eigen_simd::exp_packet<T>(ei::ploadu<P>(x + i)));
      if (i < n) {
        T buffer[w] = {};
        for (std::size_t k = 0; k < n - i; ++k) buffer[k] = x[i + k];
        ei::pstoreu(buffer, eigen_simd::exp_packet<T>(ei::ploadu<P>(buffer)));
        for (std::size_t k = 0; k < n - i; ++k) y[i + k] = buffer[k];
      }
      return;
    }
#elif defined(SEDLOSS_RUNTIME_DISPATCH)
    switch (vector_level()) {
      case 2:
        return vexp_kernel::vexp_avx512(x, y, n);
      case 1:
        return vexp_kernel::vexp_avx2(x, y, n);
      default:
        return vexp_kernel::vexp_body<T, native_vector_bytes>(x, y, n);
    }
#elif defined(SEDLOSS_VECTOR_EXTENSIONS)
    return vexp_kernel::vexp_body<T, native_vector_bytes>(x, y, n);
#endif
  }
  for (std::size_t i = 0; i < n; ++i) y[i] = std::exp(x[i]);
}

}  // namespace sedloss::detail
