// losses/inliers.hpp: every rule by hand, and the vectorised flags of the fused loss
// (detail::inlier_flags) against is_inlier.

#include <doctest/doctest.h>

#include <cmath>
#include <cstddef>
#include <vector>

#include "sedloss/sedloss.hpp"
#include "test_data.hpp"

using sedloss::span;
using test_data::random_vector;

TEST_CASE("inlier rules: every branch") {
  using sedloss::inlier_rule;
  const double mu = 2.0, b = 1.0;
  CHECK(sedloss::is_inlier({inlier_rule::none, 3}, 1e9, mu, b));
  CHECK(sedloss::is_inlier({inlier_rule::fixed, 5}, 4.9, mu, b));
  CHECK_FALSE(sedloss::is_inlier({inlier_rule::fixed, 5}, 5.0, mu, b));
  CHECK(sedloss::is_inlier({inlier_rule::adaptive, 3}, 4.9, mu, b));
  CHECK_FALSE(sedloss::is_inlier({inlier_rule::adaptive, 3}, 5.0, mu, b));
  CHECK_FALSE(sedloss::is_inlier({inlier_rule::adaptive, 0.5}, 1.0, mu, b));  // below μ − k b
  CHECK(sedloss::is_inlier({inlier_rule::adaptive_one_sided, 0.5}, 1.0, mu,
                           b));  // one-sided keeps it
  CHECK_FALSE(sedloss::is_inlier({inlier_rule::adaptive_one_sided, 3}, 5.0, mu, b));
  CHECK_FALSE(sedloss::is_inlier({inlier_rule::adaptive, 3}, 2.0, mu, 0.0));  // b = 0
  CHECK_THROWS_AS(sedloss::check_inlier_options({inlier_rule::fixed, 0.0}),
                  sedloss::invalid_argument);
  CHECK_THROWS_AS(sedloss::check_inlier_options({inlier_rule::adaptive, -1.0}),
                  sedloss::invalid_argument);
}

TEST_CASE("inlier rules: detail::inlier_flags equals is_inlier, both edges of the band") {
  using sedloss::inlier_rule;
  const std::vector<double> errors = random_vector(257, 41, 0.0, 12.0);
  // (μ, b, k) with μ − k·b > 0 (the two-sided band has a lower edge above 0), < 0, and b = 0;
  // plus errors exactly on the edges.
  const double settings[][3] = {{5.0, 2.0, 1.0}, {5.0, 2.0, 0.5}, {2.0, 3.0, 3.0}, {4.0, 0.0, 3.0}};
  for (const auto& [mean, std, k] : settings) {
    std::vector<double> x = errors;
    x.push_back(mean - k * std);
    x.push_back(mean + k * std);
    x.push_back(k);
    for (auto rule : {inlier_rule::none, inlier_rule::fixed, inlier_rule::adaptive,
                      inlier_rule::adaptive_one_sided}) {
      const sedloss::inlier_options o{rule, k};
      std::vector<double> flags(x.size(), -1.0);
      sedloss::detail::inlier_flags(o, mean, std, x.data(), x.size(), flags.data());
      std::size_t below_band = 0;
      for (std::size_t t = 0; t < x.size(); ++t) {
        CAPTURE(int(rule));
        CAPTURE(mean);
        CAPTURE(std);
        CAPTURE(k);
        CAPTURE(x[t]);
        CHECK(flags[t] == (sedloss::is_inlier(o, x[t], mean, std) ? 1.0 : 0.0));
        below_band += x[t] <= mean - k * std ? 1 : 0;
      }
      // the settings with a lower edge above 0 do test it
      if (mean - k * std > 0.0) CHECK(below_band > 1);
    }
  }
}
