// Degenerate inputs with defined results, extreme log σ, and argument errors.

#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <random>
#include <type_traits>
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

TEST_CASE("float inputs with a large |λ1| give the double path's loss and gradients") {
  // Beyond |λ1| ≈ 86 float cannot hold e^{−λ1}; the float kernels' gradients degrade well
  // before (detail::float_kernel_max_lambda1), so those λ1 use double kernels.
  const auto s = test_data::make(1000, 31);
  const auto pred = test_data::cast<float>(s.pred), gt = test_data::cast<float>(s.gt),
             ls = test_data::cast<float>(s.log_sigma);
  const std::vector<double> pred_d(pred.begin(), pred.end()), gt_d(gt.begin(), gt.end()),
      ls_d(ls.begin(), ls.end());
  for (double lambda1 : {50.0, 88.0, 200.0, 400.0, -120.0}) {
    CAPTURE(lambda1);
    sedloss::sed_loss_options o;
    o.histogram.lambda1 = lambda1;
    std::vector<float> gp(1000), gs(1000);
    std::vector<double> gp_d(1000), gs_d(1000);
    const auto b = sedloss::sed_loss_scale<float>(pred, gt, ls, o, gp, gs);
    const auto d = sedloss::sed_loss_scale<double>(pred_d, gt_d, ls_d, o, gp_d, gs_d);
    CHECK(test_data::rel_diff(b.loss, d.loss) <= 1e-7);
    CHECK(test_data::rel_diff(b.kl, d.kl) <= 1e-7);
    CHECK(test_data::max_rel_diff(gp, gp_d) <= 1e-6);
    CHECK(test_data::max_rel_diff(gs, gs_d) <= 1e-6);
  }
}

TEST_CASE_TEMPLATE("a huge grad_scale saturates the gradients instead of making NaN", T, double,
                   float) {
  const auto s = test_data::make(200, 32);
  const auto pred = test_data::cast<T>(s.pred), gt = test_data::cast<T>(s.gt),
             ls = test_data::cast<T>(s.log_sigma);
  std::vector<T> gp1(200), gs1(200);
  sedloss::sed_loss_scale<T>(pred, gt, ls, {}, gp1, gs1);
  // a power of two outside [2^-32, 2^32] scales every gradient exactly
  std::vector<T> gp(200), gs(200);
  sedloss::sed_loss_scale<T>(pred, gt, ls, {}, gp, gs, {}, 0x1p40);
  for (std::size_t i = 0; i < 200; ++i) {
    CHECK(gp[i] == gp1[i] * T(0x1p40));
    CHECK(gs[i] == gs1[i] * T(0x1p40));
  }
  const double largest = static_cast<double>(std::numeric_limits<T>::max());
  for (double scale : {1e38, 1e40, 1e300, -1e300, std::numeric_limits<double>::max()})
    for (std::size_t n : {std::size_t{3}, std::size_t{200}}) {
      CAPTURE(scale);
      CAPTURE(n);
      const span<const T> p(pred.data(), n), g(gt.data(), n), l(ls.data(), n);
      std::vector<T> gp_big(n), gs_big(n);
      std::vector<T> gp_one(n), gs_one(n);
      sedloss::sed_loss_scale<T>(p, g, l, {}, gp_one, gs_one);
      sedloss::sed_loss_scale<T>(p, g, l, {}, gp_big, gs_big, {}, scale);
      for (std::size_t i = 0; i < n; ++i) {
        CHECK(std::isfinite(gp_big[i]));
        CHECK(std::isfinite(gs_big[i]));
        // same sign as grad_scale · (the gradient at 1), magnitude scaled or saturated
        const double expected = static_cast<double>(gp_one[i]) * scale;
        if (gp_one[i] != T(0))
          CHECK(static_cast<double>(gp_big[i]) ==
                doctest::Approx(std::fmax(-largest, std::fmin(largest, expected))).epsilon(1e-4));
      }
    }
}

TEST_CASE("λ1 and λ2 outside the range of the input type are rejected, naming the option") {
  const std::vector<float> a{1, 2, 3}, b{1.5f, 2.5f, 2.0f}, ls{0, 0, 0};
  sedloss::sed_loss_options o;
  o.histogram.lambda2 = 1e-100;  // 0 in float
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<float>(a, b, ls, o),
                       doctest::Contains("option 'lambda2' is 1e-100"), sedloss::invalid_argument);
  o.histogram.lambda2 = 1e300;
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<float>(a, b, ls, o), doctest::Contains("'lambda2'"),
                       sedloss::invalid_argument);
  o = {};
  o.histogram.lambda1 = 1e39;
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<float>(a, b, ls, o),
                       doctest::Contains("option 'lambda1' is 1e+39"), sedloss::invalid_argument);
  std::vector<double> h(3);
  const std::vector<double> centres{1, 2, 3};
  CHECK_THROWS_WITH_AS(sedloss::soft_histogram<float>(a, centres, {1e39, 5.0}, h),
                       doctest::Contains("soft_histogram: option 'lambda1'"),
                       sedloss::invalid_argument);
  // the same values are fine for double inputs, with finite gradients
  const std::vector<double> ad{1, 2, 3}, bd{1.5, 2.5, 2.0}, lsd{0, 0, 0};
  o = {};
  o.histogram.lambda2 = 1e-100;
  std::vector<double> gp(3), gs(3);
  CHECK(std::isfinite(sedloss::sed_loss_scale<double>(ad, bd, lsd, o, gp, gs).loss));
  CHECK(all_finite(gp));
  CHECK(all_finite(gs));
  o.histogram.lambda1 = 1e300;  // the kernel slope 2λ1/√(λ2 log2 e) overflows double
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<double>(ad, bd, lsd, o),
                       doctest::Contains("'lambda1' = 1e+300 and 'lambda2' = 1e-100"),
                       sedloss::invalid_argument);
}

TEST_CASE_TEMPLATE("errors beyond sed_loss_max_error are rejected naming 'pred' and the index", T,
                   double, float) {
  const T huge = std::numeric_limits<T>::max();
  std::vector<T> pred{1, 2, 3, -huge, 5}, gt{1.5, 2.5, 2, 10, 4}, ls(5, T(0));
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<T>(pred, gt, ls, {}),
                       doctest::Contains("argument 'pred' is"), sedloss::invalid_argument);
  CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<T>(pred, gt, ls, {}),
                       doctest::Contains("at index 3"), sedloss::invalid_argument);
  if constexpr (std::is_same_v<T, double>) {
    pred[3] = 1e200;  // ε² overflows double
    CHECK_THROWS_WITH_AS(sedloss::sed_loss_scale<T>(pred, gt, ls, {}),
                         doctest::Contains("at index 3"), sedloss::invalid_argument);
  }
  // an invalid pixel's error does not count
  gt[3] = 0;
  CHECK(std::isfinite(sedloss::sed_loss_scale<T>(pred, gt, ls, {}).loss));
  // errors up to the limit are fine even when their sum is beyond it: μ and b stay finite
  const std::vector<T> big_pred{T(1e19), T(5e18), T(1e19), T(2e18)}, big_gt(4, T(1)),
      big_ls(4, T(0));
  sedloss::sed_loss_options o;
  o.max_disp = 1e30;
  const auto b = sedloss::sed_loss_scale<T>(big_pred, big_gt, big_ls, o);
  CHECK(std::isfinite(b.mean));
  CHECK(std::isfinite(b.std));
  CHECK(std::isfinite(b.loss));
}
