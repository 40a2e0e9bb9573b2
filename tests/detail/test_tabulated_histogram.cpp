// The tabulated soft histograms of float inputs (detail/tabulated_histogram.hpp): against the
// exact double loss, where they apply and where they must not, across threads and ranks.

#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <vector>

#include "losses/test_data.hpp"
#include "sedloss/sedloss.hpp"

using sedloss::span;
using test_data::max_rel_diff;
using test_data::rel_diff;

namespace {

struct run {
  sedloss::scale_breakdown out;
  std::vector<double> grad_pred, grad_log_sigma;
};

/// The loss and both gradients of float copies of `s` (T = float) or of the float-rounded
/// values in double (T = double: the reference the float pipeline is measured against).
template <class T>
run loss_of(const test_data::sample& s, const sedloss::sed_loss_options& o) {
  const auto pf = test_data::cast<float>(s.pred), gf = test_data::cast<float>(s.gt),
             lf = test_data::cast<float>(s.log_sigma);
  const std::vector<T> p(pf.begin(), pf.end()), g(gf.begin(), gf.end()), l(lf.begin(), lf.end());
  std::vector<T> gp(p.size()), gs(p.size());
  run r;
  r.out = sedloss::sed_loss_scale<T>(p, g, l, o, gp, gs);
  r.grad_pred.assign(gp.begin(), gp.end());
  r.grad_log_sigma.assign(gs.begin(), gs.end());
  return r;
}

/// Whether sed_loss_scale<float> tabulates for these statistics (the rule of
/// histogram_evaluation::automatic, recomputed from the outside).
bool tabulates(const sedloss::scale_breakdown& b, const sedloss::sed_loss_options& o) {
  const auto alpha = sedloss::bin_coefficients(o.bins);
  std::vector<double> centres(alpha.size());
  sedloss::bin_centres(alpha, b.mean, b.std, centres, o.bins.float32_centres);
  const auto grid = sedloss::detail::make_histogram_grid(centres.data(), centres.size(),
                                                         o.histogram.lambda1, o.histogram.lambda2,
                                                         sedloss::detail::tabulation_max_nodes);
  return grid.cells > 0 && b.n_valid >= sedloss::detail::tabulation_samples_per_node * grid.nodes();
}

/// Tolerances of float against double (the core's float32 contract): values 1e-6 relative (KL: 1e-6
/// of the loss, as it may be small), histograms 1e-7 absolute (they sum to 1), gradients 1e-5 of
/// the largest.
void check_close(const run& f, const run& d) {
  CHECK(f.out.n_valid == d.out.n_valid);
  CHECK(f.out.n_inliers == d.out.n_inliers);
  CHECK(rel_diff(f.out.loss, d.out.loss) <= 1e-6);
  CHECK(std::fabs(f.out.kl - d.out.kl) <= 1e-6 * std::fabs(d.out.loss));
  double hist = 0.0;
  for (std::size_t j = 0; j < d.out.hist_error.size(); ++j) {
    hist = std::fmax(hist, std::fabs(f.out.hist_error[j] - d.out.hist_error[j]));
    hist = std::fmax(hist, std::fabs(f.out.hist_sigma[j] - d.out.hist_sigma[j]));
  }
  CHECK(hist <= 1e-7);
  CHECK(max_rel_diff(f.grad_pred, d.grad_pred) <= 1e-5);
  CHECK(max_rel_diff(f.grad_log_sigma, d.grad_log_sigma) <= 1e-5);
}

bool bitwise_equal(const run& a, const run& b) {
  return std::memcmp(&a.out.loss, &b.out.loss, sizeof(double)) == 0 &&
         std::memcmp(&a.out.kl, &b.out.kl, sizeof(double)) == 0 &&
         a.out.hist_error == b.out.hist_error && a.out.hist_sigma == b.out.hist_sigma &&
         a.grad_pred == b.grad_pred && a.grad_log_sigma == b.grad_log_sigma;
}

}  // namespace

TEST_CASE("tabulated float histograms agree with the exact double loss") {
  struct config {
    double spread;
    sedloss::bin_schedule schedule;
    int bins;
    double lambda1, lambda2;
    bool detach;
  };
  const config configs[] = {
      {1.0, sedloss::bin_schedule::log, 11, 10.0, 5.0, false},
      {0.3, sedloss::bin_schedule::log, 11, 10.0, 5.0, false},
      {2.0, sedloss::bin_schedule::linear, 11, 10.0, 5.0, false},
      {1.0, sedloss::bin_schedule::log, 2, 10.0, 5.0, false},
      {1.0, sedloss::bin_schedule::log, 50, 10.0, 5.0, false},
      {1.0, sedloss::bin_schedule::log, 11, 2.0, 1.0, false},
      {1.0, sedloss::bin_schedule::log, 11, 30.0, 20.0, false},
      {1.0, sedloss::bin_schedule::log, 11, -5.0, 5.0, false},
      {1.0, sedloss::bin_schedule::log, 11, 10.0, 5.0, true},
  };
  const auto s1 = test_data::make(200000, 4242, 1.0);
  for (const config& c : configs) {
    CAPTURE(c.spread);
    CAPTURE(int(c.schedule));
    CAPTURE(c.bins);
    CAPTURE(c.lambda1);
    CAPTURE(c.lambda2);
    CAPTURE(c.detach);
    const auto s = c.spread == 1.0 ? s1 : test_data::make(200000, 4243, c.spread);
    sedloss::sed_loss_options o;
    o.bins.schedule = c.schedule;
    o.bins.count = c.bins;
    o.histogram = {c.lambda1, c.lambda2};
    o.detach_centres = c.detach;
    const run d = loss_of<double>(s, o);
    REQUIRE(tabulates(d.out, o));
    const run f = loss_of<float>(s, o);
    check_close(f, d);
    // Evaluated in double at the nodes, the tabulated KL is closer to double's than the exact
    // float kernels' (seen: ≤ 1.7e-8 against ≤ 3.3e-6 relative, over these configurations).
    CHECK(rel_diff(f.out.kl, d.out.kl) <= 1e-7);
    sedloss::sed_loss_options exact = o;
    exact.evaluation = sedloss::histogram_evaluation::exact;
    const run fe = loss_of<float>(s, exact);
    check_close(fe, d);
    CHECK_FALSE(bitwise_equal(f, fe));  // the tabulated path did run
  }
}

