// Tests of the LibTorch adapter against torch autograd of the straightforward formula
// (oracle.hpp), between its two implementations, by finite differences, and in training.

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <condition_variable>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <mutex>
#include <sstream>
#include <thread>

#include "oracle.hpp"
#include "sedloss/losses/bins.hpp"
#include "sedloss/losses/sed_loss.hpp"
#include "support/torch_doctest.hpp"

using sedloss::torch::SEDLoss;
using sedloss::torch::SEDLossOptions;
using torch::Tensor;

namespace {

struct grads {
  Tensor total;
  std::vector<Tensor> pred, log_sigma;
};

/// The log σ maps a loss of type o takes: none for smooth_l1.
std::vector<Tensor> sigmas_for(const oracle::scales& d, const SEDLossOptions& o) {
  return o.loss_type() == "smooth_l1" ? std::vector<Tensor>{} : d.log_sigmas;
}

/// `total` and its gradients w.r.t. every pred map of d and every map of `sigmas`.
/// allow_unused: an input that `total` does not depend on gets an undefined gradient, not an error.
grads gradients_of(const Tensor& total, const oracle::scales& d, const std::vector<Tensor>& sigmas,
                   bool allow_unused = false) {
  grads g;
  g.total = total;
  std::vector<Tensor> inputs = d.preds;
  inputs.insert(inputs.end(), sigmas.begin(), sigmas.end());
  const auto all = torch::autograd::grad({total}, inputs, {}, /*retain_graph=*/false,
                                         /*create_graph=*/false, allow_unused);
  const auto k = static_cast<std::ptrdiff_t>(d.preds.size());
  g.pred.assign(all.begin(), all.begin() + k);
  g.log_sigma.assign(all.begin() + k, all.end());
  return g;
}

/// The module's total and gradients w.r.t. every input map.
grads module_grads(const oracle::scales& d, const SEDLossOptions& o, const Tensor& mask = {}) {
  SEDLoss loss(o);
  const std::vector<Tensor> sigmas = sigmas_for(d, o);
  return gradients_of(loss(d.preds, sigmas, d.gt, mask).total, d, sigmas);
}

grads oracle_grads(const oracle::scales& d, const SEDLossOptions& o, const Tensor& mask = {}) {
  const std::vector<Tensor> sigmas = sigmas_for(d, o);
  return gradients_of(oracle::total_loss(d.preds, sigmas, d.gt, mask, o), d, sigmas,
                      /*allow_unused=*/true);
}

/// Checks totals and every gradient to `tol` relative (max-norm).
void check_close(const grads& a, const grads& b, double tol) {
  CHECK(oracle::relative_error(a.total, b.total) <= tol);
  REQUIRE(a.pred.size() == b.pred.size());
  for (std::size_t k = 0; k < a.pred.size(); ++k) {
    CAPTURE(k);
    CHECK(oracle::relative_error(a.pred[k], b.pred[k]) <= tol);
  }
  REQUIRE(a.log_sigma.size() == b.log_sigma.size());
  for (std::size_t k = 0; k < a.log_sigma.size(); ++k) {
    CAPTURE(k);
    CHECK(oracle::relative_error(a.log_sigma[k], b.log_sigma[k]) <= tol);
  }
}

std::string message_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE(
    "module equals torch autograd of the formula: every loss, inlier rule, schedule, 11/50 bins") {
  const oracle::scales d = oracle::make_data(4, {2, 7, 9}, 1234);
  for (const std::string type : {"UC", "KG", "smooth_l1"})
    for (const std::string rule : {"none", "hard", "soft", "soft_one_sided"})
      for (const std::string scale : {"log", "line"})
        for (const int64_t bins : {11, 50})
          for (const bool aten : {false, true}) {
            CAPTURE(type);
            CAPTURE(rule);
            CAPTURE(scale);
            CAPTURE(bins);
            CAPTURE(aten);
            const auto o = SEDLossOptions()
                               .loss_type(type)
                               .inliers(rule)
                               .bin_scale(scale)
                               .n_bins(bins)
                               .force_aten(aten);
            check_close(module_grads(d, o), oracle_grads(d, o), 1e-9);
          }
}

TEST_CASE("float32_centres(false): module equals the float64-centre formula") {
  const oracle::scales d = oracle::make_data(4, {2, 7, 9}, 4321);
  for (const std::string scale : {"log", "line"})
    for (const int64_t bins : {11, 50})
      for (const bool aten : {false, true}) {
        CAPTURE(scale);
        CAPTURE(bins);
        CAPTURE(aten);
        const auto exact =
            SEDLossOptions().bin_scale(scale).n_bins(bins).force_aten(aten).float32_centres(false);
        check_close(module_grads(d, exact), oracle_grads(d, exact), 1e-9);
        // The two centre precisions differ measurably, so each comparison can fail.
        const auto f32 = SEDLossOptions(exact).float32_centres(true);
        CHECK(oracle::relative_error(module_grads(d, f32).total, module_grads(d, exact).total) >
              1e-13);
      }
}

TEST_CASE("default float32 centres vs autograd of the reference's literal float32 expression") {
  // The oracle with float32_centre_grad differentiates `mu + alpha32 * b` as the reference does:
  // autograd rounds ∂L/∂C to float32 on its way back, which the module does not do.
  const oracle::scales d = oracle::make_data(4, {2, 7, 9}, 99);
  double worst_total = 0, worst_grad = 0;
  for (const std::string scale : {"log", "line"})
    for (const bool aten : {false, true}) {
      CAPTURE(scale);
      CAPTURE(aten);
      const auto o = SEDLossOptions().bin_scale(scale).force_aten(aten);
      const grads ours = module_grads(d, o);
      grads reference;
      reference.total = oracle::total_loss(d.preds, d.log_sigmas, d.gt, {}, o, true);
      std::vector<Tensor> inputs = d.preds;
      inputs.insert(inputs.end(), d.log_sigmas.begin(), d.log_sigmas.end());
      const auto all = torch::autograd::grad({reference.total}, inputs);
      const double total_error = oracle::relative_error(ours.total, reference.total);
      CHECK(total_error <= 1e-12);
      worst_total = std::max(worst_total, total_error);
      for (std::size_t k = 0; k < inputs.size(); ++k) {
        const Tensor& mine = k < 4 ? ours.pred[k] : ours.log_sigma[k - 4];
        const double e = oracle::relative_error(mine, all[k]);
        CHECK(e <= 1e-6);
        worst_grad = std::max(worst_grad, e);
      }
    }
  MESSAGE("vs the reference's float32 autograd: total rel "
          << worst_total << ", gradients max-norm rel " << worst_grad);
}

TEST_CASE("core float32 bin coefficients equal torch's float32 logspace / linspace, m = 2..64") {
  // torch::logspace / linspace run the same ATen CPU kernels as the reference's Python calls
  // `torch.logspace(0, math.log(6)/math.log(10), n) - 1` and `torch.linspace(0, 5, n)`.
  for (const double alpha_max : {5.0, 1.0, 3.7, 9.0})
    for (const auto schedule : {sedloss::bin_schedule::log, sedloss::bin_schedule::linear})
      for (int m = 2; m <= 64; ++m) {
        CAPTURE(alpha_max);
        CAPTURE(int(schedule));
        CAPTURE(m);
        sedloss::bin_options b;
        b.schedule = schedule;
        b.count = m;
        b.alpha_max = alpha_max;
        b.float32_centres = true;
        const Tensor ours = torch::tensor(sedloss::bin_coefficients(b), torch::kDouble);
        const Tensor theirs = schedule == sedloss::bin_schedule::log
                                  ? torch::logspace(0.0, std::log(1.0 + alpha_max) / std::log(10.0),
                                                    m, 10.0, torch::kFloat32) -
                                        1.0
                                  : torch::linspace(0.0, alpha_max, m, torch::kFloat32);
        CHECK(torch::equal(ours, theirs.to(torch::kDouble)));
      }
}

TEST_CASE("module equals the oracle with a mask, detached centres, gaussian likelihood, other k") {
  const oracle::scales d = oracle::make_data(4, {2, 6, 5}, 77);
  const Tensor mask = torch::rand({2, 6, 5}, torch::kDouble) < 0.7;
  for (const bool aten : {false, true}) {
    CAPTURE(aten);
    const auto base = SEDLossOptions().force_aten(aten);
    SUBCASE("mask replaces the gt rule") {
      check_close(module_grads(d, base, mask), oracle_grads(d, base, mask), 1e-9);
      check_close(module_grads(d, base, mask.to(torch::kUInt8)), oracle_grads(d, base, mask), 1e-9);
    }
    SUBCASE("detach_centres") {
      const auto o = SEDLossOptions(base).detach_centres(true);
      check_close(module_grads(d, o), oracle_grads(d, o), 1e-9);
    }
    SUBCASE("gaussian") {
      const auto o = SEDLossOptions(base).likelihood("gaussian");
      check_close(module_grads(d, o), oracle_grads(d, o), 1e-9);
    }
    SUBCASE("k, alpha_max, lambdas, max_disp, weights") {
      const auto o = SEDLossOptions(base)
                         .k(1.5)
                         .alpha_max(3.0)
                         .lambda1(4.0)
                         .lambda2(2.0)
                         .max_disp(40.0)
                         .weights({1.0, 0.25, 2.0, 0.5});
      check_close(module_grads(d, o), oracle_grads(d, o), 1e-9);
    }
  }
}

TEST_CASE("float32 batches: tabulated (default) and exact histograms agree with float64") {
  const oracle::scales f = oracle::make_data(4, {2, 300, 400}, 31, 192.0, torch::kFloat);
  oracle::scales d;  // the same float values in double: the difference is the float pipeline's
  for (const auto& t : f.preds) d.preds.push_back(t.detach().to(torch::kDouble).requires_grad_());
  for (const auto& t : f.log_sigmas)
    d.log_sigmas.push_back(t.detach().to(torch::kDouble).requires_grad_());
  d.gt = f.gt.to(torch::kDouble);
  const grads reference = module_grads(d, SEDLossOptions());
  const grads tabulated = module_grads(f, SEDLossOptions());
  const grads exact = module_grads(f, SEDLossOptions().exact_histograms(true));
  CHECK_FALSE(torch::equal(tabulated.pred[3], exact.pred[3]));  // two different evaluations
  auto to_double = [](grads g) {
    g.total = g.total.to(torch::kDouble);
    for (auto& t : g.pred) t = t.to(torch::kDouble);
    for (auto& t : g.log_sigma) t = t.to(torch::kDouble);
    return g;
  };
  check_close(to_double(tabulated), reference, 1e-5);
  check_close(to_double(exact), reference, 1e-5);
}

TEST_CASE("defined edge cases match the oracle on both paths") {
  for (const bool aten : {false, true}) {
    CAPTURE(aten);
    SUBCASE("no valid pixel: loss 0, gradients 0") {
      oracle::scales d = oracle::make_data(2, {1, 3, 4}, 5);
      d.gt = torch::zeros_like(d.gt);
      const auto o = SEDLossOptions().force_aten(aten).weights({1.0, 1.0});
      const grads g = module_grads(d, o);
      CHECK(g.total.item<double>() == 0.0);
      for (const auto& t : g.pred) CHECK(t.abs().max().item<double>() == 0.0);
      for (const auto& t : g.log_sigma) CHECK(t.abs().max().item<double>() == 0.0);
    }
    SUBCASE("no inlier: mean over valid pixels, no KL") {
      const oracle::scales d = oracle::make_data(2, {1, 4, 4}, 6);
      const auto o = SEDLossOptions().force_aten(aten).inliers("hard").k(1e-4).weights({1.0, 1.0});
      check_close(module_grads(d, o), oracle_grads(d, o), 1e-9);
      SEDLoss loss(o);
      const auto out = loss(d.preds, d.log_sigmas, d.gt);
      CHECK(out.scales[0].inlier_fraction.item<double>() == 0.0);
      CHECK(out.scales[0].kl.item<double>() == 0.0);
    }
    SUBCASE("one valid pixel (b = 0)") {
      oracle::scales d = oracle::make_data(1, {1, 2, 3}, 7);
      d.gt = torch::zeros_like(d.gt);
      d.gt.index_put_({0, 1, 2}, 12.5);
      for (const std::string rule : {"soft", "hard"}) {
        CAPTURE(rule);
        const auto o = SEDLossOptions().force_aten(aten).inliers(rule).k(100.0).weights({1.0});
        check_close(module_grads(d, o), oracle_grads(d, o), 1e-9);
      }
    }
    SUBCASE("all errors equal (b = 0)") {
      oracle::scales d = oracle::make_data(1, {1, 3, 3}, 8);
      d.gt = torch::full({1, 3, 3}, 10.0, torch::kDouble);
      d.preds[0] = torch::full({1, 3, 3}, 10.5, torch::kDouble).requires_grad_(true);
      const auto o = SEDLossOptions().force_aten(aten).inliers("hard").weights({1.0});
      check_close(module_grads(d, o), oracle_grads(d, o), 1e-9);
    }
    SUBCASE("zero error at a pixel: d|x|/dx = 0 there") {
      oracle::scales d = oracle::make_data(1, {1, 3, 4}, 9);
      {
        torch::NoGradGuard no_grad;
        d.preds[0].index_put_({0, 0, 0}, d.gt.index({0, 0, 0}));
      }
      const auto o = SEDLossOptions().force_aten(aten).weights({1.0});
      const grads g = module_grads(d, o);
      CHECK(g.pred[0].index({0, 0, 0}).item<double>() == 0.0);
      check_close(g, oracle_grads(d, o), 1e-9);
    }
  }
}

TEST_CASE("ATen-op path (forced on CPU) equals the fused path") {
  for (const auto dtype : {torch::kDouble, torch::kFloat}) {
    const oracle::scales d = oracle::make_data(4, {2, 24, 20}, 42, 192.0, dtype);
    const double tol = dtype == torch::kDouble ? 1e-12 : 2e-5;
    CAPTURE(dtype);
    for (const std::string type : {"UC", "KG", "smooth_l1"}) {
      CAPTURE(type);
      const auto o = SEDLossOptions().loss_type(type).n_bins(50);
      const grads fused = module_grads(d, o);
      const grads aten = module_grads(d, SEDLossOptions(o).force_aten(true));
      CHECK((fused.total.scalar_type() == dtype));
      CHECK((fused.pred[0].scalar_type() == dtype));
      check_close(aten, fused, tol);
      SEDLoss a(o), b(SEDLossOptions(o).force_aten(true));
      const auto sa = a(d.preds, d.log_sigmas, d.gt).scales;
      const auto sb = b(d.preds, d.log_sigmas, d.gt).scales;
      for (std::size_t k = 0; k < sa.size(); ++k) {
        CHECK(sa[k].nll.item<double>() == doctest::Approx(sb[k].nll.item<double>()).epsilon(tol));
        CHECK(sa[k].kl.item<double>() ==
              doctest::Approx(sb[k].kl.item<double>()).epsilon(100 * tol));
        CHECK(sa[k].mean.item<double>() == doctest::Approx(sb[k].mean.item<double>()).epsilon(tol));
        CHECK(sa[k].std.item<double>() == doctest::Approx(sb[k].std.item<double>()).epsilon(tol));
        CHECK(sa[k].inlier_fraction.item<double>() == sb[k].inlier_fraction.item<double>());
      }
    }
  }
}

namespace {
// The soft AUC written as plain ATen ops for autograd (the cuts from a sort, detached), and
// the APE: the references the adapter's analytic gradients are compared with.
Tensor plain_soft_auc(const Tensor& pred, const Tensor& log_sigma, const Tensor& gt, int points,
                      double tau) {
  const Tensor valid = gt.gt(0).logical_and(gt.lt(192.0));
  const Tensor e = (pred - gt).masked_select(valid).abs();
  const Tensor s = log_sigma.masked_select(valid);
  const auto n = s.numel();
  const Tensor key = std::get<0>(s.detach().sort());
  auto at = [&](int64_t i) { return key[i].item<double>(); };
  auto phi = [](const Tensor& x) {
    const Tensor u = (0.5 * x + 0.5).clamp(0.0, 1.0);
    return u * u * u * (10.0 + u * (6.0 * u - 15.0));
  };
  const int64_t steps = points - 1, h = std::max<int64_t>(1, n / (2 * steps));
  const double a = 100.0 / static_cast<double>(steps);
  Tensor auc = 0.5 * a * e.mean();
  for (int64_t i = 1; i < steps; ++i) {
    const int64_t c = i * n / steps;
    if (c == 0) continue;
    double t = at(c - 1), beta = 1.0;
    if (at(c - 1) < at(c)) {
      t = at(c - 1) + 0.5 * (at(c) - at(c - 1));
      beta = 0.0;
    } else {
      const double w = (static_cast<double>(c) - key.lt(t).sum().item<double>()) /
                       key.eq(t).sum().item<double>();
      double lo = -1.0, hi = 1.0;
      for (int k = 0; k < 100; ++k) {
        const double mid = 0.5 * (lo + hi);
        (phi(torch::scalar_tensor(mid)).item<double>() < w ? lo : hi) = mid;
      }
      beta = 0.5 * (lo + hi);
    }
    const double spread = at(std::min(c + h, n - 1)) - at(std::max<int64_t>(c - 1 - h, 0));
    const Tensor g = phi((t - s) / (tau * spread) + beta);
    auc = auc + a * (g * e).sum() / g.sum();
  }
  return auc;
}
}  // namespace

TEST_CASE("soft AUC and APE: the Functions equal autograd of plain ATen implementations") {
  const oracle::scales d = oracle::make_data(1, {2, 30, 24}, 13, 192.0, torch::kDouble);
  const Tensor& pred = d.preds[0];
  const Tensor& ls = d.log_sigmas[0];
  for (const double tau : {0.25, 1.0}) {
    CAPTURE(tau);
    const Tensor want = plain_soft_auc(pred, ls, d.gt, 21, tau);
    const auto want_grads = torch::autograd::grad({want}, {pred, ls});
    for (const bool aten : {false, true}) {
      CAPTURE(aten);
      const Tensor got = sedloss::torch::soft_auc(pred, ls, d.gt, {}, 21, tau, 192.0, aten);
      const auto got_grads = torch::autograd::grad({got * 3.0}, {pred, ls});
      CHECK(got.item<double>() == doctest::Approx(want.item<double>()).epsilon(1e-12));
      CHECK(oracle::relative_error(got_grads[0], 3.0 * want_grads[0]) <= 1e-9);
      CHECK(oracle::relative_error(got_grads[1], 3.0 * want_grads[1]) <= 1e-9);
    }
  }
  const Tensor valid = d.gt.gt(0).logical_and(d.gt.lt(192.0));
  const Tensor plain_ape = ((pred - d.gt).abs() - ls.exp()).abs().masked_select(valid).mean();
  const auto want_ape = torch::autograd::grad({plain_ape}, {pred, ls});
  for (const bool aten : {false, true}) {
    CAPTURE(aten);
    const Tensor got = sedloss::torch::ape_loss(pred, ls, d.gt, {}, 192.0, aten);
    const auto got_grads = torch::autograd::grad({got}, {pred, ls});
    CHECK(got.item<double>() == doctest::Approx(plain_ape.item<double>()).epsilon(1e-13));
    CHECK(oracle::relative_error(got_grads[0], want_ape[0]) <= 1e-12);
    CHECK(oracle::relative_error(got_grads[1], want_ape[1]) <= 1e-12);
  }
}

TEST_CASE("SEDLoss lambda_auc: both paths agree and add lambda times the soft AUC per scale") {
  const oracle::scales d = oracle::make_data(4, {2, 24, 20}, 21, 192.0, torch::kDouble);
  const auto base = SEDLossOptions();
  const auto with = SEDLossOptions().lambda_auc(0.02).auc_temperature(0.5);
  const grads fused = module_grads(d, with);
  const grads aten = module_grads(d, SEDLossOptions(with).force_aten(true));
  check_close(aten, fused, 1e-10);
  SEDLoss a(with), b(base);
  const auto out = a(d.preds, d.log_sigmas, d.gt);
  const auto plain = b(d.preds, d.log_sigmas, d.gt);
  double expected = plain.total.item<double>();
  const double c[4] = {0.5, 0.5, 0.7, 1.0};
  for (std::size_t k = 0; k < 4; ++k) {
    const double auc =
        sedloss::torch::soft_auc(d.preds[k], d.log_sigmas[k], d.gt, {}, 21, 0.5).item<double>();
    CHECK(out.scales[k].soft_auc.item<double>() == doctest::Approx(auc).epsilon(1e-14));
    expected += c[k] * 0.02 * auc;
  }
  CHECK(out.total.item<double>() == doctest::Approx(expected).epsilon(1e-13));
  CHECK(plain.scales[0].soft_auc.item<double>() == 0.0);
  CHECK_THROWS_WITH(SEDLoss(SEDLossOptions().loss_type("smooth_l1").lambda_auc(1.0)),
                    doctest::Contains("needs log sigma"));
}

TEST_CASE("logged statistics: both paths equal the reference trainer's definitions") {
  // The reference's logged values, written out in torch ops on the valid pixels (double).
  const oracle::scales d = oracle::make_data(4, {2, 24, 20}, 7, 192.0, torch::kDouble);
  for (const bool aten : {false, true})
    for (const std::string rule : {"soft", "hard"}) {
      CAPTURE(aten);
      CAPTURE(rule);
      SEDLoss loss(SEDLossOptions().force_aten(aten).inliers(rule));
      const auto scales = loss(d.preds, d.log_sigmas, d.gt).scales;
      const Tensor valid = d.gt.gt(0).logical_and(d.gt.lt(192.0));
      for (std::size_t k = 0; k < scales.size(); ++k) {
        const Tensor e = (d.preds[k] - d.gt).masked_select(valid).detach().abs();
        const Tensor s = d.log_sigmas[k].masked_select(valid).detach();
        const Tensor sigma = s.exp(), mdist = e / sigma;
        const Tensor in = rule == "soft" ? (e - e.mean()).abs().lt(3.0 * e.std()) : e.lt(3.0);
        const auto close = [](const Tensor& got, const Tensor& want) {
          CHECK(got.item<double>() ==
                doctest::Approx(want.item<double>()).epsilon(1e-11).scale(1e-300));
        };
        const sedloss::torch::ScaleStats& st = scales[k];
        close(st.valid.count, torch::scalar_tensor(static_cast<double>(e.numel())));
        close(st.valid.mean_distance, mdist.mean());
        close(st.valid.mean_log_sigma, s.mean());
        close(st.valid.mean_nll, (mdist + s).mean());
        close(st.valid.mean_error, e.mean());
        close(st.valid.std_error, e.std());
        close(st.valid.std_sigma, sigma.std());
        close(st.inliers.count, in.sum().to(torch::kDouble));
        close(st.inliers.mean_distance, mdist.masked_select(in).mean());
        close(st.inliers.mean_log_sigma, s.masked_select(in).mean());
        close(st.inliers.mean_nll, (mdist + s).masked_select(in).mean());
        close(st.inliers.mean_error, e.masked_select(in).mean());
        close(st.inliers.std_error, e.masked_select(in).std());
        close(st.inliers.std_sigma, sigma.masked_select(in).std());
        close(st.loss, (mdist + s).masked_select(in).mean() + st.kl);
      }
    }
}

TEST_CASE(
    "float32 is close to float64; float16/bfloat16 are upcast; gradients keep the input dtype") {
  const oracle::scales d = oracle::make_data(4, {2, 8, 8}, 3);
  const grads ref = module_grads(d, SEDLossOptions());
  for (const auto dtype : {torch::kFloat, torch::kHalf, torch::kBFloat16}) {
    CAPTURE(dtype);
    oracle::scales low;
    for (std::size_t k = 0; k < d.preds.size(); ++k) {
      low.preds.push_back(d.preds[k].detach().to(dtype).requires_grad_(true));
      low.log_sigmas.push_back(d.log_sigmas[k].detach().to(dtype).requires_grad_(true));
    }
    low.gt = d.gt.to(dtype);
    const grads g = module_grads(low, SEDLossOptions());
    CHECK((g.total.scalar_type() == torch::kFloat));
    CHECK((g.pred[0].scalar_type() == dtype));
    CHECK((g.log_sigma[0].scalar_type() == dtype));
    if (dtype == torch::kFloat)
      check_close(g, ref, 1e-4);
    else
      CHECK(std::isfinite(g.total.item<double>()));
  }
}

TEST_CASE("non-contiguous inputs give the values of their contiguous copies") {
  const oracle::scales d = oracle::make_data(2, {2, 6, 8}, 11);
  oracle::scales strided;  // transposed views and a sliced gt of the same values
  for (std::size_t k = 0; k < 2; ++k) {
    strided.preds.push_back(
        d.preds[k].detach().transpose(1, 2).contiguous().transpose(1, 2).requires_grad_(true));
    strided.log_sigmas.push_back(
        d.log_sigmas[k].detach().transpose(1, 2).contiguous().transpose(1, 2).requires_grad_(true));
  }
  strided.gt = torch::stack({d.gt, d.gt}, 3).select(3, 1);
  REQUIRE_FALSE(strided.preds[0].is_contiguous());
  REQUIRE_FALSE(strided.gt.is_contiguous());
  for (const bool aten : {false, true}) {
    const auto o = SEDLossOptions().force_aten(aten).weights({0.5, 1.0});
    check_close(module_grads(strided, o), module_grads(d, o), 1e-14);
  }
}

namespace {

// The reference's UC loss of one scale, written in Python from models/loss.py's formulas (not
// its code), run by Debian's torch on inputs this test writes as raw float64 files.
const char* const reference_script = R"PY(
import math, sys
import numpy as np
import torch
import torch.nn.functional as F
folder, shape, n_bins, scale = sys.argv[1], [int(v) for v in sys.argv[2].split(",")], int(sys.argv[3]), sys.argv[4]
def load(name):
    return torch.from_numpy(np.fromfile(folder + "/" + name + ".f64", dtype=np.float64)).reshape(shape)
pred, log_sigma, gt = load("pred").requires_grad_(), load("log_sigma").requires_grad_(), load("gt")
mask = (gt > 0) & (gt < 192)
bins = torch.logspace(0, math.log(6) / math.log(10), n_bins) - 1 if scale == "log" else torch.linspace(0, 5, n_bins)
error, s = (pred[mask] - gt[mask]).abs(), log_sigma[mask]
mu, b = error.mean(), error.std()
centres = mu + bins * b
assert centres.dtype == torch.float32
def histogram(x):
    w = 10 * torch.exp(-(centres[None, :] - x[:, None]) ** 2 / 5)
    return F.softmax(w, dim=1).sum(0) / len(error)
kl = F.kl_div(histogram(torch.exp(s)).log(), histogram(error), reduction="sum")
inliers = (error - mu).abs() < 3 * b
loss = (error / torch.exp(s) + s + kl)[inliers].mean()
loss.backward()
np.array([loss.item()]).tofile(folder + "/loss.f64")
pred.grad.numpy().tofile(folder + "/grad_pred.f64")
log_sigma.grad.numpy().tofile(folder + "/grad_log_sigma.f64")
)PY";

void write_raw(const std::string& path, const Tensor& t) {
  const Tensor c = t.detach().to(torch::kDouble).contiguous();
  std::ofstream out(path, std::ios::binary);
  out.write(static_cast<const char*>(c.data_ptr()), static_cast<std::streamsize>(c.nbytes()));
}

Tensor read_raw(const std::string& path, at::IntArrayRef shape) {
  Tensor t = torch::empty(shape, torch::kDouble);
  std::ifstream in(path, std::ios::binary);
  in.read(static_cast<char*>(t.data_ptr()), static_cast<std::streamsize>(t.nbytes()));
  REQUIRE(in.gcount() == static_cast<std::streamsize>(t.nbytes()));
  return t;
}

}  // namespace

