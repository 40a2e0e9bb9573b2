// The fused per-scale and multi-scale loss against the plain n×m oracle, central differences
// and a case worked by hand.

#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "oracle.hpp"
#include "sedloss/sedloss.hpp"
#include "sedloss/testing/gradient_check.hpp"
#include "test_data.hpp"

using sedloss::span;
using test_data::max_rel_diff;
using test_data::rel_diff;

namespace {

// Per-type tolerance against the oracle (evaluated in double on the same, Scalar-rounded inputs).
template <class T>
struct tolerance;
template <>
struct tolerance<double> {
  static constexpr double value = 1e-12, grad = 1e-12;
};
// float32: the kernels compute per (pixel, bin) in float (sums over pixels in double). The
// softmax multiplies a kernel weight's float rounding by λ1 = 10, which leaves ≈ 1.1e-6 in the
// gradients relative to the largest one; 1e-5 is torch's own float32 autograd error of the same
// formula against double (measured with the LibTorch baseline of bench/), so the fused float path
// is no worse than the reference's. Values and histograms are sums over pixels and keep 1e-6.
template <>
struct tolerance<float> {
  static constexpr double value = 1e-6, grad = 1e-5;
};

struct library_result {
  sedloss::scale_breakdown b;
  std::vector<double> grad_pred, grad_log_sigma;
};

template <class T>
library_result run(const test_data::sample& s, const sedloss::sed_loss_options& o,
                   bool use_mask = false) {
  const auto pred = test_data::cast<T>(s.pred), gt = test_data::cast<T>(s.gt),
             ls = test_data::cast<T>(s.log_sigma);
  std::vector<T> gp(pred.size()), gs(pred.size());
  library_result r;
  r.b = sedloss::sed_loss_scale<T>(pred, gt, ls, o, gp, gs,
                                   use_mask ? sedloss::mask_view(s.mask) : sedloss::mask_view());
  r.grad_pred.assign(gp.begin(), gp.end());
  r.grad_log_sigma.assign(gs.begin(), gs.end());
  return r;
}

// Inputs rounded to T, as the library sees them.
template <class T>
test_data::sample rounded(test_data::sample s) {
  for (auto* v : {&s.pred, &s.gt, &s.log_sigma})
    for (auto& x : *v) x = static_cast<double>(static_cast<T>(x));
  return s;
}

double worst_oracle_value = 0, worst_oracle_grad = 0;

template <class T>
void check_against_oracle(const test_data::sample& raw, const sedloss::sed_loss_options& o,
                          bool use_mask) {
  const test_data::sample s = rounded<T>(raw);
  const library_result lib = run<T>(s, o, use_mask);
  const oracle::result ref = oracle::sed_loss(s.pred, s.gt, s.log_sigma, o,
                                              use_mask ? s.mask : std::vector<std::uint8_t>{});
  REQUIRE(lib.b.n_valid == ref.n_valid);
  REQUIRE(lib.b.n_inliers == ref.n_inliers);
  const double ev = std::max({rel_diff(lib.b.loss, ref.loss), rel_diff(lib.b.nll, ref.nll),
                              std::fabs(lib.b.kl - ref.kl) / std::max(1.0, std::fabs(ref.loss)),
                              rel_diff(lib.b.mean, ref.mean), rel_diff(lib.b.std, ref.std)});
  const double eg = std::max(max_rel_diff(lib.grad_pred, ref.grad_pred),
                             max_rel_diff(lib.grad_log_sigma, ref.grad_log_sigma));
  double eh = 0;
  if (o.type == sedloss::loss_type::uc) {
    eh = std::max(max_rel_diff(lib.b.hist_error, ref.hist_error),
                  max_rel_diff(lib.b.hist_sigma, ref.hist_sigma));
  }
  CHECK(ev <= tolerance<T>::value);
  CHECK(eh <= tolerance<T>::value);
  CHECK(eg <= tolerance<T>::grad);
  if (std::is_same_v<T, double>) {
    worst_oracle_value = std::max({worst_oracle_value, ev, eh});
    worst_oracle_grad = std::max(worst_oracle_grad, eg);
  }
}

}  // namespace

