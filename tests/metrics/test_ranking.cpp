// bucket_ranking (ranking.hpp) against a sort of a copy: the keys at positions, the tie-rule
// sums, the splits at thresholds and a selection of pixels, on keys that stress the buckets
// (ties, ±0, infinities, one far key, all equal), plus its errors and the empty ranking.
#include <doctest/doctest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "metrics_oracle.hpp"
#include "sedloss/metrics/ranking.hpp"

using sedloss::span;
using sedloss::metrics::bucket_ranking;

using metrics_oracle::stress_keys;

TEST_CASE("bucket_ranking: keys, tie-rule sums and splits equal a sort of a copy") {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(0, 4);
  for (int trial = 0; trial < 36; ++trial) {
    const std::size_t n = trial < 18 ? 1 + rng() % 30000 : 1 + rng() % 40;
    const std::vector<double> k = stress_keys(trial, n, rng);
    std::vector<double> v(n), w(n);
    for (std::size_t i = 0; i < n; ++i) {
      v[i] = u(rng);
      w[i] = rng() % 3 == 0 ? 1.0 : 0.0;
    }
    std::vector<std::size_t> positions;
    for (int q = 0; q < 25; ++q) positions.push_back(rng() % n);
    positions.push_back(0);
    positions.push_back(n - 1);
    const bucket_ranking<2> ranking(
        k,
        [&](std::size_t i) {
          return std::array<double, 2>{v[i], w[i]};
        },
        positions);
    std::vector<double> sorted = k;
    std::sort(sorted.begin(), sorted.end());
    CAPTURE(trial);
    CAPTURE(n);
    REQUIRE(ranking.size() == n);
    for (std::size_t p : positions) {
      CAPTURE(p);
      CHECK(ranking.key_at(p) == sorted[p]);
      // S(c) for c = p + 1: the tie group at the cut contributes its mean
      const std::size_t c = p + 1;
      const double t = sorted[p];
      const metrics_oracle::split h = metrics_oracle::split_at(k, v, t),
                                  hw = metrics_oracle::split_at(k, w, t);
      const auto s = ranking.tie_rule_sums(c);
      const double taken = static_cast<double>(c - h.less);
      CHECK(s[0] == doctest::Approx(h.sum_less + taken * h.sum_equal / static_cast<double>(h.equal))
                        .epsilon(1e-12));
      CHECK(s[1] ==
            doctest::Approx(hw.sum_less + taken * hw.sum_equal / static_cast<double>(hw.equal))
                .epsilon(1e-12));
      // the split at a position's key, and at a threshold between it and its neighbour (the
      // sparsification thresholds lie there, possibly in a bucket that holds no key)
      std::vector<double> thresholds = {t};
      if (p + 1 < n && std::binary_search(positions.begin(), positions.end(), p + 1))
        thresholds.push_back(t + (sorted[p + 1] - t) * 0.37);
      for (double x : thresholds) {
        if (!std::isfinite(x)) continue;
        const auto got = ranking.split_at(x);
        const metrics_oracle::split want = metrics_oracle::split_at(k, v, x);
        CHECK(got.less == want.less);
        CHECK(got.equal == want.equal);
        CHECK(got.sum_less[0] == doctest::Approx(want.sum_less).epsilon(1e-12));
        CHECK(got.sum_at_most(0) == doctest::Approx(want.sum_less + want.sum_equal).epsilon(1e-12));
      }
    }
    CHECK(ranking.tie_rule_sums(0)[0] == 0.0);
    // outside the keys' range: nothing below, everything at most
    CHECK(ranking.split_at(-std::numeric_limits<double>::max()).count_at_most() ==
          static_cast<std::size_t>(std::count(k.begin(), k.end(), -INFINITY)));
    CHECK(ranking.split_at(std::numeric_limits<double>::infinity()).count_at_most() == n);
  }
}

