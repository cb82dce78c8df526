// Progress lines for long work: "label: 12/48 (25%) 3.1/s ETA 11s".
//
// Hand-written: Debian 12 packages no maintained C++ progress-bar library
// (indicators is not packaged). Lines go to stderr, at most one per
// `min_interval_s`, plus a final line. Thread-safe.
#pragma once

#include <chrono>
#include <cstddef>
#include <mutex>
#include <string>

namespace suitcap {

class Progress {
 public:
  // total: number of work items; quiet: print nothing.
  Progress(std::string label, size_t total, bool quiet = false, double min_interval_s = 1.0);
  // Marks `n` more items done and maybe prints a line.
  void Advance(size_t n = 1);
  // Prints the final line (also called by the destructor if not yet done).
  void Finish();
  ~Progress();

  // Formats one progress line (exposed for tests).
  static std::string FormatLine(const std::string& label, size_t done, size_t total, double elapsed_s);

 private:
  using Clock = std::chrono::steady_clock;
  std::string label_;
  size_t total_;
  size_t done_ = 0;
  bool quiet_;
  bool finished_ = false;
  double min_interval_s_;
  Clock::time_point start_;
  Clock::time_point last_print_;
  std::mutex mutex_;
};

}  // namespace suitcap
