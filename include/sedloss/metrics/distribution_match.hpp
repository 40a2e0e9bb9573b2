#pragma once
/// \file distribution_match.hpp
/// Distribution match score: the KL divergence between the soft histograms of ε and σ
/// (paper eq. 4–6, Fig. 5), computed with the core's bin_centres / soft_histogram / kl_divergence.
///
/// As the reference evaluation does it: μ and b are the mean and unbiased std of all ε; the
/// inliers are |ε − μ| < k·b (k = 3); the bin centres are C_j = μ_in + α_j·b_in from the mean
/// and unbiased std of the inliers (log schedule, 11 bins, α_max = 5); H_ε and H_σ are the soft
/// histograms (λ1 = 10, λ2 = 5) of all ε and of all σ on those centres, and
///   KL = Σ_j H_ε(j) (log H_ε(j) − log H_σ(j)).
/// All valid pixels take part (the reference's plotting script draws a random subset of
/// 5,000,000 pixels for the paper's Fig. 5; with fewer pixels than that the two agree).
/// Degenerate cases: no pixel, or a non-finite σ → value NaN (histograms empty); fewer than two
/// inliers → the centres use μ and b of all pixels.

#include <cmath>
#include <cstddef>
#include <limits>
#include <utility>
#include <vector>

#include "sedloss/losses/bins.hpp"
#include "sedloss/losses/kl_divergence.hpp"
#include "sedloss/losses/soft_histogram.hpp"

namespace sedloss::metrics {

/// Settings of the distribution match score (defaults = the reference evaluation).
struct distribution_match_options {
  bin_options bins;                  ///< log schedule, 11 bins, α_max = 5
  soft_histogram_options histogram;  ///< λ1 = 10, λ2 = 5
  double inlier_k = 3.0;             ///< centres from the pixels with |ε − μ| < k·b
};

/// The KL score with the histograms it compares (for plots as the paper's Fig. 5).
struct distribution_match {
  double value = std::numeric_limits<double>::quiet_NaN();  ///< KL(H_ε ‖ H_σ)
  double mean = std::numeric_limits<double>::quiet_NaN();   ///< μ_in used for the centres
  double std = std::numeric_limits<double>::quiet_NaN();    ///< b_in used for the centres
  std::vector<double> centres, hist_error, hist_sigma;
};

namespace detail {

/// Mean and unbiased std of the samples x_i with keep(i), weighted by w_i (multiplicity; an
/// empty `w` weighs each sample 1, without a vector of ones); std = 0 for n < 2.
template <class Keep>
std::pair<double, double> weighted_moments_where(span<const double> x, span<const double> w,
                                                 Keep keep) {
  const auto weight = [&](std::size_t i) { return w.empty() ? 1.0 : w[i]; };
  double n = 0.0, sum = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i)
    if (keep(i)) {
      n += weight(i);
      sum += weight(i) * x[i];
    }
  const double mean = n > 0.0 ? sum / n : 0.0;
  double ss = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i)
    if (keep(i)) ss += weight(i) * (x[i] - mean) * (x[i] - mean);
  return {mean, n > 1.0 ? std::sqrt(ss / (n - 1.0)) : 0.0};
}

/// Mean and unbiased std of weighted samples (weight = multiplicity); std = 0 for n < 2.
inline std::pair<double, double> weighted_moments(span<const double> x, span<const double> w) {
  return weighted_moments_where(x, w, [](std::size_t) { return true; });
}

/// Centres from the inliers of weighted errors (see the file comment; an empty `weight`: 1 each).
inline std::pair<double, double> inlier_centre_moments(span<const double> error,
                                                       span<const double> weight, double k) {
  const auto all = [](std::size_t) { return true; };
  const auto [mu, b] = weighted_moments_where(error, weight, all);
  const auto inlier = [&, mu = mu, b = b](std::size_t i) {
    return std::fabs(error[i] - mu) < k * b;
  };
  double n_in = 0.0;
  for (std::size_t i = 0; i < error.size(); ++i)
    if (inlier(i)) n_in += weight.empty() ? 1.0 : weight[i];
  if (n_in < 2.0) return {mu, b};
  return weighted_moments_where(error, weight, inlier);
}

/// H = Σ_i w_i p(x_i) / Σ_i w_i with the core's soft histogram of each distinct value.
inline std::vector<double> weighted_soft_histogram(span<const double> x, span<const double> w,
                                                   span<const double> centres,
                                                   const soft_histogram_options& options) {
  std::vector<double> hist(centres.size(), 0.0), one(centres.size());
  double total = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    if (w[i] <= 0.0) continue;
    soft_histogram(span<const double>(&x[i], 1), centres, options, span<double>(one));
    for (std::size_t j = 0; j < hist.size(); ++j) hist[j] += w[i] * one[j];
    total += w[i];
  }
  for (double& h : hist) h = total > 0.0 ? h / total : 0.0;
  return hist;
}

inline bool all_finite(span<const double> x) {
  for (double v : x)
    if (!std::isfinite(v)) return false;
  return true;
}

/// A result with μ_in, b_in and the bin centres filled in; histograms and value left to the caller.
inline distribution_match with_centres(span<const double> error, span<const double> weight,
                                       const distribution_match_options& options) {
  distribution_match r;
  const auto [mean, std] = inlier_centre_moments(error, weight, options.inlier_k);
  r.mean = mean;
  r.std = std;
  const std::vector<double> alpha = bin_coefficients(options.bins);
  r.centres.resize(alpha.size());
  bin_centres(alpha, mean, std, r.centres, options.bins.float32_centres);
  return r;
}

}  // namespace detail

/// The score from weighted samples: (value, multiplicity) pairs of ε and of σ, as a histogram
/// accumulator holds them. With unit weights this equals compute_distribution_match().
inline distribution_match weighted_distribution_match(
    span<const double> error, span<const double> error_weight, span<const double> sigma,
    span<const double> sigma_weight, const distribution_match_options& options = {}) {
  SEDLOSS_CHECK(error.size() == error_weight.size() && sigma.size() == sigma_weight.size(),
                "weighted_distribution_match: values and weights differ in size");
  if (error.empty() || sigma.empty() || !detail::all_finite(error) || !detail::all_finite(sigma))
    return {};
  distribution_match r = detail::with_centres(error, error_weight, options);
  r.hist_error = detail::weighted_soft_histogram(error, error_weight, r.centres, options.histogram);
  r.hist_sigma = detail::weighted_soft_histogram(sigma, sigma_weight, r.centres, options.histogram);
  r.value = kl_divergence(r.hist_error, r.hist_sigma);
  return r;
}

/// The score of per-pixel ε and σ (equal sizes).
inline distribution_match compute_distribution_match(
    span<const double> error, span<const double> sigma,
    const distribution_match_options& options = {}) {
  sedloss::detail::check_size("compute_distribution_match", "sigma", sigma.size(), "error",
                              error.size());
  if (error.empty() || !detail::all_finite(error) || !detail::all_finite(sigma)) return {};
  distribution_match r = detail::with_centres(error, {}, options);  // unit weights
  r.hist_error.resize(r.centres.size());
  r.hist_sigma.resize(r.centres.size());
  soft_histogram(error, r.centres, options.histogram, span<double>(r.hist_error));
  soft_histogram(sigma, r.centres, options.histogram, span<double>(r.hist_sigma));
  r.value = kl_divergence(r.hist_error, r.hist_sigma);
  return r;
}

}  // namespace sedloss::metrics
