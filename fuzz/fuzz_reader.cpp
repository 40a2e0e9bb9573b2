// libFuzzer target for one sedloss::io reader (selected at compile time by SEDLOSS_FUZZ_READER)
// or for metrics::accumulator::deserialize. Any input must end in a value or in
// sedloss::io_error / sedloss::invalid_argument — never a crash, a leak, a sanitizer report or
// an allocation beyond the documented size limits (libFuzzer's -rss_limit_mb catches those).
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <string>

#include "sedloss/io/formats.hpp"
#include "sedloss/metrics/accumulator.hpp"

namespace {
/// The readers take paths: the input goes through one temporary file per process.
/// In memory (/dev/shm) where the system has it: the file round trip is most of an execution.
const std::string& scratch_path() {
  static const std::string p = std::string(::access("/dev/shm", W_OK) == 0 ? "/dev/shm" : "/tmp") +
                               "/sedloss_fuzz_" + std::to_string(::getpid()) + SEDLOSS_FUZZ_SUFFIX;
  return p;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
#if SEDLOSS_FUZZ_ACCUMULATOR
    const auto a =
        sedloss::metrics::accumulator::deserialize(sedloss::span<const std::uint8_t>(data, size));
    (void)a.report();
#else
    std::FILE* f = std::fopen(scratch_path().c_str(), "wb");
    if (!f) return 0;
    if (size) std::fwrite(data, 1, size, f);
    std::fclose(f);
    const auto img = SEDLOSS_FUZZ_READER(scratch_path());
    (void)img;
#endif
  } catch (const sedloss::io_error&) {
  } catch (const sedloss::invalid_argument&) {
  }
  return 0;
}
