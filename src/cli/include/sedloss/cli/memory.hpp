#pragma once
/// \file memory.hpp
/// Memory settings of the programs (sedloss-eval, sednet): the memory the system can give the
/// process now, for up-front refusals of a job that would not fit (sedloss-eval's exact pooling,
/// sednet's inference batches), and glibc's heap kept between allocations. Target sedloss::cli
/// (src/cli), not part of the core library.

#include <cstdint>
#include <fstream>
#include <string>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace sedloss::cli {

/// MemAvailable of /proc/meminfo in bytes; 0 when unknown (no /proc, another system).
inline std::uint64_t available_memory_bytes() {
  std::ifstream meminfo("/proc/meminfo");
  std::string key, unit;
  std::uint64_t kib = 0;
  while (meminfo >> key >> kib >> unit)
    if (key == "MemAvailable:") return kib * 1024;
  return 0;
}

/// The programs free and re-allocate the same large blocks again and again (an image's
/// temporaries, a training step's activations). glibc serves big blocks by mmap and trims the
/// heap top, returning both to the kernel, so every reuse pays its page faults again (a third of
/// sedloss-eval's per-image time, ~14 % of a full-width training step). This keeps freed memory
/// in the heap for reuse: the same values, a resident set at the peak of one unit of work.
/// Call once at the start of main; no effect outside glibc.
inline void keep_freed_memory() {
#if defined(__GLIBC__)
  mallopt(M_MMAP_MAX, 0);         // no mmap: big blocks come from the (reused) heap
  mallopt(M_TRIM_THRESHOLD, -1);  // never trim the free heap top (mallopt(3): -1 disables)
#endif
}

}  // namespace sedloss::cli