TEST_CASE_TEMPLATE("sed_loss_scale matches the n×m oracle: every type, rule, schedule, m", T,
                   double, float) {
  using namespace sedloss;
  unsigned seed = 100;
  for (auto type : {loss_type::uc, loss_type::kg, loss_type::smooth_l1})
    for (auto rule : {inlier_rule::adaptive, inlier_rule::adaptive_one_sided, inlier_rule::fixed,
                      inlier_rule::none})
      for (auto schedule : {bin_schedule::log, bin_schedule::linear})
        for (int m : {2, 11, 20, 50}) {
          if (type != loss_type::uc && m != 11) continue;  // bins only matter for uc
          sed_loss_options o;
          o.type = type;
          o.inliers.rule = rule;
          o.inliers.k = rule == inlier_rule::fixed ? 5.0 : 3.0;
          o.bins.schedule = schedule;
          o.bins.count = m;
          for (int variant = 0; variant < 4; ++variant) {
            o.nll = variant % 2 ? likelihood::gaussian : likelihood::laplace;
            o.detach_centres = variant == 3;
            const bool use_mask = variant == 2;
            const double spread = variant == 1 ? 4.0 : 1.0;
            const auto s = test_data::make(300, ++seed, spread);
            CAPTURE(int(type));
            CAPTURE(int(rule));
            CAPTURE(int(schedule));
            CAPTURE(m);
            CAPTURE(variant);
            check_against_oracle<T>(s, o, use_mask);
          }
        }
  if (std::is_same_v<T, double>)
    MESSAGE("oracle (double): max rel diff values " << worst_oracle_value << ", gradients "
                                                    << worst_oracle_grad);
}

TEST_CASE_TEMPLATE("adaptive rules where mu - k*b > 0: both sides of the band against the oracle",
                   T, double, float) {
  // With k = 3 on these errors μ − k·b < 0 and the two adaptive rules admit the same pixels;
  // k = μ/(2b) puts the lower edge of the two-sided band at μ/2, above many errors.
  using namespace sedloss;
  unsigned seed = 700;
  for (auto type : {loss_type::uc, loss_type::kg})
    for (std::size_t n : {300, 5000}) {
      const auto s = rounded<T>(test_data::make(n, ++seed));
      const scale_breakdown probe = run<T>(s, sed_loss_options{}).b;  // μ and b of the errors
      const double k = 0.5 * probe.mean / probe.std;
      REQUIRE(probe.mean - k * probe.std > 0.0);
      std::size_t inliers[2] = {0, 0};
      int r = 0;
      for (auto rule : {inlier_rule::adaptive, inlier_rule::adaptive_one_sided}) {
        sed_loss_options o;
        o.type = type;
        o.inliers = {rule, k};
        CAPTURE(int(type));
        CAPTURE(n);
        CAPTURE(int(rule));
        check_against_oracle<T>(s, o, false);
        inliers[r++] = run<T>(s, o).b.n_inliers;
      }
      CHECK(inliers[0] < inliers[1]);  // the two-sided band drops errors below μ − k·b
    }
}

TEST_CASE_TEMPLATE("float32_centres: sed_loss_scale matches the oracle with float32 centres", T,
                   double, float) {
  using namespace sedloss;
  unsigned seed = 500;
  for (auto schedule : {bin_schedule::log, bin_schedule::linear})
    for (int m : {2, 11, 20, 50})
      for (int variant = 0; variant < 4; ++variant) {
        sed_loss_options o;
        o.bins.schedule = schedule;
        o.bins.count = m;
        o.bins.float32_centres = true;
        o.nll = variant % 2 ? likelihood::gaussian : likelihood::laplace;
        o.detach_centres = variant == 3;
        const bool use_mask = variant == 2;
        const auto s = test_data::make(300, ++seed, variant == 1 ? 4.0 : 1.0);
        CAPTURE(int(schedule));
        CAPTURE(m);
        CAPTURE(variant);
        check_against_oracle<T>(s, o, use_mask);
      }
}

