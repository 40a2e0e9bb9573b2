// LibTorch's c10d Gloo classes are only declared when USE_C10D_GLOO is defined; Debian's
// libtorch is built with Gloo (headers from libgloo-dev), so the symbols exist in libtorch_cpu.
#ifndef USE_C10D_GLOO
#define USE_C10D_GLOO 1
#endif

#include "distributed.hpp"

#include <torch/torch.h>

#include <torch/csrc/distributed/c10d/FileStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#if defined(SEDNET_WITH_NCCL)
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <sedloss/error.hpp>
#include <thread>

namespace sednet {

struct process_group::impl {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroup> group;
  /// Where the backend's messages live: the GPU for NCCL, the host for Gloo.
  torch::Device message_device{torch::kCPU};

  /// Runs `collective` on `message` (any device) in place, through a copy on message_device
  /// when it lives elsewhere.
  template <typename collective_fn>
  void run(at::Tensor& message, collective_fn collective) const {
    if (message.device() == message_device) {
      std::vector<at::Tensor> t{message};
      collective(t);
      return;
    }
    std::vector<at::Tensor> t{message.to(message_device)};
    collective(t);
    message.copy_(t[0]);
  }
};

process_group::process_group(int world_size, int rank, const std::string& url,
                             double timeout_seconds, int cuda_device)
    : world_size_(world_size), rank_(rank) {
  SEDLOSS_CHECK(world_size >= 1, "distributed: world_size = " << world_size << " must be >= 1");
  SEDLOSS_CHECK(
      rank >= 0 && rank < world_size,
      "distributed: rank = " << rank << " must be in [0, world_size = " << world_size << ")");
  if (world_size == 1) return;
  impl_ = std::make_unique<impl>();
  const auto timeout = std::chrono::milliseconds(static_cast<long>(timeout_seconds * 1000));
  if (url.rfind("file://", 0) == 0) {
    impl_->store = c10::make_intrusive<c10d::FileStore>(url.substr(7), world_size);
  } else if (url.rfind("tcp://", 0) == 0) {
    const std::string rest = url.substr(6);
    const auto colon = rest.rfind(':');
    SEDLOSS_CHECK(colon != std::string::npos && colon + 1 < rest.size(),
                  "distributed: --dist_url '" << url << "' needs a port (tcp://host:port)");
    c10d::TCPStoreOptions o;
    o.port = static_cast<std::uint16_t>(std::stoi(rest.substr(colon + 1)));
    o.isServer = rank == 0;
    o.numWorkers = static_cast<std::size_t>(world_size);
    o.timeout = timeout;
    impl_->store = c10::make_intrusive<c10d::TCPStore>(rest.substr(0, colon), o);
  } else {
    SEDLOSS_CHECK(false,
                  "distributed: --dist_url '" << url << "' must start with file:// or tcp://");
  }
  impl_->store->setTimeout(timeout);
#if defined(SEDNET_WITH_NCCL)
  if (cuda_device >= 0) {
    auto options = c10d::ProcessGroupNCCL::Options::create();
    impl_->group =
        c10::make_intrusive<c10d::ProcessGroupNCCL>(impl_->store, rank, world_size, options);
    impl_->message_device = torch::Device(torch::kCUDA, static_cast<c10::DeviceIndex>(cuda_device));
    return;
  }
#else
  (void)cuda_device;  // Gloo: host messages
#endif
  auto options = c10d::ProcessGroupGloo::Options::create();
  options->timeout = timeout;
  options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
  impl_->group =
      c10::make_intrusive<c10d::ProcessGroupGloo>(impl_->store, rank, world_size, options);
}

process_group::~process_group() = default;

void process_group::all_reduce_sum(double* data, std::size_t count) const {
  if (world_size_ == 1 || count == 0) return;
  at::Tensor t = torch::from_blob(data, {static_cast<std::int64_t>(count)}, torch::kFloat64);
  impl_->run(t, [this](std::vector<at::Tensor>& m) { impl_->group->allreduce(m)->wait(); });
}

void process_group::all_reduce_sum(std::vector<at::Tensor>& tensors) const {
  if (world_size_ == 1 || tensors.empty()) return;
  std::vector<at::Tensor> flat_parts;
  for (const auto& t : tensors) flat_parts.push_back(t.reshape({-1}));
  at::Tensor message = torch::cat(flat_parts);
  impl_->run(message, [this](std::vector<at::Tensor>& m) { impl_->group->allreduce(m)->wait(); });
  std::int64_t offset = 0;
  for (auto& t : tensors) {
    const auto n = t.numel();
    t.copy_(message.narrow(0, offset, n).view_as(t));
    offset += n;
  }
}

void process_group::all_reduce_gradients(const std::vector<at::Tensor>& parameters,
                                         double scale) const {
  std::vector<at::Tensor> grads;
  for (const auto& p : parameters) {
    auto& g = p.mutable_grad();
    if (!g.defined()) g = torch::zeros_like(p);
    grads.push_back(g);
  }
  all_reduce_sum(grads);
  if (scale != 1.0)
    for (auto& g : grads) g.mul_(scale);
}

void process_group::broadcast_from_rank0(const std::vector<at::Tensor>& tensors) const {
  if (world_size_ == 1 || tensors.empty()) return;
  torch::NoGradGuard no_grad;
  std::vector<at::Tensor> flat_parts;
  for (const auto& t : tensors) flat_parts.push_back(t.detach().reshape({-1}).to(torch::kFloat64));
  at::Tensor message = torch::cat(flat_parts);
  impl_->run(message, [this](std::vector<at::Tensor>& m) { impl_->group->broadcast(m)->wait(); });
  std::int64_t offset = 0;
  for (const auto& t : tensors) {
    const auto n = t.numel();
    t.detach().copy_(message.narrow(0, offset, n).view_as(t));
    offset += n;
  }
}

void process_group::barrier() const {
  if (world_size_ == 1) return;
  impl_->group->barrier()->wait();
}

int launch_local(int n, const std::vector<std::string>& arguments, const std::string& url) {
  SEDLOSS_CHECK(n >= 1, "launch: --launch " << n << " must be >= 1");
  std::vector<pid_t> children;
  for (int r = 0; r < n; ++r) {
    std::vector<std::string> args{"sednet"};
    args.insert(args.end(), arguments.begin(), arguments.end());
    for (const std::string& extra :
         {std::string("--world_size"), std::to_string(n), std::string("--rank"), std::to_string(r),
          std::string("--dist_url"), url})
      args.push_back(extra);
    const pid_t pid = fork();
    SEDLOSS_CHECK(pid >= 0, "launch: fork failed");
    if (pid == 0) {
      std::vector<char*> argv;
      for (auto& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      execv("/proc/self/exe", argv.data());
      std::perror("sednet launch: execv /proc/self/exe");
      _exit(127);
    }
    children.push_back(pid);
  }
  // Wait for all; the first failure terminates the rest (they would block in a collective).
  int result = 0;
  std::size_t running = children.size();
  while (running > 0) {
    int status = 0;
    const pid_t pid = wait(&status);
    if (pid < 0) break;
    --running;
    const int code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    if (code != 0 && result == 0) {
      result = code;
      for (pid_t c : children)
        if (c != pid) kill(c, SIGTERM);
    }
  }
  return result;
}

}  // namespace sednet
