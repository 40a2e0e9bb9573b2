// Dataset-scale accumulator: merge = one pass, serialisation, the documented error bounds,
// agreement with the exact evaluation.
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "sedloss/metrics/accumulator.hpp"

using namespace sedloss::metrics;

namespace {

/// The reports of a default (histogram-mode) and an exact accumulator over one image.
template <class T>
std::pair<metrics_report, metrics_report> histogram_and_exact_reports(const std::vector<T>& pred,
                                                                      const std::vector<T>& gt,
                                                                      const std::vector<T>& sigma) {
  accumulator_options oe;
  oe.mode = accumulator_mode::exact;
  accumulator h, e(oe);
  h.add<T>(pred, gt, sigma);
  e.add<T>(pred, gt, sigma);
  return {h.report(), e.report()};
}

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
    for (std::size_t cut :
         {std::size_t{0}, std::size_t{5}, std::size_t{40}, bytes.size() / 2, bytes.size() - 1}) {
      const std::vector<std::uint8_t> t(bytes.begin(),
                                        bytes.begin() + static_cast<std::ptrdiff_t>(cut));
      CHECK_THROWS_AS(accumulator::deserialize(t), sedloss::io_error);
    }
    std::vector<std::uint8_t> bad = bytes;
    bad[0] = 'X';
    CHECK_THROWS_WITH_AS(accumulator::deserialize(bad), doctest::Contains("magic"),
                         sedloss::io_error);
    std::vector<std::uint8_t> longer = bytes;
    longer.push_back(0);
    CHECK_THROWS_WITH_AS(accumulator::deserialize(longer), doctest::Contains("trailing"),
                         sedloss::io_error);
    if (mode == accumulator_mode::exact) {
      // each stored sample is (ε, D1 outlier flag, key): a flag other than 0 or 1 is refused
      const std::size_t record = 2 * sizeof(double) + 1;
      std::vector<std::uint8_t> bad_flag = bytes;
      bad_flag[bytes.size() - record + sizeof(double)] = 2;
      CHECK_THROWS_WITH_AS(accumulator::deserialize(bad_flag),
                           doctest::Contains("outlier flag 2 is not 0 or 1"), sedloss::io_error);
      // version 3 stored (ε, d, key, σ): read with the flag taken from d (d = 0: ε > 3 decides,
      // d = 1e9: never an outlier), the same report
      const std::size_t n = a.pixel_count(), header = bytes.size() - n * record;
      std::vector<std::uint8_t> v3(bytes.begin(),
                                   bytes.begin() + static_cast<std::ptrdiff_t>(header));
      const std::uint32_t three = 3;
      std::memcpy(v3.data() + 8, &three, sizeof three);
      const auto put = [&](double x) {
        const auto* p = reinterpret_cast<const std::uint8_t*>(&x);
        v3.insert(v3.end(), p, p + sizeof x);
      };
      for (std::size_t i = 0; i < n; ++i) {
        const std::uint8_t* r = bytes.data() + header + i * record;
        double error = 0.0, key = 0.0;
        std::memcpy(&error, r, sizeof error);
        std::memcpy(&key, r + sizeof(double) + 1, sizeof key);
        put(error);
        put(r[sizeof(double)] ? 0.0 : 1e9);
        put(key);
        put(key);
      }
      check_reports_equal(accumulator::deserialize(v3).report(), a.report(), 1e-15);
    }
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
  const auto [rh, re] = histogram_and_exact_reports(pred, gt, sigma);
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

namespace {

/// Pixels whose gt and ε sit on the float neighbours of max_disp and of every threshold, so that
/// the float comparisons of histogram mode must equal the double ones of gather().
template <class T>
void boundary_image(std::mt19937& rng, std::size_t n, double max_disp,
                    const std::vector<double>& thresholds, std::vector<T>& pred, std::vector<T>& gt,
                    std::vector<T>& sigma) {
  std::uniform_real_distribution<double> ud(1.0, 90.0), noise(-5.0, 5.0);
  const auto neighbour = [&](double x) {  // x, or one of the floats just around it
    auto f = static_cast<float>(x);
    switch (rng() % 4) {
      case 0:
        f = std::nextafter(f, -1e30f);
        break;
      case 1:
        f = std::nextafter(f, 1e30f);
        break;
      case 2:
        break;
      default:
        return static_cast<T>(x);
    }
    return static_cast<T>(f);
  };
  pred.resize(n);
  gt.resize(n);
  sigma.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto kind = rng() % 6;
    gt[i] = kind == 0 ? neighbour(max_disp) : kind == 1 ? T(0) : static_cast<T>(ud(rng));
    const double t = thresholds[rng() % thresholds.size()];
    pred[i] = kind == 2 ? static_cast<T>(gt[i] + noise(rng)) : static_cast<T>(gt[i] + neighbour(t));
    sigma[i] = static_cast<T>(std::fabs(noise(rng)));
  }
}

template <class T>
void check_running_sums_equal_exact() {
  std::mt19937 rng(21);
  accumulator_options oh, oe;
  oh.metrics.max_disp = oe.metrics.max_disp = 80.1;  // not a float
  oh.metrics.bad_thresholds =
      oe.metrics.bad_thresholds = {0.1, 1, 2, 3, 4.7};  // 0.1, 4.7: not floats
  oe.mode = accumulator_mode::exact;
  const std::size_t chunk = sedloss::metrics::detail::add_chunk;
  for (std::size_t n : {std::size_t{1}, chunk - 1, chunk, chunk + 1, 3 * chunk + 7}) {
    for (bool masked : {false, true}) {
      CAPTURE(n);
      CAPTURE(masked);
      std::vector<T> pred, gt, sigma;
      boundary_image(rng, n, oh.metrics.max_disp, oh.metrics.bad_thresholds, pred, gt, sigma);
      std::vector<std::uint8_t> mask(masked ? n : 0);
      for (auto& m : mask) m = rng() % 3 != 0;
      accumulator h(oh), e(oe);
      for (int rep = 0; rep < 2; ++rep) {
        h.add<T>(pred, gt, sigma, mask);
        e.add<T>(pred, gt, sigma, mask);
      }
      const metrics_report rh = h.report(), re = e.report();
      REQUIRE(rh.n_pixels == re.n_pixels);
      CHECK(rh.n_gt == re.n_gt);
      if (re.n_pixels == 0) continue;
      CHECK(rh.d1 == re.d1);
      REQUIRE(rh.bad.size() == re.bad.size());
      for (std::size_t k = 0; k < re.bad.size(); ++k) CHECK(rh.bad[k] == re.bad[k]);
      CHECK(rh.epe == doctest::Approx(re.epe).epsilon(1e-12));
      CHECK(rh.ape_mean == doctest::Approx(re.ape_mean).epsilon(1e-12));
      if (re.n_pixels > 2) CHECK(rh.pearson == doctest::Approx(re.pearson).epsilon(1e-9));
      CHECK(std::fabs(rh.auc_opt - re.auc_opt) <= rh.auc_opt_error_bound + 1e-9);
      CHECK(std::fabs(rh.auc_est - re.auc_est) <= rh.auc_est_error_bound + 1e-9);
      CHECK(std::fabs(rh.auc_d1_est - re.auc_d1_est) <= rh.auc_d1_est_error_bound + 1e-9);
    }
  }
}

}  // namespace

