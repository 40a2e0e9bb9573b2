// metrics/report.hpp: evaluate_image over σ, log σ and confidence; per-image averaging and the
// skip rule.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <vector>

#include "metrics_oracle.hpp"
#include "sedloss/metrics/metrics.hpp"

using namespace sedloss::metrics;
using namespace metrics_oracle;
using sedloss::span;

TEST_CASE_TEMPLATE("evaluate_image: σ, log σ and confidence agree; properties", Scalar, float,
                   double) {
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
  CHECK(r.auc_opt <= r.auc_est);  // Opt. is the lower bound
  CHECK(r.auc_d1_opt <= r.auc_d1_est + 1e-9);
  CHECK(rl.auc_est == doctest::Approx(r.auc_est).epsilon(1e-3));  // same ranking up to rounding
  CHECK(rc.auc_est == doctest::Approx(r.auc_est).epsilon(1e-3));  // descending confidence
  CHECK(std::isnan(rc.ape_mean));                                 // no σ for a confidence
  CHECK(r.sparsification_epe.ause >= -1e-12);
  // σ = ε: Est. = Opt.
  std::vector<Scalar> exact_sigma(n);
  for (std::size_t i = 0; i < n; ++i)
    exact_sigma[i] = static_cast<Scalar>(std::fabs(pred[i] - gt[i]));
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
