// A fork-join loop over std::thread, for the per-frame and per-window work
// of the body stage.
#pragma once

#include <algorithm>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace suitcap {

// Calls f(i) for i in [0, n) on `threads` threads, each taking a contiguous
// block of i (the work of one i never depends on the thread count); rethrows
// the first error after every thread has finished.
template <class F>
void ParallelFor(int n, int threads, F&& f) {
  threads = std::max(1, std::min(threads, n));
  if (threads <= 1) {
    for (int i = 0; i < n; ++i) f(i);
    return;
  }
  std::exception_ptr failure;
  std::mutex mutex;
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) {
    pool.emplace_back([&, t] {
      try {
        for (int i = static_cast<int>(static_cast<long long>(n) * t / threads);
             i < static_cast<int>(static_cast<long long>(n) * (t + 1) / threads); ++i)
          f(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mutex);
        if (!failure) failure = std::current_exception();
      }
    });
  }
  for (auto& th : pool) th.join();
  if (failure) std::rethrow_exception(failure);
}

}  // namespace suitcap
