// Hand-computed cases for every metric, sort-based oracles with and without ties, properties.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <vector>

#include "sedloss/metrics/metrics.hpp"

using namespace sedloss::metrics;
using sedloss::span;

namespace {

// ---------------------------------------------------------------- independent oracles (full sort)

/// Density curve by full sort: cut c takes the pixels before the tied group of the c-th key,
/// plus (c − start) times the group mean.
std::vector<double> oracle_density(const std::vector<double>& key, const std::vector<double>& value,
                                   int points) {
  const std::size_t n = key.size();
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return key[a] < key[b]; });
  std::vector<double> curve(static_cast<std::size_t>(points), 0.0);
  for (int i = 1; i < points; ++i) {
    const std::size_t c = static_cast<std::size_t>(i) * n / static_cast<std::size_t>(points - 1);
    if (c == 0) continue;
    const double t = key[order[c - 1]];
    std::size_t start = c - 1, stop = c - 1;
    while (start > 0 && key[order[start - 1]] == t) --start;
    while (stop + 1 < n && key[order[stop + 1]] == t) ++stop;
    double before = 0.0, group = 0.0;
    for (std::size_t k = 0; k < start; ++k) before += value[order[k]];
    for (std::size_t k = start; k <= stop; ++k) group += value[order[k]];
    const double mean = group / static_cast<double>(stop - start + 1);
    curve[static_cast<std::size_t>(i)] = (before + static_cast<double>(c - start) * mean) / static_cast<double>(c);
  }
  return curve;
}

/// numpy.percentile (linear) of a sorted vector.
double np_percentile(const std::vector<double>& sorted, double q) {
  const double h = (static_cast<double>(sorted.size()) - 1.0) * q / 100.0;
  const auto f = static_cast<std::size_t>(std::floor(h));
  const double frac = h - std::floor(h);
  const double a = sorted[f], b = sorted[std::min(f + 1, sorted.size() - 1)];
  return frac >= 0.5 ? b - (b - a) * (1.0 - frac) : a + (b - a) * frac;
}

/// Poggi et al.'s compute_aucs, re-stated: u = −uncert, keep u ≥ percentile(u, 100 t / I).
std::vector<double> oracle_sparsification(const std::vector<double>& key, const std::vector<double>& value,
                                          int intervals) {
  std::vector<double> u(key.size());
  for (std::size_t i = 0; i < key.size(); ++i) u[i] = -key[i];
  std::vector<double> sorted = u;
  std::sort(sorted.begin(), sorted.end());
  std::vector<double> curve;
  for (int t = 0; t < intervals; ++t) {
    const double thr = np_percentile(sorted, 100.0 / intervals * t);
    double sum = 0.0;
    std::size_t n = 0;
    for (std::size_t i = 0; i < u.size(); ++i)
      if (u[i] >= thr) {
        sum += value[i];
        ++n;
      }
    curve.push_back(sum / static_cast<double>(n));
  }
  curve.push_back(0.0);
  return curve;
}

double trapz(const std::vector<double>& y) {
  double s = 0.0;
  for (std::size_t i = 1; i < y.size(); ++i) s += 0.5 * (y[i - 1] + y[i]);
  return s / static_cast<double>(y.size() - 1);
}

void check_close(const std::vector<double>& a, const std::vector<double>& b, double tol) {
  REQUIRE(a.size() == b.size());
  for (std::size_t i = 0; i < a.size(); ++i) CHECK(a[i] == doctest::Approx(b[i]).epsilon(tol));
}

}  // namespace

