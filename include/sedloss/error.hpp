#pragma once
/// \file error.hpp
/// Exception types and the checking macros used by every sedloss header.
///
/// User input is always checked (SEDLOSS_CHECK throws sedloss::invalid_argument);
/// internal invariants use SEDLOSS_ASSERT, which compiles away under NDEBUG.

#include <cassert>
#include <cstddef>
#include <sstream>
#include <stdexcept>
#include <string>

namespace sedloss {

/// Thrown for bad arguments: mismatched sizes, NaN/Inf, out-of-range options.
/// The message names the function, the argument, the sizes or the first offending index.
class invalid_argument : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

/// Thrown for failures that depend on the outside world: unreadable, corrupt or
/// truncated files. The message names the file.
class io_error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

namespace detail {

#if defined(__GNUC__) || defined(__clang__)
#define SEDLOSS_COLD __attribute__((cold, noinline))
#else
#define SEDLOSS_COLD
#endif

/// Cold, out-of-line throw so that the checks cost one predictable branch in hot code.
[[noreturn]] SEDLOSS_COLD inline void throw_invalid_argument(const std::string& message) {
  throw ::sedloss::invalid_argument(message);
}

[[noreturn]] SEDLOSS_COLD inline void throw_io_error(const std::string& message) {
  throw ::sedloss::io_error(message);
}

[[noreturn]] SEDLOSS_COLD inline void throw_size_mismatch(const char* function,
                                                          const char* argument, std::size_t size,
                                                          const char* reference,
                                                          std::size_t expected, const char* unit) {
  std::ostringstream message;
  message << function << ": argument '" << argument << "' has " << size << ' ' << unit << ", '"
          << reference << "' has " << expected;
  throw ::sedloss::invalid_argument(message.str());
}

/// The size check of every array argument: `size` must be `expected` (or 0, where the argument
/// is optional). \throws invalid_argument "<function>: argument '<argument>' has <size>
/// <unit>, '<reference>' has <expected>".
inline void check_size(const char* function, const char* argument, std::size_t size,
                       const char* reference, std::size_t expected, bool optional = false,
                       const char* unit = "elements") {
  if (size != expected && !(optional && size == 0))
    throw_size_mismatch(function, argument, size, reference, expected, unit);
}

}  // namespace detail
}  // namespace sedloss

/// Always-on check of user input. `message` is a stream expression:
///   SEDLOSS_CHECK(a.size() == b.size(), "sed_loss: gt has " << b.size() << " elements, pred " <<
///   a.size());
#define SEDLOSS_CHECK(condition, message)                                     \
  do {                                                                        \
    if (!(condition)) {                                                       \
      std::ostringstream sedloss_check_stream_;                               \
      sedloss_check_stream_ << message;                                       \
      ::sedloss::detail::throw_invalid_argument(sedloss_check_stream_.str()); \
    }                                                                         \
  } while (false)

/// Internal invariant; removed by NDEBUG.
#define SEDLOSS_ASSERT(condition) assert(condition)
