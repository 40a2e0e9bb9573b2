#pragma once
/// \file serialization.hpp
/// accumulator::serialize() and accumulator::deserialize() over one list of fields
/// (visit_options, visit_state) that byte_writer writes and byte_reader reads and checks; the
/// payloads that follow (the exact mode's samples, the histograms' nonzero buckets) as a writer
/// and a reader side by side.
///
/// Format (version 3): magic "SEDLACC1", version, the options, the running sums (version 3
/// adds the quantile levels, Σε², the signed-error moments and the calibration sums), then
/// either
/// the samples (exact mode) or the nonzero buckets of both rankings and the nonzero cells of
/// the APE grid, each list as (uint64 count, (uint32 index, value)…).

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <type_traits>
#include <vector>

#include "sedloss/detail/accumulator/byte_io.hpp"
#include "sedloss/metrics/accumulator.hpp"

namespace sedloss::metrics {

template <class Io, class Options>
void accumulator::visit_options(Io& io, Options& o) {
  io.template field<std::uint32_t>(o.mode, "mode");
  io.template field<std::uint32_t>(o.kind, "kind");
  io.require(static_cast<std::uint32_t>(o.mode) <= 1 && static_cast<std::uint32_t>(o.kind) <= 3,
             "invalid mode or uncertainty kind");
  io.template field<std::int32_t>(o.key_bits, "key_bits");
  io.template field<double>(o.metrics.max_disp, "max_disp");
  io.template field<std::int32_t>(o.metrics.curve_points, "curve_points");
  io.template field<std::int32_t>(o.metrics.sparsification_intervals, "sparsification_intervals");
  io.template field<double>(o.metrics.ape_fraction, "ape_fraction");
  io.template field<double>(o.metrics.min_valid_fraction, "min_valid_fraction");
  io.list(o.metrics.bad_thresholds, "threshold count", "threshold list", "threshold");
  io.list(o.metrics.quantile_levels, "quantile count", "quantile list", "quantile level");
  io.template field<std::uint32_t>(o.distribution.bins.schedule, "bin schedule");
  io.require(static_cast<std::uint32_t>(o.distribution.bins.schedule) <= 1, "invalid bin schedule");
  io.template field<std::int32_t>(o.distribution.bins.count, "bin count");
  io.template field<double>(o.distribution.bins.alpha_max, "alpha_max");
  io.template field<double>(o.distribution.histogram.lambda1, "lambda1");
  io.template field<double>(o.distribution.histogram.lambda2, "lambda2");
  io.template field<double>(o.distribution.inlier_k, "inlier_k");
}

template <class Io, class Self>
void accumulator::visit_state(Io& io, Self& a) {
  io.template field<std::uint64_t>(a.count_, "pixel count");
  io.template field<std::uint64_t>(a.n_gt_, "gt count");
  io.template field<std::uint64_t>(a.outliers_, "outlier count");
  io.template field<double>(a.sum_error_, "error sum");
  io.template field<double>(a.sum_ape_, "ape sum");
  io.items(a.bad_counts_, "bad count");
  io.template field<double>(a.moments_.n, "moments");
  io.template field<double>(a.moments_.mean_e, "moments");
  io.template field<double>(a.moments_.mean_s, "moments");
  io.template field<double>(a.moments_.m2_e, "moments");
  io.template field<double>(a.moments_.m2_s, "moments");
  io.template field<double>(a.moments_.c, "moments");
  io.template field<double>(a.sum_sq_error_, "squared error sum");
  io.template field<double>(a.signed_.n, "signed moments");
  io.template field<double>(a.signed_.mean, "signed moments");
  io.template field<double>(a.signed_.m2, "signed moments");
  for (std::size_t c = 0; c < a.calibration_.count.size(); ++c) {
    io.template field<std::uint64_t>(a.calibration_.count[c], "calibration count");
    io.template field<double>(a.calibration_.sum_error[c], "calibration sum");
  }
  io.template field<double>(a.calibration_.sum_nll, "calibration nll");
  io.template field<std::uint64_t>(a.calibration_.zero_sigma, "calibration zero sigma");
}

inline std::vector<std::uint8_t> accumulator::serialize() const {
  detail::byte_writer w;
  for (char ch : detail::accumulator_magic) w.put(ch);
  w.put(detail::accumulator_version);
  visit_options(w, options_);
  if (options_.mode == accumulator_mode::exact) {
    accumulator state(options_);  // the running sums of the samples, for the same byte format
    state.add_running_sums(exact_);
    visit_state(w, state);
    w.put(static_cast<std::uint64_t>(exact_.size()));
    w.put(static_cast<std::uint64_t>(exact_.n_gt));
    const span<const double> key = exact_.ranking_key();  // σ itself with a σ
    for (std::size_t i = 0; i < exact_.size(); ++i) {
      w.put(exact_.error[i]);
      w.put(exact_.outlier[i]);
      if (exact_.has_key) w.put(key[i]);
    }
    return std::move(w.bytes);
  }
  visit_state(w, *this);
  // Nonzero entries only: (count, (index, value)…), for the buckets and the grid alike.
  const auto put_nonzero = [&](const auto& entries, auto is_nonzero) {
    std::uint64_t nonzero = 0;
    for (const auto& e : entries) nonzero += is_nonzero(e) ? 1 : 0;
    w.put(nonzero);
    for (std::size_t i = 0; i < entries.size(); ++i)
      if (is_nonzero(entries[i])) {
        w.put(static_cast<std::uint32_t>(i));
        w.put(entries[i]);
      }
  };
  const auto bucket_used = [](const auto& b) { return b.count != 0; };
  put_nonzero(by_error_, bucket_used);
  put_nonzero(by_key_, bucket_used);
  put_nonzero(ape_grid_, [](std::uint64_t v) { return v != 0; });
  return std::move(w.bytes);
}

inline accumulator accumulator::deserialize(span<const std::uint8_t> bytes) {
  detail::byte_reader rd{bytes};
  for (char ch : detail::accumulator_magic)
    if (rd.get<char>("magic") != ch)
      ::sedloss::detail::throw_io_error(
          "accumulator::deserialize: not sedloss accumulator data (bad magic)");
  const auto version = rd.get<std::uint32_t>("version");
  if (version != detail::accumulator_version && version != 3)
    ::sedloss::detail::throw_io_error("accumulator::deserialize: unsupported version " +
                                      std::to_string(version));
  accumulator_options o;
  visit_options(rd, o);
  if (o.key_bits < 8 || o.key_bits > 20 || o.metrics.curve_points < 2 ||
      o.metrics.curve_points > 10000 || o.metrics.sparsification_intervals < 1 ||
      o.metrics.sparsification_intervals > 10000 ||
      !(o.metrics.ape_fraction > 0.0 && o.metrics.ape_fraction <= 1.0) ||
      o.distribution.bins.count < 2 || o.distribution.bins.count > 10000 ||
      !std::all_of(o.metrics.quantile_levels.begin(), o.metrics.quantile_levels.end(),
                   [](double q) { return q > 0.0 && q <= 1.0; }))
    ::sedloss::detail::throw_io_error("accumulator::deserialize: option values out of range");
  accumulator a(o);
  visit_state(rd, a);
  const auto fail = [](const std::string& what) {
    ::sedloss::detail::throw_io_error("accumulator::deserialize: " + what);
  };
  if (a.outliers_ > a.count_) fail("more outliers than pixels");
  if (!(a.signed_.n == static_cast<double>(a.count_)) || !(a.signed_.m2 >= 0.0))
    fail("signed error moments do not match the pixel count");
  if (a.calibration_.total() != (a.has_sigma() ? a.count_ : 0) ||
      a.calibration_.zero_sigma > a.count_)
    fail("calibration counts do not add up");
  a.exact_.signed_error = a.signed_;
  for (auto b : a.bad_counts_)
    if (b > a.count_) fail("more bad pixels than pixels");
  if (o.mode == accumulator_mode::exact) {
    const auto n = rd.get<std::uint64_t>("sample count");
    a.exact_.n_gt = rd.get<std::uint64_t>("sample gt count");
    // version 3: (ε, d, key, σ) with the key equal to σ; 4: (ε, outlier flag, key)
    const bool v3 = version == 3;
    const std::size_t record = sizeof(double) * (1 + (a.exact_.has_key ? 1 : 0) +
                                                 (v3 ? 1 + (a.exact_.has_sigma ? 1 : 0) : 0)) +
                               (v3 ? 0 : 1);
    rd.expect(n, record, "sample list");
    if (n != a.count_) fail("sample count differs from the pixel count");
    std::vector<double>& keys = a.exact_.has_sigma ? a.exact_.sigma : a.exact_.key;
    for (std::uint64_t i = 0; i < n; ++i) {
      const double error = rd.get<double>("error");
      const std::uint8_t outlier = v3 ? (is_d1_outlier(error, rd.get<double>("gt")) ? 1 : 0)
                                      : rd.get<std::uint8_t>("outlier");
      const double key = a.exact_.has_key ? rd.get<double>("key") : 0.0;
      const double sigma = v3 && a.exact_.has_sigma ? rd.get<double>("sigma") : key;
      if (std::isnan(error) || std::isnan(key)) fail("NaN sample");
      if (outlier > 1) fail("outlier flag " + std::to_string(outlier) + " is not 0 or 1");
      if (!(key == sigma)) fail("sample key differs from its sigma");  // σ is the key
      a.exact_.error.push_back(error);
      a.exact_.outlier.push_back(outlier);
      if (a.exact_.has_key) keys.push_back(key);
    }
    if (a.exact_.has_sigma)  // in sample order, as gather() adds them
      for (std::size_t i = 0; i < a.exact_.size(); ++i)
        a.exact_.calibration.add(a.exact_.error[i], a.exact_.sigma[i]);
  } else {
    const auto get_buckets = [&](auto& buckets, const char* what) {
      using bucket = typename std::decay_t<decltype(buckets)>::value_type;
      const auto nonzero = rd.get<std::uint64_t>(what);
      rd.expect(nonzero, sizeof(std::uint32_t) + sizeof(bucket), what);
      std::uint64_t total = 0;
      for (std::uint64_t k = 0; k < nonzero; ++k) {
        const auto i = rd.get<std::uint32_t>("bucket index");
        const auto b = rd.get<bucket>("bucket");
        // a repeated index would drop pixels (and report() would walk past the counts)
        if (i >= buckets.size() || buckets[i].count != 0 || !b.valid())
          fail(std::string(what) + ": invalid bucket " + std::to_string(i));
        buckets[i] = b;
        total += b.count;
      }
      if (!buckets.empty() && total != a.count_)
        fail(std::string(what) + ": bucket counts do not add up");
    };
    get_buckets(a.by_error_, "error histogram");
    get_buckets(a.by_key_, "key histogram");
    const auto nonzero = rd.get<std::uint64_t>("ape grid");
    rd.expect(nonzero, sizeof(std::uint32_t) + sizeof(std::uint64_t), "ape grid");
    std::uint64_t total = 0;
    for (std::uint64_t k = 0; k < nonzero; ++k) {
      const auto i = rd.get<std::uint32_t>("grid index");
      const auto v = rd.get<std::uint64_t>("grid count");
      if (i >= a.ape_grid_.size() || v == 0 || a.ape_grid_[i] != 0)
        fail("ape grid: invalid cell " + std::to_string(i));
      a.ape_grid_[i] = v;
      total += v;
    }
    if (!a.ape_grid_.empty() && total != a.count_) fail("ape grid: counts do not add up");
  }
  if (rd.at != bytes.size()) fail(std::to_string(bytes.size() - rd.at) + " trailing bytes");
  return a;
}

}  // namespace sedloss::metrics
