// Degenerate inputs with defined results, extreme log σ, and argument errors.

#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "oracle.hpp"
#include "sedloss/sedloss.hpp"
#include "test_data.hpp"

using sedloss::span;

namespace {
template <class T>
bool all_finite(const std::vector<T>& v) {
  for (T x : v)
    if (!std::isfinite(x)) return false;
  return true;
}
}  // namespace

TEST_CASE_TEMPLATE("no valid pixel: loss 0 and zero gradients", T, double, float) {
  const std::vector<T> pred{1, 2, 3}, gt{0, 200, 0}, ls{0.5, 0.5, 0.5};
  std::vector<T> gp(3, T(9)), gs(3, T(9));
  const auto b = sedloss::sed_loss_scale<T>(pred, gt, ls, {}, gp, gs);
  CHECK(b.loss == 0.0);
  CHECK(b.n_valid == 0);
  CHECK(b.inlier_fraction == 0.0);
  for (std::size_t i = 0; i < 3; ++i) {
    CHECK(gp[i] == T(0));
    CHECK(gs[i] == T(0));
  }
  const std::vector<std::uint8_t> none{0, 0, 0};
  const std::vector<T> good_gt{1, 2, 3};
  CHECK(sedloss::sed_loss_scale<T>(pred, good_gt, ls, {}, {}, {}, none).loss == 0.0);
  CHECK(sedloss::sed_loss_scale<T>(span<const T>(), span<const T>(), span<const T>(), {}).loss ==
        0.0);
}

TEST_CASE_TEMPLATE("no inlier: mean NLL over valid pixels, no KL", T, double, float) {
  auto s = test_data::make(100, 77);
  sedloss::sed_loss_options o;
  o.inliers.rule = sedloss::inlier_rule::fixed;
  o.inliers.k = 1e-6;  // every |d| ≥ 1e-3
  const auto pred = test_data::cast<T>(s.pred), gt = test_data::cast<T>(s.gt),
             ls = test_data::cast<T>(s.log_sigma);
  std::vector<T> gp(100), gs(100);
  const auto b = sedloss::sed_loss_scale<T>(pred, gt, ls, o, gp, gs);
  CHECK(b.n_inliers == 0);
  CHECK(b.kl == 0.0);
  double expected = 0;
  for (std::size_t i = 0; i < 100; ++i)
    if (gt[i] > 0 && gt[i] < 192) {
      const double e = std::fabs(double(pred[i]) - double(gt[i]));
      expected += e * std::exp(-double(ls[i])) + double(ls[i]);
      CHECK(double(gs[i]) ==
            doctest::Approx((1 - e * std::exp(-double(ls[i]))) / double(b.n_valid)).epsilon(1e-6));
    }
  expected /= double(b.n_valid);
  CHECK(b.loss == doctest::Approx(expected).epsilon(1e-12));
}

TEST_CASE_TEMPLATE("n = 1: b = 0, the single pixel's NLL", T, double, float) {
  const std::vector<T> pred{12}, gt{10}, ls{T(0.25)};
  std::vector<T> gp(1), gs(1);
  const auto b = sedloss::sed_loss_scale<T>(pred, gt, ls, {}, gp, gs);
  CHECK(b.n_valid == 1);
  CHECK(b.std == 0.0);
  CHECK(b.kl == 0.0);
  CHECK(b.n_inliers == 0);  // |ε − μ| < 3·0 admits nothing → the no-inlier rule applies
  CHECK(b.loss == doctest::Approx(2 * std::exp(-0.25) + 0.25).epsilon(1e-7));
  CHECK(double(gp[0]) == doctest::Approx(std::exp(-0.25)).epsilon(1e-6));
  CHECK(double(gs[0]) == doctest::Approx(1 - 2 * std::exp(-0.25)).epsilon(1e-6));
}