TEST_CASE("sed_loss_scale gradients vs central differences (double), through μ and b") {
  using namespace sedloss;
  double worst = 0;
  unsigned seed = 7;
  for (auto schedule : {bin_schedule::log, bin_schedule::linear})
    for (int m : {2, 11, 50})
      for (auto type : {loss_type::uc, loss_type::kg})
        for (auto lik : {likelihood::laplace, likelihood::gaussian}) {
          if (type == loss_type::kg && (m != 11 || schedule != bin_schedule::log)) continue;
          sed_loss_options o;
          o.type = type;
          o.nll = lik;
          o.bins.schedule = schedule;
          o.bins.count = m;
          // far-from-boundary data: moderate errors, no outlier near the 3b edge
          auto s = test_data::make(80, ++seed, 1.0);
          CAPTURE(int(schedule));
          CAPTURE(m);
          CAPTURE(int(type));
          CAPTURE(int(lik));
          std::vector<double> gp(s.pred.size()), gs(s.pred.size());
          const auto b0 = sed_loss_scale<double>(s.pred, s.gt, s.log_sigma, o, gp, gs);
          REQUIRE(b0.n_inliers > 0);
          // Differentiate w.r.t. d = pred − gt (same derivative as w.r.t. pred) so the step
          // is relative to the error, not to the disparity magnitude.
          std::vector<double> d(s.pred.size()), p(s.pred.size());
          for (std::size_t i = 0; i < d.size(); ++i) d[i] = s.pred[i] - s.gt[i];
          auto by_pred = [&](span<const double> dd) {
            for (std::size_t i = 0; i < dd.size(); ++i) p[i] = s.gt[i] + dd[i];
            return sed_loss_scale<double>(p, s.gt, s.log_sigma, o).loss;
          };
          auto by_sigma = [&](span<const double> ls) {
            return sed_loss_scale<double>(s.pred, s.gt, ls, o).loss;
          };
          testing::gradient_check_options fd;
          // Five-point stencil (truncation O(h⁴)) with h = 1e-4·max(1, |x|): the softmax of
          // λ1 = 10 is strongly curved, so the default step eps^(1/5) ≈ 7e-4 is too wide.
          fd.order = 4;
          fd.step = 1e-4;
          const auto rp = testing::check_gradient<double>(by_pred, d, gp, fd);
          const auto rs = testing::check_gradient<double>(by_sigma, s.log_sigma, gs, fd);
          INFO(rp.report);
          INFO(rs.report);
          CHECK(rp.ok);
          CHECK(rs.ok);
          worst = std::max({worst, rp.max_relative_error, rs.max_relative_error});
        }
  MESSAGE("finite differences: max relative error " << worst);
}

TEST_CASE("the μ/b path matters: detached gradients differ from the full ones") {
  using namespace sedloss;
  const auto s = test_data::make(200, 3);
  sed_loss_options o;
  std::vector<double> full(200), detached(200);
  sed_loss_scale<double>(s.pred, s.gt, s.log_sigma, o, full);
  o.detach_centres = true;
  sed_loss_scale<double>(s.pred, s.gt, s.log_sigma, o, detached);
  CHECK(max_rel_diff(detached, full) > 1e-4);
}

TEST_CASE("grad_scale scales the VJP (random upstream gradient)") {
  using namespace sedloss;
  const auto s = test_data::make(150, 9);
  sed_loss_options o;
  std::vector<double> g1(150), s1(150), g2(150), s2(150);
  sed_loss_scale<double>(s.pred, s.gt, s.log_sigma, o, g1, s1);
  const double upstream = -0.37;
  sed_loss_scale<double>(s.pred, s.gt, s.log_sigma, o, g2, s2, {}, upstream);
  for (std::size_t i = 0; i < 150; ++i) {
    CHECK(g2[i] == doctest::Approx(upstream * g1[i]).epsilon(1e-13));
    CHECK(s2[i] == doctest::Approx(upstream * s1[i]).epsilon(1e-13));
  }
}

