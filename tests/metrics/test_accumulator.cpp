// Dataset-scale accumulator: merge = one pass, serialisation, the documented error bounds,
// agreement with the exact evaluation.
#include <doctest/doctest.h>

#include <cmath>
#include <random>
#include <vector>

#include "sedloss/metrics/accumulator.hpp"

using namespace sedloss::metrics;

namespace {

struct image_data {
  std::vector<float> pred, gt, sigma;
};

/// Random image: heteroscedastic errors, σ correlated with them; `tied` quantises σ.
image_data random_image(std::mt19937& rng, std::size_t n, bool tied) {
  std::normal_distribution<float> nd(0, 1);
  std::uniform_real_distribution<float> ud(0.5f, 200.0f);  // some gt ≥ 192: invalid
  image_data im{std::vector<float>(n), std::vector<float>(n), std::vector<float>(n)};
  for (std::size_t i = 0; i < n; ++i) {
    im.gt[i] = i % 17 == 0 ? 0.0f : ud(rng);
    const float scale = std::exp(0.8f * nd(rng));
    im.pred[i] = im.gt[i] + scale * nd(rng);
    float s = scale * std::exp(0.3f * nd(rng));
    if (tied) s = std::round(s * 4.0f) / 4.0f;
    im.sigma[i] = s;
  }
  return im;
}

void check_reports_equal(const metrics_report& a, const metrics_report& b, double tol) {
  CHECK(a.n_pixels == b.n_pixels);
  CHECK(a.n_gt == b.n_gt);
  CHECK(a.epe == doctest::Approx(b.epe).epsilon(tol));
  CHECK(a.d1 == doctest::Approx(b.d1).epsilon(tol));
  CHECK(a.auc_opt == doctest::Approx(b.auc_opt).epsilon(tol));
  CHECK(a.auc_est == doctest::Approx(b.auc_est).epsilon(tol));
  CHECK(a.auc_d1_est == doctest::Approx(b.auc_d1_est).epsilon(tol));
  CHECK(a.ape_mean == doctest::Approx(b.ape_mean).epsilon(tol));
  CHECK(a.ape_median == doctest::Approx(b.ape_median).epsilon(tol));
  CHECK(a.pearson == doctest::Approx(b.pearson).epsilon(tol));
  CHECK(a.kl.value == doctest::Approx(b.kl.value).epsilon(tol));
  CHECK(a.sparsification_epe.ause == doctest::Approx(b.sparsification_epe.ause).epsilon(tol));
  CHECK(a.sparsification_d1.aurg == doctest::Approx(b.sparsification_d1.aurg).epsilon(tol));
  REQUIRE(a.curve_est.size() == b.curve_est.size());
  for (std::size_t i = 0; i < a.curve_est.size(); ++i)
    CHECK(a.curve_est[i] == doctest::Approx(b.curve_est[i]).epsilon(tol));
}

}  // namespace

TEST_CASE("accumulator: merge equals one pass and is associative, in both modes") {
  for (accumulator_mode mode : {accumulator_mode::histogram, accumulator_mode::exact}) {
    CAPTURE(static_cast<int>(mode));
    std::mt19937 rng(1);
    std::vector<image_data> images;
    for (int i = 0; i < 6; ++i) images.push_back(random_image(rng, 3000 + 500 * i, i % 2 == 0));
    accumulator_options o;
    o.mode = mode;
    accumulator all(o), a(o), b(o), c(o);
    for (std::size_t i = 0; i < images.size(); ++i) {
      all.add<float>(images[i].pred, images[i].gt, images[i].sigma);
      accumulator& part = i < 2 ? a : i < 4 ? b : c;
      part.add<float>(images[i].pred, images[i].gt, images[i].sigma);
    }
    accumulator left = a;  // (a + b) + c
    left.merge(b);
    left.merge(c);
    accumulator right = b;  // a + (b + c) in another order
    right.merge(c);
    accumulator right2 = a;
    right2.merge(right);
    check_reports_equal(left.report(), all.report(), 1e-10);
    check_reports_equal(right2.report(), all.report(), 1e-10);
  }
}

