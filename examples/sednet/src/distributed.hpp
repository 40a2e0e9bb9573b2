#pragma once
/// \file distributed.hpp
/// Data-parallel training over LibTorch's c10d: a process group (Gloo on CPU; NCCL for CUDA
/// tensors when LibTorch was built with it), the loss-statistics reducer, gradient
/// all-reduce, and a local launcher that runs N copies of the program.
///
/// Rendezvous: `file:///path/to/store` (c10d::FileStore, a file all ranks can see; it must
/// not exist before the run) or `tcp://host:port` (c10d::TCPStore, rank 0 serves).

#include <cstddef>
#include <memory>
#include <sedloss/losses/reducer.hpp>
#include <string>
#include <vector>

namespace at {
class Tensor;
}

namespace sednet {

/// A group of `world_size` processes; this one is `rank`. world_size 1 = no communication.
class process_group {
 public:
  /// `cuda_device` >= 0: this process trains on that GPU; with NCCL (SEDNET_WITH_NCCL) the
  /// collectives then run on tensors of that device, with Gloo on host copies.
  /// \throws sedloss::invalid_argument for a bad rank / world size / URL;
  ///         c10::Error (from c10d) when the rendezvous fails or times out.
  process_group(int world_size, int rank, const std::string& url, double timeout_seconds = 300.0,
                int cuda_device = -1);
  ~process_group();
  process_group(const process_group&) = delete;
  process_group& operator=(const process_group&) = delete;

  int world_size() const { return world_size_; }
  int rank() const { return rank_; }

  /// In place element-wise sum over the processes (blocking).
  void all_reduce_sum(double* data, std::size_t count) const;
  /// In place sum of each tensor (all ranks pass the same shapes; flattened into one message,
  /// on any device).
  void all_reduce_sum(std::vector<at::Tensor>& tensors) const;
  /// Sum of gradients of `parameters` (undefined gradients count as zeros), then ×scale.
  void all_reduce_gradients(const std::vector<at::Tensor>& parameters, double scale) const;
  /// Copies rank 0's values of the tensors to all ranks (initial weights).
  void broadcast_from_rank0(const std::vector<at::Tensor>& tensors) const;
  void barrier() const;

 private:
  struct impl;
  int world_size_ = 1, rank_ = 0;
  std::unique_ptr<impl> impl_;
};

/// sedloss::reducer over a process group: the loss statistics of all ranks are summed, so each
/// rank gets the loss of the global batch and the gradient of its own part of it.
class group_reducer : public sedloss::reducer {
 public:
  explicit group_reducer(const process_group& group) : group_(group) {}
  void all_reduce_sum(double* data, std::size_t count) const override {
    group_.all_reduce_sum(data, count);
  }

 private:
  const process_group& group_;
};

/// Runs `n` copies of this program (/proc/self/exe) with `arguments` plus
/// `--world_size n --rank r --dist_url <url>` and waits for them. If one fails, the others
/// are terminated. Returns 0 when all exit 0, else the first non-zero exit status.
int launch_local(int n, const std::vector<std::string>& arguments, const std::string& url);

}  // namespace sednet
