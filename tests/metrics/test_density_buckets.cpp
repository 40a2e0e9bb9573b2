// The bucket multi-selection of tie_rule_prefix_sums against an independent sort-based tie-rule
// oracle on inputs that stress the buckets: negative keys, ±0 ties, few distinct keys, one far
// key (one huge bucket), all keys equal.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "metrics_oracle.hpp"
#include "sedloss/metrics/density_curve.hpp"

namespace {
std::vector<double> oracle_curve(const std::vector<double>& k, const std::vector<double>& v,
                                 int points) {
  const std::size_t n = k.size();
  std::vector<double> sorted = k;
  std::sort(sorted.begin(), sorted.end());
  std::vector<double> c(static_cast<std::size_t>(points), 0.0);
  for (int i = 1; i < points; ++i) {
    const std::size_t cut = static_cast<std::size_t>(i) * n / static_cast<std::size_t>(points - 1);
    if (cut == 0) continue;
    const metrics_oracle::split h = metrics_oracle::split_at(k, v, sorted[cut - 1]);
    c[static_cast<std::size_t>(i)] =
        (h.sum_less +
         static_cast<double>(cut - h.less) * (h.sum_equal / static_cast<double>(h.equal))) /
        static_cast<double>(cut);
  }
  return c;
}
}  // namespace

TEST_CASE("density curve: bucket selection equals a sort-based oracle on adversarial keys") {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> g(0, 1);
  for (int trial = 0; trial < 24; ++trial) {
    const std::size_t n = trial < 12 ? 1 + rng() % 20000 : 1 + rng() % 40;
    std::vector<double> k(n), v(n);
    for (std::size_t i = 0; i < n; ++i) {
      switch (trial % 6) {
        case 0:
          k[i] = g(rng);
          break;
        case 1:
          k[i] = rng() % 5 == 0 ? 1.0 : (rng() % 2 ? 0.0 : -0.0);
          break;
        case 2:
          k[i] = std::floor(g(rng) * 3);
          break;
        case 3:
          k[i] = i == 0 ? 1e300 : 1.0 + 1e-12 * static_cast<double>(rng() % 1000);
          break;
        case 4:
          k[i] = -std::exp(g(rng) * 5);
          break;
        default:
          k[i] = 7.0;
          break;
      }
      v[i] = std::fabs(g(rng)) * 3;
    }
    const int points = 2 + static_cast<int>(rng() % 40);
    const auto fast = sedloss::metrics::density_curve(k, v, points);
    const auto slow = oracle_curve(k, v, points);
    for (int i = 0; i < points; ++i)
      CHECK(fast[static_cast<std::size_t>(i)] ==
            doctest::Approx(slow[static_cast<std::size_t>(i)]).epsilon(1e-10));
  }
}
