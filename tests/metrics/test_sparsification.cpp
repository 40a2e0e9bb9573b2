// metrics/sparsification.hpp: curves, AUSE and AURG by hand and against Poggi et al.'s
// percentile procedure.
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

TEST_CASE("sparsification: hand-computed curves, AUSE, AURG") {
  const std::vector<double> value{1, 2, 3, 4, 5};
  {
    const std::vector<double> key{1, 2, 3, 4, 5};  // perfect ranking
    const auto s = sparsification(key, value, 5);
    check_close(s.curve, {3, 2.5, 2, 1.5, 1, 0}, 1e-15);
    CHECK(s.ause == doctest::Approx(0.0));
    CHECK(s.aurg == doctest::Approx(3.0 - 1.7));
  }
  {
    const std::vector<double> key{5, 4, 3, 2, 1};  // the worst ranking
    const auto s = sparsification(key, value, 5);
    check_close(s.curve, {3, 3.5, 4, 4.5, 5, 0}, 1e-15);
    CHECK(s.ause == doctest::Approx(3.7 - 1.7));
    CHECK(s.aurg == doctest::Approx(3.0 - 3.7));
  }
}

TEST_CASE("sparsification: equals Poggi's percentile procedure, with and without ties") {
  std::mt19937 rng(11);
  for (int trial = 0; trial < 12; ++trial) {
    const std::size_t n = 1 + rng() % 2000;
    std::vector<double> key(n), value(n);
    std::uniform_real_distribution<double> u(0, 5);
    for (std::size_t i = 0; i < n; ++i) {
      key[i] = trial % 2 ? std::round(u(rng)) : u(rng);
      value[i] = u(rng);
    }
    const int intervals = trial < 6 ? 50 : 1 + static_cast<int>(rng() % 60);
    const auto s = sparsification(key, value, intervals);
    const auto expected = oracle_sparsification(key, value, intervals);
    check_close(s.curve, expected, 1e-12);
    const auto expected_oracle = oracle_sparsification(value, value, intervals);
    check_close(s.oracle, expected_oracle, 1e-12);
    CHECK(s.ause == doctest::Approx(trapz(expected) - trapz(expected_oracle)));
  }
}

TEST_CASE("sparsification_pair: both curves as two sparsification() calls, bit for bit") {
  std::mt19937 rng(5);
  std::exponential_distribution<double> ex(1.0);
  for (const int n : {1, 2, 50, 5000, 30000}) {
    std::vector<double> key, error, outlier;
    for (int i = 0; i < n; ++i) {
      key.push_back(std::round(ex(rng) * 32) / 32);  // ties
      error.push_back(std::round(ex(rng) * 256) / 256);
      outlier.push_back(error.back() > 3.0 ? 1.0 : 0.0);
    }
    const auto pair = sparsification_pair(key, error, outlier, 50);
    const auto a = sparsification(key, error, 50), b = sparsification(key, outlier, 50);
    CHECK(pair[0].curve == a.curve);
    CHECK(pair[0].oracle == a.oracle);
    CHECK(pair[1].curve == b.curve);
    CHECK(pair[1].oracle == b.oracle);
    CHECK(pair[0].ause == a.ause);
    CHECK(pair[1].aurg == b.aurg);
  }
}
