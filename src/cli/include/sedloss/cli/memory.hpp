#pragma once
/// \file memory.hpp
/// The memory the system can give this process now, for the programs' up-front refusals of a
/// job that would not fit (sedloss-eval's exact pooling, sednet's inference batches). Target
/// sedloss::cli (src/cli), not part of the core library.

#include <cstdint>
#include <fstream>
#include <string>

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

}  // namespace sedloss::cli
