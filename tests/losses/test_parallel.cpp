// Determinism across thread counts and the distributed reducer hook.

#include <doctest/doctest.h>

#include <condition_variable>
#include <cstring>
#include <mutex>
#include <thread>
#include <vector>

#include "sedloss/sedloss.hpp"
#include "test_data.hpp"

using sedloss::span;

TEST_CASE_TEMPLATE("results are bitwise identical for 1 and 2 threads", T, double, float) {
  const auto s = test_data::make(20011, 61);  // 5 blocks
  const auto pred = test_data::cast<T>(s.pred), gt = test_data::cast<T>(s.gt),
             ls = test_data::cast<T>(s.log_sigma);
  std::vector<sedloss::scale_breakdown> out;
  std::vector<std::vector<T>> gps, gss;
  for (int threads : {1, 2, 3}) {
    sedloss::sed_loss_options o;
    o.threads = threads;
    std::vector<T> gp(pred.size()), gs(pred.size());
    out.push_back(sedloss::sed_loss_scale<T>(pred, gt, ls, o, gp, gs));
    gps.push_back(gp);
    gss.push_back(gs);
  }
  for (std::size_t k = 1; k < out.size(); ++k) {
    CHECK(std::memcmp(&out[k].loss, &out[0].loss, sizeof(double)) == 0);
    CHECK(std::memcmp(&out[k].kl, &out[0].kl, sizeof(double)) == 0);
    CHECK(out[k].hist_error == out[0].hist_error);
    CHECK(std::memcmp(gps[k].data(), gps[0].data(), gps[0].size() * sizeof(T)) == 0);
    CHECK(std::memcmp(gss[k].data(), gss[0].data(), gss[0].size() * sizeof(T)) == 0);
  }
}

namespace {
// Two emulated ranks in two threads: each all_reduce_sum publishes its buffer, waits for the
// other, then both add the two buffers in rank order.
class two_rank_reducer : public sedloss::reducer {
 public:
  struct shared_state {
    std::mutex mutex;
    std::condition_variable cv;
    std::vector<double> slot[2];
    int arrived = 0;
    long generation = 0;
    int calls = 0;
    void barrier() {
      std::unique_lock<std::mutex> lock(mutex);
      const long gen = generation;
      if (++arrived == 2) {
        arrived = 0;
        ++generation;
        cv.notify_all();
      } else {
        cv.wait(lock, [&] { return generation != gen; });
      }
    }
  };
  two_rank_reducer(shared_state& s, int rank) : state_(s), rank_(rank) {}
  void all_reduce_sum(double* data, std::size_t count) const override {
    {
      std::lock_guard<std::mutex> lock(state_.mutex);
      state_.slot[rank_].assign(data, data + count);
      if (rank_ == 0) ++state_.calls;
    }
    state_.barrier();
    for (std::size_t k = 0; k < count; ++k) data[k] = state_.slot[0][k] + state_.slot[1][k];
    state_.barrier();
  }

 private:
  shared_state& state_;
  int rank_;
};
}  // namespace

TEST_CASE("reducer: two ranks holding halves give the one-array loss and gradients") {
  const auto s = test_data::make(3001, 83);
  const std::size_t split = 1234;
  for (auto type :
       {sedloss::loss_type::uc, sedloss::loss_type::kg, sedloss::loss_type::smooth_l1}) {
    CAPTURE(int(type));
    sedloss::sed_loss_options o;
    o.type = type;
    std::vector<double> gp(3001), gs(3001);
    const auto whole = sedloss::sed_loss_scale<double>(s.pred, s.gt, s.log_sigma, o, gp, gs);

    two_rank_reducer::shared_state state;
    std::vector<double> gp2(3001), gs2(3001);
    sedloss::scale_breakdown part[2];
    auto rank_main = [&](int rank) {
      const std::size_t begin = rank == 0 ? 0 : split, count = rank == 0 ? split : 3001 - split;
      two_rank_reducer red(state, rank);
      sedloss::sed_loss_options ro = o;
      ro.reduce = &red;
      part[rank] = sedloss::sed_loss_scale<double>(
          span<const double>(s.pred.data() + begin, count),
          span<const double>(s.gt.data() + begin, count),
          span<const double>(s.log_sigma.data() + begin, count), ro,
          span<double>(gp2.data() + begin, count), span<double>(gs2.data() + begin, count));
    };
    std::thread r0(rank_main, 0), r1(rank_main, 1);
    r0.join();
    r1.join();
    CHECK(state.calls == (type == sedloss::loss_type::uc ? 4 : 3));
    for (const auto& p : part) {
      CHECK(p.n_valid == whole.n_valid);
      CHECK(p.n_inliers == whole.n_inliers);
      CHECK(test_data::rel_diff(p.loss, whole.loss) <= 1e-12);
      CHECK(test_data::rel_diff(p.std, whole.std) <= 1e-12);
    }
    CHECK(test_data::max_rel_diff(gp2, gp) <= 1e-12);
    CHECK(test_data::max_rel_diff(gs2, gs) <= 1e-12);
  }
}

TEST_CASE("reducer: two ranks with tabulated (float) histograms give the one-array loss") {
  const std::size_t n = 200000, split = 73456;
  const auto s = test_data::make(n, 85);
  const auto pred = test_data::cast<float>(s.pred), gt = test_data::cast<float>(s.gt),
             ls = test_data::cast<float>(s.log_sigma);
  sedloss::sed_loss_options o;
  std::vector<float> gp(n), gs(n);
  const auto whole = sedloss::sed_loss_scale<float>(pred, gt, ls, o, gp, gs);
  sedloss::sed_loss_options exact = o;
  exact.evaluation = sedloss::histogram_evaluation::exact;
  REQUIRE(sedloss::sed_loss_scale<float>(pred, gt, ls, exact).kl != whole.kl);  // tabulated

  two_rank_reducer::shared_state state;
  std::vector<float> gp2(n), gs2(n);
  sedloss::scale_breakdown part[2];
  auto rank_main = [&](int rank) {
    const std::size_t begin = rank == 0 ? 0 : split, count = rank == 0 ? split : n - split;
    two_rank_reducer red(state, rank);
    sedloss::sed_loss_options ro = o;
    ro.reduce = &red;
    part[rank] = sedloss::sed_loss_scale<float>(
        span<const float>(pred.data() + begin, count), span<const float>(gt.data() + begin, count),
        span<const float>(ls.data() + begin, count), ro, span<float>(gp2.data() + begin, count),
        span<float>(gs2.data() + begin, count));
  };
  std::thread r0(rank_main, 0), r1(rank_main, 1);
  r0.join();
  r1.join();
  CHECK(state.calls == 4);
  for (const auto& p : part) {
    CHECK(p.n_valid == whole.n_valid);
    CHECK(test_data::rel_diff(p.loss, whole.loss) <= 1e-12);
    CHECK(test_data::rel_diff(p.kl, whole.kl) <= 1e-12);
  }
  // the float tables may round differently in their last bit (H differs by ≈ 1e-16)
  CHECK(test_data::max_rel_diff(gp2, gp) <= 1e-6);
  CHECK(test_data::max_rel_diff(gs2, gs) <= 1e-6);
}