TEST_CASE("Python torch (if present): the reference formula agrees best with float32 centres") {
  if (std::system("/usr/bin/python3 -c 'import numpy, torch' > /dev/null 2>&1") != 0) {
    MESSAGE("skipped: /usr/bin/python3 with torch and numpy not found");
    return;
  }
  const std::string folder =
      (std::filesystem::temp_directory_path() / ("sedloss_reference_" + std::to_string(::getpid())))
          .string();
  std::filesystem::create_directories(folder);
  {
    std::ofstream script(folder + "/reference.py");
    script << reference_script;
  }
  const oracle::scales d = oracle::make_data(1, {2, 16, 20}, 555);
  write_raw(folder + "/pred.f64", d.preds[0]);
  write_raw(folder + "/log_sigma.f64", d.log_sigmas[0]);
  write_raw(folder + "/gt.f64", d.gt);
  for (const std::string scale : {"log", "line"})
    for (const int64_t bins : {11, 50}) {
      CAPTURE(scale);
      CAPTURE(bins);
      const std::string command = "/usr/bin/python3 " + folder + "/reference.py " + folder +
                                  " 2,16,20 " + std::to_string(bins) + " " + scale;
      REQUIRE(std::system(command.c_str()) == 0);
      const double reference_loss = read_raw(folder + "/loss.f64", {1}).item<double>();
      const Tensor reference_pred = read_raw(folder + "/grad_pred.f64", {2, 16, 20});
      const Tensor reference_sigma = read_raw(folder + "/grad_log_sigma.f64", {2, 16, 20});
      double element_error[2] = {0, 0};
      for (const bool f32 : {true, false}) {
        CAPTURE(f32);
        const auto o =
            SEDLossOptions().bin_scale(scale).n_bins(bins).weights({1.0}).float32_centres(f32);
        const grads g = module_grads(d, o);
        const double loss_error =
            std::fabs(g.total.item<double>() - reference_loss) / std::fabs(reference_loss);
        const double grad_error = std::max(oracle::relative_error(g.pred[0], reference_pred),
                                           oracle::relative_error(g.log_sigma[0], reference_sigma));
        // worst single element, relative to itself (elements below 1e-3 of the largest skipped)
        const Tensor big = reference_pred.abs() > 1e-3 * reference_pred.abs().max();
        element_error[f32 ? 0 : 1] = ((g.pred[0] - reference_pred).abs() / reference_pred.abs())
                                         .masked_select(big)
                                         .max()
                                         .item<double>();
        if (f32) {
          CHECK(loss_error <= 1e-12);
          CHECK(grad_error <= 1e-6);
        }
        MESSAGE(scale << " m=" << bins << " float32_centres=" << f32 << ": loss rel " << loss_error
                      << ", gradients max-norm rel " << grad_error
                      << ", worst grad_pred element rel " << element_error[f32 ? 0 : 1]);
      }
      CHECK(element_error[0] < element_error[1]);
    }
  std::filesystem::remove_all(folder);
}

