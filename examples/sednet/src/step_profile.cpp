#include "step_profile.hpp"

#include <sys/resource.h>

#include <algorithm>
#include <cstdio>
#include <numeric>
#include <string>

namespace sednet {
namespace {

long minor_faults() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_minflt;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const std::size_t h = v.size() / 2;
  return v.size() % 2 == 1 ? v[h] : 0.5 * (v[h - 1] + v[h]);
}

double mean(const std::vector<double>& v) {
  return v.empty() ? 0.0 : std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}

}  // namespace

const char* stage_name(step_stage s) {
  static constexpr std::array<const char*, step_stage_count> names{
      "data", "forward", "loss", "backward", "optimizer", "other"};
  return names[static_cast<std::size_t>(s)];
}

step_profile::step_profile(bool enabled, std::function<void()> synchronize)
    : enabled_(enabled), synchronize_(std::move(synchronize)) {}

std::chrono::steady_clock::time_point step_profile::read() {
  if (synchronize_) synchronize_();
  return std::chrono::steady_clock::now();
}

void step_profile::start() {
  if (!enabled_) return;
  current_.fill(0.0);
  faults_start_ = minor_faults();
  running_ = true;
  last_ = read();
}

void step_profile::mark(step_stage stage) {
  if (!enabled_ || !running_) return;
  const auto now = read();
  current_[static_cast<std::size_t>(stage)] += std::chrono::duration<double>(now - last_).count();
  last_ = now;
}

void step_profile::finish(std::int64_t step, bool print, std::ostream& out) {
  if (!enabled_ || !running_) return;
  mark(step_stage::other);
  running_ = false;
  steps_.push_back(current_);
  faults_.push_back(minor_faults() - faults_start_);
  if (!print) return;
  const double total = std::accumulate(current_.begin(), current_.end(), 0.0);
  char text[64];
  out << "profile step " << step << ":";
  for (std::size_t s = 0; s < step_stage_count; ++s) {
    std::snprintf(text, sizeof text, " %s %.1f ms (%.1f%%)", stage_name(step_stage(s)),
                  1e3 * current_[s], total > 0 ? 100.0 * current_[s] / total : 0.0);
    out << text;
  }
  std::snprintf(text, sizeof text, "  step %.1f ms, %ld minor faults\n", 1e3 * total,
                faults_.back());
  out << text << std::flush;
}

void step_profile::summary(std::ostream& out) const {
  if (!enabled_ || steps_.empty()) return;
  // The first step pays one-time costs (allocator growth, lazy initialisation).
  const std::size_t first = steps_.size() > 1 ? 1 : 0;
  const std::size_t count = steps_.size() - first;
  std::vector<double> totals, faults;
  for (std::size_t i = first; i < steps_.size(); ++i) {
    totals.push_back(std::accumulate(steps_[i].begin(), steps_[i].end(), 0.0));
    faults.push_back(static_cast<double>(faults_[i]));
  }
  const double mean_total = mean(totals), median_total = median(totals);
  char line[128];
  out << "profile: " << count << " step(s)" << (first ? " after the first (warm-up)" : "") << "\n";
  std::snprintf(line, sizeof line, "  %-10s %10s %8s %10s %8s\n", "stage", "mean ms", "mean %",
                "median ms", "median %");
  out << line;
  for (std::size_t s = 0; s < step_stage_count; ++s) {
    std::vector<double> v;
    for (std::size_t i = first; i < steps_.size(); ++i) v.push_back(steps_[i][s]);
    const double a = mean(v), m = median(v);
    std::snprintf(line, sizeof line, "  %-10s %10.1f %7.1f%% %10.1f %7.1f%%\n",
                  stage_name(step_stage(s)), 1e3 * a, mean_total > 0 ? 100 * a / mean_total : 0.0,
                  1e3 * m, median_total > 0 ? 100 * m / median_total : 0.0);
    out << line;
  }
  std::snprintf(line, sizeof line, "  %-10s %10.1f %7.1f%% %10.1f %7.1f%%\n", "step",
                1e3 * mean_total, 100.0, 1e3 * median_total, 100.0);
  out << line;
  std::snprintf(line, sizeof line, "  minor page faults per step: mean %.0f, median %.0f\n",
                mean(faults), median(faults));
  out << line << std::flush;
}

}  // namespace sednet