TEST_CASE(
    "accumulator: histogram running sums equal exact mode at chunk and comparison boundaries") {
  SUBCASE("float") { check_running_sums_equal_exact<float>(); }
  SUBCASE("double") { check_running_sums_equal_exact<double>(); }
}

TEST_CASE("accumulator: double input stays within its error bounds") {
  std::mt19937 rng(31);
  accumulator_options oe;
  oe.mode = accumulator_mode::exact;
  accumulator h, e(oe);
  std::uniform_real_distribution<double> tiny(-1e-9, 1e-9);
  for (int i = 0; i < 3; ++i) {
    const image_data im = random_image(rng, 20000, i == 1);
    // values between floats: buckets hold distinct doubles that round to one float
    std::vector<double> pred(im.pred.size()), gt(im.gt.begin(), im.gt.end()),
        sigma(im.sigma.size());
    for (std::size_t k = 0; k < pred.size(); ++k) {
      pred[k] = im.pred[k] + tiny(rng);
      sigma[k] = im.sigma[k] + (k % 3 == 0 ? 0.0 : std::fabs(tiny(rng)));
    }
    h.add<double>(pred, gt, sigma);
    e.add<double>(pred, gt, sigma);
  }
  const metrics_report rh = h.report(), re = e.report();
  CHECK(rh.n_pixels == re.n_pixels);
  CHECK(rh.epe == doctest::Approx(re.epe).epsilon(1e-12));
  CHECK(std::fabs(rh.auc_opt - re.auc_opt) <= rh.auc_opt_error_bound + 1e-9);
  CHECK(std::fabs(rh.auc_est - re.auc_est) <= rh.auc_est_error_bound + 1e-9);
  CHECK(std::fabs(rh.auc_d1_est - re.auc_d1_est) <= rh.auc_d1_est_error_bound + 1e-9);
  CHECK(rh.auc_opt_error_bound < 0.01);
}