TEST_CASE("finite-difference gradient check of the module in double") {
  const oracle::scales d = oracle::make_data(2, {1, 4, 5}, 2024);
  for (const std::string type : {"UC", "KG", "smooth_l1"})
    for (const bool aten : {false, true}) {
      CAPTURE(type);
      CAPTURE(aten);
      // Exact centres: float32-rounded ones make the loss a step function at the 1e-7 scale,
      // below any useful difference step (their gradient is checked against the oracle).
      const auto o = SEDLossOptions()
                         .loss_type(type)
                         .force_aten(aten)
                         .weights({0.7, 1.0})
                         .float32_centres(false);
      const grads g = module_grads(d, o);
      SEDLoss loss(o);
      const bool smooth = type == "smooth_l1";
      const auto value = [&] {
        torch::NoGradGuard no_grad;
        return loss(d.preds, smooth ? std::vector<Tensor>{} : d.log_sigmas, d.gt)
            .total.item<double>();
      };
      const double h = 1e-6;
      double worst = 0.0;
      for (std::size_t k = 0; k < 2; ++k)
        for (int which = 0; which < (smooth ? 1 : 2); ++which) {
          Tensor x = which == 0 ? d.preds[k] : d.log_sigmas[k];
          const Tensor analytic = which == 0 ? g.pred[k] : g.log_sigma[k];
          auto flat = x.detach().view(-1);  // shares memory with the leaf
          for (int64_t i = 0; i < flat.numel(); ++i) {
            const double x0 = flat[i].item<double>();
            flat[i] = x0 + h;
            const double up = value();
            flat[i] = x0 - h;
            const double down = value();
            flat[i] = x0;
            const double numeric = (up - down) / (2 * h);
            const double a = analytic.view(-1)[i].item<double>();
            worst = std::max(worst, std::fabs(numeric - a) / std::max(1.0, std::fabs(a)));
          }
        }
      CHECK(worst < 1e-6);
    }
}

