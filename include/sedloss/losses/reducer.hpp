#pragma once
/// \file reducer.hpp
/// Hook for data-parallel training: N processes that each hold a part of a batch compute the
/// loss of the whole batch and the gradient of their own part.

#include <cstddef>

namespace sedloss {

/// Cross-process sum. `sed_loss_scale` calls `all_reduce_sum` on its partial sums at each stage
/// (valid count and Σε; Σ(ε−μ)²; histogram sums, NLL sums and inlier count; centre gradients).
/// After the call every process must hold the element-wise sum over all processes, in place.
/// All processes must call the loss with the same options (the same number of calls follows).
/// An exception thrown on one process (bad input) is not propagated to the others.
struct reducer {
  virtual ~reducer() = default;
  /// In place: data[k] = Σ_over_processes data[k] for k < count.
  virtual void all_reduce_sum(double* data, std::size_t count) const = 0;
};

}  // namespace sedloss