TEST_CASE_TEMPLATE("b = 0: uniform histograms, KL = 0, no gradient through b", T, double, float) {
  std::vector<T> pred(50), gt(50), ls(50);
  for (std::size_t i = 0; i < 50; ++i) {
    gt[i] = T(10 + i);
    pred[i] = gt[i] + T(i % 2 ? 1 : -1);  // ε = 1 everywhere
    ls[i] = T(0.1 * double(i % 7));
  }
  sedloss::sed_loss_options o;
  o.inliers.rule = sedloss::inlier_rule::none;
  std::vector<T> gp(50), gs(50);
  const auto b = sedloss::sed_loss_scale<T>(pred, gt, ls, o, gp, gs);
  CHECK(b.std == 0.0);
  CHECK(b.kl == 0.0);
  for (std::size_t j = 0; j < 11; ++j) {
    CHECK(b.hist_error[j] == doctest::Approx(1.0 / 11.0).epsilon(1e-14));
    CHECK(b.hist_sigma[j] == doctest::Approx(1.0 / 11.0).epsilon(1e-14));
  }
  for (std::size_t i = 0; i < 50; ++i) {
    const double e_s = std::exp(-double(ls[i]));
    CHECK(double(gp[i]) == doctest::Approx((i % 2 ? 1.0 : -1.0) * e_s / 50).epsilon(1e-6));
    CHECK(double(gs[i]) == doctest::Approx((1 - e_s) / 50).epsilon(1e-6));
  }
}

TEST_CASE_TEMPLATE("extreme log sigma (±100) gives finite values and gradients", T, double, float) {
  auto s = test_data::make(500, 5);
  for (std::size_t i = 0; i < s.log_sigma.size(); ++i)
    s.log_sigma[i] = i % 3 == 0 ? 100.0 : (i % 3 == 1 ? -100.0 : s.log_sigma[i]);
  for (auto type : {sedloss::loss_type::uc, sedloss::loss_type::kg})
    for (auto lik : {sedloss::likelihood::laplace, sedloss::likelihood::gaussian})
      for (auto rule : {sedloss::inlier_rule::adaptive, sedloss::inlier_rule::none}) {
        sedloss::sed_loss_options o;
        o.type = type;
        o.nll = lik;
        o.inliers.rule = rule;
        const auto pred = test_data::cast<T>(s.pred), gt = test_data::cast<T>(s.gt),
                   ls = test_data::cast<T>(s.log_sigma);
        std::vector<T> gp(500), gs(500);
        const auto b = sedloss::sed_loss_scale<T>(pred, gt, ls, o, gp, gs);
        CHECK(std::isfinite(b.loss));
        CHECK(std::isfinite(b.kl));
        CHECK(all_finite(b.hist_sigma));
        CHECK(all_finite(gp));
        CHECK(all_finite(gs));
        // everything finite in double agrees with the oracle
        if (std::is_same_v<T, double>) {
          const auto ref = oracle::sed_loss(s.pred, s.gt, s.log_sigma, o);
          CHECK(test_data::rel_diff(b.loss, ref.loss) <= 1e-12);
          CHECK(test_data::max_rel_diff(gp, ref.grad_pred) <= 1e-12);
        }
      }
  // all pixels at +100 or all at −100
  for (double v : {100.0, -100.0}) {
    const std::vector<T> pred{1, 2, 5, 9}, gt{2, 3, 4, 5}, ls(4, T(v));
    std::vector<T> gp(4), gs(4);
    const auto b = sedloss::sed_loss_scale<T>(pred, gt, ls, {}, gp, gs);
    CHECK(std::isfinite(b.loss));
    CHECK(all_finite(gp));
    CHECK(all_finite(gs));
  }
}

TEST_CASE("a pixel with pred == gt gets zero gradient w.r.t. pred (d|x|/dx at 0 is 0)") {
  std::vector<double> pred{5, 6, 7, 8.5}, gt{5, 5, 5, 5}, ls{0, 0, 0, 0};
  sedloss::sed_loss_options o;
  o.inliers.rule = sedloss::inlier_rule::none;
  std::vector<double> gp(4);
  sedloss::sed_loss_scale<double>(pred, gt, ls, o, gp);
  CHECK(gp[0] == 0.0);
  CHECK(gp[1] != 0.0);
}