TEST_CASE("a few Adam steps on a toy model decrease the loss") {
  torch::manual_seed(0);
  // Per-pixel model from a 3-channel "image" to 4 disparity and 4 log-sigma maps.
  torch::nn::Sequential model(torch::nn::Conv2d(torch::nn::Conv2dOptions(3, 16, 3).padding(1)),
                              torch::nn::ReLU(),
                              torch::nn::Conv2d(torch::nn::Conv2dOptions(16, 8, 1)));
  model->to(torch::kDouble);
  const Tensor image = torch::rand({2, 3, 12, 16}, torch::kDouble);
  const Tensor gt = 20.0 * image.select(1, 0) + 5.0 * image.select(1, 1) + 1.0;
  for (const bool aten : {false, true}) {
    CAPTURE(aten);
    torch::optim::Adam adam(model->parameters(), torch::optim::AdamOptions(0.05));
    SEDLoss loss(SEDLossOptions().force_aten(aten));
    std::vector<double> history;
    for (int step = 0; step < 25; ++step) {
      const Tensor out = model->forward(image);
      std::vector<Tensor> disp, sigma;
      for (int64_t k = 0; k < 4; ++k) {
        disp.push_back(out.select(1, k) * 10.0 + 15.0);
        sigma.push_back(out.select(1, 4 + k));
      }
      adam.zero_grad();
      const Tensor total = loss(disp, sigma, gt).total;
      total.backward();
      adam.step();
      history.push_back(total.item<double>());
    }
    CAPTURE(history.front());
    CAPTURE(history.back());
    CHECK(history.back() < 0.8 * history.front());
  }
}

