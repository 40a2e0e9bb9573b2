// sedloss_bench: Google Benchmark main that prints the build configuration in the context.
//
// GNU OpenMP's default spin-wait slows 2-thread LibTorch runs at small n on a 2-vCPU machine
// (bench/README.md has the measurement), and libgomp reads OMP_WAIT_POLICY when it is loaded
// (before main), so the binary re-executes itself once with OMP_WAIT_POLICY=PASSIVE unless the
// variable is already set (set it yourself to compare, e.g. OMP_WAIT_POLICY=ACTIVE).

#include <benchmark/benchmark.h>
#include <malloc.h>
#include <unistd.h>

#include <cstdlib>
#include <string>
#include <thread>

#include "bench_config.hpp"
#include "sedloss/detail/vector_math.hpp"
#ifdef _OPENMP
#include <omp.h>
#endif
#ifdef SEDLOSS_BENCH_HAS_TORCH
#include "torch_reference.hpp"
#endif

int main(int argc, char** argv) {
  if (std::getenv("OMP_WAIT_POLICY") == nullptr) {
    setenv("OMP_WAIT_POLICY", "PASSIVE", 1);
    execv("/proc/self/exe", argv);  // returns only on failure: then go on without it
  }
  // Freed blocks stay in the heap for reuse instead of going back to the OS, so repeated large
  // allocations inside a library call (LibTorch's n×m tensors, the metrics' work copies) do
  // not pay first-touch page faults on every iteration: the baseline's best configuration.
  mallopt(M_MMAP_MAX, 0);
  mallopt(M_TRIM_THRESHOLD, -1);

  benchmark::AddCustomContext("sedloss.compiler", SEDLOSS_BENCH_COMPILER);
  benchmark::AddCustomContext("sedloss.build_type", SEDLOSS_BENCH_BUILD_TYPE);
  benchmark::AddCustomContext("sedloss.cxx_flags", SEDLOSS_BENCH_FLAGS);
#ifdef _OPENMP
  benchmark::AddCustomContext("sedloss.openmp", "yes (_OPENMP " + std::to_string(_OPENMP) +
                                                    ", max threads " +
                                                    std::to_string(omp_get_max_threads()) + ")");
#else
  benchmark::AddCustomContext("sedloss.openmp", "no");
#endif
  benchmark::AddCustomContext("sedloss.vexp", sedloss::detail::vexp_implementation());
  benchmark::AddCustomContext("sedloss.eigen_simd", SEDLOSS_BENCH_EIGEN_SIMD);
  const char* wait = std::getenv("OMP_WAIT_POLICY");
  benchmark::AddCustomContext("sedloss.omp_wait_policy", wait ? wait : "(unset)");
  benchmark::AddCustomContext("sedloss.hardware_threads",
                              std::to_string(std::thread::hardware_concurrency()));
#ifdef SEDLOSS_BENCH_HAS_TORCH
  benchmark::AddCustomContext("sedloss.libtorch", sedloss_bench::torch_version());
#else
  benchmark::AddCustomContext("sedloss.libtorch", "not found (BM_SedLoss_TorchAutograd not built)");
#endif

  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
