// The soft density–EPE AUC: against a sort-based implementation of its definition, its limit
// (the exact AUC Est. of metrics/density_curve.hpp) with the derived error bound, central
// differences, and its defined cases. Also the key selection it rests on.

#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "sedloss/detail/key_selection.hpp"
#include "sedloss/losses/soft_auc.hpp"
#include "sedloss/metrics/density_curve.hpp"
#include "sedloss/testing/gradient_check.hpp"
#include "test_data.hpp"

using sedloss::span;

namespace {

// ---------------------------------------------------------------- the definition, by sorting
double phi(double x) {  // quintic smooth step on [−1, 1]
  const double u = std::clamp(0.5 * (x + 1.0), 0.0, 1.0);
  return u * u * u * (u * (u * 6.0 - 15.0) + 10.0);
}
double phi_inverse(double w) {
  double lo = -1.0, hi = 1.0;
  for (int k = 0; k < 200; ++k) {
    const double mid = 0.5 * (lo + hi);
    (phi(mid) < w ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

struct soft_curve {
  double auc = 0.0;
  double bound = 0.0;              // the derived bound on |auc − exact auc|
  std::vector<double> order_keys;  // the order statistics the cuts used
};

// e, s: the valid pixels' errors and log σ.
soft_curve soft_by_sorting(const std::vector<double>& e, const std::vector<double>& s, int points,
                           double tau) {
  soft_curve out;
  const std::size_t n = e.size(), steps = static_cast<std::size_t>(points - 1);
  std::vector<std::size_t> order(n);
  for (std::size_t i = 0; i < n; ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return s[a] < s[b]; });
  std::vector<double> key(n);
  for (std::size_t i = 0; i < n; ++i) key[i] = s[order[i]];
  const std::size_t h = std::max<std::size_t>(1, n / (2 * steps));
  const double a = 100.0 / static_cast<double>(steps);
  double mean = 0;
  for (double x : e) mean += x;
  mean /= static_cast<double>(n);
  out.auc = 0.5 * a * mean;
  for (std::size_t i = 1; i < steps; ++i) {
    const std::size_t c = i * n / steps;
    if (c == 0) continue;
    const double lo = key[c - 1], hi = key[c];
    double t = lo, beta = 1.0;
    if (lo < hi) {
      t = lo + 0.5 * (hi - lo);
      beta = 0.0;
    } else {
      const auto less =
          static_cast<double>(std::lower_bound(key.begin(), key.end(), lo) - key.begin());
      const auto equal = static_cast<double>(std::upper_bound(key.begin(), key.end(), lo) -
                                             std::lower_bound(key.begin(), key.end(), lo));
      beta = phi_inverse((static_cast<double>(c) - less) / equal);
    }
    const std::size_t up = std::min(c + h, n - 1), down = c - 1 >= h ? c - 1 - h : 0;
    out.order_keys.insert(out.order_keys.end(), {lo, hi, key[up], key[down]});
    const double tau_i = tau * (key[up] - key[down]);
    double f = 0, g_e = 0;
    std::size_t window = 0;
    for (std::size_t j = 0; j < n; ++j) {
      const double x =
          tau_i > 0 ? (t - s[j]) / tau_i + beta : (s[j] < t ? 1.0 : (s[j] > t ? -1.0 : beta));
      f += phi(x);
      g_e += phi(x) * e[j];
      const bool tied = lo == hi && s[j] == lo;
      if (!tied && x > -1.0 && x < 1.0) ++window;
    }
    out.auc += a * g_e / f;
    // The exact point ŷ_i by the tie rule, and the bound of the file comment.
    double exact = 0;
    {
      double below = 0, tied_sum = 0;
      std::size_t count_below = 0, tied = 0;
      for (std::size_t j = 0; j < n; ++j) {
        if (s[j] < lo) {
          below += e[j];
          ++count_below;
        } else if (s[j] == lo) {
          tied_sum += e[j];
          ++tied;
        }
      }
      exact =
          (below + static_cast<double>(c - count_below) * tied_sum / static_cast<double>(tied)) /
          static_cast<double>(c);
    }
    double max_dev = 0;
    for (std::size_t j = 0; j < n; ++j) {
      const double x = tau_i > 0 ? (t - s[j]) / tau_i + beta : 0.0;
      const bool tied = lo == hi && s[j] == lo;
      if (tau_i > 0 && !tied && x > -1.0 && x < 1.0)
        max_dev = std::max(max_dev, std::fabs(e[j] - exact));
    }
    out.bound += window == 0 ? 0.0
                 : window < c
                     ? a * static_cast<double>(window) * max_dev / static_cast<double>(c - window)
                     : INFINITY;
  }
  return out;
}

// Forward-mode derivative (dual numbers) of the soft AUC by its definition, the cuts held at
// their values: d auc / d s_j for every j, an autodiff check independent of the library's
// hand-written gradient.
struct dual {
  double v = 0, d = 0;
};
dual operator+(dual a, dual b) { return {a.v + b.v, a.d + b.d}; }
dual operator-(dual a, dual b) { return {a.v - b.v, a.d - b.d}; }
dual operator*(dual a, dual b) { return {a.v * b.v, a.d * b.v + a.v * b.d}; }
dual operator/(dual a, dual b) { return {a.v / b.v, (a.d * b.v - a.v * b.d) / (b.v * b.v)}; }
dual phi(dual x) {
  const dual u{0.5 * (x.v + 1.0), 0.5 * x.d};
  if (u.v <= 0.0) return {0.0, 0.0};
  if (u.v >= 1.0) return {1.0, 0.0};
  return u * u * u * (u * (u * dual{6.0, 0} - dual{15.0, 0}) + dual{10.0, 0});
}

std::vector<double> soft_gradient_by_duals(const std::vector<double>& e,
                                           const std::vector<double>& s, int points, double tau) {
  const std::size_t n = e.size(), steps = static_cast<std::size_t>(points - 1);
  std::vector<double> key = s;
  std::sort(key.begin(), key.end());
  const std::size_t h = std::max<std::size_t>(1, n / (2 * steps));
  struct cut {
    double t, tau;
  };
  std::vector<cut> cuts;
  for (std::size_t i = 1; i < steps; ++i) {
    const std::size_t c = i * n / steps;
    if (c == 0) continue;
    REQUIRE(key[c - 1] < key[c]);  // distinct keys in this check
    const std::size_t up = std::min(c + h, n - 1), down = c - 1 >= h ? c - 1 - h : 0;
    cuts.push_back({key[c - 1] + 0.5 * (key[c] - key[c - 1]), tau * (key[up] - key[down])});
  }
  const double a = 100.0 / static_cast<double>(steps);
  std::vector<double> grad(n);
  for (std::size_t j = 0; j < n; ++j) {
    dual auc{0, 0};
    for (const cut& c : cuts) {
      dual f{0, 0}, fe{0, 0};
      for (std::size_t k = 0; k < n; ++k) {
        const dual sk{s[k], k == j ? 1.0 : 0.0};
        const dual g = phi((dual{c.t, 0} - sk) / dual{c.tau, 0});
        f = f + g;
        fe = fe + g * dual{e[k], 0};
      }
      auc = auc + dual{a, 0} * fe / f;
    }
    grad[j] = auc.d;
  }
  return grad;
}

double exact_auc(const std::vector<double>& e, const std::vector<double>& s, int points) {
  std::vector<double> sigma(s.size());
  for (std::size_t i = 0; i < s.size(); ++i) sigma[i] = std::exp(s[i]);
  return sedloss::metrics::curve_auc(sedloss::metrics::density_curve(sigma, e, points));
}

// Valid pixels only (gt inside (0, 192)): errors and log σ, plus the full maps.
struct auc_data {
  std::vector<double> pred, gt, ls, e, s;
};
auc_data make(std::size_t n, unsigned seed, int levels = 0) {
  auto d = test_data::make(n, seed);
  auc_data out{d.pred, d.gt, d.log_sigma, {}, {}};
  for (std::size_t i = 0; i < n; ++i) {
    if (levels > 0) out.ls[i] = std::round(out.ls[i] * levels / 2.0) / (levels / 2.0);
    if (d.gt[i] > 0 && d.gt[i] < 192) {
      out.e.push_back(std::fabs(d.pred[i] - d.gt[i]));
      out.s.push_back(out.ls[i]);
    }
  }
  return out;
}

sedloss::soft_auc_result run(const auc_data& d, double tau, int points = 21, int threads = 0) {
  sedloss::soft_auc_options o;
  o.temperature = tau;
  o.points = points;
  o.threads = threads;
  return sedloss::soft_auc<double>(d.pred, d.gt, d.ls, o);
}

}  // namespace

TEST_CASE("soft AUC equals its definition computed by sorting, at every temperature") {
  for (const int levels : {0, 6}) {  // distinct keys; heavy ties (6 levels of log σ)
    const auc_data d = make(3000, 11, levels);
    for (const double tau : {2.0, 0.5, 0.1, 0.01, 0.0}) {
      CAPTURE(levels);
      CAPTURE(tau);
      const double want = soft_by_sorting(d.e, d.s, 21, tau).auc;
      CHECK(run(d, tau).auc == doctest::Approx(want).epsilon(1e-12));
    }
    CHECK(run(d, 0.5, 7).auc ==
          doctest::Approx(soft_by_sorting(d.e, d.s, 7, 0.5).auc).epsilon(1e-12));
  }
}

TEST_CASE("soft AUC → exact AUC Est. as τ → 0: exact below the gap, within the derived bound") {
  for (const int levels : {0, 5}) {
    CAPTURE(levels);
    const auc_data d = make(4000, 23, levels);
    const double exact = exact_auc(d.e, d.s, 21);
    // Below half the smallest gap at any cut, relative to its spread, no pixel is in a window.
    CHECK(run(d, 1e-12).auc == doctest::Approx(exact).epsilon(1e-12));
    if (levels > 0) CHECK(run(d, 0.0).auc == doctest::Approx(exact).epsilon(1e-12));
    double previous_bound = INFINITY;
    for (const double tau : {1.0, 0.5, 0.25, 0.1, 0.03, 0.01, 0.001}) {
      CAPTURE(tau);
      const soft_curve reference = soft_by_sorting(d.e, d.s, 21, tau);
      const double soft = run(d, tau).auc;
      CHECK(std::fabs(soft - exact) <= reference.bound * (1 + 1e-12) + 1e-12 * exact);
      CHECK(reference.bound <= previous_bound);  // the bound shrinks with τ
      previous_bound = reference.bound;
    }
    CHECK(previous_bound < 0.05 * exact);
  }
}

TEST_CASE("soft AUC: gradients vs autodiff and central differences in double (cuts held)") {
  using namespace sedloss;
  // log σ on a lattice with gaps ≫ the difference step, so no perturbation crosses a key;
  // errors that grow with σ (no gross outliers: their size would only scale the rounding).
  auc_data d;
  std::mt19937 rng(5);
  std::normal_distribution<double> normal(0.0, 1.0);
  const std::size_t n = 420;
  for (std::size_t i = 0; i < n; ++i) d.ls.push_back(-2.0 + 4.0 * static_cast<double>(i) / n);
  std::shuffle(d.ls.begin(), d.ls.end(), rng);
  for (std::size_t i = 0; i < n; ++i) {
    const double err = (0.05 + 0.5 * std::fabs(normal(rng))) * std::exp(0.5 * d.ls[i]);
    d.gt.push_back(i % 9 == 0 ? 0.0 : 50.0);  // some invalid pixels
    d.pred.push_back(50.0 + (i % 2 == 0 ? err : -err));
    if (d.gt.back() > 0) {
      d.e.push_back(err);
      d.s.push_back(d.ls[i]);
    }
  }
  auto valid_only = [&](const std::vector<double>& full) {
    std::vector<double> out;
    for (std::size_t i = 0; i < full.size(); ++i)
      if (d.gt[i] > 0) out.push_back(full[i]);
    return out;
  };
  for (const double tau : {0.1, 0.5, 1.0, 2.0, 4.0}) {
    CAPTURE(tau);
    soft_auc_options o;
    o.temperature = tau;
    std::vector<double> gp(d.pred.size()), gs(d.pred.size());
    soft_auc<double>(d.pred, d.gt, d.ls, o, gp, gs);
    // Against autodiff of the definition with the cuts held (every valid pixel).
    const std::vector<double> by_duals = soft_gradient_by_duals(d.e, d.s, 21, tau);
    const std::vector<double> library = valid_only(gs);
    double scale = 0, worst_dual = 0;
    for (double v : by_duals) scale = std::max(scale, std::fabs(v));
    for (std::size_t i = 0; i < library.size(); ++i)
      worst_dual = std::max(worst_dual, std::fabs(library[i] - by_duals[i]) / scale);
    CHECK(worst_dual <= 1e-12);
    if (tau < 2.0) continue;
    // Central differences. The third derivative of Φ((t − s)/τ_i) grows as 1/τ_i³, and with
    // it the stencil's truncation error: at τ = 1 it reaches 2e-6 of the gradient here, so
    // the differences are compared at τ ≥ 2 (the autodiff check covers the smaller τ).
    const auto by_pred = testing::check_gradient<double>(
        [&](span<const double> p) { return soft_auc<double>(p, d.gt, d.ls, o).auc; },
        span<const double>(d.pred), gp);
    CHECK_MESSAGE(by_pred.ok, by_pred.report);
    // The cuts are detached: the pixels whose log σ is one of the order statistics they are
    // made of move them, so they are left out of the comparison.
    const std::vector<double> keys = soft_by_sorting(d.e, d.s, 21, tau).order_keys;
    const std::vector<double> numeric = testing::numeric_gradient<double>(
        [&](span<const double> s) { return soft_auc<double>(d.pred, d.gt, s, o).auc; },
        span<const double>(d.ls));
    double worst = 0;
    scale = 0;
    for (double v : numeric) scale = std::max(scale, std::fabs(v));
    std::size_t compared = 0, nonzero = 0;
    for (std::size_t i = 0; i < d.ls.size(); ++i) {
      if (std::find(keys.begin(), keys.end(), d.ls[i]) != keys.end()) continue;
      ++compared;
      nonzero += gs[i] != 0.0;
      worst = std::max(
          worst, std::fabs(gs[i] - numeric[i]) / std::max({std::fabs(numeric[i]), 1e-3 * scale}));
    }
    CHECK(compared > 300);
    CHECK(nonzero > 100);  // the check compares real gradients, not zeros
    CHECK(worst <= 1e-6);
  }
}

TEST_CASE("soft AUC: constant σ, n = 1, no valid pixel, ties at τ = 0") {
  using namespace sedloss;
  // constant σ: every cut is a tie group with τ_i = 0; every point is mean ε
  auc_data d = make(1000, 3);
  std::fill(d.ls.begin(), d.ls.end(), 0.25);
  std::vector<double> gp(d.pred.size()), gs(d.pred.size());
  const soft_auc_result r = soft_auc<double>(d.pred, d.gt, d.ls, {}, gp, gs);
  double mean = 0;
  for (double x : d.e) mean += x;
  mean /= static_cast<double>(d.e.size());
  CHECK(r.auc == doctest::Approx(100.0 * mean * 19.5 / 20.0).epsilon(1e-12));
  CHECK(r.auc ==
        doctest::Approx(exact_auc(d.e, std::vector<double>(d.e.size(), 0.25), 21)).epsilon(1e-12));
  const double per_pixel = 100.0 / 20.0 * 19.5 / static_cast<double>(d.e.size());
  for (std::size_t i = 0; i < gs.size(); ++i) {
    CHECK(gs[i] == 0.0);
    const bool valid = d.gt[i] > 0 && d.gt[i] < 192;
    const double sign = d.pred[i] > d.gt[i] ? 1.0 : -1.0;
    CHECK(gp[i] == doctest::Approx(valid ? sign * per_pixel : 0.0).epsilon(1e-12));
  }
  // n = 1: only the last point, 50/(P − 1)·ε
  std::vector<double> g1{0.0}, g2{0.0};
  const soft_auc_result one = soft_auc<double>(std::vector<double>{12.0}, std::vector<double>{10.0},
                                               std::vector<double>{0.3}, {}, g1, g2);
  CHECK(one.auc == doctest::Approx(2.5 * 2.0));
  CHECK(one.auc == doctest::Approx(exact_auc({2.0}, {0.3}, 21)));
  CHECK(g1[0] == doctest::Approx(2.5));
  CHECK(g2[0] == 0.0);
  // no valid pixel
  g1 = {5.0};
  g2 = {5.0};
  const soft_auc_result none = soft_auc<double>(std::vector<double>{1.0}, std::vector<double>{0.0},
                                                std::vector<double>{0.0}, {}, g1, g2);
  CHECK(none.count == 0);
  CHECK(none.auc == 0.0);
  CHECK(none.curve.empty());
  CHECK(g1[0] == 0.0);
  CHECK(g2[0] == 0.0);
}

TEST_CASE("soft AUC: bitwise the same for any thread count; float agrees with double") {
  const auc_data d = make(200000, 8);
  const sedloss::soft_auc_result one = run(d, 0.5, 21, 1), three = run(d, 0.5, 21, 3);
  CHECK(one.auc == three.auc);
  CHECK(one.curve == three.curve);
  sedloss::soft_auc_options o;
  std::vector<double> a(d.pred.size()), b(d.pred.size());
  o.threads = 1;
  sedloss::soft_auc<double>(d.pred, d.gt, d.ls, o, a, {});
  o.threads = 2;
  sedloss::soft_auc<double>(d.pred, d.gt, d.ls, o, b, {});
  CHECK(a == b);
  const auto pf = test_data::cast<float>(d.pred), gf = test_data::cast<float>(d.gt),
             sf = test_data::cast<float>(d.ls);
  CHECK(sedloss::soft_auc<float>(pf, gf, sf).auc == doctest::Approx(one.auc).epsilon(1e-5));
}

TEST_CASE("soft AUC: bad options and inputs name the argument") {
  using namespace sedloss;
  const std::vector<double> p{1, 2}, g{1.5, 2.5}, s{0, 0};
  soft_auc_options o;
  o.points = 1;
  CHECK_THROWS_WITH_AS(soft_auc<double>(p, g, s, o),
                       "soft_auc: option 'points' is 1, need at least 2", invalid_argument);
  o = {};
  o.temperature = -1;
  CHECK_THROWS_AS(soft_auc<double>(p, g, s, o), invalid_argument);
  CHECK_THROWS_WITH_AS(soft_auc<double>(p, g, std::vector<double>{0.0}),
                       "soft_auc: argument 'log_sigma' has 1 elements, 'pred' has 2",
                       invalid_argument);
}

TEST_CASE("key selection: order statistics and tie counts equal sorting, in every regime") {
  using namespace sedloss::detail;
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  for (int regime = 0; regime < 4; ++regime) {
    CAPTURE(regime);
    const std::size_t n = 60000;
    std::vector<double> s(n), gt(n, 10.0), pred(n, 11.0);
    for (std::size_t i = 0; i < n; ++i) {
      s[i] = u(rng);
      if (regime == 1) s[i] = std::round(s[i] * 2);  // few heavy tie groups
      if (regime == 2) s[i] = 0.75;                  // constant
      if (regime == 3 && i % 10 != 0) s[i] = 0.1 + 1e-13 * static_cast<double>(i % 3);  // dense
      if (i % 7 == 0) gt[i] = 0.0;  // invalid pixels are skipped
    }
    std::vector<double> valid_keys;
    for (std::size_t i = 0; i < n; ++i)
      if (gt[i] > 0) valid_keys.push_back(s[i]);
    std::sort(valid_keys.begin(), valid_keys.end());
    const pixel_inputs<double> in(pred.data(), gt.data(), s.data(), nullptr, 192.0);
    const key_range all = valid_key_range(in, n);
    CHECK(all.count == valid_keys.size());
    std::vector<std::size_t> positions{
        0, 1, 777, valid_keys.size() / 2, valid_keys.size() - 2, valid_keys.size() - 1};
    const std::vector<ranked_key> got = select_keys(in, n, all, positions);
    for (std::size_t k = 0; k < positions.size(); ++k) {
      const double v = valid_keys[positions[k]];
      CHECK(got[k].key == v);
      CHECK(got[k].less ==
            static_cast<std::size_t>(std::lower_bound(valid_keys.begin(), valid_keys.end(), v) -
                                     valid_keys.begin()));
      CHECK(got[k].equal ==
            static_cast<std::size_t>(std::upper_bound(valid_keys.begin(), valid_keys.end(), v) -
                                     std::lower_bound(valid_keys.begin(), valid_keys.end(), v)));
    }
  }
}