TEST_CASE("accumulator: NaN and negative sigma name the pixel and leave a consistent state") {
  const std::size_t chunk = sedloss::metrics::detail::add_chunk, n = 3 * chunk;
  std::vector<float> pred(n, 10.0f), gt(n, 12.0f), sigma(n, 1.0f);
  for (std::size_t i = 0; i < n; i += 5) gt[i] = 0.0f;  // invalid: its NaN prediction is ignored
  for (std::size_t i = 0; i < n; i += 5) pred[i] = std::numeric_limits<float>::quiet_NaN();
  {
    accumulator h;
    h.add<float>(pred, gt, sigma);  // no valid NaN: no error
    CHECK(h.pixel_count() == n - (n + 4) / 5);
  }
  const std::size_t bad = 2 * chunk + 3;  // in the third chunk
  std::vector<float> p = pred;
  p[bad] = std::numeric_limits<float>::quiet_NaN();
  accumulator h;
  CHECK_THROWS_WITH_AS(h.add<float>(p, gt, sigma),
                       doctest::Contains(("pixel " + std::to_string(bad) + " is NaN").c_str()),
                       sedloss::invalid_argument);
  std::size_t before = 0;  // the first two chunks stay added
  for (std::size_t i = 0; i < 2 * chunk; ++i) before += gt[i] > 0.0f ? 1 : 0;
  CHECK(h.pixel_count() == before);
  const accumulator back = accumulator::deserialize(h.serialize());  // consistent counts
  CHECK(back.report().n_pixels == before);
  std::vector<float> s = sigma;
  s[7] = -0.5f;
  accumulator h2;
  CHECK_THROWS_WITH_AS(h2.add<float>(pred, gt, s),
                       doctest::Contains("sigma at pixel 7 is negative"),
                       sedloss::invalid_argument);
  CHECK(h2.pixel_count() == 0);
  s[7] = std::numeric_limits<float>::quiet_NaN();
  CHECK_THROWS_WITH_AS(h2.add<float>(pred, gt, s),
                       doctest::Contains("uncertainty at pixel 7 is NaN"),
                       sedloss::invalid_argument);
  s[7] = -0.0f;  // −0 is a valid σ
  h2.add<float>(pred, gt, s);
  CHECK(h2.pixel_count() == n - (n + 4) / 5);
  // with a mask, a NaN ground truth at a masked-in pixel is an error, elsewhere not
  std::vector<std::uint8_t> mask(n, 1);
  std::vector<float> g = gt, q = pred;
  for (std::size_t i = 0; i < n; ++i) q[i] = 10.0f;
  g[chunk + 1] = std::numeric_limits<float>::quiet_NaN();
  mask[chunk + 1] = 0;
  accumulator h3;
  h3.add<float>(q, g, sigma, mask);
  CHECK(h3.pixel_count() == n - 1);
  mask[chunk + 1] = 1;
  CHECK_THROWS_WITH_AS(
      h3.add<float>(q, g, sigma, mask),
      doctest::Contains(("pixel " + std::to_string(chunk + 1) + " is NaN").c_str()),
      sedloss::invalid_argument);
}