TEST_CASE_TEMPLATE("disparity errors: hand-computed EPE, D1, bad-k and validity", Scalar, float, double) {
  // valid: (1 vs 1.5), (2 vs 2), (3 vs 7), (10 vs 4), (103.5 vs 100); invalid: gt 0, gt 250
  const std::vector<Scalar> pred{1, 2, 3, 10, 103.5, 5, 5};
  const std::vector<Scalar> gt{1.5, 2, 7, 4, 100, 0, 250};
  const disparity_errors e = compute_disparity_errors<Scalar>(pred, gt);
  CHECK(e.count == 5);
  CHECK(e.epe == doctest::Approx((0.5 + 0 + 4 + 6 + 3.5) / 5));
  // D1: 4 > 3 and 4/7 > 5 %; 6 > 3 and 6/4 > 5 %; 3.5 > 3 but 3.5/100 < 5 % -> not an outlier
  CHECK(e.d1 == doctest::Approx(2.0 / 5));
  REQUIRE(e.bad.size() == 3);
  CHECK(e.bad[0] == doctest::Approx(3.0 / 5));  // ε > 1: 4, 6, 3.5
  CHECK(e.bad[1] == doctest::Approx(3.0 / 5));
  CHECK(e.bad[2] == doctest::Approx(3.0 / 5));
  CHECK(bad_fraction<Scalar>(pred, gt, 0.25) == doctest::Approx(4.0 / 5));
  metric_options o;
  o.max_disp = 50;  // gt 100 is now invalid
  CHECK(epe<Scalar>(pred, gt, o) == doctest::Approx(10.5 / 4));
  CHECK(d1<Scalar>(pred, gt, o) == doctest::Approx(0.5));
  // an explicit mask replaces the rule
  const std::vector<std::uint8_t> mask{0, 0, 0, 0, 0, 1, 0};
  CHECK(epe<Scalar>(pred, gt, {}, mask) == doctest::Approx(5.0));
  // no valid pixel: NaN
  const std::vector<Scalar> none{0, 0};
  CHECK(std::isnan(epe<Scalar>(none, none)));
}

TEST_CASE("disparity errors: bad input names the problem") {
  const std::vector<float> a{1, 2, 3}, b{1, 2};
  CHECK_THROWS_AS(compute_disparity_errors<float>(a, b), sedloss::invalid_argument);
  const std::vector<float> nan_pred{1, std::nanf(""), 3}, gt{1, 2, 3};
  CHECK_THROWS_WITH_AS(compute_disparity_errors<float>(nan_pred, gt), doctest::Contains("pixel 1"),
                       sedloss::invalid_argument);
  const std::vector<float> sigma{1, -1, 1};
  CHECK_THROWS_WITH_AS(gather<float>(gt, gt, sigma, uncertainty_kind::sigma), doctest::Contains("negative"),
                       sedloss::invalid_argument);
  CHECK_THROWS_AS(gather<float>(gt, gt, {}, uncertainty_kind::sigma), sedloss::invalid_argument);
}

TEST_CASE("density curve: hand-computed, ties, empty and small sets") {
  {
    const std::vector<double> key{4, 3, 2, 1}, value{10, 20, 30, 40};
    const auto c = density_curve(key, value, 5);
    check_close(c, {0, 40, 35, 30, 25}, 1e-15);
    CHECK(curve_auc(c) == doctest::Approx(25.0 * (20 + 37.5 + 32.5 + 27.5)));
  }
  {  // tie rule: key 1 group {0, 10} straddles cut 1; key 2 group {20, 40} straddles cut 3
    const std::vector<double> key{2, 1, 2, 1}, value{20, 0, 40, 10};
    check_close(density_curve(key, value, 5), {0, 5, 5, 40.0 / 3.0, 17.5}, 1e-15);
  }
  {  // all tied: every point is the overall mean
    const std::vector<double> key(6, 7.0), value{1, 2, 3, 4, 5, 9};
    check_close(density_curve(key, value, 4), {0, 4, 4, 4}, 1e-15);
  }
  {  // N = 3 with 21 points: cuts ⌊i·3/20⌋, points with no pixel are 0
    const std::vector<double> key{3, 1, 2}, value{3, 1, 2};
    const auto c = density_curve(key, value);
    REQUIRE(c.size() == 21);
    CHECK(c[6] == 0.0);    // ⌊6·3/20⌋ = 0
    CHECK(c[7] == 1.0);    // ⌊7·3/20⌋ = 1
    CHECK(c[14] == 1.5);   // 2
    CHECK(c[20] == 2.0);   // 3
  }
  CHECK(std::isnan(density_curve({}, {}, 21)[3]));
  CHECK_THROWS_AS(density_curve({}, {}, 1), sedloss::invalid_argument);
}

