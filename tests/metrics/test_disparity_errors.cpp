// metrics/disparity_errors.hpp: EPE, D1, bad-k and the validity rule by hand; input errors.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <vector>

#include "metrics_oracle.hpp"
#include "sedloss/metrics/metrics.hpp"

using namespace sedloss::metrics;
using namespace metrics_oracle;
using sedloss::span;

TEST_CASE_TEMPLATE("disparity errors: hand-computed EPE, D1, bad-k and validity", Scalar, float,
                   double) {
  // valid: (1 vs 1.5), (2 vs 2), (3 vs 7), (10 vs 4), (103.5 vs 100); invalid: gt 0, gt 250
  const std::vector<Scalar> pred{1, 2, 3, 10, 103.5, 5, 5};
  const std::vector<Scalar> gt{1.5, 2, 7, 4, 100, 0, 250};
  const disparity_errors e = compute_disparity_errors<Scalar>(pred, gt);
  CHECK(e.count == 5);
  CHECK(e.epe == doctest::Approx((0.5 + 0 + 4 + 6 + 3.5) / 5));
  // D1: 4 > 3 and 4/7 > 5 %; 6 > 3 and 6/4 > 5 %; 3.5 > 3 but 3.5/100 < 5 % -> not an outlier
  CHECK(e.d1 == doctest::Approx(2.0 / 5));
  REQUIRE(e.bad.size() == 3);
  CHECK(e.bad[0] == doctest::Approx(3.0 / 5));  // ε > 1: 4, 6, 3.5
  CHECK(e.bad[1] == doctest::Approx(3.0 / 5));
  CHECK(e.bad[2] == doctest::Approx(3.0 / 5));
  CHECK(bad_fraction<Scalar>(pred, gt, 0.25) == doctest::Approx(4.0 / 5));
  metric_options o;
  o.max_disp = 50;  // gt 100 is now invalid
  CHECK(epe<Scalar>(pred, gt, o) == doctest::Approx(10.5 / 4));
  CHECK(d1<Scalar>(pred, gt, o) == doctest::Approx(0.5));
  // an explicit mask replaces the rule
  const std::vector<std::uint8_t> mask{0, 0, 0, 0, 0, 1, 0};
  CHECK(epe<Scalar>(pred, gt, {}, mask) == doctest::Approx(5.0));
  // no valid pixel: NaN
  const std::vector<Scalar> none{0, 0};
  CHECK(std::isnan(epe<Scalar>(none, none)));
}

TEST_CASE("disparity errors: bad input names the problem") {
  const std::vector<float> a{1, 2, 3}, b{1, 2};
  CHECK_THROWS_AS(compute_disparity_errors<float>(a, b), sedloss::invalid_argument);
  const std::vector<float> nan_pred{1, std::nanf(""), 3}, gt{1, 2, 3};
  CHECK_THROWS_WITH_AS(compute_disparity_errors<float>(nan_pred, gt), doctest::Contains("pixel 1"),
                       sedloss::invalid_argument);
  const std::vector<float> sigma{1, -1, 1};
  CHECK_THROWS_WITH_AS(gather<float>(gt, gt, sigma, uncertainty_kind::sigma),
                       doctest::Contains("negative"), sedloss::invalid_argument);
  CHECK_THROWS_AS(gather<float>(gt, gt, {}, uncertainty_kind::sigma), sedloss::invalid_argument);
}