TEST_CASE("accumulator: serialisation round trip and rejection of corrupt bytes") {
  std::mt19937 rng(2);
  for (accumulator_mode mode : {accumulator_mode::histogram, accumulator_mode::exact}) {
    accumulator_options o;
    o.mode = mode;
    accumulator a(o);
    const image_data im = random_image(rng, 2000, false);
    a.add<float>(im.pred, im.gt, im.sigma);
    const std::vector<std::uint8_t> bytes = a.serialize();
    const accumulator back = accumulator::deserialize(bytes);
    check_reports_equal(back.report(), a.report(), 1e-15);
    // truncated at any of a few points
    for (std::size_t cut : {std::size_t{0}, std::size_t{5}, std::size_t{40}, bytes.size() / 2, bytes.size() - 1}) {
      const std::vector<std::uint8_t> t(bytes.begin(), bytes.begin() + static_cast<std::ptrdiff_t>(cut));
      CHECK_THROWS_AS(accumulator::deserialize(t), sedloss::io_error);
    }
    std::vector<std::uint8_t> bad = bytes;
    bad[0] = 'X';
    CHECK_THROWS_WITH_AS(accumulator::deserialize(bad), doctest::Contains("magic"), sedloss::io_error);
    std::vector<std::uint8_t> longer = bytes;
    longer.push_back(0);
    CHECK_THROWS_WITH_AS(accumulator::deserialize(longer), doctest::Contains("trailing"), sedloss::io_error);
    // random corruption: an error or a valid accumulator, never a crash
    for (int k = 0; k < (mode == accumulator_mode::exact ? 200 : 30); ++k) {
      std::vector<std::uint8_t> f = bytes;
      f[rng() % f.size()] ^= static_cast<std::uint8_t>(1u << (rng() % 8));
      try {
        (void)accumulator::deserialize(f).report();
      } catch (const sedloss::io_error&) {
      } catch (const sedloss::invalid_argument&) {
      }
    }
  }
  accumulator_options other;
  other.kind = uncertainty_kind::confidence;
  accumulator x, y(other);
  CHECK_THROWS_AS(x.merge(y), sedloss::invalid_argument);
}

TEST_CASE("accumulator: histogram mode stays within its error bounds of the exact evaluation") {
  for (int trial = 0; trial < 4; ++trial) {
    CAPTURE(trial);
    std::mt19937 rng(100 + static_cast<unsigned>(trial));
    accumulator_options oh, oe;
    oe.mode = accumulator_mode::exact;
    oh.key_bits = trial == 3 ? 10 : 16;  // a coarse histogram too: bounds must still hold
    accumulator h(oh), e(oe);
    for (int i = 0; i < 4; ++i) {
      const image_data im = random_image(rng, 20000, trial == 1);
      h.add<float>(im.pred, im.gt, im.sigma);
      e.add<float>(im.pred, im.gt, im.sigma);
    }
    const metrics_report rh = h.report(), re = e.report();
    CHECK(rh.n_pixels == re.n_pixels);
    CHECK(rh.epe == doctest::Approx(re.epe).epsilon(1e-12));  // exact running sums
    CHECK(rh.d1 == doctest::Approx(re.d1).epsilon(1e-12));
    CHECK(rh.bad[0] == doctest::Approx(re.bad[0]).epsilon(1e-12));
    CHECK(rh.ape_mean == doctest::Approx(re.ape_mean).epsilon(1e-12));
    CHECK(rh.pearson == doctest::Approx(re.pearson).epsilon(1e-9));
    CHECK(std::fabs(rh.auc_opt - re.auc_opt) <= rh.auc_opt_error_bound + 1e-9);
    CHECK(std::fabs(rh.auc_est - re.auc_est) <= rh.auc_est_error_bound + 1e-9);
    CHECK(std::fabs(rh.auc_d1_est - re.auc_d1_est) <= rh.auc_d1_est_error_bound + 1e-9);
    CHECK(rh.auc_d1_opt == doctest::Approx(re.auc_d1_opt).epsilon(1e-12));
    if (trial != 3) {  // at 16 bits the bound itself is small
      CHECK(rh.auc_opt_error_bound < 0.01);
      CHECK(rh.auc_est_error_bound < 0.5);
    }
    CHECK(rh.ape_median == doctest::Approx(re.ape_median).epsilon(0.07));  // one 1/16-octave bucket
    CHECK(rh.kl.value == doctest::Approx(re.kl.value).epsilon(0.02));
    CHECK(rh.sparsification_epe.ause == doctest::Approx(re.sparsification_epe.ause).epsilon(0.05));
    CHECK(rh.sparsification_epe.aurg == doctest::Approx(re.sparsification_epe.aurg).epsilon(0.02));
    CHECK(rh.sparsification_d1.aurg == doctest::Approx(re.sparsification_d1.aurg).epsilon(0.05));
  }
}