TEST_CASE("density curve: equals a sort-based oracle on random data, with and without ties") {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 20; ++trial) {
    const std::size_t n = 1 + rng() % 3000;
    const bool ties = trial % 2 == 1;
    std::vector<double> key(n), value(n);
    std::uniform_real_distribution<double> u(0, 10);
    for (std::size_t i = 0; i < n; ++i) {
      key[i] = ties ? std::floor(u(rng)) : u(rng);  // ties: 10 distinct keys
      value[i] = u(rng);
    }
    const int points = trial < 10 ? 21 : 2 + static_cast<int>(rng() % 50);
    const auto fast = density_curve(key, value, points);
    check_close(fast, oracle_density(key, value, points), 1e-12);
    // the result does not depend on the input order (nor the selection algorithm)
    std::vector<std::size_t> perm(n);
    std::iota(perm.begin(), perm.end(), 0);
    std::shuffle(perm.begin(), perm.end(), rng);
    std::vector<double> k2(n), v2(n);
    for (std::size_t i = 0; i < n; ++i) {
      k2[i] = key[perm[i]];
      v2[i] = value[perm[i]];
    }
    check_close(density_curve(k2, v2, points), fast, 1e-12);
  }
}

TEST_CASE("optimal D1 AUC closed form") {
  CHECK(optimal_d1_auc(0.0) == 0.0);
  CHECK(optimal_d1_auc(1.0) == 100.0);
  CHECK(optimal_d1_auc(0.5) == doctest::Approx(100 * (0.5 + 0.5 * std::log(0.5))));
  // it is the continuum limit of the D1 curve ranked by the outlier indicator
  const std::size_t n = 200000;
  std::vector<double> indicator(n);
  for (std::size_t i = 0; i < n; ++i) indicator[i] = i % 10 < 3 ? 1.0 : 0.0;  // b = 0.3
  // 21-point trapezoid slightly over-estimates the concave-up integral
  const double trapezoid = curve_auc(density_curve(indicator, indicator));
  CHECK(trapezoid == doctest::Approx(optimal_d1_auc(0.3)).epsilon(0.05));
  CHECK_THROWS_AS(optimal_d1_auc(1.5), sedloss::invalid_argument);
}

TEST_CASE("sparsification: hand-computed curves, AUSE, AURG") {
  const std::vector<double> value{1, 2, 3, 4, 5};
  {
    const std::vector<double> key{1, 2, 3, 4, 5};  // perfect ranking
    const auto s = sparsification(key, value, 5);
    check_close(s.curve, {3, 2.5, 2, 1.5, 1, 0}, 1e-15);
    CHECK(s.ause == doctest::Approx(0.0));
    CHECK(s.aurg == doctest::Approx(3.0 - 1.7));
  }
  {
    const std::vector<double> key{5, 4, 3, 2, 1};  // the worst ranking
    const auto s = sparsification(key, value, 5);
    check_close(s.curve, {3, 3.5, 4, 4.5, 5, 0}, 1e-15);
    CHECK(s.ause == doctest::Approx(3.7 - 1.7));
    CHECK(s.aurg == doctest::Approx(3.0 - 3.7));
  }
}

TEST_CASE("sparsification: equals Poggi's percentile procedure, with and without ties") {
  std::mt19937 rng(11);
  for (int trial = 0; trial < 12; ++trial) {
    const std::size_t n = 1 + rng() % 2000;
    std::vector<double> key(n), value(n);
    std::uniform_real_distribution<double> u(0, 5);
    for (std::size_t i = 0; i < n; ++i) {
      key[i] = trial % 2 ? std::round(u(rng)) : u(rng);
      value[i] = u(rng);
    }
    const int intervals = trial < 6 ? 50 : 1 + static_cast<int>(rng() % 60);
    const auto s = sparsification(key, value, intervals);
    const auto expected = oracle_sparsification(key, value, intervals);
    check_close(s.curve, expected, 1e-12);
    const auto expected_oracle = oracle_sparsification(value, value, intervals);
    check_close(s.oracle, expected_oracle, 1e-12);
    CHECK(s.ause == doctest::Approx(trapz(expected) - trapz(expected_oracle)));
  }
}

