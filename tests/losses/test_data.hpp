#pragma once
// Random stereo-like inputs for the loss tests: heavy-tailed errors, outliers, missing gt.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <random>
#include <vector>

namespace test_data {

struct sample {
  std::vector<double> pred, gt, log_sigma;
  std::vector<std::uint8_t> mask;  // gt-rule validity, for tests that pass an explicit mask
};

/// n pixels; ~10 % missing ground truth (gt = 0 or ≥ 192), Student-t(2) errors scaled by
/// `spread`, ~3 % gross outliers, log σ correlated with the error, |pred − gt| ≥ 1e-3 (away
/// from the kink of |·|).
inline sample make(std::size_t n, unsigned seed, double spread = 1.0) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::student_t_distribution<double> heavy(2.0);
  sample s;
  s.pred.resize(n);
  s.gt.resize(n);
  s.log_sigma.resize(n);
  s.mask.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const double g = 2.0 + 150.0 * uni(rng);
    double d = spread * heavy(rng);
    if (uni(rng) < 0.03) d = (uni(rng) < 0.5 ? -1.0 : 1.0) * (20.0 + 40.0 * uni(rng));
    if (std::fabs(d) < 1e-3) d = d < 0 ? -1e-3 : 1e-3;
    s.gt[i] = g;
    s.pred[i] = g + d;
    s.log_sigma[i] = std::log(0.3 + std::fabs(d)) * 0.7 + 0.4 * normal(rng);
    const double u = uni(rng);
    if (u < 0.05)
      s.gt[i] = 0.0;
    else if (u < 0.10)
      s.gt[i] = 192.0 + 10.0 * uni(rng);
    s.mask[i] = s.gt[i] > 0 && s.gt[i] < 192.0;
  }
  return s;
}

/// n values drawn uniformly from [lo, hi).
inline std::vector<double> random_vector(std::size_t n, unsigned seed, double lo, double hi) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(lo, hi);
  std::vector<double> v(n);
  for (auto& x : v) x = u(rng);
  return v;
}

template <class T>
std::vector<T> cast(const std::vector<double>& v) {
  return std::vector<T>(v.begin(), v.end());
}

/// max_i |a_i − b_i| / max(max_k |b_k|, tiny): relative to the scale of the reference.
template <class A, class B>
double max_rel_diff(const A& a, const B& b) {
  double scale = 1e-300, diff = 0.0;
  for (std::size_t i = 0; i < b.size(); ++i) {
    scale = std::fmax(scale, std::fabs(static_cast<double>(b[i])));
    diff = std::fmax(diff, std::fabs(static_cast<double>(a[i]) - static_cast<double>(b[i])));
  }
  return diff / scale;
}

inline double rel_diff(double a, double b) {
  return std::fabs(a - b) / std::fmax(std::fabs(b), 1e-300);
}

}  // namespace test_data
