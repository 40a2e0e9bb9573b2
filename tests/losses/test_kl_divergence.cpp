// losses/kl_divergence.hpp: a value by hand, both gradients, zero bins, errors.

#include <doctest/doctest.h>

#include <cmath>
#include <vector>

#include "sedloss/sedloss.hpp"
#include "sedloss/testing/gradient_check.hpp"
#include "test_data.hpp"

using sedloss::span;
using test_data::random_vector;

TEST_CASE("KL divergence: hand value, gradients, zero bins, errors") {
  const std::vector<double> p{0.5, 0.5}, q{0.25, 0.75};
  std::vector<double> gp(2), gq(2);
  const double kl = sedloss::kl_divergence(p, q, gp, gq);
  CHECK(kl == doctest::Approx(0.5 * std::log(2.0) + 0.5 * std::log(2.0 / 3.0)).epsilon(1e-15));
  CHECK(gp[0] == doctest::Approx(std::log(2.0) + 1.0));
  CHECK(gq[1] == doctest::Approx(-2.0 / 3.0));
  CHECK(sedloss::kl_divergence(p, p) == 0.0);
  const auto pr = random_vector(9, 31, 0.05, 1), qr = random_vector(9, 37, 0.05, 1);
  std::vector<double> gpr(9), gqr(9);
  sedloss::kl_divergence(pr, qr, gpr, gqr);
  auto rp = sedloss::testing::check_gradient<double>(
      [&](span<const double> a) { return sedloss::kl_divergence(a, qr); }, pr, gpr);
  auto rq = sedloss::testing::check_gradient<double>(
      [&](span<const double> a) { return sedloss::kl_divergence(pr, a); }, qr, gqr);
  INFO(rp.report << " / " << rq.report);
  CHECK(rp.ok);
  CHECK(rq.ok);
  const std::vector<double> z{0.0, 1.0};
  CHECK(sedloss::kl_divergence(z, q, gp, gq) == doctest::Approx(std::log(4.0 / 3.0)));
  CHECK(gp[0] == 0.0);
  CHECK_THROWS_AS(sedloss::kl_divergence(p, z), sedloss::invalid_argument);
  const std::vector<double> three{0.2, 0.3, 0.5};
  CHECK_THROWS_WITH_AS(sedloss::kl_divergence(p, three), doctest::Contains("3 elements"),
                       sedloss::invalid_argument);
}
