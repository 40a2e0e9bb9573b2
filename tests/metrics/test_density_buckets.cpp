// density_curve (one bucket ranking) against the full-sort tie-rule oracle on keys that stress
// the buckets: ties, ±0, quantised values, one far key (one huge bucket), negative keys over many
// binades, all keys equal, infinities (metrics_oracle::stress_keys).
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "metrics_oracle.hpp"
#include "sedloss/metrics/density_curve.hpp"

TEST_CASE("density curve: bucket selection equals a sort-based oracle on adversarial keys") {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> g(0, 1);
  for (int trial = 0; trial < 27; ++trial) {
    const std::size_t n = trial < 18 ? 1 + rng() % 20000 : 1 + rng() % 40;
    const std::vector<double> k = metrics_oracle::stress_keys(trial, n, rng);
    std::vector<double> v(n);
    for (double& x : v) x = std::fabs(g(rng)) * 3;
    const int points = 2 + static_cast<int>(rng() % 40);
    const auto fast = sedloss::metrics::density_curve(k, v, points);
    const auto slow = metrics_oracle::oracle_density(k, v, points);
    for (int i = 0; i < points; ++i)
      CHECK(fast[static_cast<std::size_t>(i)] ==
            doctest::Approx(slow[static_cast<std::size_t>(i)]).epsilon(1e-10));
  }
}
