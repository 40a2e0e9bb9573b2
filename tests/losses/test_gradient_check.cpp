// testing/gradient_check.hpp: the checker accepts a true gradient and reports a wrong one.

#include <doctest/doctest.h>

#include <cmath>
#include <vector>

#include "sedloss/sedloss.hpp"
#include "sedloss/testing/gradient_check.hpp"
#include "test_data.hpp"

using sedloss::span;
using test_data::random_vector;

TEST_CASE_TEMPLATE("gradient checker: accepts the true gradient, reports a wrong one", T, double,
                   float) {
  // f(x) = Σ x_i³ / 3 + x_0 x_1, ∇f = x_i² + [x_1, x_0, 0, ...]
  const std::vector<T> x{T(0.5), T(-1.25), T(2.0), T(3.5)};
  auto f = [](span<const T> y) {
    double v = double(y[0]) * double(y[1]);
    for (T yi : y) v += double(yi) * double(yi) * double(yi) / 3.0;
    return v;
  };
  std::vector<double> g{0.25 - 1.25, 1.5625 + 0.5, 4.0, 12.25};
  sedloss::testing::gradient_check_options o;
  o.tolerance = std::is_same_v<T, double> ? 1e-8 : 1e-3;
  const auto good = sedloss::testing::check_gradient<T>(f, x, g, o);
  INFO(good.report);
  CHECK(good.ok);
  o.order = 4;
  CHECK(sedloss::testing::check_gradient<T>(f, x, g, o).ok);
  g[2] *= 1.01;
  const auto bad = sedloss::testing::check_gradient<T>(f, x, g, o);
  CHECK_FALSE(bad.ok);
  CHECK(bad.worst_index == 2);
  CHECK(bad.report.find("FAILED") != std::string::npos);
  CHECK(bad.report.find("index 2 of 4") != std::string::npos);
}
