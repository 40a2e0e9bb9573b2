#pragma once
// Independent oracles of the metrics tests (full sorts, Poggi et al.'s procedure re-stated) and
// their comparison helpers.

#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <numeric>
#include <random>
#include <vector>

namespace metrics_oracle {

/// Keys that stress bucketed rankings, by kind (any int; taken modulo 9): normal; ±0 and 1;
/// integers; errors on KITTI's 1/256 px grid; one far key beside nearly equal ones; one far key
/// beside normal ones; negative keys over many binades; all equal; normal with some ±inf.
inline std::vector<double> stress_keys(int kind, std::size_t n, std::mt19937_64& rng) {
  std::normal_distribution<double> g(0, 1);
  std::vector<double> k(n);
  for (std::size_t i = 0; i < n; ++i) {
    switch (kind % 9) {
      case 0:
        k[i] = g(rng);
        break;
      case 1:
        k[i] = rng() % 5 == 0 ? 1.0 : (rng() % 2 ? 0.0 : -0.0);
        break;
      case 2:
        k[i] = std::floor(g(rng) * 3);
        break;
      case 3:
        k[i] = std::floor(g(rng) * 3) / 256.0;
        break;
      case 4:
        k[i] = i == 0 ? 1e300 : 1.0 + 1e-12 * static_cast<double>(rng() % 1000);
        break;
      case 5:
        k[i] = i == 0 ? 1e300 : g(rng);
        break;
      case 6:
        k[i] = -std::exp(g(rng) * 5);
        break;
      case 7:
        k[i] = 2.5;
        break;
      default:
        k[i] = rng() % 50 == 0 ? (rng() % 2 ? std::numeric_limits<double>::infinity()
                                            : -std::numeric_limits<double>::infinity())
                               : g(rng);
    }
  }
  return k;
}

/// The pixels with key < t and key = t and their value sums, by one plain loop in pixel order.
struct split {
  std::size_t less = 0, equal = 0;
  double sum_less = 0.0, sum_equal = 0.0;
};
inline split split_at(const std::vector<double>& key, const std::vector<double>& value, double t) {
  split r;
  for (std::size_t i = 0; i < key.size(); ++i) {
    if (key[i] < t) {
      ++r.less;
      r.sum_less += value[i];
    } else if (key[i] == t) {
      ++r.equal;
      r.sum_equal += value[i];
    }
  }
  return r;
}

/// Density curve by full sort: cut c takes the pixels before the tied group of the c-th key,
/// plus (c − start) times the group mean.
inline std::vector<double> oracle_density(const std::vector<double>& key,
                                          const std::vector<double>& value, int points) {
  const std::size_t n = key.size();
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(),
            [&](std::size_t a, std::size_t b) { return key[a] < key[b]; });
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
    curve[static_cast<std::size_t>(i)] =
        (before + static_cast<double>(c - start) * mean) / static_cast<double>(c);
  }
  return curve;
}

/// numpy.percentile (linear) of a sorted vector.
inline double np_percentile(const std::vector<double>& sorted, double q) {
  const double h = (static_cast<double>(sorted.size()) - 1.0) * q / 100.0;
  const auto f = static_cast<std::size_t>(std::floor(h));
  const double frac = h - std::floor(h);
  const double a = sorted[f], b = sorted[std::min(f + 1, sorted.size() - 1)];
  return frac >= 0.5 ? b - (b - a) * (1.0 - frac) : a + (b - a) * frac;
}

/// Poggi et al.'s compute_aucs, re-stated: u = −uncert, keep u ≥ percentile(u, 100 t / I).
inline std::vector<double> oracle_sparsification(const std::vector<double>& key,
                                                 const std::vector<double>& value, int intervals) {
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

inline double trapz(const std::vector<double>& y) {
  double s = 0.0;
  for (std::size_t i = 1; i < y.size(); ++i) s += 0.5 * (y[i - 1] + y[i]);
  return s / static_cast<double>(y.size() - 1);
}

inline void check_close(const std::vector<double>& a, const std::vector<double>& b, double tol) {
  REQUIRE(a.size() == b.size());
  for (std::size_t i = 0; i < a.size(); ++i) CHECK(a[i] == doctest::Approx(b[i]).epsilon(tol));
}

}  // namespace metrics_oracle