TEST_CASE("the autograd Functions equal autograd of their formulas, and compose into UC") {
  const oracle::scales d = oracle::make_data(1, {2, 5, 6}, 13);
  const Tensor valid = oracle::valid_pixels(d.gt, {}, 192.0);
  for (const bool aten : {false, true}) {
    CAPTURE(aten);
    const Tensor pred = d.preds[0], s = d.log_sigmas[0];
    const Tensor e_full = (pred - d.gt).abs();
    // The composition: centres from μ, b by autograd ops; each block one of our Functions.
    const Tensor e = e_full.masked_select(valid);
    const Tensor alpha = torch::logspace(0.0, std::log10(6.0), 11, 10.0, torch::kDouble) - 1.0;
    const Tensor centres = e.mean() + alpha * e.std();
    const Tensor h_error = sedloss::torch::soft_histogram(e_full, centres, 10.0, 5.0, valid, aten);
    const Tensor h_sigma =
        sedloss::torch::soft_histogram(torch::exp(s), centres, 10.0, 5.0, valid, aten);
    const Tensor kl = sedloss::torch::kl_divergence(h_error, h_sigma, aten);
    const Tensor inl = ((e_full - e.mean()).abs() < 3.0 * e.std()).logical_and(valid).detach();
    const Tensor nll = sedloss::torch::laplace_nll(e_full, s, inl, aten);
    const Tensor composed = nll + kl;
    const auto o = SEDLossOptions().force_aten(aten).float32_centres(false);  // as composed
    const Tensor reference = oracle::scale_loss(pred, s, d.gt, {}, o);
    CHECK(oracle::relative_error(composed, reference) <= 1e-12);
    const auto gc = torch::autograd::grad({composed}, {pred, s});
    const auto gr = torch::autograd::grad({reference}, {pred, s});
    CHECK(oracle::relative_error(gc[0], gr[0]) <= 1e-9);
    CHECK(oracle::relative_error(gc[1], gr[1]) <= 1e-9);
    // Each Function alone against its formula.
    const Tensor x = torch::randn({3, 7}, torch::kDouble).requires_grad_(true);
    const Tensor c = torch::linspace(-1.0, 2.0, 9, torch::kDouble).requires_grad_(true);
    const Tensor ours = sedloss::torch::soft_histogram(x, c, 10.0, 5.0, {}, aten);
    const Tensor plain =
        torch::softmax(10.0 * torch::exp(-(c.unsqueeze(0) - x.reshape({-1, 1})).pow(2) / 5.0), 1)
            .sum(0) /
        21.0;
    CHECK(oracle::relative_error(ours, plain) <= 1e-14);
    const Tensor up = torch::randn({9}, torch::kDouble);
    const auto g1 = torch::autograd::grad({ours}, {x, c}, {up});
    const auto g2 = torch::autograd::grad({plain}, {x, c}, {up});
    CHECK(oracle::relative_error(g1[0], g2[0]) <= 1e-12);
    CHECK(oracle::relative_error(g1[1], g2[1]) <= 1e-12);
  }
}