TEST_CASE_TEMPLATE("bad input names the argument, sizes or index", T, double, float) {
  using sedloss::invalid_argument;
  const std::vector<T> a{1, 2, 3}, b{1, 2}, ls{0, 0, 0};
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<T>(a, b, ls, {}),
                       doctest::Contains("'gt' has 2 elements, 'pred' has 3"), invalid_argument);
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<T>(a, a, b, {}),
                       doctest::Contains("'log_sigma' has 2"), invalid_argument);
  std::vector<T> g2(2);
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<T>(a, a, ls, {}, g2),
                       doctest::Contains("'grad_pred' has 2"), invalid_argument);
  const std::vector<std::uint8_t> m2{1, 1};
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<T>(a, a, ls, {}, {}, {}, m2),
                       doctest::Contains("'mask' has 2"), invalid_argument);
  const T nan = std::numeric_limits<T>::quiet_NaN(), inf = std::numeric_limits<T>::infinity();
  std::vector<T> big(9000, T(3));
  big[8999] = nan;
  CHECK_THROWS_WITH_AS(
      sedloss::sed_loss_scale<T>(big, std::vector<T>(9000, T(2)), std::vector<T>(9000, T(0)), {}),
      doctest::Contains("'pred' is not finite at index 8999"), invalid_argument);
  const std::vector<T> gt_inf{1, inf, 3};
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<T>(a, gt_inf, ls, {}),
                       doctest::Contains("'gt' is not finite at index 1"), invalid_argument);
  const std::vector<T> ls_nan{0, 0, nan};
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<T>(a, a, ls_nan, {}),
                       doctest::Contains("'log_sigma' is not finite at index 2"), invalid_argument);
  sedloss::sed_loss_options o;
  o.bins.count = 1;
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<T>(a, a, ls, o), doctest::Contains("count"),
                       invalid_argument);
  o = {};
  o.histogram.lambda2 = 0;
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<T>(a, a, ls, o), doctest::Contains("lambda2"),
                       invalid_argument);
  o = {};
  o.bins.alpha_max = -1;
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<T>(a, a, ls, o), doctest::Contains("alpha_max"),
                       invalid_argument);
  o = {};
  o.inliers.k = 0;
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<T>(a, a, ls, o), doctest::Contains("'k'"),
                       invalid_argument);
  // smooth_l1 does not need log σ, the others do
  o = {};
  o.type = sedloss::loss_type::smooth_l1;
  CHECK_NOTHROW(sedloss::sed_loss_scale<T>(a, a, {}, o));
  CHECK_THROWS_AS(sedloss::sed_loss_scale<T>(a, a, {}, {}), invalid_argument);
}

TEST_CASE("μ and b over many blocks, with empty blocks and a large offset, match two passes") {
  // 40000 pixels = 10 blocks of 4096 (detail::partition_blocks); blocks 2 and 3 have no valid
  // pixel; the errors sit at 1e4 ± 1e-2, where a one-pass Σε² would cancel to nothing and the
  // rounding of the block means matters.
  const std::size_t n = 40000;
  std::vector<double> pred(n), gt(n, 100.0);
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> uni(-1.0, 1.0);
  for (std::size_t i = 0; i < n; ++i) pred[i] = 100.0 + 1e4 + 1e-2 * uni(rng);
  std::vector<std::uint8_t> mask(n, 1);
  for (std::size_t i = 2 * 4096; i < 4 * 4096; ++i) mask[i] = 0;
  long double sum = 0.0L, squares = 0.0L;
  std::size_t count = 0;
  for (std::size_t i = 0; i < n; ++i)
    if (mask[i] != 0) {
      sum += std::fabs(pred[i] - gt[i]);
      ++count;
    }
  const long double mean = sum / count;
  for (std::size_t i = 0; i < n; ++i)
    if (mask[i] != 0) squares += std::pow(std::fabs(pred[i] - gt[i]) - mean, 2.0L);
  const double std_dev = static_cast<double>(std::sqrt(squares / (count - 1)));
  sedloss::sed_loss_options o;
  o.type = sedloss::loss_type::kg;  // moments only; no σ needed
  const std::vector<double> ls(n, 0.0);
  const auto b = sedloss::sed_loss_scale<double>(pred, gt, ls, o, {}, {}, mask);
  CHECK(b.n_valid == count);
  CHECK(test_data::rel_diff(b.mean, static_cast<double>(mean)) <= 1e-15);
  CHECK(test_data::rel_diff(b.std, std_dev) <= 1e-14);  // without the cross term: 8.9e-13
  MESSAGE("μ rel diff " << test_data::rel_diff(b.mean, static_cast<double>(mean)) << ", b rel diff "
                        << test_data::rel_diff(b.std, std_dev) << " (b = " << b.std << ")");
}