TEST_CASE("worked by hand: two pixels, m = 2") {
  // ε = {1, 3}: μ = 2, b = √2 (unbiased); α = {0, 5}; C = {2, 2 + 5√2}; s = 0 → σ = 1.
  // Both pixels are inliers (|ε − μ| = 1 < 3√2); NLL = mean(ε) = 2.
  using namespace sedloss;
  const std::vector<double> pred{11, 7}, gt{10, 10}, ls{0, 0};
  sed_loss_options o;
  o.bins.count = 2;
  const auto b = sed_loss_scale<double>(pred, gt, ls, o);
  const double c0 = 2.0, c1 = 2.0 + 5.0 * std::sqrt(2.0);
  auto p0 = [&](double x) {  // softmax weight of bin 0
    const double w0 = 10 * std::exp(-(c0 - x) * (c0 - x) / 5),
                 w1 = 10 * std::exp(-(c1 - x) * (c1 - x) / 5);
    return 1.0 / (1.0 + std::exp(w1 - w0));
  };
  const double he0 = (p0(1) + p0(3)) / 2, hs0 = p0(1);
  const double kl = he0 * std::log(he0 / hs0) + (1 - he0) * std::log((1 - he0) / (1 - hs0));
  CHECK(b.mean == 2.0);
  CHECK(b.std == doctest::Approx(std::sqrt(2.0)).epsilon(1e-15));
  CHECK(b.n_inliers == 2);
  CHECK(b.nll == doctest::Approx(2.0).epsilon(1e-15));
  CHECK(b.hist_error[0] == doctest::Approx(he0).epsilon(1e-14));
  CHECK(b.hist_sigma[0] == doctest::Approx(hs0).epsilon(1e-14));
  CHECK(b.kl == doctest::Approx(kl).epsilon(1e-12));
  CHECK(b.loss == doctest::Approx(2.0 + kl).epsilon(1e-13));
  // kg: the same NLL, no KL; smooth_l1: mean(ε − 0.5) = 1.5
  o.type = loss_type::kg;
  CHECK(sed_loss_scale<double>(pred, gt, ls, o).loss == doctest::Approx(2.0));
  o.type = loss_type::smooth_l1;
  CHECK(sed_loss_scale<double>(pred, gt, {}, o).loss == doctest::Approx(1.5));
  // smooth-L1 gradient: sign(d) for |d| ≥ 1, over 2 inliers
  std::vector<double> g(2);
  sed_loss_scale<double>(pred, gt, {}, o, g);
  CHECK(g[0] == doctest::Approx(0.5));
  CHECK(g[1] == doctest::Approx(-0.5));
}

TEST_CASE_TEMPLATE("multi-scale total: default weights, custom K, gradients scaled by c_k", T,
                   double, float) {
  using namespace sedloss;
  std::vector<test_data::sample> scales;
  for (unsigned k = 0; k < 4; ++k) scales.push_back(test_data::make(250, 40 + k));
  const auto gt = test_data::cast<T>(scales[3].gt);
  std::vector<std::vector<T>> preds, sigmas, gps(4, std::vector<T>(250)), gss = gps;
  for (auto& s : scales) {
    preds.push_back(test_data::cast<T>(s.pred));
    sigmas.push_back(test_data::cast<T>(s.log_sigma));
  }
  std::vector<span<const T>> p, ls;
  std::vector<span<T>> gp, gs;
  for (std::size_t k = 0; k < 4; ++k) {
    p.emplace_back(preds[k]);
    ls.emplace_back(sigmas[k]);
    gp.emplace_back(gps[k]);
    gs.emplace_back(gss[k]);
  }
  sed_loss_options o;
  const auto total = sed_loss_multi_scale<T>(p, gt, ls, o, {}, gp, gs);
  const double c[4] = {0.5, 0.5, 0.7, 1.0};
  double expected = 0;
  for (std::size_t k = 0; k < 4; ++k) {
    std::vector<T> g(250), h(250);
    const auto one = sed_loss_scale<T>(p[k], gt, ls[k], o, g, h);
    CHECK(total.scales[k].loss == one.loss);
    expected += c[k] * one.loss;
    for (std::size_t i = 0; i < 250; ++i) {
      CHECK(static_cast<double>(gps[k][i]) ==
            doctest::Approx(c[k] * static_cast<double>(g[i])).epsilon(1e-6));
      CHECK(static_cast<double>(gss[k][i]) ==
            doctest::Approx(c[k] * static_cast<double>(h[i])).epsilon(1e-6));
    }
  }
  CHECK(total.total == doctest::Approx(expected).epsilon(1e-15));
  // K = 2 with explicit weights; mismatches are rejected
  const std::vector<double> w2{0.25, 2.0};
  const auto two = sed_loss_multi_scale<T>(span<const span<const T>>(p.data(), 2), gt,
                                           span<const span<const T>>(ls.data(), 2), o, w2);
  CHECK(two.total == doctest::Approx(0.25 * total.scales[0].loss + 2.0 * total.scales[1].loss));
  CHECK_THROWS_WITH_AS(sed_loss_multi_scale<T>(span<const span<const T>>(p.data(), 2), gt,
                                               span<const span<const T>>(ls.data(), 2), o),
                       doctest::Contains("'weights' has 4 elements, 'preds' has 2"),
                       sedloss::invalid_argument);
  CHECK_THROWS_AS(sed_loss_multi_scale<T>(p, gt, span<const span<const T>>(ls.data(), 3), o),
                  sedloss::invalid_argument);
}