namespace {
/// N threads play N processes: each call waits for all, then every one gets the sum.
class thread_reducer : public sedloss::reducer {
 public:
  explicit thread_reducer(int parties) : parties_(parties) {}
  void all_reduce_sum(double* data, std::size_t count) const override {
    std::unique_lock<std::mutex> lock(mutex_);
    const long generation = generation_;
    if (arrived_ == 0)
      sum_.assign(data, data + count);
    else
      for (std::size_t i = 0; i < count; ++i) sum_[i] += data[i];
    if (++arrived_ == parties_) {
      result_ = sum_;
      arrived_ = 0;
      ++generation_;
      cv_.notify_all();
    } else {
      cv_.wait(lock, [&] { return generation_ != generation; });
    }
    std::copy(result_.begin(), result_.end(), data);
  }

 private:
  int parties_;
  mutable std::mutex mutex_;
  mutable std::condition_variable cv_;
  mutable std::vector<double> sum_, result_;
  mutable int arrived_ = 0;
  mutable long generation_ = 0;
};
}  // namespace

TEST_CASE(
    "with a reducer, two 'processes' holding half a batch get the whole batch's loss and their "
    "gradients") {
  const oracle::scales d = oracle::make_data(4, {2, 9, 8}, 99);
  // mode 0: both fused, 1: both ATen, 2: one of each (the two paths make the same reducer calls)
  for (const std::string type : {"UC", "KG", "smooth_l1"})
    for (const int mode : {0, 1, 2}) {
      CAPTURE(type);
      CAPTURE(mode);
      const auto o = SEDLossOptions().loss_type(type);
      const grads whole = module_grads(d, o);
      auto reducer = std::make_shared<thread_reducer>(2);
      std::vector<grads> parts(2);
      std::vector<std::string> errors(2);
      std::vector<std::thread> threads;
      for (int64_t r = 0; r < 2; ++r)
        threads.emplace_back([&, r] {
          try {
            oracle::scales half;
            for (std::size_t k = 0; k < 4; ++k) {
              half.preds.push_back(
                  d.preds[k].detach().narrow(0, r, 1).clone().requires_grad_(true));
              half.log_sigmas.push_back(
                  d.log_sigmas[k].detach().narrow(0, r, 1).clone().requires_grad_(true));
            }
            half.gt = d.gt.narrow(0, r, 1).clone();
            const bool aten = mode == 1 || (mode == 2 && r == 1);
            parts[static_cast<std::size_t>(r)] =
                module_grads(half, SEDLossOptions(o).reducer(reducer).force_aten(aten));
          } catch (const std::exception& e) {
            errors[static_cast<std::size_t>(r)] = e.what();
          }
        });
      for (auto& t : threads) t.join();
      REQUIRE(errors[0].empty());
      REQUIRE(errors[1].empty());
      for (int r = 0; r < 2; ++r) {
        const auto& p = parts[static_cast<std::size_t>(r)];
        CHECK(oracle::relative_error(p.total, whole.total) <= 1e-12);
        for (std::size_t k = 0; k < 4; ++k) {
          CHECK(oracle::relative_error(p.pred[k], whole.pred[k].narrow(0, r, 1)) <= 1e-11);
          if (type != "smooth_l1")
            CHECK(oracle::relative_error(p.log_sigma[k], whole.log_sigma[k].narrow(0, r, 1)) <=
                  1e-11);
        }
      }
    }
}

