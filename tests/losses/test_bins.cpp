// losses/bins.hpp: the schedules α_j, the centres μ + α_j·b and their backward, the option checks.

#include <doctest/doctest.h>

#include <cmath>
#include <vector>

#include "sedloss/sedloss.hpp"
#include "sedloss/testing/gradient_check.hpp"
#include "test_data.hpp"

using sedloss::span;
using test_data::random_vector;

TEST_CASE("bin coefficients: schedules worked by hand") {
  sedloss::bin_options o;
  o.count = 2;
  for (auto schedule : {sedloss::bin_schedule::log, sedloss::bin_schedule::linear}) {
    o.schedule = schedule;
    const auto a = sedloss::bin_coefficients(o);
    REQUIRE(a.size() == 2);
    CHECK(a[0] == 0.0);
    CHECK(a[1] == doctest::Approx(5.0).epsilon(1e-15));
  }
  o.count = 3;
  o.schedule = sedloss::bin_schedule::log;  // 10^(0, log10(6)/2, log10(6)) − 1 = 0, √6 − 1, 5
  auto a = sedloss::bin_coefficients(o);
  CHECK(a[1] == doctest::Approx(std::sqrt(6.0) - 1.0).epsilon(1e-15));
  CHECK(a[2] == doctest::Approx(5.0).epsilon(1e-15));
  o.schedule = sedloss::bin_schedule::linear;
  o.alpha_max = 2.0;
  a = sedloss::bin_coefficients(o);
  CHECK(a == std::vector<double>{0.0, 1.0, 2.0});
  // default: 11 log bins from 0 to 5, increasing, denser near 0
  const auto d = sedloss::bin_coefficients(sedloss::bin_options{});
  REQUIRE(d.size() == 11);
  CHECK(d[10] == doctest::Approx(5.0));
  CHECK(d[1] - d[0] < d[10] - d[9]);
  std::vector<double> centres(11);
  sedloss::bin_centres(d, 2.0, 0.5, centres);
  CHECK(centres[0] == 2.0);
  CHECK(centres[10] == doctest::Approx(4.5));
  const std::vector<double> g = random_vector(11, 3, -1, 1);
  const auto cg = sedloss::bin_centres_backward(d, g);
  double sm = 0, sa = 0;
  for (std::size_t j = 0; j < 11; ++j) {
    sm += g[j];
    sa += g[j] * d[j];
  }
  CHECK(cg.d_loss_d_mean == doctest::Approx(sm));
  CHECK(cg.d_loss_d_std == doctest::Approx(sa));
}

TEST_CASE("bin options are validated") {
  sedloss::bin_options o;
  o.count = 1;
  CHECK_THROWS_AS(sedloss::bin_coefficients(o), sedloss::invalid_argument);
  o.count = 11;
  o.alpha_max = 0.0;
  CHECK_THROWS_WITH_AS(sedloss::bin_coefficients(o), doctest::Contains("alpha_max"),
                       sedloss::invalid_argument);
}
