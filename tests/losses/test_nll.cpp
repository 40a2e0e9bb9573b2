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

TEST_CASE_TEMPLATE("nll_mean: the mean of the kernel over the mask, with its gradients", T, double,
                   float) {
  using namespace sedloss;
  const std::vector<T> e{T(0.5), T(2.0), T(1.0), T(4.0)}, s{T(0.0), T(0.5), T(-1.0), T(2.0)};
  const std::vector<std::uint8_t> mask{1, 0, 1, 1};
  for (const likelihood kind : {likelihood::laplace, likelihood::gaussian}) {
    std::vector<T> ge(4, T(9)), gs(4, T(9));
    const double mean = nll_mean<T>(kind, e, s, mask, ge, gs);
    double want = 0;
    for (int i : {0, 2, 3}) want += nll(kind, double(e[i]), double(s[i])).value;
    CHECK(mean == doctest::Approx(want / 3.0).epsilon(1e-15));
    CHECK(ge[1] == T(0));
    CHECK(gs[1] == T(0));
    for (int i : {0, 2, 3}) {
      const nll_value v = nll(kind, double(e[i]), double(s[i]));
      CHECK(double(ge[i]) == doctest::Approx(v.d_error / 3.0));
      CHECK(double(gs[i]) == doctest::Approx(v.d_log_sigma / 3.0));
    }
  }
  const std::vector<std::uint8_t> none(4, 0);
  std::vector<T> ge(4, T(9));
  CHECK(nll_mean<T>(likelihood::laplace, e, s, none, ge) == 0.0);
  CHECK(ge == std::vector<T>(4, T(0)));
  CHECK_THROWS_WITH_AS(nll_mean<T>(likelihood::laplace, e, std::vector<T>(3)),
                       "nll_mean: argument 'log_sigma' has 3 elements, 'error' has 4",
                       invalid_argument);
}
