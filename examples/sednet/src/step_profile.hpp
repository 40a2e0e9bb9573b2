#pragma once
/// \file step_profile.hpp
/// `sednet train --profile`: where the wall time of each training step goes. Torch-free; the
/// caller passes the device synchronisation (CUDA work runs asynchronously, so without it a
/// stage's kernels would be billed to whichever later stage waits for them).

#include <array>
#include <chrono>
#include <cstdint>
#include <functional>
#include <ostream>
#include <vector>

namespace sednet {

/// The stages of a training step, in the order they run.
enum class step_stage { data, forward, loss, backward, optimizer, other };
constexpr std::size_t step_stage_count = 6;
/// "data", "forward", "loss", "backward", "optimizer", "other".
const char* stage_name(step_stage s);

/// Per-step stage times from a steady clock. Disabled, every call returns at once (no clock
/// reading, no synchronisation), so the training computes and times exactly as without it.
class step_profile {
 public:
  /// `synchronize`: waits for the device (empty on the CPU); called before every reading.
  step_profile(bool enabled, std::function<void()> synchronize);

  bool enabled() const { return enabled_; }
  /// Start of a step.
  void start();
  /// The time since the last reading goes to `stage` (a stage may be marked several times).
  void mark(step_stage stage);
  /// End of a step: the rest goes to `other`; with `print`, one line per step on `out`.
  void finish(std::int64_t step, bool print, std::ostream& out);
  /// Drops a step that start() began but that did not run (the epoch ended).
  void cancel() { running_ = false; }
  /// Mean and median of every stage (ms and % of the step) over the steps after the first,
  /// the warm-up (over all steps when there is only one).
  void summary(std::ostream& out) const;

  using stage_times = std::array<double, step_stage_count>;  ///< seconds per stage
  const std::vector<stage_times>& steps() const { return steps_; }

 private:
  std::chrono::steady_clock::time_point read();
  bool enabled_;
  bool running_ = false;
  std::function<void()> synchronize_;
  std::chrono::steady_clock::time_point last_;
  stage_times current_{};
  long faults_start_ = 0;
  std::vector<stage_times> steps_;
  std::vector<long> faults_;  ///< minor page faults per step (fresh memory from the OS)
};

}  // namespace sednet