TEST_CASE(
    "accumulator: the same pixels in the same order give the same bytes; old versions are "
    "rejected") {
  std::mt19937 rng(41);
  std::vector<image_data> images;
  for (int i = 0; i < 3; ++i) images.push_back(random_image(rng, 4000 + 777 * i, i == 1));
  accumulator a, b;
  for (const image_data& im : images) a.add<float>(im.pred, im.gt, im.sigma);
  for (const image_data& im : images) b.add<float>(im.pred, im.gt, im.sigma);
  const std::vector<std::uint8_t> bytes = a.serialize();
  CHECK(bytes == b.serialize());
  std::vector<std::uint8_t> v1 = bytes;
  const std::uint32_t version = 1;  // the 56-byte buckets of the first format
  std::memcpy(v1.data() + 8, &version, sizeof version);
  CHECK_THROWS_WITH_AS(accumulator::deserialize(v1), doctest::Contains("unsupported version 1"),
                       sedloss::io_error);
}

TEST_CASE("accumulator: distinct double keys that round to one float are no tie group") {
  // keys 1 + k·1e-12: one float, four doubles; ε ranked by them is 10, 10, 0, 0
  const std::vector<double> gt(4, 50.0), pred = {60.0, 60.0, 50.0, 50.0},
                                         sigma = {1.0, 1.0 + 1e-12, 1.0 + 2e-12, 1.0 + 3e-12};
  const auto [rh, re] = histogram_and_exact_reports(pred, gt, sigma);
  CHECK(std::fabs(rh.auc_est - re.auc_est) > 1.0);  // one bucket: the tie rule is far off here
  CHECK(std::fabs(rh.auc_est - re.auc_est) <= rh.auc_est_error_bound + 1e-9);
}

TEST_CASE("accumulator: deserialize rejects a repeated bucket index") {
  std::mt19937 rng(51);
  const image_data im = random_image(rng, 1000, false);
  accumulator a;
  a.add<float>(im.pred, im.gt, im.sigma);
  std::vector<std::uint8_t> bytes = a.serialize();
  // the ε histogram starts where an empty accumulator's three zero counts start
  const std::size_t at = accumulator().serialize().size() - 3 * sizeof(std::uint64_t);
  std::uint64_t nonzero = 0;
  std::memcpy(&nonzero, bytes.data() + at, sizeof nonzero);
  REQUIRE(nonzero >= 2);
  const std::size_t first = at + sizeof nonzero,
                    record = sizeof(std::uint32_t) + 32;  // index + error bucket
  std::memcpy(bytes.data() + first + record, bytes.data() + first,
              sizeof(std::uint32_t));  // second index := first
  CHECK_THROWS_WITH_AS(accumulator::deserialize(bytes), doctest::Contains("invalid bucket"),
                       sedloss::io_error);
}

