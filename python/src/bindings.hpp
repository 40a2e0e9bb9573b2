#pragma once
/// \file bindings.hpp
/// The two halves of the extension module `sedloss._C`: the loss on torch tensors
/// (torch_bindings.cpp, the only translation unit that includes torch) and the evaluation
/// metrics on numpy arrays (metrics_bindings.cpp, pybind11 and the core only).

#include <pybind11/pybind11.h>

namespace sedloss::python {

/// Adds `evaluate_arrays`, `evaluate_files` and the class `Accumulator` to `m`.
void bind_metrics(pybind11::module_& m);

}  // namespace sedloss::python