TEST_CASE("accumulator: one distinct key per bucket gives the exact curves (bound 0)") {
  // keys 1..128 are 128 distinct top-16-bit patterns; ε and gt arbitrary
  std::mt19937 rng(9);
  std::uniform_real_distribution<float> ud(0, 10);
  std::vector<float> pred, gt, sigma;
  for (int rep = 0; rep < 3; ++rep)
    for (int k = 1; k <= 128; ++k) {
      gt.push_back(50.0f);
      pred.push_back(50.0f + static_cast<float>(k % 7));  // ε ∈ {0..6}: distinct buckets as well
      sigma.push_back(static_cast<float>((k * 37) % 128 + 1));
    }
  accumulator_options oe;
  oe.mode = accumulator_mode::exact;
  accumulator h, e(oe);
  h.add<float>(pred, gt, sigma);
  e.add<float>(pred, gt, sigma);
  const auto rh = h.report(), re = e.report();
  CHECK(rh.auc_est_error_bound == 0.0);
  CHECK(rh.auc_opt_error_bound == 0.0);
  CHECK(rh.auc_est == doctest::Approx(re.auc_est).epsilon(1e-12));
  CHECK(rh.auc_opt == doctest::Approx(re.auc_opt).epsilon(1e-12));
  CHECK(rh.auc_d1_est == doctest::Approx(re.auc_d1_est).epsilon(1e-12));
}

TEST_CASE("accumulator: memory does not grow with the pixel count") {
  accumulator h;
  std::mt19937 rng(4);
  const image_data im = random_image(rng, 5000, false);
  h.add<float>(im.pred, im.gt, im.sigma);
  const std::size_t size_small = h.serialize().size();
  for (int i = 0; i < 20; ++i) h.add<float>(im.pred, im.gt, im.sigma);  // same values: same buckets
  CHECK(h.serialize().size() == size_small);
  CHECK(h.pixel_count() > 20 * 4000);
}

TEST_CASE("accumulator: confidence and no uncertainty") {
  std::mt19937 rng(6);
  image_data im = random_image(rng, 5000, false);
  std::vector<float> conf(im.sigma.size());
  for (std::size_t i = 0; i < conf.size(); ++i) conf[i] = -im.sigma[i];
  accumulator_options oc;
  oc.kind = uncertainty_kind::confidence;
  accumulator hc(oc), hs;
  hc.add<float>(im.pred, im.gt, conf);
  hs.add<float>(im.pred, im.gt, im.sigma);
  CHECK(hc.report().auc_est == doctest::Approx(hs.report().auc_est).epsilon(1e-12));
  CHECK(std::isnan(hc.report().ape_mean));
  accumulator_options on;
  on.kind = uncertainty_kind::none;
  accumulator hn(on);
  hn.add<float>(im.pred, im.gt);
  CHECK(std::isnan(hn.report().auc_est));
  CHECK(hn.report().auc_opt == doctest::Approx(hs.report().auc_opt));
  CHECK_THROWS_AS(hn.add<float>(im.pred, im.gt, im.sigma), sedloss::invalid_argument);
  accumulator empty;
  CHECK(std::isnan(empty.report().epe));
}
