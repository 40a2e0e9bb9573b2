// Calibration of a Laplace σ (calibration.hpp): coverage of samples drawn from the model, a
// mis-scaled σ, the NLL, and the accumulator's merge, serialisation and modes.
#include <doctest/doctest.h>

#include <cmath>
#include <random>
#include <vector>

#include "sedloss/metrics/accumulator.hpp"
#include "sedloss/metrics/calibration.hpp"

using namespace sedloss::metrics;

namespace {

struct laplace_image {
  std::vector<float> pred, gt, sigma;
};

/// gt in (10, 100), σ log-uniform in [0.1, 5], d̂ = gt + Laplace(0, σ) (inverse CDF); every
/// pixel valid.
laplace_image laplace_samples(std::mt19937& rng, std::size_t n) {
  std::uniform_real_distribution<double> u(-0.5, 0.5), g(10.0, 100.0),
      ls(std::log(0.1), std::log(5.0));
  laplace_image im;
  for (std::size_t i = 0; i < n; ++i) {
    const double sigma = std::exp(ls(rng)), a = u(rng);
    const double noise = -sigma * std::copysign(std::log(1.0 - 2.0 * std::fabs(a)), a);
    const double gt = g(rng);
    im.gt.push_back(static_cast<float>(gt));
    im.pred.push_back(static_cast<float>(gt + noise));
    im.sigma.push_back(static_cast<float>(sigma));
  }
  return im;
}

metrics_report report_of(const laplace_image& im, accumulator_mode mode, double sigma_scale = 1) {
  accumulator_options o;
  o.mode = mode;
  accumulator a(o);
  std::vector<float> s = im.sigma;
  for (float& v : s) v = static_cast<float>(v * sigma_scale);
  a.add<float>(im.pred, im.gt, s);
  return a.report();
}

}  // namespace

TEST_CASE("calibration: Laplace samples cover every level within 3 binomial standard errors") {
  std::mt19937 rng(7);
  const std::size_t n = 200000;
  const laplace_image im = laplace_samples(rng, n);
  for (accumulator_mode mode : {accumulator_mode::exact, accumulator_mode::histogram}) {
    const calibration_result c = report_of(im, mode).calibration;
    REQUIRE(c.levels.size() == 19);
    for (std::size_t j = 0; j < c.levels.size(); ++j) {
      const double p = 0.05 * static_cast<double>(j + 1);
      CHECK(c.levels[j] == doctest::Approx(p));
      const double se = std::sqrt(p * (1 - p) / static_cast<double>(n));
      CHECK_MESSAGE(std::fabs(c.coverage[j] - p) <= 3 * se, "p = " << p);
    }
    // the mean of 19 deviations each within ~3 standard errors (≤ 0.0034 here)
    CHECK(c.calibration_error < 0.004);
    // E[ε/σ] = 1 for a Laplace: NLL ≈ 1 + mean ln 2σ (standard error of ε/σ: 1/√n)
    double mean_log = 0;
    for (float s : im.sigma) mean_log += std::log(2.0 * s) / static_cast<double>(n);
    CHECK(std::fabs(c.nll - (1.0 + mean_log)) < 4.0 / std::sqrt(static_cast<double>(n)));
    // "S vs. Prediction": P(ε ≤ kσ) = 1 − e^(−k)
    REQUIRE(c.multiples.size() == 8);
    for (std::size_t k = 0; k < c.multiples.size(); ++k) {
      const double q = 1 - std::exp(-c.multiples[k]);
      CHECK(std::fabs(c.within_fraction[k] - q) <=
            3 * std::sqrt(q * (1 - q) / static_cast<double>(n)) + 1e-12);
    }
  }
}

TEST_CASE("calibration: σ scaled by 2 is clearly miscalibrated") {
  std::mt19937 rng(8);
  const laplace_image im = laplace_samples(rng, 50000);
  const calibration_result good = report_of(im, accumulator_mode::exact).calibration;
  const calibration_result wide = report_of(im, accumulator_mode::exact, 2.0).calibration;
  // coverage of 2σ at level p: 1 − (1 − p)², so the error → mean p(1 − p) over the levels
  double expected = 0;
  for (int j = 1; j <= 19; ++j) expected += 0.05 * j * (1 - 0.05 * j) / 19;
  CHECK(wide.calibration_error == doctest::Approx(expected).epsilon(0.03));
  CHECK(wide.calibration_error > 10 * good.calibration_error);
  for (std::size_t j = 0; j < wide.coverage.size(); ++j)
    CHECK(wide.coverage[j] > good.coverage[j]);  // every interval wider
}

