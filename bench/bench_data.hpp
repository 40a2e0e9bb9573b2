#pragma once
// Inputs shared by the benchmarks and the memory tool: stereo-like, generated once per size
// and reused: first-touch page faults would dominate small sizes (bench/README.md), so no
// benchmark allocates its inputs or outputs inside the timed loop.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <vector>

namespace sedloss_bench {

/// SplitMix64: small, fast, reproducible.
class random_source {
 public:
  explicit random_source(std::uint64_t seed) : state_(seed) {}
  std::uint64_t next() noexcept {
    std::uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  /// Uniform in (0, 1).
  double uniform() noexcept { return (static_cast<double>(next() >> 11) + 0.5) * 0x1p-53; }

 private:
  std::uint64_t state_;
};

/// One scale of a stereo batch, float32 as a network produces it: ≈ 10 % invalid ground truth
/// (0 or ≥ 192), heavy-tailed errors (Student-t with 2 degrees of freedom), ≈ 3 % gross
/// outliers (20–60 px), log σ correlated with the error.
struct loss_inputs {
  std::vector<float> pred, gt, log_sigma;
};

inline loss_inputs make_loss_inputs(std::size_t n, std::uint64_t seed = 2023) {
  random_source rng(seed);
  loss_inputs in;
  in.pred.resize(n);
  in.gt.resize(n);
  in.log_sigma.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    double g = 2.0 + 150.0 * rng.uniform();
    // Student-t(2) by inversion: t = (2u − 1) / sqrt(2u(1 − u)).
    const double u = rng.uniform();
    double d = (2.0 * u - 1.0) / std::sqrt(2.0 * u * (1.0 - u));
    if (rng.uniform() < 0.03)
      d = (rng.uniform() < 0.5 ? -1.0 : 1.0) * (20.0 + 40.0 * rng.uniform());
    const double noise = rng.uniform() - 0.5;
    const double v = rng.uniform();
    if (v < 0.05)
      g = 0.0;
    else if (v < 0.10)
      g = 192.0 + 10.0 * rng.uniform();
    in.gt[i] = static_cast<float>(g);
    in.pred[i] = static_cast<float>(g + d);
    in.log_sigma[i] = static_cast<float>(0.7 * std::log(0.3 + std::fabs(d)) + 0.8 * noise);
  }
  return in;
}

/// Cached per size (the benchmarks of one size share one copy).
inline const loss_inputs& loss_inputs_of_size(std::size_t n) {
  static std::map<std::size_t, std::unique_ptr<loss_inputs>> cache;
  auto& slot = cache[n];
  if (!slot) slot = std::make_unique<loss_inputs>(make_loss_inputs(n));
  return *slot;
}

/// Per-pixel error and uncertainty for the metrics benchmarks (valid pixels only, double).
struct metric_inputs {
  std::vector<double> error, sigma;
};

inline const metric_inputs& metric_inputs_of_size(std::size_t n) {
  static std::map<std::size_t, std::unique_ptr<metric_inputs>> cache;
  auto& slot = cache[n];
  if (!slot) {
    slot = std::make_unique<metric_inputs>();
    random_source rng(n ^ 0x5EDull);
    slot->error.resize(n);
    slot->sigma.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      const double e = 0.5 * (1.0 / std::sqrt(rng.uniform()) - 1.0);  // heavy-tailed, no ties
      slot->error[i] = e;
      slot->sigma[i] = (0.2 + e) * std::exp(1.2 * (rng.uniform() - 0.5));
    }
  }
  return *slot;
}

}  // namespace sedloss_bench