TEST_CASE("bucket_ranking: a selection ranks the kept pixels only, as a copy of them") {
  std::mt19937_64 rng(5);
  for (int trial = 0; trial < 12; ++trial) {
    const std::size_t n = 1 + rng() % 20000;
    const std::vector<double> k = stress_keys(trial, n, rng);
    std::vector<char> keep(n);
    std::vector<double> kept;
    for (std::size_t i = 0; i < n; ++i) {
      keep[i] = rng() % 4 != 0;
      if (keep[i]) kept.push_back(k[i]);
    }
    if (kept.empty()) continue;
    std::vector<std::size_t> positions;
    for (int q = 0; q < 10; ++q) positions.push_back(rng() % kept.size());
    const auto none = [](std::size_t) { return std::array<double, 0>{}; };
    const bucket_ranking<0> selected(k, none, positions,
                                     [&](std::size_t i) { return keep[i] != 0; });
    const bucket_ranking<0> copy(kept, none, positions);
    std::sort(kept.begin(), kept.end());
    CAPTURE(trial);
    REQUIRE(selected.size() == kept.size());
    for (std::size_t p : positions) {
      CHECK(selected.key_at(p) == kept[p]);
      CHECK(copy.key_at(p) == kept[p]);
    }
  }
}

TEST_CASE("bucket_ranking: empty input, one pixel, and the errors") {
  const auto one_value = [](std::size_t) { return std::array<double, 1>{1.0}; };
  const bucket_ranking<1> empty(span<const double>(), one_value, {});
  CHECK(empty.size() == 0);
  CHECK(empty.tie_rule_sums(0)[0] == 0.0);
  CHECK(empty.split_at(3.0).count_at_most() == 0);

  const std::vector<double> single = {-0.0};
  const bucket_ranking<1> one(single, one_value, {0});
  CHECK(one.key_at(0) == 0.0);
  CHECK(one.tie_rule_sums(1)[0] == 1.0);
  CHECK(one.split_at(0.0).equal == 1);  // −0 and +0 are one key

  const std::vector<double> k = {3, 1, 2};
  CHECK_THROWS_WITH_AS(bucket_ranking<1>(k, one_value, {3}),
                       doctest::Contains("position 3 >= size 3"), sedloss::invalid_argument);
  const bucket_ranking<1> r(k, one_value, {0});
  CHECK_THROWS_WITH_AS(r.key_at(1), doctest::Contains("position 1 was not asked for"),
                       sedloss::invalid_argument);
}

TEST_CASE("bucket_ranking: thresholds in binades without a key, and buckets of one key") {
  // exact zeros beside errors on a 1/256 px grid (KITTI's 16-bit PNGs): many binades between
  // them hold no key, and every bucket holds one error value (a tie group)
  std::vector<double> k, v;
  for (int i = 0; i < 40000; ++i) {
    k.push_back(i % 5 == 0 ? 0.0 : static_cast<double>(i % 700) / 256.0);
    v.push_back(static_cast<double>(i % 3));
  }
  std::vector<std::size_t> positions = {0, 7999, 8000, 20000, 39999};
  const bucket_ranking<1> ranking(
      k, [&](std::size_t i) { return std::array<double, 1>{v[i]}; }, positions);
  std::vector<double> sorted = k;
  std::sort(sorted.begin(), sorted.end());
  for (std::size_t p : positions) {
    CAPTURE(p);
    CHECK(ranking.key_at(p) == sorted[p]);
    const metrics_oracle::split h = metrics_oracle::split_at(k, v, sorted[p]);
    const double taken = static_cast<double>(p + 1 - h.less);
    CHECK(ranking.tie_rule_sums(p + 1)[0] ==
          doctest::Approx(h.sum_less + taken * h.sum_equal / static_cast<double>(h.equal)));
  }
  for (double t : {1e-300, 1e-10, 0.5 / 256.0, 1.0 / 256.0, 1e3, -1e-10}) {
    CAPTURE(t);
    const auto got = ranking.split_at(t);
    const metrics_oracle::split want = metrics_oracle::split_at(k, v, t);
    CHECK(got.less == want.less);
    CHECK(got.equal == want.equal);
    CHECK(got.sum_at_most(0) == doctest::Approx(want.sum_less + want.sum_equal));
  }
}