TEST_CASE("APE mean, APE median (with the tie rule) and Pearson: hand-computed") {
  const std::vector<double> error{0, 0.5, 4, 6}, sigma{0.2, 0.1, 2, 3};
  CHECK(ape_mean(error, sigma) == doctest::Approx((0.2 + 0.4 + 2 + 3) / 4));
  CHECK(ape_median(error, sigma) == doctest::Approx(0.4));  // ⌊0.95·4⌋ = 3 pixels: 0.2, 0.4, 2
  CHECK(pearson(error, sigma) == doctest::Approx(12.1375 / std::sqrt(24.6875 * 6.0275)));
  {  // ⌊0.95·3⌋ = 2: ε = 1 is shared by two pixels that straddle the cut -> weight 1/2 each
    const std::vector<double> e{0, 1, 1}, s{0.5, 0, 3};
    CHECK(ape_median(e, s) == doctest::Approx(0.75));
    const std::vector<double> e2{1, 1, 0}, s2{3, 0, 0.5};  // other order, same answer
    CHECK(ape_median(e2, s2) == doctest::Approx(0.75));
  }
  {  // even count: mean of the two middle values
    const std::vector<double> e{1, 2, 3, 4, 5, 100}, s{0, 0, 0, 0, 0, 0};
    CHECK(ape_median(e, s, 4.0 / 6.0 + 1e-12) == doctest::Approx(2.5));
  }
  const std::vector<double> flat{1, 1, 1};
  CHECK(std::isnan(pearson(flat, error.size() == 4 ? std::vector<double>{1, 2, 3} : flat)));
  CHECK(std::isnan(ape_median(std::vector<double>{}, std::vector<double>{})));
}

TEST_CASE_TEMPLATE("evaluate_image: σ, log σ and confidence agree; properties", Scalar, float, double) {
  std::mt19937 rng(3);
  std::normal_distribution<double> nd(0, 1);
  std::uniform_real_distribution<double> ud(1, 150);
  const std::size_t n = 40000;
  std::vector<Scalar> pred(n), gt(n), sigma(n), log_sigma(n), conf(n), random_sigma(n);
  std::vector<double> err(n);
  for (std::size_t i = 0; i < n; ++i) {
    gt[i] = static_cast<Scalar>(ud(rng));
    const double scale = std::exp(nd(rng));
    pred[i] = static_cast<Scalar>(static_cast<double>(gt[i]) + scale * nd(rng));
    sigma[i] = static_cast<Scalar>(scale);
    log_sigma[i] = static_cast<Scalar>(std::log(static_cast<double>(sigma[i])));
    conf[i] = static_cast<Scalar>(1.0 / (1.0 + static_cast<double>(sigma[i])));
    random_sigma[i] = static_cast<Scalar>(std::exp(nd(rng)));
  }
  const auto r = evaluate_image<Scalar>(pred, gt, sigma, uncertainty_kind::sigma);
  const auto rl = evaluate_image<Scalar>(pred, gt, log_sigma, uncertainty_kind::log_sigma);
  const auto rc = evaluate_image<Scalar>(pred, gt, conf, uncertainty_kind::confidence);
  CHECK(r.n_pixels == n);
  CHECK(r.auc_opt <= r.auc_est);                    // Opt. is the lower bound
  CHECK(r.auc_d1_opt <= r.auc_d1_est + 1e-9);
  CHECK(rl.auc_est == doctest::Approx(r.auc_est).epsilon(1e-3));  // same ranking up to rounding
  CHECK(rc.auc_est == doctest::Approx(r.auc_est).epsilon(1e-3));  // descending confidence
  CHECK(std::isnan(rc.ape_mean));                   // no σ for a confidence
  CHECK(r.sparsification_epe.ause >= -1e-12);
  // σ = ε: Est. = Opt.
  std::vector<Scalar> exact_sigma(n);
  for (std::size_t i = 0; i < n; ++i) exact_sigma[i] = static_cast<Scalar>(std::fabs(pred[i] - gt[i]));
  const auto ro = evaluate_image<Scalar>(pred, gt, exact_sigma, uncertainty_kind::sigma);
  CHECK(ro.auc_est == doctest::Approx(ro.auc_opt).epsilon(1e-12));
  CHECK(ro.sparsification_epe.ause == doctest::Approx(0.0));
  CHECK(ro.ape_mean == doctest::Approx(0.0));
  // random σ: AURG ≈ 0 (the ranking gains nothing over random removal)
  const auto rr = evaluate_image<Scalar>(pred, gt, random_sigma, uncertainty_kind::sigma);
  CHECK(std::fabs(rr.sparsification_epe.aurg) < 0.03 * rr.epe);
  CHECK(std::fabs(rr.pearson) < 0.03);
  CHECK(r.pearson > 0.3);
}

