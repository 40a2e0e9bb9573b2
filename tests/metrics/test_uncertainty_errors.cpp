// metrics/uncertainty_errors.hpp: APE mean, APE median (tie rule) and Pearson by hand.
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

TEST_CASE("APE mean, APE median (with the tie rule) and Pearson: hand-computed") {
  const std::vector<double> error{0, 0.5, 4, 6}, sigma{0.2, 0.1, 2, 3};
  CHECK(ape_mean(error, sigma) == doctest::Approx((0.2 + 0.4 + 2 + 3) / 4));
  CHECK(ape_median(error, sigma) == doctest::Approx(0.4));  // ⌊0.95·4⌋ = 3 pixels: 0.2, 0.4, 2
  CHECK(pearson(error, sigma) == doctest::Approx(12.1375 / std::sqrt(24.6875 * 6.0275)));
  {  // ⌊0.95·3⌋ = 2: ε = 1 is shared by two pixels that straddle the cut -> weight 1/2 each
    const std::vector<double> e{0, 1, 1}, s{0.5, 0, 3};
    CHECK(ape_median(e, s) == doctest::Approx(0.75));
    const std::vector<double> e2{1, 1, 0}, s2{3, 0, 0.5};  // other order, same answer
    CHECK(ape_median(e2, s2) == doctest::Approx(0.75));
  }
  {  // even count: mean of the two middle values
    const std::vector<double> e{1, 2, 3, 4, 5, 100}, s{0, 0, 0, 0, 0, 0};
    CHECK(ape_median(e, s, 4.0 / 6.0 + 1e-12) == doctest::Approx(2.5));
  }
  const std::vector<double> flat{1, 1, 1};
  CHECK(std::isnan(pearson(flat, error.size() == 4 ? std::vector<double>{1, 2, 3} : flat)));
  CHECK(std::isnan(ape_median(std::vector<double>{}, std::vector<double>{})));
}
