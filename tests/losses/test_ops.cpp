// Standalone operations: bins, moments, soft histogram, KL, NLL kernel, inlier rules.
// Derivatives against central differences (sedloss::testing) and values worked by hand.

#include <doctest/doctest.h>

#include <cmath>
#include <random>
#include <vector>

#include "sedloss/sedloss.hpp"
#include "sedloss/testing/gradient_check.hpp"
#include "test_data.hpp"

using sedloss::span;

namespace {
std::vector<double> random_vector(std::size_t n, unsigned seed, double lo, double hi) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(lo, hi);
  std::vector<double> v(n);
  for (auto& x : v) x = u(rng);
  return v;
}
}  // namespace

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

TEST_CASE("moments: hand values, degenerate sizes, VJP against finite differences") {
  const std::vector<double> x{1, 2, 3, 4};
  auto m = sedloss::compute_moments<double>(x);
  CHECK(m.count == 4);
  CHECK(m.mean == 2.5);
  CHECK(m.std == doctest::Approx(std::sqrt(5.0 / 3.0)).epsilon(1e-15));
  const std::vector<std::uint8_t> mask{1, 0, 1, 0};
  m = sedloss::compute_moments<double>(x, mask);
  CHECK(m.count == 2);
  CHECK(m.mean == 2.0);
  CHECK(m.std == doctest::Approx(std::sqrt(2.0)));
  const std::vector<double> one{7.0};
  m = sedloss::compute_moments<double>(one);
  CHECK(m.count == 1);
  CHECK(m.mean == 7.0);
  CHECK(m.std == 0.0);
  m = sedloss::compute_moments<double>(span<const double>());
  CHECK(m.count == 0);

  const std::vector<double> v = random_vector(37, 5, -3, 8);
  const double dmu = 0.7, dstd = -1.3;  // random upstream gradient of (μ, b)
  auto f = [&](span<const double> y) {
    const auto mm = sedloss::compute_moments<double>(y);
    return dmu * mm.mean + dstd * mm.std;
  };
  std::vector<double> grad(v.size());
  sedloss::moments_backward<double>(v, sedloss::compute_moments<double>(v), dmu, dstd, grad);
  const auto r = sedloss::testing::check_gradient<double>(f, v, grad);
  INFO(r.report);
  CHECK(r.ok);
  MESSAGE("moments VJP max rel err " << r.max_relative_error);
}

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
  CHECK_THROWS_WITH_AS(sedloss::soft_histogram<double>(bad, c, {}, h),
                       doctest::Contains("index 1"), sedloss::invalid_argument);
}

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

TEST_CASE("NLL kernel: values and derivatives of both likelihoods") {
  using sedloss::likelihood;
  auto v = sedloss::nll(likelihood::laplace, 2.0, std::log(4.0));
  CHECK(v.value == doctest::Approx(0.5 + std::log(4.0)));
  CHECK(v.d_error == doctest::Approx(0.25));
  CHECK(v.d_log_sigma == doctest::Approx(0.5));
  v = sedloss::nll(likelihood::gaussian, 2.0, std::log(4.0));
  CHECK(v.value == doctest::Approx(4.0 / 32.0 + std::log(4.0)));
  CHECK(v.d_error == doctest::Approx(2.0 / 16.0));
  CHECK(v.d_log_sigma == doctest::Approx(1.0 - 4.0 / 16.0));
  for (auto kind : {likelihood::laplace, likelihood::gaussian})
    for (double e : {0.0, 0.3, 7.0})
      for (double s : {-2.0, 0.1, 3.0}) {
        const std::vector<double> at{e, s};
        const auto r0 = sedloss::nll(kind, e, s);
        const std::vector<double> grad{r0.d_error, r0.d_log_sigma};
        const auto r = sedloss::testing::check_gradient<double>(
            [&](span<const double> y) { return sedloss::nll(kind, y[0], y[1]).value; }, at, grad);
        INFO(r.report);
        CHECK(r.ok);
      }
  // extreme log σ stays finite in double
  v = sedloss::nll(likelihood::laplace, 3.0, -100.0);
  CHECK(std::isfinite(v.value));
  CHECK(std::isfinite(v.d_log_sigma));
  v = sedloss::nll(likelihood::gaussian, 3.0, 100.0);
  CHECK(v.value == doctest::Approx(100.0));
}

TEST_CASE("inlier rules: every branch") {
  using sedloss::inlier_rule;
  const double mu = 2.0, b = 1.0;
  CHECK(sedloss::is_inlier({inlier_rule::none, 3}, 1e9, mu, b));
  CHECK(sedloss::is_inlier({inlier_rule::fixed, 5}, 4.9, mu, b));
  CHECK_FALSE(sedloss::is_inlier({inlier_rule::fixed, 5}, 5.0, mu, b));
  CHECK(sedloss::is_inlier({inlier_rule::adaptive, 3}, 4.9, mu, b));
  CHECK_FALSE(sedloss::is_inlier({inlier_rule::adaptive, 3}, 5.0, mu, b));
  CHECK_FALSE(sedloss::is_inlier({inlier_rule::adaptive, 0.5}, 1.0, mu, b));   // below μ − k b
  CHECK(sedloss::is_inlier({inlier_rule::adaptive_one_sided, 0.5}, 1.0, mu, b)); // one-sided keeps it
  CHECK_FALSE(sedloss::is_inlier({inlier_rule::adaptive_one_sided, 3}, 5.0, mu, b));
  CHECK_FALSE(sedloss::is_inlier({inlier_rule::adaptive, 3}, 2.0, mu, 0.0));  // b = 0
  CHECK_THROWS_AS(sedloss::check_inlier_options({inlier_rule::fixed, 0.0}),
                  sedloss::invalid_argument);
  CHECK_THROWS_AS(sedloss::check_inlier_options({inlier_rule::adaptive, -1.0}),
                  sedloss::invalid_argument);
}

TEST_CASE_TEMPLATE("gradient checker: accepts the true gradient, reports a wrong one", T, double,
                   float) {
  // f(x) = Σ x_i³ / 3 + x_0 x_1, ∇f = x_i² + [x_1, x_0, 0, ...]
  const std::vector<T> x{T(0.5), T(-1.25), T(2.0), T(3.5)};
  auto f = [](span<const T> y) {
    double v = double(y[0]) * double(y[1]);
    for (T yi : y) v += double(yi) * double(yi) * double(yi) / 3.0;
    return v;
  };
  std::vector<double> g{0.25 - 1.25, 1.5625 + 0.5, 4.0, 12.25};
  sedloss::testing::gradient_check_options o;
  o.tolerance = std::is_same_v<T, double> ? 1e-8 : 1e-3;
  const auto good = sedloss::testing::check_gradient<T>(f, x, g, o);
  INFO(good.report);
  CHECK(good.ok);
  o.order = 4;
  CHECK(sedloss::testing::check_gradient<T>(f, x, g, o).ok);
  g[2] *= 1.01;
  const auto bad = sedloss::testing::check_gradient<T>(f, x, g, o);
  CHECK_FALSE(bad.ok);
  CHECK(bad.worst_index == 2);
  CHECK(bad.report.find("FAILED") != std::string::npos);
  CHECK(bad.report.find("index 2 of 4") != std::string::npos);
}
