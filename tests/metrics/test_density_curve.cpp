// metrics/density_curve.hpp: curves by hand, ties, small sets, a sort-based oracle, the
// closed form of the optimal D1 AUC.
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

TEST_CASE("density curve: hand-computed, ties, empty and small sets") {
  {
    const std::vector<double> key{4, 3, 2, 1}, value{10, 20, 30, 40};
    const auto c = density_curve(key, value, 5);
    check_close(c, {0, 40, 35, 30, 25}, 1e-15);
    CHECK(curve_auc(c) == doctest::Approx(25.0 * (20 + 37.5 + 32.5 + 27.5)));
  }
  {  // tie rule: key 1 group {0, 10} straddles cut 1; key 2 group {20, 40} straddles cut 3
    const std::vector<double> key{2, 1, 2, 1}, value{20, 0, 40, 10};
    check_close(density_curve(key, value, 5), {0, 5, 5, 40.0 / 3.0, 17.5}, 1e-15);
  }
  {  // all tied: every point is the overall mean
    const std::vector<double> key(6, 7.0), value{1, 2, 3, 4, 5, 9};
    check_close(density_curve(key, value, 4), {0, 4, 4, 4}, 1e-15);
  }
  {  // N = 3 with 21 points: cuts ⌊i·3/20⌋, points with no pixel are 0
    const std::vector<double> key{3, 1, 2}, value{3, 1, 2};
    const auto c = density_curve(key, value);
    REQUIRE(c.size() == 21);
    CHECK(c[6] == 0.0);   // ⌊6·3/20⌋ = 0
    CHECK(c[7] == 1.0);   // ⌊7·3/20⌋ = 1
    CHECK(c[14] == 1.5);  // 2
    CHECK(c[20] == 2.0);  // 3
  }
  CHECK(std::isnan(density_curve({}, {}, 21)[3]));
  CHECK_THROWS_AS(density_curve({}, {}, 1), sedloss::invalid_argument);
}

TEST_CASE("density curve: equals a sort-based oracle on random data, with and without ties") {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 20; ++trial) {
    const std::size_t n = 1 + rng() % 3000;
    const bool ties = trial % 2 == 1;
    std::vector<double> key(n), value(n);
    std::uniform_real_distribution<double> u(0, 10);
    for (std::size_t i = 0; i < n; ++i) {
      key[i] = ties ? std::floor(u(rng)) : u(rng);  // ties: 10 distinct keys
      value[i] = u(rng);
    }
    const int points = trial < 10 ? 21 : 2 + static_cast<int>(rng() % 50);
    const auto fast = density_curve(key, value, points);
    check_close(fast, oracle_density(key, value, points), 1e-12);
    // the result does not depend on the input order (nor the selection algorithm)
    std::vector<std::size_t> perm(n);
    std::iota(perm.begin(), perm.end(), 0);
    std::shuffle(perm.begin(), perm.end(), rng);
    std::vector<double> k2(n), v2(n);
    for (std::size_t i = 0; i < n; ++i) {
      k2[i] = key[perm[i]];
      v2[i] = value[perm[i]];
    }
    check_close(density_curve(k2, v2, points), fast, 1e-12);
  }
}

TEST_CASE("optimal D1 AUC closed form") {
  CHECK(optimal_d1_auc(0.0) == 0.0);
  CHECK(optimal_d1_auc(1.0) == 100.0);
  CHECK(optimal_d1_auc(0.5) == doctest::Approx(100 * (0.5 + 0.5 * std::log(0.5))));
  // it is the continuum limit of the D1 curve ranked by the outlier indicator
  const std::size_t n = 200000;
  std::vector<double> indicator(n);
  for (std::size_t i = 0; i < n; ++i) indicator[i] = i % 10 < 3 ? 1.0 : 0.0;  // b = 0.3
  // 21-point trapezoid slightly over-estimates the concave-up integral
  const double trapezoid = curve_auc(density_curve(indicator, indicator));
  CHECK(trapezoid == doctest::Approx(optimal_d1_auc(0.3)).epsilon(0.05));
  CHECK_THROWS_AS(optimal_d1_auc(1.5), sedloss::invalid_argument);
}
