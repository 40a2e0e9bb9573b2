// ape_loss against its definition, metrics::ape_mean, central differences and its edge cases.

#include <doctest/doctest.h>

#include <cmath>
#include <vector>

#include "sedloss/losses/ape.hpp"
#include "sedloss/metrics/uncertainty_errors.hpp"
#include "sedloss/testing/gradient_check.hpp"
#include "test_data.hpp"

using sedloss::span;

namespace {
// mean |ε − σ| over the pixels of `in`, straight from the definition.
double ape_of(const std::vector<double>& pred, const std::vector<double>& gt,
              const std::vector<double>& ls, const std::vector<bool>& in, std::size_t* count) {
  double sum = 0.0;
  std::size_t n = 0;
  for (std::size_t i = 0; i < pred.size(); ++i)
    if (in[i]) {
      sum += std::fabs(std::fabs(pred[i] - gt[i]) - std::exp(ls[i]));
      ++n;
    }
  *count = n;
  return n > 0 ? sum / static_cast<double>(n) : 0.0;
}
}  // namespace

TEST_CASE("ape_loss: the definition over valid pixels and over inliers; the metric agrees") {
  using namespace sedloss;
  const auto d = test_data::make(30000, 5);
  std::vector<bool> valid(d.pred.size());
  double sum = 0, count = 0;
  for (std::size_t i = 0; i < valid.size(); ++i) {
    valid[i] = d.gt[i] > 0 && d.gt[i] < 192;
    sum += valid[i] ? std::fabs(d.pred[i] - d.gt[i]) : 0.0;
    count += valid[i];
  }
  const double mu = sum / count;
  double sq = 0;
  for (std::size_t i = 0; i < valid.size(); ++i)
    if (valid[i]) sq += std::pow(std::fabs(d.pred[i] - d.gt[i]) - mu, 2);
  const double b = std::sqrt(sq / (count - 1));
  for (const inlier_rule rule : {inlier_rule::none, inlier_rule::fixed, inlier_rule::adaptive}) {
    CAPTURE(static_cast<int>(rule));
    ape_options o;
    o.inliers.rule = rule;
    std::vector<bool> in(valid.size());
    for (std::size_t i = 0; i < in.size(); ++i) {
      const double e = std::fabs(d.pred[i] - d.gt[i]);
      in[i] = valid[i] && (rule == inlier_rule::none    ? true
                           : rule == inlier_rule::fixed ? e < 3.0
                                                        : std::fabs(e - mu) < 3.0 * b);
    }
    std::size_t n = 0;
    const double want = ape_of(d.pred, d.gt, d.log_sigma, in, &n);
    const ape_result r = ape_loss<double>(d.pred, d.gt, d.log_sigma, o);
    CHECK(r.count == n);
    CHECK(r.loss == doctest::Approx(want).epsilon(1e-13));
    if (rule == inlier_rule::none) {  // the evaluation metric of the same name
      std::vector<double> e, s;
      for (std::size_t i = 0; i < in.size(); ++i)
        if (in[i]) {
          e.push_back(std::fabs(d.pred[i] - d.gt[i]));
          s.push_back(std::exp(d.log_sigma[i]));
        }
      CHECK(r.loss == doctest::Approx(metrics::ape_mean(e, s)).epsilon(1e-13));
    }
  }
  // an explicit mask equals the gt rule it encodes
  const ape_result masked = ape_loss<double>(d.pred, d.gt, d.log_sigma, {}, {}, {}, d.mask);
  CHECK(masked.loss == ape_loss<double>(d.pred, d.gt, d.log_sigma).loss);
}

