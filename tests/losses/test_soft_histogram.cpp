// losses/soft_histogram.hpp: values by hand, normalisation, far samples, the backward against
// central differences with a random upstream gradient, argument errors.

#include <doctest/doctest.h>

#include <cmath>
#include <vector>

#include "sedloss/sedloss.hpp"
#include "sedloss/testing/gradient_check.hpp"
#include "test_data.hpp"

using sedloss::span;
using test_data::random_vector;

TEST_CASE("soft histogram: m = 2 by hand") {
  // x = {0, 1}, centres {0, 1}, λ1 = 10, λ2 = 5: w = 10 and 10·e^{−1/5}.
  const std::vector<double> x{0.0, 1.0}, c{0.0, 1.0};
  std::vector<double> h(2);
  sedloss::soft_histogram<double>(x, c, {}, h);
  const double near = 10.0, far = 10.0 * std::exp(-0.2);
  const double p_near = std::exp(near) / (std::exp(near) + std::exp(far));
  // each sample puts p_near in its own bin and 1 − p_near in the other: H = {1/2, 1/2}
  CHECK(h[0] == doctest::Approx(0.5).epsilon(1e-15));
  const std::vector<double> x0{0.0};
  sedloss::soft_histogram<double>(x0, c, {}, h);
  CHECK(h[0] == doctest::Approx(p_near).epsilon(1e-15));
  CHECK(h[1] == doctest::Approx(1.0 - p_near).epsilon(1e-14));
  // masked-out samples do not count; no sample → all zero
  const std::vector<std::uint8_t> mask{1, 0};
  sedloss::soft_histogram<double>(x, c, {}, h, mask);
  CHECK(h[0] == doctest::Approx(p_near).epsilon(1e-15));
  const std::vector<std::uint8_t> none{0, 0};
  sedloss::soft_histogram<double>(x, c, {}, h, none);
  CHECK(h[0] == 0.0);
  CHECK(h[1] == 0.0);
}

TEST_CASE("soft histogram: sums to 1, minimum mass, far samples") {
  const auto x = random_vector(500, 11, 0, 20);
  std::vector<double> c{0, 1, 2, 5, 9, 15};
  std::vector<double> h(c.size());
  sedloss::soft_histogram<double>(x, c, {}, h);
  double total = 0;
  for (double v : h) {
    total += v;
    CHECK(v >= 1.0 / (6.0 * std::exp(10.0)));
  }
  CHECK(total == doctest::Approx(1.0).epsilon(1e-14));
  // a sample at 1e30 has w = 0 in every bin: uniform, finite backward
  const std::vector<double> far{1e30};
  sedloss::soft_histogram<double>(far, c, {}, h);
  for (double v : h) CHECK(v == doctest::Approx(1.0 / 6.0));
  std::vector<double> gx(1), gc(6);
  const std::vector<double> gh{1, 2, 3, 4, 5, 6};
  sedloss::soft_histogram_backward<double>(far, c, {}, gh, gx, gc);
  CHECK(gx[0] == 0.0);
  for (double v : gc) CHECK(v == 0.0);
}

TEST_CASE("soft histogram backward: VJP with random upstream vs finite differences") {
  for (int m : {2, 11, 50}) {
    CAPTURE(m);
    const auto x = random_vector(40, 17u + unsigned(m), 0, 6);
    std::vector<double> c(static_cast<std::size_t>(m));
    for (std::size_t j = 0; j < c.size(); ++j) c[j] = 0.3 + 5.5 * double(j) / double(m - 1);
    const auto gh = random_vector(c.size(), 23, -1, 1);
    sedloss::soft_histogram_options opt{7.0, 3.0};
    auto project = [&](span<const double> xs, span<const double> cs) {
      std::vector<double> h(cs.size());
      sedloss::soft_histogram<double>(xs, cs, opt, h);
      double v = 0;
      for (std::size_t j = 0; j < h.size(); ++j) v += gh[j] * h[j];
      return v;
    };
    std::vector<double> gx(x.size()), gc(c.size());
    sedloss::soft_histogram_backward<double>(x, c, opt, gh, gx, gc);
    const auto rx = sedloss::testing::check_gradient<double>(
        [&](span<const double> xs) { return project(xs, c); }, x, gx);
    INFO(rx.report);
    CHECK(rx.ok);
    const auto rc = sedloss::testing::check_gradient<double>(
        [&](span<const double> cs) { return project(x, cs); }, c, gc);
    INFO(rc.report);
    CHECK(rc.ok);
    MESSAGE("soft histogram m=" << m << " FD rel err x " << rx.max_relative_error << ", centres "
                                << rc.max_relative_error);
    // optional outputs are independent
    std::vector<double> gx_only(x.size());
    sedloss::soft_histogram_backward<double>(x, c, opt, gh, gx_only, {});
    CHECK(gx_only == gx);
  }
}

TEST_CASE("soft histogram: argument errors") {
  const std::vector<double> x{1, 2}, c{0, 1}, c1{0};
  std::vector<double> h(2), h3(3);
  CHECK_THROWS_WITH_AS(sedloss::soft_histogram<double>(x, c, {}, h3),
                       doctest::Contains("'hist' has 3"), sedloss::invalid_argument);
  CHECK_THROWS_AS(sedloss::soft_histogram<double>(x, c1, {}, h), sedloss::invalid_argument);
  CHECK_THROWS_WITH_AS(sedloss::soft_histogram<double>(x, c, {10.0, 0.0}, h),
                       doctest::Contains("lambda2"), sedloss::invalid_argument);
  const std::vector<double> bad{1, NAN};
  CHECK_THROWS_WITH_AS(sedloss::soft_histogram<double>(bad, c, {}, h), doctest::Contains("index 1"),
                       sedloss::invalid_argument);
}