TEST_CASE("float32 over 4M pixels agrees with double to 1e-6 relative") {
  using namespace sedloss;
  const std::size_t n = std::size_t(1) << 22;
  const auto s = test_data::make(n, 2024);
  const auto pf = test_data::cast<float>(s.pred), gf = test_data::cast<float>(s.gt),
             lf = test_data::cast<float>(s.log_sigma);
  // double run on the float-rounded inputs: the difference measured is the float pipeline's
  const std::vector<double> pd(pf.begin(), pf.end()), gd(gf.begin(), gf.end()),
      ld(lf.begin(), lf.end());
  sed_loss_options o;
  const auto bf = sed_loss_scale<float>(pf, gf, lf, o);
  const auto bd = sed_loss_scale<double>(pd, gd, ld, o);
  CHECK(bf.n_valid == bd.n_valid);
  CHECK(rel_diff(bf.loss, bd.loss) <= 1e-6);
  CHECK(rel_diff(bf.kl, bd.kl) <= 1e-6);
  MESSAGE("4M pixels: loss float " << bf.loss << " double " << bd.loss << " rel diff "
                                   << rel_diff(bf.loss, bd.loss) << "; KL float " << bf.kl
                                   << " double " << bd.kl << " rel diff "
                                   << rel_diff(bf.kl, bd.kl));
}

namespace {
// The reference trainer's logged statistics of one pixel set, straight from their definitions
// (two-pass means and unbiased standard deviations in double).
struct logged_set {
  std::size_t count = 0;
  double nll = 0, distance = 0, log_sigma = 0, error = 0, std_error = 0, std_sigma = 0;
};

logged_set logged(const std::vector<double>& error, const std::vector<double>& log_sigma,
                  const std::vector<bool>& in_set, sedloss::likelihood kind) {
  logged_set r;
  std::vector<double> e, s, sigma;
  for (std::size_t i = 0; i < error.size(); ++i)
    if (in_set[i]) {
      e.push_back(error[i]);
      s.push_back(log_sigma[i]);
      sigma.push_back(std::exp(log_sigma[i]));
    }
  r.count = e.size();
  if (e.empty()) return r;
  const double n = static_cast<double>(e.size());
  auto mean = [&](const std::vector<double>& v) {
    double sum = 0;
    for (double x : v) sum += x;
    return sum / n;
  };
  auto stdev = [&](const std::vector<double>& v) {
    if (v.size() < 2) return 0.0;
    const double mu = mean(v);
    double sum = 0;
    for (double x : v) sum += (x - mu) * (x - mu);
    return std::sqrt(sum / (n - 1));
  };
  std::vector<double> distance(e.size());
  for (std::size_t i = 0; i < e.size(); ++i)
    distance[i] = kind == sedloss::likelihood::laplace ? e[i] / sigma[i]
                                                       : 0.5 * e[i] * e[i] / (sigma[i] * sigma[i]);
  r.distance = mean(distance);
  r.log_sigma = mean(s);
  r.nll = r.distance + r.log_sigma;
  r.error = mean(e);
  r.std_error = stdev(e);
  r.std_sigma = stdev(sigma);
  return r;
}

void check_set(const sedloss::pixel_set_statistics& got, const logged_set& want, double tol) {
  CHECK(got.count == want.count);
  CHECK(rel_diff(got.mean_nll, want.nll) <= tol);
  CHECK(rel_diff(got.mean_distance, want.distance) <= tol);
  CHECK(rel_diff(got.mean_log_sigma, want.log_sigma) <= tol);
  CHECK(rel_diff(got.mean_error, want.error) <= tol);
  CHECK(rel_diff(got.std_error, want.std_error) <= tol);
  CHECK(rel_diff(got.std_sigma, want.std_sigma) <= tol);
}
}  // namespace