TEST_CASE("ape_loss: gradients vs central differences in double") {
  using namespace sedloss;
  auto d = test_data::make(300, 9);
  for (std::size_t i = 0; i < d.pred.size(); ++i)  // keep ε − σ away from the kink at 0
    if (std::fabs(std::fabs(d.pred[i] - d.gt[i]) - std::exp(d.log_sigma[i])) < 1e-3)
      d.log_sigma[i] += 0.01;
  for (const inlier_rule rule : {inlier_rule::none, inlier_rule::fixed}) {
    ape_options o;
    o.inliers.rule = rule;
    std::vector<double> gp(d.pred.size()), gs(d.pred.size());
    ape_loss<double>(d.pred, d.gt, d.log_sigma, o, gp, gs, {}, 1.0);
    const auto by_pred = testing::check_gradient<double>(
        [&](span<const double> p) { return ape_loss<double>(p, d.gt, d.log_sigma, o).loss; },
        span<const double>(d.pred), gp);
    const auto by_sigma = testing::check_gradient<double>(
        [&](span<const double> s) { return ape_loss<double>(d.pred, d.gt, s, o).loss; },
        span<const double>(d.log_sigma), gs);
    CHECK_MESSAGE(by_pred.ok, by_pred.report);
    CHECK_MESSAGE(by_sigma.ok, by_sigma.report);
    // grad_scale multiplies both
    std::vector<double> hp(d.pred.size()), hs(d.pred.size());
    ape_loss<double>(d.pred, d.gt, d.log_sigma, o, hp, hs, {}, -2.5);
    for (std::size_t i = 0; i < hp.size(); ++i) {
      CHECK(hp[i] == -2.5 * gp[i]);
      CHECK(hs[i] == doctest::Approx(-2.5 * gs[i]).epsilon(1e-15));
    }
  }
}

TEST_CASE("ape_loss: defined cases (ε = σ, pred = gt, n = 1, no valid pixel), threads, float") {
  using namespace sedloss;
  // pixel 0: ε = 1 = σ (s = 0): subgradient 0; pixel 1: pred = gt: ∂/∂pred 0, ∂/∂s = σ/n;
  // pixel 2: invalid.
  const std::vector<double> pred{11.0, 5.0, 3.0}, gt{10.0, 5.0, 0.0}, ls{0.0, 0.5, 0.0};
  std::vector<double> gp(3), gs(3);
  const ape_result r = ape_loss<double>(pred, gt, ls, {}, gp, gs);
  CHECK(r.count == 2);
  CHECK(r.loss == doctest::Approx(std::exp(0.5) / 2.0));
  CHECK(gp == std::vector<double>{0.0, 0.0, 0.0});
  CHECK(gs[0] == 0.0);
  CHECK(gs[1] == doctest::Approx(std::exp(0.5) / 2.0));  // −sign(0 − σ)·σ/n
  CHECK(gs[2] == 0.0);
  // n = 1
  const ape_result one = ape_loss<double>(std::vector<double>{13.0}, std::vector<double>{10.0},
                                          std::vector<double>{0.0}, {}, gp = {0.0}, gs = {0.0});
  CHECK(one.loss == 2.0);
  CHECK(gp[0] == 1.0);
  CHECK(gs[0] == -1.0);
  // no valid pixel: 0, gradients 0
  std::vector<double> g1{7.0}, g2{7.0};
  const ape_result none = ape_loss<double>(std::vector<double>{1.0}, std::vector<double>{0.0},
                                           std::vector<double>{0.0}, {}, g1, g2);
  CHECK(none.count == 0);
  CHECK(none.loss == 0.0);
  CHECK(g1[0] == 0.0);
  CHECK(g2[0] == 0.0);
  // bitwise the same for any thread count; float agrees with double
  const auto d = test_data::make(50000, 3);
  std::vector<double> a(d.pred.size()), b(d.pred.size());
  ape_options o;
  o.threads = 1;
  const double l1 = ape_loss<double>(d.pred, d.gt, d.log_sigma, o, a).loss;
  o.threads = 3;
  const double l3 = ape_loss<double>(d.pred, d.gt, d.log_sigma, o, b).loss;
  CHECK(l1 == l3);
  CHECK(a == b);
  const auto pf = test_data::cast<float>(d.pred), gf = test_data::cast<float>(d.gt),
             sf = test_data::cast<float>(d.log_sigma);
  CHECK(ape_loss<float>(pf, gf, sf).loss == doctest::Approx(l1).epsilon(1e-6));
  // bad input names the argument
  CHECK_THROWS_WITH_AS(ape_loss<double>(pred, gt, std::vector<double>{0.0}),
                       "ape_loss: argument 'log_sigma' has 1 elements, 'pred' has 3",
                       invalid_argument);
  CHECK_THROWS_WITH_AS(ape_loss<double>(pred, gt, std::vector<double>{0.0, NAN, 0.0}),
                       doctest::Contains("ape_loss: argument 'log_sigma' is not finite at index 1"),
                       invalid_argument);
}
