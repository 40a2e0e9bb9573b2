// losses/moments.hpp: μ and the unbiased b, degenerate sizes, the VJP against central differences.

#include <doctest/doctest.h>

#include <cmath>
#include <vector>

#include "sedloss/sedloss.hpp"
#include "sedloss/testing/gradient_check.hpp"
#include "test_data.hpp"

using sedloss::span;
using test_data::random_vector;

TEST_CASE("moments: hand values, degenerate sizes, VJP against finite differences") {
  const std::vector<double> x{1, 2, 3, 4};
  auto m = sedloss::compute_moments<double>(x);
  CHECK(m.count == 4);
  CHECK(m.mean == 2.5);
  CHECK(m.std == doctest::Approx(std::sqrt(5.0 / 3.0)).epsilon(1e-15));
  const std::vector<std::uint8_t> mask{1, 0, 1, 0};
  m = sedloss::compute_moments<double>(x, mask);
  CHECK(m.count == 2);
  CHECK(m.mean == 2.0);
  CHECK(m.std == doctest::Approx(std::sqrt(2.0)));
  const std::vector<double> one{7.0};
  m = sedloss::compute_moments<double>(one);
  CHECK(m.count == 1);
  CHECK(m.mean == 7.0);
  CHECK(m.std == 0.0);
  m = sedloss::compute_moments<double>(span<const double>());
  CHECK(m.count == 0);

  const std::vector<double> v = random_vector(37, 5, -3, 8);
  const double dmu = 0.7, dstd = -1.3;  // random upstream gradient of (μ, b)
  auto f = [&](span<const double> y) {
    const auto mm = sedloss::compute_moments<double>(y);
    return dmu * mm.mean + dstd * mm.std;
  };
  std::vector<double> grad(v.size());
  sedloss::moments_backward<double>(v, sedloss::compute_moments<double>(v), dmu, dstd, grad);
  const auto r = sedloss::testing::check_gradient<double>(f, v, grad);
  INFO(r.report);
  CHECK(r.ok);
  MESSAGE("moments VJP max rel err " << r.max_relative_error);
}