TEST_CASE("tabulated: bitwise identical for 1, 2 and 3 threads") {
  const auto s = test_data::make(200001, 99);
  std::vector<run> runs;
  for (int threads : {1, 2, 3}) {
    sedloss::sed_loss_options o;
    o.threads = threads;
    runs.push_back(loss_of<float>(s, o));
    REQUIRE(tabulates(runs.back().out, o));
  }
  CHECK(bitwise_equal(runs[1], runs[0]));
  CHECK(bitwise_equal(runs[2], runs[0]));
}

TEST_CASE("automatic is exact where the tables do not apply") {
  sedloss::sed_loss_options automatic, exact;
  exact.evaluation = sedloss::histogram_evaluation::exact;
  SUBCASE("double inputs") {
    const auto s = test_data::make(60000, 7);
    CHECK(bitwise_equal(loss_of<double>(s, automatic), loss_of<double>(s, exact)));
  }
  SUBCASE("too few pixels for the grid") {
    const auto s = test_data::make(3000, 7);
    const run f = loss_of<float>(s, automatic);
    CHECK_FALSE(tabulates(f.out, automatic));
    CHECK(bitwise_equal(f, loss_of<float>(s, exact)));
  }
  SUBCASE("a spread too wide for the grid's nodes") {
    const auto s = test_data::make(60000, 7, 12.0);
    const run f = loss_of<float>(s, automatic);
    CHECK(f.out.std > 25.0);
    CHECK_FALSE(tabulates(f.out, automatic));
    CHECK(bitwise_equal(f, loss_of<float>(s, exact)));
  }
}

TEST_CASE("tabulated: far outliers and extreme log sigma") {
  auto s = test_data::make(200000, 5);
  // errors and σ far beyond the grid (clamped to its ends), and |s| ≥ 80 (the double σ path
  // of their tiles)
  for (std::size_t i = 0; i < s.pred.size(); i += 997) s.pred[i] = s.gt[i] + 150.0;
  for (std::size_t i = 1; i < s.pred.size(); i += 1009) s.log_sigma[i] = 100.0;
  for (std::size_t i = 2; i < s.pred.size(); i += 1013) s.log_sigma[i] = -100.0;
  sedloss::sed_loss_options o;
  run d = loss_of<double>(s, o);
  REQUIRE(tabulates(d.out, o));
  run f = loss_of<float>(s, o);
  CHECK(std::isfinite(f.out.loss));
  CHECK(rel_diff(f.out.loss, d.out.loss) <= 1e-6);
  CHECK(rel_diff(f.out.kl, d.out.kl) <= 1e-6);
  // At s = −100, ∂ℓ/∂ε = e^{100}/n and ∂ℓ/∂s = 1 − ε e^{100} leave float's range: saturated
  // at its max (the documented clamp), not in double. Everywhere else the usual tolerance.
  for (std::size_t i = 2; i < s.pred.size(); i += 1013) {
    f.grad_pred[i] = d.grad_pred[i] = 0.0;
    f.grad_log_sigma[i] = d.grad_log_sigma[i] = 0.0;
  }
  CHECK(max_rel_diff(f.grad_pred, d.grad_pred) <= 1e-5);
  CHECK(max_rel_diff(f.grad_log_sigma, d.grad_log_sigma) <= 1e-5);
}

TEST_CASE("tabulated: sparse validity (compacted tiles)") {
  // Half of the image dense, half 75 % invalid: the second half's chunks are compacted, so
  // pass 3 stores ∂L/∂pred, μ/b path and sign included, through the tiles' pixel indices.
  auto s = test_data::make(400000, 11);
  for (std::size_t i = s.gt.size() / 2; i < s.gt.size(); ++i)
    if (i % 4 != 0) s.gt[i] = 0.0;
  for (bool detach : {false, true}) {
    CAPTURE(detach);
    sedloss::sed_loss_options o;
    o.detach_centres = detach;
    const run d = loss_of<double>(s, o);
    REQUIRE(tabulates(d.out, o));
    const run f = loss_of<float>(s, o);
    check_close(f, d);
    for (std::size_t i = s.gt.size() / 2; i < s.gt.size(); ++i)
      if (i % 4 != 0) REQUIRE(f.grad_pred[i] == 0.0);
  }
}
