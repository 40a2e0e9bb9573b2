// Tests of sedloss::detail::vexp against an independent reference: std::exp in double for
// float arguments, std::exp in long double for double arguments (80-bit on x86-64). Every
// implementation compiled into this binary is tested (on x86-64 the AVX-512 and AVX2 variants too,
// where the CPU runs them).

#include <doctest/doctest.h>

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <type_traits>
#include <vector>

#include "sedloss/detail/vector_math.hpp"

namespace {

template <class T>
using vexp_function = void (*)(const T*, T*, std::size_t);

template <class T>
struct implementation {
  std::string name;
  vexp_function<T> run;
  double max_ulp = 2.0;  ///< where exp(x) is a normal number
};

#if defined(SEDLOSS_HAS_EIGEN_SIMD)
constexpr double public_vexp_max_ulp = 5.0;  // Eigen 3.4's AVX-512 exp: 4.5 ulp at |x| > 60
#else
constexpr double public_vexp_max_ulp = 2.0;
#endif

/// The public vexp, and each instruction-set variant this CPU can run.
template <class T>
std::vector<implementation<T>> implementations() {
  std::vector<implementation<T>> list{
      {std::string("vexp = ") + sedloss::detail::vexp_implementation(), &sedloss::detail::vexp<T>,
       public_vexp_max_ulp}};
#if defined(SEDLOSS_VECTOR_EXTENSIONS)
  namespace k = sedloss::detail::vexp_kernel;
  list.push_back(
      {"16-byte vectors", [](const T* x, T* y, std::size_t n) { k::vexp_body<T, 16>(x, y, n); }});
#if defined(SEDLOSS_RUNTIME_DISPATCH)
  if (sedloss::detail::vector_level() >= 1) list.push_back({"avx2+fma", &k::vexp_avx2<T>});
  if (sedloss::detail::vector_level() >= 2) list.push_back({"avx512f+fma", &k::vexp_avx512<T>});
#endif
#endif
  return list;
}

/// Reference exp(x) with more precision than T, and the size of one ulp of T at that value
/// (the smallest subnormal below the normal range).
struct reference {
  long double value;
  long double ulp;
};

template <class T>
reference exact_exp(T x) {
  using wider = std::conditional_t<std::is_same_v<T, float>, double, long double>;
  const long double e = static_cast<long double>(std::exp(static_cast<wider>(x)));
  constexpr int digits = std::numeric_limits<T>::digits;
  const long double smallest_normal = static_cast<long double>(std::numeric_limits<T>::min());
  // NaN and ∞ have no ulp (ilogb would return FP_ILOGBNAN = INT_MIN, and INT_MIN − 23 overflows).
  const long double ulp = !std::isfinite(e) ? std::numeric_limits<long double>::quiet_NaN()
                          : e < smallest_normal
                              ? static_cast<long double>(std::numeric_limits<T>::denorm_min())
                              : std::ldexp(1.0L, std::ilogb(static_cast<T>(e)) - (digits - 1));
  return {e, ulp};
}

/// Error of y = vexp(x) in ulps of T; +∞ when y is infinite but exp(x) rounds to a finite value
/// (or the other way round).
template <class T>
double ulp_error(const reference& r, T y) {
  const T rounded = static_cast<T>(r.value);
  if (std::isinf(rounded) || std::isinf(y))
    return rounded == y ? 0.0 : std::numeric_limits<double>::infinity();
  return static_cast<double>(std::fabs(static_cast<long double>(y) - r.value) / r.ulp);
}

template <class T>
double ulp_error(T x, T y) {
  return ulp_error(exact_exp(x), y);
}

struct sweep_result {
  double worst_normal = 0.0;     ///< ulps, where exp(x) is a normal number
  double worst_subnormal = 0.0;  ///< units of the smallest subnormal, where it is not
  double worst_x_normal = 0.0;
  double worst_x_subnormal = 0.0;
  std::size_t zero_mismatches = 0;  ///< exp(x) rounds to 0 but y != 0, or y == 0 but it doesn't
};

template <class T>
sweep_result sweep(const implementation<T>& impl, const std::vector<T>& xs,
                   const std::vector<reference>& refs) {
  std::vector<T> ys(xs.size());
  impl.run(xs.data(), ys.data(), xs.size());
  sweep_result result;
  const long double smallest_normal = static_cast<long double>(std::numeric_limits<T>::min());
  for (std::size_t i = 0; i < xs.size(); ++i) {
    const T x = xs[i];
    if (std::isnan(x)) continue;
    const reference& r = refs[i];
    const T rounded = static_cast<T>(r.value);
    if ((rounded == T(0)) != (ys[i] == T(0))) ++result.zero_mismatches;
    const double e = ulp_error(r, ys[i]);
    if (r.value >= smallest_normal) {
      if (e > result.worst_normal) {
        result.worst_normal = e;
        result.worst_x_normal = static_cast<double>(x);
      }
    } else if (e > result.worst_subnormal) {
      result.worst_subnormal = e;
      result.worst_x_subnormal = static_cast<double>(x);
    }
  }
  return result;
}

template <class T>
std::vector<reference> references(const std::vector<T>& xs) {
  std::vector<reference> refs(xs.size());
  for (std::size_t i = 0; i < xs.size(); ++i) refs[i] = exact_exp(xs[i]);
  return refs;
}

template <class T>
void check_sweep(const implementation<T>& impl, const std::vector<T>& xs,
                 const std::vector<reference>& refs) {
  const sweep_result r = sweep(impl, xs, refs);
  INFO(impl.name << ": worst " << r.worst_normal << " ulp at x = " << r.worst_x_normal
                 << ", subnormal results: worst " << r.worst_subnormal
                 << " at x = " << r.worst_x_subnormal);
  CHECK(r.worst_normal <= impl.max_ulp);
  CHECK(r.worst_subnormal <= 2.0);
  CHECK(r.zero_mismatches == 0);
}

/// Checks every implementation on xs.
template <class T>
void check_sweep_all(const std::vector<T>& xs) {
  const std::vector<reference> refs = references(xs);
  for (const auto& impl : implementations<T>()) check_sweep(impl, xs, refs);
}

float float_from_bits(std::uint32_t bits) {
  float f;
  std::memcpy(&f, &bits, sizeof f);
  return f;
}

double double_from_bits(std::uint64_t bits) {
  double d;
  std::memcpy(&d, &bits, sizeof d);
  return d;
}

/// Every float in [lo, hi].
std::vector<float> every_float(float lo, float hi) {
  std::vector<float> xs;
  for (float x = lo; x <= hi; x = std::nextafter(x, std::numeric_limits<float>::infinity()))
    xs.push_back(x);
  return xs;
}

template <class T>
std::vector<T> special_values() {
  using L = std::numeric_limits<T>;
  using C = sedloss::detail::exp_constants<T>;
  return {T(0),
          -T(0),
          L::infinity(),
          -L::infinity(),
          L::max(),
          L::lowest(),
          L::min(),
          L::denorm_min(),
          -L::denorm_min(),
          L::epsilon(),
          T(1),
          T(-1),
          C::underflow,
          std::nextafter(C::underflow, -L::infinity()),
          C::overflow,
          std::nextafter(C::overflow, L::infinity()),
          std::log(L::min()),
          std::nextafter(std::log(L::min()), T(0)),
          std::nextafter(std::log(L::min()), -L::infinity())};
}

}  // namespace