TEST_CASE("bad input: TORCH_CHECK messages name the argument") {
  const oracle::scales d = oracle::make_data(2, {2, 4, 4}, 1);
  SEDLoss loss(SEDLossOptions().weights({1.0, 1.0}));
  const auto msg = [&](std::vector<Tensor> p, std::vector<Tensor> s, Tensor gt, Tensor mask = {}) {
    return message_of([&] { loss(p, s, gt, mask); });
  };
  CHECK(msg({d.preds[0], d.preds[1].narrow(2, 0, 3)}, d.log_sigmas, d.gt)
            .find("disp_scales[1] has shape [2, 4, 3]") != std::string::npos);
  CHECK(msg(d.preds, {d.log_sigmas[0], d.log_sigmas[1].to(torch::kLong)}, d.gt)
            .find("log_sigma_scales[1] must be a floating-point tensor") != std::string::npos);
  CHECK(msg(d.preds, {d.log_sigmas[0]}, d.gt)
            .find("log_sigma_scales has 1 tensors, disp_scales has 2") != std::string::npos);
  CHECK(msg(d.preds, d.log_sigmas, d.gt, torch::ones({2, 4, 4}, torch::kFloat))
            .find("mask must be a bool or uint8") != std::string::npos);
  CHECK(msg(d.preds, d.log_sigmas, d.gt, torch::ones({2, 4}, torch::kBool))
            .find("mask has shape [2, 4]") != std::string::npos);
  CHECK(msg({d.preds[0].detach().to(torch::Device(torch::kMeta)), d.preds[1]}, d.log_sigmas, d.gt)
            .find("disp_scales[0] is on meta but gt is on cpu") != std::string::npos);
  CHECK(msg({}, {}, d.gt).find("disp_scales is empty") != std::string::npos);
  CHECK(msg(d.preds, d.log_sigmas, d.gt.to(torch::kLong))
            .find("gt must be a floating-point tensor") != std::string::npos);
  // Exactly one weight per scale, as the core's sed_loss_multi_scale: neither more nor fewer.
  const std::vector<Tensor> five(5, d.preds[0]);
  CHECK(msg(five, five, d.gt).find("options.weights has 2 values, disp_scales has 5 scales") !=
        std::string::npos);
  CHECK(message_of([&] {
          SEDLoss()->forward(d.preds, d.log_sigmas, d.gt);
        }).find("options.weights has 4 values, disp_scales has 2 scales") != std::string::npos);
  Tensor bad = d.preds[1].detach().clone();
  bad.index_put_({1, 2, 3}, std::numeric_limits<double>::quiet_NaN());
  for (const bool aten : {false, true}) {
    SEDLoss l(SEDLossOptions().force_aten(aten).weights({1.0, 1.0}));
    const std::string m = message_of([&] { l->forward({d.preds[0], bad}, d.log_sigmas, d.gt); });
    CAPTURE(m);
    CHECK(m.find("disp_scales[1]") != std::string::npos);
    CHECK(m.find("'pred' is not finite at index 27") != std::string::npos);
  }
  CHECK(message_of([] { SEDLoss(SEDLossOptions().loss_type("uc2")); }).find("loss_type must be") !=
        std::string::npos);
  CHECK(message_of([] { SEDLoss(SEDLossOptions().inliers("soft2")); }).find("inliers must be") !=
        std::string::npos);
  // Numeric options: the core's checks, behind the adapter's option names.
  CHECK(message_of([] {
          SEDLoss(SEDLossOptions().n_bins(1));
        }).find("SEDLossOptions (n_bins, alpha_max): bin_options: 'count' is 1") !=
        std::string::npos);
  CHECK(message_of([] { SEDLoss(SEDLossOptions().alpha_max(-1.0)); }).find("'alpha_max' is -1") !=
        std::string::npos);
  CHECK(message_of([] { SEDLoss(SEDLossOptions().k(0.0)); }).find("'k' is 0") != std::string::npos);
  CHECK(message_of([] {
          SEDLoss(SEDLossOptions().max_disp(std::nan("")));
        }).find("max_disp is NaN") != std::string::npos);
  CHECK(message_of([] {
          SEDLoss(SEDLossOptions().weights({1.0, std::numeric_limits<double>::infinity()}));
        }).find("weights[1] is inf") != std::string::npos);
  CHECK(message_of([] { SEDLoss(SEDLossOptions().bin_scale("lin")); }).find("bin_scale must be") !=
        std::string::npos);
  CHECK(message_of([] {
          SEDLoss(SEDLossOptions().lambda2(0.0));
        }).find("SEDLossOptions (lambda1, lambda2): soft_histogram_options: 'lambda2' is 0") !=
        std::string::npos);
  // smooth_l1 needs no log-sigma maps.
  SEDLoss smooth(SEDLossOptions().loss_type("smooth_l1").weights({1.0, 1.0}));
  CHECK(std::isfinite(smooth->forward(d.preds, {}, d.gt).total.item<double>()));
  // The saved gradients are constants: double backward is refused, not silently wrong.
  const Tensor t = loss(d.preds, d.log_sigmas, d.gt).total;
  CHECK(message_of([&] {
          torch::autograd::grad({t}, {d.preds[0]}, {}, true, true);
        }).find("double backward") != std::string::npos);
}