TEST_CASE("accumulator: float bounds of doubles beyond the float range") {
  using sedloss::metrics::detail::float_above;
  using sedloss::metrics::detail::float_below;
  const double inf = std::numeric_limits<double>::infinity(), big = 1e300;
  const float finf = std::numeric_limits<float>::infinity(),
              fmax = std::numeric_limits<float>::max();
  CHECK(float_below(inf) == finf);
  CHECK(float_below(big) == fmax);
  CHECK(float_above(big) == finf);
  CHECK(float_below(-big) == -finf);
  CHECK(float_above(-big) == -fmax);
  CHECK(float_above(-inf) == -finf);
  CHECK(std::isnan(float_below(std::numeric_limits<double>::quiet_NaN())));
  CHECK(float_below(0.1) < 0.1);
  CHECK(float_above(0.1) > 0.1);
  CHECK(std::nextafter(float_below(0.1), 1.0f) == float_above(0.1));
  CHECK(float_below(0.5) == 0.5f);
  CHECK(float_above(0.5) == 0.5f);
  // an infinite threshold and an infinite ε: never ε > threshold, as in double
  accumulator_options o, oe;
  o.metrics.bad_thresholds = oe.metrics.bad_thresholds = {inf, 1.0};
  o.metrics.max_disp = oe.metrics.max_disp = inf;  // no upper limit
  oe.mode = accumulator_mode::exact;
  const std::vector<float> pred = {finf, 5.0f, 1e30f}, gt = {3.0f, 4.0f, 1e30f},
                           sigma = {1.0f, 1.0f, 1.0f};
  accumulator h(o), e(oe);
  h.add<float>(pred, gt, sigma);
  e.add<float>(pred, gt, sigma);
  CHECK(h.pixel_count() == 3);
  CHECK(h.report().bad[0] == e.report().bad[0]);
  CHECK(h.report().bad[1] == e.report().bad[1]);
}

TEST_CASE("exact accumulator: the calibration from its running sums equals evaluate()'s") {
  // report() takes the calibration sums added image by image when they are in sample order
  // (adds, an empty side of a merge); after a merge of two non-empty accumulators or a
  // deserialize it sums the samples again. Either way: evaluate() of the stored samples.
  accumulator_options o;
  o.mode = accumulator_mode::exact;
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> d(1.0f, 60.0f), noise(-4.0f, 4.0f), s(0.05f, 3.0f);
  const auto image = [&](std::vector<float>& pred, std::vector<float>& gt,
                         std::vector<float>& sigma) {
    pred.clear();
    gt.clear();
    sigma.clear();
    for (int i = 0; i < 3000; ++i) {
      gt.push_back(i % 5 == 0 ? 0.0f : d(rng));
      pred.push_back(gt.back() + noise(rng));
      sigma.push_back(s(rng));  // no σ = 0: the NLL stays finite, so that its last bits count
    }
  };
  const auto same = [](const calibration_result& a, const calibration_result& b) {
    CHECK(a.coverage == b.coverage);
    CHECK(a.within_fraction == b.within_fraction);
    CHECK(a.within_epe == b.within_epe);
    CHECK(std::memcmp(&a.nll, &b.nll, sizeof a.nll) == 0);
    CHECK(std::memcmp(&a.calibration_error, &b.calibration_error, sizeof(double)) == 0);
  };
  std::vector<float> p, g, u;
  accumulator a(o), b(o), empty(o);
  for (int k = 0; k < 3; ++k) {
    image(p, g, u);
    a.add<float>(p, g, u);
    image(p, g, u);
    b.add<float>(p, g, u);
  }
  same(a.report().calibration, evaluate(a.samples(), o.metrics).calibration);
  accumulator e = empty;
  e.merge(a);  // empty + a: a's order
  same(e.report().calibration, evaluate(e.samples(), o.metrics).calibration);
  accumulator m = a;
  m.merge(b);  // two non-empty: summed again from the samples
  same(m.report().calibration, evaluate(m.samples(), o.metrics).calibration);
  const accumulator r = accumulator::deserialize(m.serialize());
  same(r.report().calibration, evaluate(r.samples(), o.metrics).calibration);
}
