// metrics/distribution_match.hpp: the KL score of the soft histograms.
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
  CHECK(std::accumulate(same.hist_error.begin(), same.hist_error.end(), 0.0) ==
        doctest::Approx(1.0));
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
      w[static_cast<std::size_t>(j)] = std::exp(
          10.0 * std::exp(-std::pow(diff.centres[static_cast<std::size_t>(j)] - x, 2) / 5.0));
      z += w[static_cast<std::size_t>(j)];
    }
    for (int j = 0; j < 11; ++j)
      h[static_cast<std::size_t>(j)] += w[static_cast<std::size_t>(j)] / z;
  };
  for (double x : e) soft(x, he);
  for (double x : far) soft(x, hs);
  double kl = 0;
  for (int j = 0; j < 11; ++j) {
    const double p = he[static_cast<std::size_t>(j)] / 5000.0,
                 q = hs[static_cast<std::size_t>(j)] / 5000.0;
    kl += p * (std::log(p) - std::log(q));
  }
  CHECK(diff.value == doctest::Approx(kl).epsilon(1e-9));
}