TEST_CASE("vexp float: sampled bit patterns over the whole range are within 2 ulp") {
  std::vector<float> xs;
  // 4.2 million patterns spread over all 2^32 (a stride co-prime to the exponent field).
  for (std::uint64_t bits = 0; bits <= 0xFFFFFFFFu; bits += 1021)
    xs.push_back(float_from_bits(static_cast<std::uint32_t>(bits)));
  check_sweep_all(xs);
}

TEST_CASE("vexp float: every argument near underflow (below -87) and overflow (above 88)") {
  // The subnormal band, where Eigen-style clamping and glibc's vector expf go wrong or slow.
  std::vector<float> xs = every_float(-105.0f, -86.0f);
  const std::vector<float> high = every_float(88.0f, 89.0f);
  xs.insert(xs.end(), high.begin(), high.end());
  check_sweep_all(xs);
}

TEST_CASE("vexp double: random arguments over the whole range are within 2 ulp") {
  if (std::numeric_limits<long double>::digits < 64) {
    MESSAGE("long double has no extra precision here: double reference skipped");
    return;
  }
  std::mt19937_64 rng(20230613);
  std::vector<double> xs;
  std::uniform_real_distribution<double> wide(-760.0, 720.0);
  std::uniform_real_distribution<double> low(-746.0, -707.0);
  std::uniform_real_distribution<double> high(709.0, 710.0);
  std::uniform_real_distribution<double> small(-1.0, 1.0);
  for (int i = 0; i < 100000; ++i) {
    xs.push_back(wide(rng));
    xs.push_back(low(rng));
    xs.push_back(small(rng));
    xs.push_back(double_from_bits(rng()));
  }
  for (int i = 0; i < 10000; ++i) xs.push_back(high(rng));
  check_sweep_all(xs);
}

