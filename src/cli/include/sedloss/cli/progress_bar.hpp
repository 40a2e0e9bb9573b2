#pragma once
/// \file progress_bar.hpp
/// The progress bar of the programs (sedloss-eval, sednet), on stderr; standard library only,
/// plus isatty where POSIX has it. Target sedloss::cli (src/cli), not part of the core library.
/// On a terminal it redraws one line with '\r' (at most 10 times a second); otherwise (logs,
/// CI) it prints a plain line every 10 %. Shows done/total, percentage, rate, ETA and a status.
///
///   sedloss::cli::progress_bar bar(total, "eval");
///   for (...) bar.update(done, "epe 0.71");
///   bar.finish();

#include <chrono>
#include <cstddef>
#include <cstdio>
#include <string>
#include <utility>

#if defined(__has_include)
#if __has_include(<unistd.h>)
#include <unistd.h>
#define SEDLOSS_CLI_HAS_ISATTY 1
#endif
#endif

namespace sedloss::cli {

class progress_bar {
 public:
  /// \param total   number of steps (0 allowed: only counts are shown)
  /// \param label   printed in front of the bar
  /// \param enabled false: print nothing at all
  progress_bar(std::size_t total, std::string label, bool enabled = true, std::FILE* out = stderr)
      : total_(total),
        label_(std::move(label)),
        enabled_(enabled),
        out_(out),
        start_(clock::now()),
        last_draw_(start_) {
#ifdef SEDLOSS_CLI_HAS_ISATTY
    tty_ = ::isatty(::fileno(out_)) != 0;
#endif
  }
  progress_bar(const progress_bar&) = delete;
  progress_bar& operator=(const progress_bar&) = delete;
  ~progress_bar() {
    if (!finished_) finish();
  }

  /// Reports `done` steps (monotone) with an optional status text.
  void update(std::size_t done, const std::string& status = {}) {
    done_ = done;
    if (!enabled_) return;
    const auto now = clock::now();
    if (tty_) {
      if (now - last_draw_ < std::chrono::milliseconds(100) && done < total_) return;
      last_draw_ = now;
      std::fprintf(out_, "\r%s\033[K", line(done, status, now).c_str());
      std::fflush(out_);
    } else if (total_ > 0) {
      const std::size_t decile = done * 10 / total_;
      if (decile > last_decile_ || (done == total_ && !printed_total_)) {
        last_decile_ = decile;
        printed_total_ = done == total_;
        std::fprintf(out_, "%s\n", line(done, status, now).c_str());
      }
    }
  }

  /// Final line (with a newline on a terminal).
  void finish(const std::string& status = {}) {
    if (finished_) return;
    finished_ = true;
    if (!enabled_) return;
    const auto now = clock::now();
    if (tty_)
      std::fprintf(out_, "\r%s\033[K\n", line(done_, status, now).c_str());
    else if (!printed_total_)
      std::fprintf(out_, "%s\n", line(done_, status, now).c_str());
    std::fflush(out_);
  }

 private:
  using clock = std::chrono::steady_clock;

  static std::string format_duration(double seconds) {
    if (!(seconds >= 0.0) || seconds > 1e7) return "--:--";
    const long s = static_cast<long>(seconds + 0.5);
    char buf[32];
    if (s >= 3600)
      std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", s / 3600, s / 60 % 60, s % 60);
    else
      std::snprintf(buf, sizeof buf, "%02ld:%02ld", s / 60, s % 60);
    return buf;
  }

  std::string line(std::size_t done, const std::string& status, clock::time_point now) const {
    const double elapsed = std::chrono::duration<double>(now - start_).count();
    const double rate = elapsed > 0.0 ? static_cast<double>(done) / elapsed : 0.0;
    std::string s = label_ + " ";
    char buf[160];
    if (total_ > 0) {
      const double f = static_cast<double>(done) / static_cast<double>(total_);
      constexpr int width = 24;
      const int filled = static_cast<int>(f * width + 1e-9);
      s += "[";
      for (int i = 0; i < width; ++i) s += i < filled ? "#" : (i == filled ? ">" : ".");
      const double eta = rate > 0.0 ? static_cast<double>(total_ - done) / rate : -1.0;
      std::snprintf(buf, sizeof buf, "] %zu/%zu %3.0f%% %.2f/s %s<%s", done, total_, 100.0 * f,
                    rate, format_duration(elapsed).c_str(), format_duration(eta).c_str());
    } else {
      std::snprintf(buf, sizeof buf, "%zu %.2f/s %s", done, rate, format_duration(elapsed).c_str());
    }
    s += buf;
    if (!status.empty()) s += "  " + status;
    return s;
  }

  std::size_t total_, done_ = 0, last_decile_ = 0;
  std::string label_;
  bool enabled_, tty_ = false, finished_ = false, printed_total_ = false;
  std::FILE* out_;
  clock::time_point start_, last_draw_;
};

}  // namespace sedloss::cli
