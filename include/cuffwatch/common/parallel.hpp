// Running independent jobs on a few threads (map builds, fits): the caller is one of the workers.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace cuffwatch::common {

// Runs `job(n)` for n in [0, count) on `threads` workers (the caller is one); the first exception wins and stops
// the others; `cancel` is checked before each job. Returns false when cancelled.
template <class Job>
bool run_parallel(std::size_t count, unsigned threads, const std::atomic<bool>* cancel, Job&& job) {
  std::atomic<std::size_t> next{0};
  std::atomic<bool> failed{false}, cancelled{false};
  std::exception_ptr error;
  std::mutex mutex;
  auto worker = [&] {
    try {
      for (;;) {
        if (failed.load()) return;
        if (cancel && cancel->load()) {
          cancelled.store(true);
          return;
        }
        const std::size_t n = next.fetch_add(1);
        if (n >= count) return;
        job(n);
      }
    } catch (...) {
      std::lock_guard lock(mutex);
      if (!error) error = std::current_exception();
      failed.store(true);
    }
  };
  std::vector<std::thread> pool;
  const unsigned t = static_cast<unsigned>(std::min<std::size_t>(threads, std::max<std::size_t>(count, 1)));
  for (unsigned w = 1; w < t; ++w) pool.emplace_back(worker);
  worker();
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
  return !cancelled.load();
}

}  // namespace cuffwatch::common