TEST_CASE_TEMPLATE("vexp special values: 0, +-inf, NaN, limits and the thresholds", T, float,
                   double) {
  using L = std::numeric_limits<T>;
  for (const auto& impl : implementations<T>()) {
    INFO(impl.name);
    const std::vector<T> xs = special_values<T>();
    std::vector<T> ys(xs.size());
    impl.run(xs.data(), ys.data(), xs.size());
    for (std::size_t i = 0; i < xs.size(); ++i) {
      INFO("x = " << xs[i] << ", vexp = " << ys[i]);
      CHECK(ulp_error(xs[i], ys[i]) <= impl.max_ulp);
    }
    CHECK(ys[0] == T(1));
    CHECK(ys[1] == T(1));
    CHECK(ys[2] == L::infinity());
    CHECK(ys[3] == T(0));
    CHECK(ys[4] == L::infinity());
    CHECK(ys[5] == T(0));
    CHECK(ys[12] == L::denorm_min());  // smallest argument whose exp does not round to 0
    CHECK(ys[13] == T(0));
    CHECK(std::isfinite(ys[14]));  // largest argument whose exp is finite
    CHECK(ys[15] == L::infinity());

    const T nans[] = {L::quiet_NaN(), -L::quiet_NaN(), L::signaling_NaN()};
    T out[3];
    impl.run(nans, out, 3);
    for (T y : out) CHECK(std::isnan(y));
  }
}

TEST_CASE_TEMPLATE("vexp in place (x == y) equals out of place, for every length", T, float,
                   double) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<T> dist(T(-120), T(100));
  for (const auto& impl : implementations<T>()) {
    INFO(impl.name);
    for (std::size_t n : {0u, 1u, 2u, 3u, 7u, 8u, 15u, 16u, 17u, 31u, 33u, 100u, 704u}) {
      std::vector<T> x(n), out(n);
      for (auto& v : x) v = dist(rng);
      impl.run(x.data(), out.data(), n);
      std::vector<T> in_place = x;
      impl.run(in_place.data(), in_place.data(), n);
      // memcmp with n = 0 still needs valid pointers (an empty vector may hold none)
      CHECK((n == 0 || std::memcmp(in_place.data(), out.data(), n * sizeof(T)) == 0));
    }
  }
}

TEST_CASE_TEMPLATE("vexp: each result depends only on its argument, not on position or length", T,
                   float, double) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<T> dist(T(-110), T(90));
  std::vector<T> x(70);
  for (auto& v : x) v = dist(rng);
  for (const auto& impl : implementations<T>()) {
    INFO(impl.name);
    std::vector<T> whole(x.size());
    impl.run(x.data(), whole.data(), x.size());
    for (std::size_t offset = 0; offset < 20; ++offset) {
      for (std::size_t n = 1; offset + n <= x.size(); n += 9) {
        std::vector<T> part(n);
        impl.run(x.data() + offset, part.data(), n);
        CHECK(std::memcmp(part.data(), whole.data() + offset, n * sizeof(T)) == 0);
      }
    }
    // n = 0 touches nothing.
    T sentinel = T(42);
    impl.run(x.data(), &sentinel, 0);
    CHECK(sentinel == T(42));
  }
}

TEST_CASE("vexp: the implementation name is reported") {
  const std::string name = sedloss::detail::vexp_implementation();
  MESSAGE("vexp implementation: " << name);
  CHECK(!name.empty());
}