TEST_CASE_TEMPLATE("the breakdown carries what the reference logs, over valid pixels and inliers",
                   T, double, float) {
  using namespace sedloss;
  const auto d = test_data::make(20000, 91);
  const auto pred = test_data::cast<T>(d.pred), gt = test_data::cast<T>(d.gt),
             ls = test_data::cast<T>(d.log_sigma);
  // the definitions on the Scalar-rounded inputs
  std::vector<double> error(pred.size()), log_sigma(ls.begin(), ls.end());
  std::vector<bool> valid(pred.size());
  double sum = 0, count = 0;
  for (std::size_t i = 0; i < pred.size(); ++i) {
    error[i] = std::fabs(static_cast<double>(pred[i]) - static_cast<double>(gt[i]));
    valid[i] = gt[i] > T(0) && gt[i] < T(192);
    sum += valid[i] ? error[i] : 0.0;
    count += valid[i] ? 1.0 : 0.0;
  }
  const double mu = sum / count;
  double squares = 0;
  for (std::size_t i = 0; i < pred.size(); ++i)
    if (valid[i]) squares += (error[i] - mu) * (error[i] - mu);
  const double b = std::sqrt(squares / (count - 1));
  for (const likelihood kind : {likelihood::laplace, likelihood::gaussian})
    for (const inlier_rule rule : {inlier_rule::adaptive, inlier_rule::fixed, inlier_rule::none}) {
      CAPTURE(static_cast<int>(kind));
      CAPTURE(static_cast<int>(rule));
      sed_loss_options o;
      o.nll = kind;
      o.inliers.rule = rule;
      std::vector<bool> inlier(pred.size());
      for (std::size_t i = 0; i < pred.size(); ++i)
        inlier[i] = valid[i] && (rule == inlier_rule::none    ? true
                                 : rule == inlier_rule::fixed ? error[i] < 3.0
                                                              : std::fabs(error[i] - mu) < 3.0 * b);
      const scale_breakdown r = sed_loss_scale<T>(pred, gt, ls, o);
      const logged_set want_valid = logged(error, log_sigma, valid, kind);
      const logged_set want_inliers = logged(error, log_sigma, inlier, kind);
      check_set(r.valid, want_valid, 1e-11);
      check_set(r.inliers, want_inliers, 1e-11);
      CHECK(r.nll == r.inliers.mean_nll);
      CHECK(r.loss == r.inliers.mean_nll + r.kl);
      CHECK(r.inlier_fraction == static_cast<double>(want_inliers.count) / count);
    }
  // smooth_l1: the error statistics only; log σ is not used
  sed_loss_options o;
  o.type = loss_type::smooth_l1;
  const scale_breakdown r = sed_loss_scale<T>(pred, gt, {}, o);
  CHECK(r.valid.count == static_cast<std::size_t>(count));
  CHECK(rel_diff(r.valid.mean_error, mu) <= 1e-13);
  CHECK(rel_diff(r.valid.std_error, b) <= 1e-12);
  CHECK(r.valid.mean_log_sigma == 0.0);
  CHECK(r.valid.std_sigma == 0.0);
  CHECK(r.inliers.mean_distance == 0.0);
}

TEST_CASE("logged statistics: degenerate sets are defined") {
  using namespace sedloss;
  sed_loss_options o;
  // one valid pixel: standard deviations 0
  const std::vector<double> pred{11.0, 3.0}, gt{10.0, 0.0}, ls{0.5, 0.1};
  scale_breakdown r = sed_loss_scale<double>(pred, gt, ls, o);
  CHECK(r.valid.count == 1);
  CHECK(r.valid.std_error == 0.0);
  CHECK(r.valid.std_sigma == 0.0);
  CHECK(r.valid.mean_log_sigma == 0.5);
  CHECK(r.valid.mean_distance == doctest::Approx(std::exp(-0.5)).epsilon(1e-15));
  // no inlier (fixed k below every error): the inlier set is empty and all zero
  o.inliers.rule = inlier_rule::fixed;
  o.inliers.k = 0.5;
  r = sed_loss_scale<double>(pred, gt, ls, o);
  CHECK(r.inliers.count == 0);
  CHECK(r.inliers.mean_nll == 0.0);
  CHECK(r.inliers.std_sigma == 0.0);
  CHECK(r.nll == r.valid.mean_nll);
  // σ beyond double: its standard deviation is +∞, the means stay finite
  const std::vector<double> big_pred{11.0, 12.0, 13.0}, big_gt{10.0, 10.0, 10.0},
      big_ls{1.0, 800.0, 2.0};
  o = sed_loss_options();
  r = sed_loss_scale<double>(big_pred, big_gt, big_ls, o);
  CHECK(std::isinf(r.valid.std_sigma));
  CHECK(r.valid.mean_log_sigma == doctest::Approx(803.0 / 3.0));
  // no valid pixel: everything 0
  r = sed_loss_scale<double>(std::vector<double>{1.0}, std::vector<double>{0.0},
                             std::vector<double>{0.0}, o);
  CHECK(r.valid.count == 0);
  CHECK(r.valid.mean_nll == 0.0);
}

