// The fused kernels give bitwise identical results for any thread count (1, 2, 3, 8), for the
// per-scale loss and the soft histogram, float and double, with sizes that leave a partial
// last block and a partial last tile, with and without a mask.

#include <doctest/doctest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <random>
#include <vector>

#include "sedloss/losses/bins.hpp"
#include "sedloss/losses/sed_loss.hpp"
#include "sedloss/losses/soft_histogram.hpp"

namespace {

template <class T>
struct inputs {
  std::vector<T> pred, gt, log_sigma;
  std::vector<std::uint8_t> mask;
};

// Heavy-tailed errors with gross outliers and missing ground truth (written here, not shared
// with the library).
template <class T>
inputs<T> make_inputs(std::size_t n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  std::cauchy_distribution<double> heavy(0.0, 0.7);
  inputs<T> in;
  for (std::size_t i = 0; i < n; ++i) {
    const double gt = uni(rng) < 0.08 ? 0.0 : 1.0 + 180.0 * uni(rng);
    double d = std::fmax(-60.0, std::fmin(60.0, heavy(rng)));
    in.gt.push_back(static_cast<T>(gt));
    in.pred.push_back(static_cast<T>(gt + d));
    in.log_sigma.push_back(static_cast<T>(std::log(0.2 + std::fabs(d)) + 0.3 * (uni(rng) - 0.5)));
    in.mask.push_back(uni(rng) < 0.9 ? 1 : 0);
  }
  return in;
}

template <class T>
bool same_bits(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0;
}

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

}  // namespace

TEST_CASE_TEMPLATE("sed_loss_scale: bitwise identical for 1, 2, 3 and 8 threads", T, float,
                   double) {
  // 4096·9 + 77 pixels: 10 blocks, a partial last block and a partial last tile.
  const auto in = make_inputs<T>(4096 * 9 + 77, 17);
  for (bool use_mask : {false, true}) {
    CAPTURE(use_mask);
    std::vector<sedloss::scale_breakdown> out;
    std::vector<std::vector<T>> grad_pred, grad_log_sigma;
    for (int threads : {1, 2, 3, 8}) {
      sedloss::sed_loss_options options;
      options.threads = threads;
      std::vector<T> gp(in.pred.size()), gs(in.pred.size());
      out.push_back(sedloss::sed_loss_scale<T>(
          in.pred, in.gt, in.log_sigma, options, gp, gs,
          use_mask ? sedloss::mask_view(in.mask) : sedloss::mask_view()));
      grad_pred.push_back(gp);
      grad_log_sigma.push_back(gs);
    }
    REQUIRE(out[0].n_valid > 0);
    REQUIRE(out[0].kl > 0.0);
    for (std::size_t k = 1; k < out.size(); ++k) {
      CAPTURE(k);
      CHECK(same_bits(out[k].loss, out[0].loss));
      CHECK(same_bits(out[k].kl, out[0].kl));
      CHECK(same_bits(out[k].nll, out[0].nll));
      CHECK(same_bits(out[k].hist_error, out[0].hist_error));
      CHECK(same_bits(out[k].hist_sigma, out[0].hist_sigma));
      CHECK(same_bits(grad_pred[k], grad_pred[0]));
      CHECK(same_bits(grad_log_sigma[k], grad_log_sigma[0]));
    }
  }
}

TEST_CASE_TEMPLATE("soft_histogram and its backward: bitwise identical for 1, 2, 3, 8 threads", T,
                   float, double) {
  const auto in = make_inputs<T>(4096 * 5 + 13, 23);
  std::vector<T> x(in.pred.size());
  for (std::size_t i = 0; i < x.size(); ++i) x[i] = std::fabs(in.pred[i] - in.gt[i]);
  sedloss::bin_options bins;
  std::vector<double> centres(static_cast<std::size_t>(bins.count));
  sedloss::bin_centres(sedloss::bin_coefficients(bins), 1.5, 2.5, centres);
  std::vector<double> grad_hist(centres.size());
  for (std::size_t j = 0; j < grad_hist.size(); ++j) grad_hist[j] = std::sin(1.0 + double(j));
  std::vector<std::vector<double>> hists, grad_centres;
  std::vector<std::vector<T>> grad_x;
  for (int threads : {1, 2, 3, 8}) {
    std::vector<double> h(centres.size()), gc(centres.size());
    std::vector<T> gx(x.size());
    sedloss::soft_histogram<T>(x, centres, {}, h, in.mask, threads);
    sedloss::soft_histogram_backward<T>(x, centres, {}, grad_hist, gx, gc, in.mask, threads);
    hists.push_back(h);
    grad_centres.push_back(gc);
    grad_x.push_back(gx);
  }
  for (std::size_t k = 1; k < hists.size(); ++k) {
    CAPTURE(k);
    CHECK(same_bits(hists[k], hists[0]));
    CHECK(same_bits(grad_centres[k], grad_centres[0]));
    CHECK(same_bits(grad_x[k], grad_x[0]));
  }
}
