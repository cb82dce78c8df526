#include "util/progress.h"

#include <cstdio>
#include <sstream>

namespace suitcap {

Progress::Progress(std::string label, size_t total, bool quiet, double min_interval_s)
    : label_(std::move(label)),
      total_(total),
      quiet_(quiet),
      min_interval_s_(min_interval_s),
      start_(Clock::now()),
      last_print_(start_) {}

std::string Progress::FormatLine(const std::string& label, size_t done, size_t total, double elapsed_s) {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(1);
  const double rate = elapsed_s > 0 ? done / elapsed_s : 0.0;
  s << label << ": " << done << "/" << total;
  if (total > 0) s << " (" << (100.0 * done / total) << "%)";
  s << " " << rate << "/s";
  if (done < total && rate > 0) s << " ETA " << (total - done) / rate << "s";
  if (done >= total) s << " in " << elapsed_s << "s";
  return s.str();
}

void Progress::Advance(size_t n) {
  std::lock_guard<std::mutex> lock(mutex_);
  done_ += n;
  const auto now = Clock::now();
  const double since = std::chrono::duration<double>(now - last_print_).count();
  if (!quiet_ && since >= min_interval_s_ && done_ < total_) {
    const double elapsed = std::chrono::duration<double>(now - start_).count();
    std::fprintf(stderr, "%s\n", FormatLine(label_, done_, total_, elapsed).c_str());
    last_print_ = now;
  }
}

void Progress::Finish() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (finished_) return;
  finished_ = true;
  if (quiet_) return;
  const double elapsed = std::chrono::duration<double>(Clock::now() - start_).count();
  std::fprintf(stderr, "%s\n", FormatLine(label_, done_, total_, elapsed).c_str());
}

Progress::~Progress() { Finish(); }

}  // namespace suitcap