/// Worst relative error of vexp2_nonpositive_for against exp2 in long double over `xs`; also
/// checks that in-place evaluation gives the same bits.
template <class T>
double exp2_nonpositive_worst(const std::vector<T>& xs) {
  std::vector<T> ys(xs.size());
  sedloss::detail::vexp2_nonpositive_for<sedloss::detail::native_vector_bytes>(xs.data(), ys.data(),
                                                                               xs.size());
  double worst = 0.0;
  for (std::size_t i = 0; i < xs.size(); ++i) {
    const long double ref = std::exp2(static_cast<long double>(xs[i]));
    worst = std::max(worst, static_cast<double>(std::fabs((ys[i] - ref) / ref)));
  }
  std::vector<T> in_place = xs;
  sedloss::detail::vexp2_nonpositive_for<sedloss::detail::native_vector_bytes>(
      in_place.data(), in_place.data(), in_place.size());
  CHECK(std::equal(in_place.begin(), in_place.end(), ys.begin(),
                   [](T a, T b) { return std::memcmp(&a, &b, sizeof a) == 0; }));
  return worst;
}

TEST_CASE("vexp2_nonpositive (double, x in [-1021, 0]) is within 1e-15 relative") {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> wide(-1021.0, 0.0), near(-1.0, 0.0);
  std::vector<double> xs = {0.0, -0.0, -1021.0, -1e-300, -0.5, -1.5, -0.49999999999999994};
  for (int i = 0; i < 50000; ++i) {
    xs.push_back(wide(rng));
    xs.push_back(near(rng));
  }
  const double worst = exp2_nonpositive_worst(xs);
  INFO("worst relative error " << worst);
  CHECK(worst <= 1e-15);
}

TEST_CASE("vexp2_nonpositive (float, x in [-125, 0]) is within 2 ulp") {
  // The soft-histogram kernels' exponentials: 2^(−u²) with |u| ≤ √125 and the softmax shifts.
  // Every 97th float in [-1, -2^-24] (by bit pattern: all exponents, many mantissas), and
  // uniform samples over the whole range.
  std::vector<float> xs = {0.0f, -0.0f, -125.0f, -1e-30f, -0.5f, -1.5f, -124.5f};
  for (std::uint32_t b = 0xB3800000u; b <= 0xBF800000u; b += 97u) {
    float x;
    std::memcpy(&x, &b, sizeof x);
    xs.push_back(x);
  }
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> wide(-125.0f, 0.0f);
  for (int i = 0; i < 200000; ++i) xs.push_back(wide(rng));
  const double worst = exp2_nonpositive_worst(xs);
  INFO("worst relative error " << worst << " (2 ulp = " << 2.0 * FLT_EPSILON << ")");
  CHECK(worst <= 2.0 * FLT_EPSILON);
}

#if defined(SEDLOSS_VECTOR_EXTENSIONS)
TEST_CASE_TEMPLATE("exp2_nonpositive_vectors, negated: 2^(−a) has the bits of 2^v at v = −a", T,
                   float, double) {
  // The kernels' weight 2^{−u²} takes u² itself (the negation folds into the reduction).
  namespace vk = sedloss::detail::vexp_kernel;
  using real = typename vk::vector_types<T, 16>::real;
  constexpr std::size_t lanes = 16 / sizeof(T), N = 3;
  const T top = -sedloss::detail::exp2_floor<T>;
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<T> wide(T(0), top), near(T(0), T(1));
  for (int round = 0; round < 20000; ++round) {
    real a[N], v[N];
    for (std::size_t i = 0; i < N; ++i)
      for (std::size_t l = 0; l < lanes; ++l) {
        const T x = round == 0 ? (l == 0 ? T(0) : (l == 1 ? top : T(0.5)))
                               : (i == 0 ? near(rng) : wide(rng));
        a[i][l] = x;
        v[i][l] = -x;
      }
    vk::exp2_nonpositive_vectors<T, 16, N, true>(a);
    vk::exp2_nonpositive_vectors<T, 16, N>(v);
    REQUIRE(std::memcmp(a, v, sizeof a) == 0);
  }
}
#endif