TEST_CASE("multi-scale on containers of maps equals the span form") {
  using namespace sedloss;
  std::vector<std::vector<double>> preds, sigmas;
  for (unsigned k = 0; k < 4; ++k) {
    const auto s = test_data::make(300, 70 + k);
    preds.push_back(s.pred);
    sigmas.push_back(s.log_sigma);
  }
  const std::vector<double> gt = test_data::make(300, 73).gt;
  sed_loss_options o;
  std::vector<std::vector<double>> gp(4, std::vector<double>(300)), gs = gp;
  const multi_scale_breakdown a = sed_loss_multi_scale(preds, gt, sigmas, o, {}, &gp, &gs);
  std::vector<span<const double>> p, s;
  std::vector<std::vector<double>> hp = gp, hs = gs;
  std::vector<span<double>> vp, vs;
  for (std::size_t k = 0; k < 4; ++k) {
    p.emplace_back(preds[k]);
    s.emplace_back(sigmas[k]);
    vp.emplace_back(hp[k]);
    vs.emplace_back(hs[k]);
  }
  const multi_scale_breakdown b = sed_loss_multi_scale<double>(p, gt, s, o, {}, vp, vs);
  CHECK(a.total == b.total);
  CHECK(gp == hp);
  CHECK(gs == hs);
  // without gradient outputs
  CHECK(sed_loss_multi_scale(preds, gt, sigmas, o).total == b.total);
}

TEST_CASE_TEMPLATE(
    "lambda_auc: 0 leaves the loss as it was; otherwise adds λ·soft AUC, values and "
    "gradients",
    T, double, float) {
  using namespace sedloss;
  const auto d = test_data::make(5000, 17);
  const auto pred = test_data::cast<T>(d.pred), gt = test_data::cast<T>(d.gt),
             ls = test_data::cast<T>(d.log_sigma);
  const std::size_t n = pred.size();
  sed_loss_options o;
  std::vector<T> gp(n), gs(n), hp(n), hs(n), ap(n), as(n);
  const scale_breakdown base = sed_loss_scale<T>(pred, gt, ls, o, gp, gs);
  CHECK(base.soft_auc == 0.0);
  o.lambda_auc = 0.05;
  o.auc.temperature = 0.25;
  const scale_breakdown with = sed_loss_scale<T>(pred, gt, ls, o, hp, hs, {}, 2.0);
  soft_auc_options a;
  a.temperature = 0.25;
  const soft_auc_result alone = soft_auc<T>(pred, gt, ls, a, ap, as);
  CHECK(with.soft_auc == alone.auc);
  CHECK(with.loss == doctest::Approx(base.loss + 0.05 * alone.auc).epsilon(1e-15));
  CHECK(with.nll == base.nll);
  CHECK(with.kl == base.kl);
  // relative to the largest gradient (float stores each sum rounded, near 0 too)
  const double tol = std::is_same_v<T, double> ? 1e-13 : 1e-6;
  std::vector<double> want_p(n), want_s(n), got_p(n), got_s(n);
  for (std::size_t i = 0; i < n; ++i) {
    want_p[i] = 2.0 * (double(gp[i]) + 0.05 * double(ap[i]));
    want_s[i] = 2.0 * (double(gs[i]) + 0.05 * double(as[i]));
    got_p[i] = double(hp[i]);
    got_s[i] = double(hs[i]);
  }
  CHECK(max_rel_diff(got_p, want_p) <= tol);
  CHECK(max_rel_diff(got_s, want_s) <= tol);
  // the term needs log σ and no reducer
  o.type = loss_type::smooth_l1;
  CHECK_THROWS_WITH_AS(sed_loss_scale<T>(pred, gt, {}, o),
                       doctest::Contains("'lambda_auc' needs log sigma"), invalid_argument);
}