TEST_CASE("calibration: direct per-pixel sums, σ = 0, normalised AUC") {
  // ε = 0.5, 1, 2, 8 with σ = 1, 1, 2, 0: NLL of σ = 0 is +inf
  const std::vector<double> gt(4, 10.0), pred{10.5, 9, 12, 18}, sigma{1, 1, 2, 0};
  accumulator_options o;
  o.mode = accumulator_mode::exact;
  accumulator a(o);
  a.add<double>(pred, gt, sigma);
  const metrics_report r = a.report();
  CHECK(std::isinf(r.calibration.nll));
  // coverage at p = 0.5: q = ln 2 ≈ 0.693: ε ≤ 0.693σ for pixel 1 (0.5 ≤ 0.69) only
  CHECK(r.calibration.coverage[9] == doctest::Approx(0.25));
  // at p = 0.65: q = −ln 0.35 ≈ 1.0498: pixels 1, 2 (1 ≤ 1.05), 3 (2 ≤ 2.1)
  CHECK(r.calibration.coverage[12] == doctest::Approx(0.75));
  CHECK(r.calibration.normalised_auc == doctest::Approx(r.auc_est / r.epe));
  const std::vector<double> sigma2{1, 1, 2, 4};
  accumulator b(o);
  b.add<double>(pred, gt, sigma2);
  // Σ ε/σ + ln 2σ = 0.5 + ln 2 + 1 + ln 2 + 1 + ln 4 + 2 + ln 8
  CHECK(b.report().calibration.nll ==
        doctest::Approx((4.5 + std::log(2.0) * 7) / 4).epsilon(1e-12));
}

TEST_CASE("calibration: merge of two halves = the whole; serialisation; both modes agree") {
  std::mt19937 rng(9);
  const laplace_image im = laplace_samples(rng, 30000);
  const std::size_t half = 13001;
  for (accumulator_mode mode : {accumulator_mode::exact, accumulator_mode::histogram}) {
    accumulator_options o;
    o.mode = mode;
    accumulator whole(o), first(o), second(o);
    whole.add<float>(im.pred, im.gt, im.sigma);
    const auto part = [&](std::size_t from, std::size_t to, accumulator& acc) {
      const std::vector<float> p(im.pred.begin() + from, im.pred.begin() + to),
          g(im.gt.begin() + from, im.gt.begin() + to),
          s(im.sigma.begin() + from, im.sigma.begin() + to);
      acc.add<float>(p, g, s);
    };
    part(0, half, first);
    part(half, im.pred.size(), second);
    first.merge(second);
    const metrics_report w = whole.report(), m = first.report(),
                         back = accumulator::deserialize(first.serialize()).report();
    for (const metrics_report* r : {&m, &back}) {
      CHECK(r->calibration.coverage == w.calibration.coverage);  // counts: exact
      CHECK(r->calibration.within_fraction == w.calibration.within_fraction);
      CHECK(r->calibration.nll == doctest::Approx(w.calibration.nll).epsilon(1e-12));
      CHECK(r->signed_error_mean == doctest::Approx(w.signed_error_mean).epsilon(1e-10));
      CHECK(r->signed_error_std == doctest::Approx(w.signed_error_std).epsilon(1e-10));
      for (std::size_t k = 0; k < w.calibration.within_epe.size(); ++k)
        CHECK(r->calibration.within_epe[k] ==
              doctest::Approx(w.calibration.within_epe[k]).epsilon(1e-12));
    }
  }
  const metrics_report e = report_of(im, accumulator_mode::exact),
                       h = report_of(im, accumulator_mode::histogram);
  CHECK(e.calibration.coverage == h.calibration.coverage);
  CHECK(e.calibration.nll == doctest::Approx(h.calibration.nll).epsilon(1e-12));
  CHECK(e.signed_error_std == doctest::Approx(h.signed_error_std).epsilon(1e-10));
  // the signed error d − d̂ from its definition
  double mean = 0, sq = 0;
  for (std::size_t i = 0; i < im.gt.size(); ++i) mean += static_cast<double>(im.gt[i] - im.pred[i]);
  mean /= static_cast<double>(im.gt.size());
  for (std::size_t i = 0; i < im.gt.size(); ++i) {
    const double d = static_cast<double>(im.gt[i] - im.pred[i]) - mean;
    sq += d * d;
  }
  CHECK(h.signed_error_mean == doctest::Approx(mean).epsilon(1e-10));
  CHECK(h.signed_error_std ==
        doctest::Approx(std::sqrt(sq / static_cast<double>(im.gt.size()))).epsilon(1e-10));
}
