// losses/nll.hpp: values and derivatives of both likelihoods.

#include <doctest/doctest.h>

#include <cmath>
#include <vector>

#include "sedloss/sedloss.hpp"
#include "sedloss/testing/gradient_check.hpp"
#include "test_data.hpp"

using sedloss::span;
using test_data::random_vector;

TEST_CASE("NLL kernel: values and derivatives of both likelihoods") {
  using sedloss::likelihood;
  auto v = sedloss::nll(likelihood::laplace, 2.0, std::log(4.0));
  CHECK(v.value == doctest::Approx(0.5 + std::log(4.0)));
  CHECK(v.d_error == doctest::Approx(0.25));
  CHECK(v.d_log_sigma == doctest::Approx(0.5));
  v = sedloss::nll(likelihood::gaussian, 2.0, std::log(4.0));
  CHECK(v.value == doctest::Approx(4.0 / 32.0 + std::log(4.0)));
  CHECK(v.d_error == doctest::Approx(2.0 / 16.0));
  CHECK(v.d_log_sigma == doctest::Approx(1.0 - 4.0 / 16.0));
  for (auto kind : {likelihood::laplace, likelihood::gaussian})
    for (double e : {0.0, 0.3, 7.0})
      for (double s : {-2.0, 0.1, 3.0}) {
        const std::vector<double> at{e, s};
        const auto r0 = sedloss::nll(kind, e, s);
        const std::vector<double> grad{r0.d_error, r0.d_log_sigma};
        const auto r = sedloss::testing::check_gradient<double>(
            [&](span<const double> y) { return sedloss::nll(kind, y[0], y[1]).value; }, at, grad);
        INFO(r.report);
        CHECK(r.ok);
      }
  // extreme log σ stays finite in double
  v = sedloss::nll(likelihood::laplace, 3.0, -100.0);
  CHECK(std::isfinite(v.value));
  CHECK(std::isfinite(v.d_log_sigma));
  v = sedloss::nll(likelihood::gaussian, 3.0, 100.0);
  CHECK(v.value == doctest::Approx(100.0));
}
