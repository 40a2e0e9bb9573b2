#pragma once
/// \file batch_loader.hpp
/// The distributed sampler and a deterministic multi-threaded batch loader over a
/// stereo_dataset (the reference's DistributedSampler + DataLoader). Torch-free: batches are
/// plain float buffers; the training loop turns them into tensors.

#include <cstdint>
#include <memory>
#include <vector>

#include "stereo_dataset.hpp"

namespace sednet {

/// A batch of equally sized samples, stacked: left/right B·3·H·W, disparity B·H·W.
struct stereo_batch {
  int batch = 0, height = 0, width = 0;
  std::vector<float> left, right, disparity;
  bool has_disparity = false;
  std::vector<stereo_sample> samples;  ///< metadata (pads, names) with the buffers moved out
};

/// Which samples a rank takes: the epoch's permutation (seeded by seed and epoch, identity
/// when not shuffling) cut into global batches of batch_size·world_size; rank r takes slice r
/// of each global batch. Hence one process with batch B·W sees the same samples, in the same
/// order, as W processes with batch B each (the distributed sampler). Incomplete global
/// batches are dropped when drop_last, else the last one is shortened (test).
struct sampler_options {
  std::uint64_t seed = 0;
  bool shuffle = true;
  bool drop_last = true;
  int batch_size = 1;  ///< per rank
  int world_size = 1;
  int rank = 0;
};

/// Steps per epoch for a dataset of `size` samples.
std::int64_t steps_per_epoch(std::int64_t size, const sampler_options& options);

/// Indices of the samples of (epoch, step) for this rank.
std::vector<std::int64_t> batch_indices(std::int64_t size, const sampler_options& options,
                                        std::int64_t epoch, std::int64_t step);

/// Crop seed of a sample: a function of (seed, epoch, position in the epoch) only, so the
/// data are the same for any worker count and after resuming.
std::uint64_t sample_seed(std::uint64_t seed, std::int64_t epoch, std::int64_t position);

/// Loads the batches of one epoch with `workers` background threads (0 = in the caller),
/// `prefetch` batches ahead; output identical for any worker count.
class batch_loader {
 public:
  batch_loader(const stereo_dataset& dataset, sampler_options sampler, int workers,
               int prefetch = 2);
  ~batch_loader();
  batch_loader(const batch_loader&) = delete;
  batch_loader& operator=(const batch_loader&) = delete;
  /// Starts (or restarts) an epoch at batch `first_step`.
  void start_epoch(std::int64_t epoch, std::int64_t first_step = 0);
  /// Next batch of the epoch; false when the epoch is exhausted. Rethrows a worker's exception.
  bool next(stereo_batch& out);
  std::int64_t steps() const;

 private:
  struct state;
  std::unique_ptr<state> state_;
};

/// Builds the batch of the given indices (in the caller's thread).
stereo_batch load_batch(const stereo_dataset& dataset, const std::vector<std::int64_t>& indices,
                        std::uint64_t seed, std::int64_t epoch, std::int64_t first_position);

}  // namespace sednet
