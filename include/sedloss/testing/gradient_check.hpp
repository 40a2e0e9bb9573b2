#pragma once
/// \file gradient_check.hpp
/// Central-difference gradient checker (in the spirit of ceres' GradientChecker): compares an
/// analytic gradient of a scalar function with numeric derivatives and reports the worst index.

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "sedloss/error.hpp"
#include "sedloss/view.hpp"

namespace sedloss::testing {

struct gradient_check_options {
  /// Accuracy order of the central stencil: 2 = (f(x+h) − f(x−h))/2h; 4 = the five-point
  /// stencil (8[f(x+h) − f(x−h)] − [f(x+2h) − f(x−2h)])/12h.
  int order = 2;
  /// Relative step: h_i = step · max(1, |x_i|). 0 = the optimum for the order, balancing
  /// truncation O(h^order) against rounding O(eps/h): cbrt(eps) for order 2, eps^(1/5) for 4,
  /// eps the machine epsilon of Scalar.
  double step = 0.0;
  /// Largest accepted relative error.
  double tolerance = 1e-6;
  /// Denominator floor of the relative error, as a fraction of max_k |numeric_k| (so entries
  /// that are tiny next to the largest one are judged on the gradient's scale).
  double relative_floor = 1e-3;
};

struct gradient_check_result {
  bool ok = true;
  double max_relative_error = 0.0;
  std::size_t worst_index = 0;
  double analytic_at_worst = 0.0;
  double numeric_at_worst = 0.0;
  std::vector<double> numeric;  ///< the numeric gradient
  std::string report;           ///< one readable line, e.g. for doctest INFO/CHECK_MESSAGE
};

/// Numeric gradient of f at x by central differences (f receives a modified copy of x).
template <class Scalar, class Function>
std::vector<double> numeric_gradient(Function&& f, span<const Scalar> x, double step = 0.0,
                                     int order = 2) {
  SEDLOSS_CHECK(order == 2 || order == 4,
                "numeric_gradient: argument 'order' is " << order << ", need 2 or 4");
  const double eps = std::numeric_limits<Scalar>::epsilon();
  const double rel = step > 0.0 ? step : (order == 2 ? std::cbrt(eps) : std::pow(eps, 0.2));
  std::vector<Scalar> work(x.begin(), x.end());
  std::vector<double> grad(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    const Scalar original = work[i];
    // A step that is an exact difference of two Scalar values (x + h − x == h).
    const auto nominal =
        static_cast<Scalar>(rel * std::max(1.0, std::fabs(static_cast<double>(original))));
    const Scalar h = (original + nominal) - original;
    auto at = [&](Scalar offset) {
      work[i] = original + offset;
      const double v = static_cast<double>(f(span<const Scalar>(work)));
      work[i] = original;
      return v;
    };
    const double d1 = at(h) - at(-h);
    const double hd = static_cast<double>(h);
    grad[i] = order == 2 ? d1 / (2.0 * hd) : (8.0 * d1 - (at(2 * h) - at(-2 * h))) / (12.0 * hd);
  }
  return grad;
}

/// Checks `analytic` (size of x) against numeric_gradient(f, x).
/// Relative error at i: |a_i − n_i| / max(|a_i|, |n_i|, relative_floor · max_k |n_k|, tiny).
template <class Scalar, class Function, class Analytic>
gradient_check_result check_gradient(Function&& f, span<const Scalar> x, const Analytic& analytic,
                                     const gradient_check_options& options = {}) {
  detail::check_size("check_gradient", "analytic", static_cast<std::size_t>(analytic.size()), "x",
                     x.size());
  gradient_check_result r;
  r.numeric = numeric_gradient<Scalar>(f, x, options.step, options.order);
  double scale = 0.0;
  for (double v : r.numeric) scale = std::max(scale, std::fabs(v));
  const double floor = std::max(options.relative_floor * scale, std::numeric_limits<double>::min());
  for (std::size_t i = 0; i < x.size(); ++i) {
    const double a = static_cast<double>(analytic[i]), nu = r.numeric[i];
    const double err = std::fabs(a - nu) / std::max({std::fabs(a), std::fabs(nu), floor});
    // A NaN error is the worst possible and stays reported.
    const bool worse =
        std::isnan(err) ? !std::isnan(r.max_relative_error) : err > r.max_relative_error;
    if (i == 0 || worse) {
      r.max_relative_error = err;
      r.worst_index = i;
      r.analytic_at_worst = a;
      r.numeric_at_worst = nu;
    }
  }
  r.ok = r.max_relative_error <= options.tolerance;
  std::ostringstream s;
  s << "gradient check " << (r.ok ? "passed" : "FAILED") << ": max relative error "
    << r.max_relative_error << " (tolerance " << options.tolerance << ") at index " << r.worst_index
    << " of " << x.size() << ": analytic " << r.analytic_at_worst << ", numeric "
    << r.numeric_at_worst << ", scale " << scale;
  r.report = s.str();
  return r;
}

}  // namespace sedloss::testing