TEST_CASE("default options: the published configuration, scale weights 0.5, 0.5, 0.7, 1.0") {
  const SEDLossOptions o;
  CHECK(o.weights() == std::vector<double>{0.5, 0.5, 0.7, 1.0});
  CHECK(o.weights() == sedloss::default_scale_weights());
  CHECK(o.loss_type() == "UC");
  CHECK(o.n_bins() == 11);
  CHECK(o.bin_scale() == "log");
  CHECK(o.alpha_max() == 5.0);
  CHECK(o.lambda1() == 10.0);
  CHECK(o.lambda2() == 5.0);
  CHECK(o.inliers() == "soft");
  CHECK(o.k() == 3.0);
  CHECK(o.max_disp() == 192.0);
  CHECK(o.float32_centres());
  CHECK_FALSE(o.detach_centres());
  CHECK(o.likelihood() == "laplace");
  // The default module weighs the per-scale losses with exactly these literals.
  const oracle::scales d = oracle::make_data(4, {1, 5, 6}, 31);
  for (const bool aten : {false, true}) {
    CAPTURE(aten);
    SEDLoss loss(SEDLossOptions().force_aten(aten));
    torch::NoGradGuard no_grad;
    const auto out = loss(d.preds, d.log_sigmas, d.gt);
    REQUIRE(out.scales.size() == 4);
    const double expected =
        0.5 * out.scales[0].loss.item<double>() + 0.5 * out.scales[1].loss.item<double>() +
        0.7 * out.scales[2].loss.item<double>() + 1.0 * out.scales[3].loss.item<double>();
    CHECK(out.total.item<double>() == doctest::Approx(expected).epsilon(1e-14));
  }
}

TEST_CASE("no gradient requested: forward only, no error; module clones and prints") {
  const oracle::scales d = oracle::make_data(4, {1, 4, 4}, 21);
  SEDLoss loss;
  torch::NoGradGuard no_grad;
  const auto out = loss(d.preds, d.log_sigmas, d.gt);
  CHECK_FALSE(out.total.requires_grad());
  CHECK(out.scales.size() == 4);
  const auto copy = std::dynamic_pointer_cast<sedloss::torch::SEDLossImpl>(loss->clone());
  REQUIRE(copy);
  CHECK(copy->forward(d.preds, d.log_sigmas, d.gt).total.item<double>() ==
        out.total.item<double>());
  std::ostringstream text;
  text << *loss;
  CHECK(text.str().find("loss_type=UC") != std::string::npos);
}

TEST_CASE(
    "no mask through the ModuleHolder, loss(d, s, gt): validity 0 < gt < max_disp, both paths") {
  oracle::scales d = oracle::make_data(4, {2, 6, 5}, 404);
  {
    torch::NoGradGuard no_grad;
    d.gt.view(-1).slice(0, 0, 7).zero_();      // gt = 0: invalid
    d.gt.view(-1).slice(0, 7, 9).fill_(-3.0);  // negative: invalid
  }
  // gt spans [0.5, 60.5]: max_disp 40 makes about a third of the rest invalid too.
  const Tensor rule = (d.gt > 0) & (d.gt < 40.0);
  REQUIRE(rule.sum().item<int64_t>() > 10);
  REQUIRE(rule.logical_not().sum().item<int64_t>() > 10);
  for (const std::string type : {"UC", "KG", "smooth_l1"}) {
    for (const bool aten : {false, true}) {
      CAPTURE(type);
      CAPTURE(aten);
      const auto o = SEDLossOptions().loss_type(type).max_disp(40.0).force_aten(aten);
      SEDLoss loss(o);
      const std::vector<Tensor> sigmas = sigmas_for(d, o);
      // three arguments: the default mask
      const grads g = gradients_of(loss(d.preds, sigmas, d.gt).total, d, sigmas);
      // The oracle with the rule as an explicit mask; invalid pixels get no gradient.
      check_close(g, oracle_grads(d, o, rule), 1e-9);
      for (const Tensor& gp : g.pred)
        CHECK(gp.masked_select(rule.logical_not()).abs().max().item<double>() == 0.0);
    }
  }
}
