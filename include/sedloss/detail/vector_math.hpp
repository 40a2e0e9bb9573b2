#pragma once
/// \file vector_math.hpp
/// Array maths used by the fused kernels. The portable version below is written so that
/// compilers can vectorise it; a SIMD implementation may replace the bodies (same contract).

#include <cmath>
#include <cstddef>

namespace sedloss::detail {

/// y[i] = exp(x[i]) for i < n. `x` and `y` may alias exactly. Relative error ≤ 2 ulp of T.
template <class T>
inline void vexp(const T* x, T* y, std::size_t n) {
  for (std::size_t i = 0; i < n; ++i) y[i] = std::exp(x[i]);
}

}  // namespace sedloss::detail
