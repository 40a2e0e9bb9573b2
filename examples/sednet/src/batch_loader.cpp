#include "batch_loader.hpp"

#include <algorithm>
#include <condition_variable>
#include <exception>
#include <map>
#include <mutex>
#include <numeric>
#include <random>
#include <sedloss/error.hpp>
#include <thread>
#include <utility>

#include "synthetic.hpp"

namespace sednet {

std::int64_t steps_per_epoch(std::int64_t size, const sampler_options& o) {
  const std::int64_t global = static_cast<std::int64_t>(o.batch_size) * o.world_size;
  return o.drop_last ? size / global : (size + global - 1) / global;
}

std::vector<std::int64_t> batch_indices(std::int64_t size, const sampler_options& o,
                                        std::int64_t epoch, std::int64_t step) {
  SEDLOSS_CHECK(o.batch_size > 0 && o.world_size > 0 && o.rank >= 0 && o.rank < o.world_size,
                "sampler: batch_size " << o.batch_size << ", rank " << o.rank << " of world_size "
                                       << o.world_size << " is invalid");
  std::vector<std::int64_t> order(static_cast<std::size_t>(size));
  std::iota(order.begin(), order.end(), std::int64_t{0});
  if (o.shuffle) {
    // Fisher–Yates with the portable engine (std::shuffle's use of the engine is unspecified).
    std::mt19937_64 rng(mix(o.seed ^ mix(static_cast<std::uint64_t>(epoch) + 1)));
    for (std::size_t i = order.size(); i > 1; --i) {
      const std::size_t j = static_cast<std::size_t>((rng() >> 11) % i);
      std::swap(order[i - 1], order[j]);
    }
  }
  const std::int64_t global = static_cast<std::int64_t>(o.batch_size) * o.world_size;
  const std::int64_t begin = step * global + static_cast<std::int64_t>(o.rank) * o.batch_size;
  std::vector<std::int64_t> out;
  for (std::int64_t i = begin; i < std::min(begin + o.batch_size, size); ++i)
    out.push_back(order[static_cast<std::size_t>(i)]);
  return out;
}

std::uint64_t sample_seed(std::uint64_t seed, std::int64_t epoch, std::int64_t position) {
  return mix(mix(seed + 0x632be59bd9b4e019ULL) ^
             mix(static_cast<std::uint64_t>(epoch) * 0x9e3779b97f4a7c15ULL) ^
             static_cast<std::uint64_t>(position));
}

stereo_batch load_batch(const stereo_dataset& dataset, const std::vector<std::int64_t>& indices,
                        std::uint64_t seed, std::int64_t epoch, std::int64_t first_position) {
  stereo_batch b;
  b.batch = static_cast<int>(indices.size());
  for (std::size_t j = 0; j < indices.size(); ++j)
    b.samples.push_back(dataset.get(
        indices[j], sample_seed(seed, epoch, first_position + static_cast<std::int64_t>(j))));
  if (b.samples.empty()) return b;
  b.height = b.samples[0].height;
  b.width = b.samples[0].width;
  b.has_disparity = !b.samples[0].disparity.empty();
  for (const auto& s : b.samples) {
    SEDLOSS_CHECK(s.width == b.width && s.height == b.height,
                  "load_batch: '" << s.name << "' is " << s.width << "x" << s.height
                                  << " but the batch is " << b.width << "x" << b.height
                                  << " (use batch size 1 for images of different sizes)");
    SEDLOSS_CHECK(s.disparity.empty() != b.has_disparity,
                  "load_batch: '" << s.name << "' differs from the batch in having ground truth");
  }
  for (auto& s : b.samples) {
    b.left.insert(b.left.end(), s.left.begin(), s.left.end());
    b.right.insert(b.right.end(), s.right.begin(), s.right.end());
    b.disparity.insert(b.disparity.end(), s.disparity.begin(), s.disparity.end());
    s.left.clear();
    s.left.shrink_to_fit();
    s.right.clear();
    s.right.shrink_to_fit();
    s.disparity.clear();
    s.disparity.shrink_to_fit();
  }
  return b;
}

struct batch_loader::state {
  const stereo_dataset* dataset = nullptr;
  sampler_options sampler;
  int workers = 0;
  int prefetch = 2;
  std::int64_t epoch = 0, next_to_take = 0, next_to_make = 0, steps = 0;
  std::map<std::int64_t, stereo_batch> ready;
  std::map<std::int64_t, std::exception_ptr> failed;
  std::mutex mutex;
  std::condition_variable changed;
  bool stop = false;
  std::vector<std::thread> threads;

  stereo_batch make(std::int64_t step) const {
    const auto idx = batch_indices(dataset->size(), sampler, epoch, step);
    const std::int64_t position = step * sampler.batch_size * sampler.world_size +
                                  static_cast<std::int64_t>(sampler.rank) * sampler.batch_size;
    return load_batch(*dataset, idx, sampler.seed, epoch, position);
  }

  void work() {
    for (;;) {
      std::int64_t step = 0;
      {
        std::unique_lock<std::mutex> lock(mutex);
        changed.wait(lock, [&] {
          return stop || (next_to_make < steps && next_to_make < next_to_take + prefetch + workers);
        });
        if (stop) return;
        step = next_to_make++;
      }
      stereo_batch b;
      std::exception_ptr error;
      try {
        b = make(step);
      } catch (...) {
        error = std::current_exception();
      }
      {
        std::lock_guard<std::mutex> lock(mutex);
        if (error)
          failed[step] = error;
        else
          ready[step] = std::move(b);
      }
      changed.notify_all();
    }
  }

  void halt() {
    {
      std::lock_guard<std::mutex> lock(mutex);
      stop = true;
    }
    changed.notify_all();
    for (auto& t : threads) t.join();
    threads.clear();
    ready.clear();
    failed.clear();
    stop = false;
  }
};

batch_loader::batch_loader(const stereo_dataset& dataset, sampler_options sampler, int workers,
                           int prefetch)
    : state_(std::make_unique<state>()) {
  state_->dataset = &dataset;
  state_->sampler = sampler;
  state_->workers = std::max(0, workers);
  state_->prefetch = std::max(1, prefetch);
  state_->steps = steps_per_epoch(dataset.size(), sampler);
}

batch_loader::~batch_loader() { state_->halt(); }

std::int64_t batch_loader::steps() const { return state_->steps; }

void batch_loader::start_epoch(std::int64_t epoch, std::int64_t first_step) {
  state_->halt();
  state_->epoch = epoch;
  state_->next_to_take = first_step;
  state_->next_to_make = first_step;
  for (int i = 0; i < state_->workers; ++i)
    state_->threads.emplace_back([s = state_.get()] { s->work(); });
}

bool batch_loader::next(stereo_batch& out) {
  state& s = *state_;
  if (s.next_to_take >= s.steps) return false;
  const std::int64_t step = s.next_to_take;
  if (s.workers == 0) {
    out = s.make(step);
    ++s.next_to_take;
    return true;
  }
  std::unique_lock<std::mutex> lock(s.mutex);
  s.changed.wait(lock, [&] { return s.ready.count(step) || s.failed.count(step); });
  if (s.failed.count(step)) std::rethrow_exception(s.failed[step]);
  out = std::move(s.ready[step]);
  s.ready.erase(step);
  ++s.next_to_take;
  lock.unlock();
  s.changed.notify_all();
  return true;
}

}  // namespace sednet