TEST_CASE("per-image averaging and the 10 % skip rule") {
  // image A: 4 valid pixels, EPE 1; image B: 2 valid pixels, EPE 3
  const std::vector<float> pa{1, 2, 3, 4}, ga{2, 3, 4, 5};
  const std::vector<float> pb{4, 10}, gb{1, 13};
  // image C: 1 valid pixel among 20 with ground truth (19 beyond max_disp): 5 % < 10 % -> skipped
  std::vector<float> pc(20, 300.0f), gc(20, 250.0f);
  pc[0] = 100;
  gc[0] = 50;
  std::vector<metrics_report> reports{evaluate_image<float>(pa, ga, {}, uncertainty_kind::none),
                                      evaluate_image<float>(pb, gb, {}, uncertainty_kind::none),
                                      evaluate_image<float>(pc, gc, {}, uncertainty_kind::none)};
  const image_average avg = average_over_images(reports);
  CHECK(avg.n_images == 2);
  CHECK(avg.n_skipped == 1);
  CHECK(avg.mean.epe == doctest::Approx(2.0));
  CHECK(avg.mean.n_pixels == 6);
  // pooled over all pixels instead: (4 + 6 + 50) / 7
  sample_set all;
  for (const auto& [p, g] : {std::pair{pa, ga}, std::pair{pb, gb}, std::pair{pc, gc}})
    all.append(gather<float>(p, g, {}, uncertainty_kind::none));
  CHECK(evaluate(all).epe == doctest::Approx(60.0 / 7.0));
}

TEST_CASE("distribution match: KL of soft histograms is 0 for σ = ε and positive otherwise") {
  std::mt19937 rng(5);
  std::exponential_distribution<double> ex(1.0);
  std::vector<double> e(5000), s(5000), far(5000);
  for (std::size_t i = 0; i < e.size(); ++i) {
    e[i] = ex(rng);
    s[i] = e[i];
    far[i] = 5.0 * ex(rng);
  }
  const auto same = compute_distribution_match(e, s);
  CHECK(same.value == doctest::Approx(0.0));
  REQUIRE(same.hist_error.size() == 11);
  CHECK(std::accumulate(same.hist_error.begin(), same.hist_error.end(), 0.0) == doctest::Approx(1.0));
  const auto diff = compute_distribution_match(e, far);
  CHECK(diff.value > 0.01);
  // independent re-statement: centres from the inliers |ε − μ| < 3b, soft histograms, KL
  double mu = 0, b = 0;
  for (double x : e) mu += x;
  mu /= static_cast<double>(e.size());
  for (double x : e) b += (x - mu) * (x - mu);
  b = std::sqrt(b / static_cast<double>(e.size() - 1));
  std::vector<double> in;
  for (double x : e)
    if (std::fabs(x - mu) < 3 * b) in.push_back(x);
  double mi = 0, bi = 0;
  for (double x : in) mi += x;
  mi /= static_cast<double>(in.size());
  for (double x : in) bi += (x - mi) * (x - mi);
  bi = std::sqrt(bi / static_cast<double>(in.size() - 1));
  CHECK(diff.mean == doctest::Approx(mi));
  CHECK(diff.std == doctest::Approx(bi));
  std::vector<double> he(11, 0.0), hs(11, 0.0);
  for (int j = 0; j < 11; ++j) {
    const double alpha = std::pow(10.0, j * std::log10(6.0) / 10.0) - 1.0;
    CHECK(diff.centres[static_cast<std::size_t>(j)] == doctest::Approx(mi + alpha * bi));
  }
  const auto soft = [&](double x, std::vector<double>& h) {
    std::vector<double> w(11);
    double z = 0;
    for (int j = 0; j < 11; ++j) {
      w[static_cast<std::size_t>(j)] = std::exp(10.0 * std::exp(-std::pow(diff.centres[static_cast<std::size_t>(j)] - x, 2) / 5.0));
      z += w[static_cast<std::size_t>(j)];
    }
    for (int j = 0; j < 11; ++j) h[static_cast<std::size_t>(j)] += w[static_cast<std::size_t>(j)] / z;
  };
  for (double x : e) soft(x, he);
  for (double x : far) soft(x, hs);
  double kl = 0;
  for (int j = 0; j < 11; ++j) {
    const double p = he[static_cast<std::size_t>(j)] / 5000.0, q = hs[static_cast<std::size_t>(j)] / 5000.0;
    kl += p * (std::log(p) - std::log(q));
  }
  CHECK(diff.value == doctest::Approx(kl).epsilon(1e-9));
}
