#pragma once
// The span API's result on test data: what every interop overload must reproduce exactly.

#include <cstddef>
#include <vector>

#include "../losses/test_data.hpp"
#include "sedloss/losses/sed_loss.hpp"

namespace interop_test {

template <class T>
struct span_reference {
  std::vector<T> pred, gt, log_sigma;
  std::vector<T> grad_pred, grad_log_sigma;
  sedloss::sed_loss_options options;  // defaults
  sedloss::scale_breakdown result;
};

/// sed_loss_scale<T> with gradients on test_data::make(n, seed).
template <class T>
span_reference<T> make_span_reference(std::size_t n, unsigned seed) {
  const test_data::sample s = test_data::make(n, seed);
  span_reference<T> r;
  r.pred = test_data::cast<T>(s.pred);
  r.gt = test_data::cast<T>(s.gt);
  r.log_sigma = test_data::cast<T>(s.log_sigma);
  r.grad_pred.resize(n);
  r.grad_log_sigma.resize(n);
  r.result = sedloss::sed_loss_scale<T>(r.pred, r.gt, r.log_sigma, r.options, r.grad_pred,
                                        r.grad_log_sigma);
  return r;
}

}  // namespace interop_test
