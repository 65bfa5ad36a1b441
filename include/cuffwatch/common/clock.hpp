// The injectable clock: real time for the server, or a manually advanced simulated time for tests
// and the digital twin, so anything that runs against time is deterministic when it needs to be.
#pragma once

#include <atomic>
#include <chrono>

namespace cuffwatch::common {

using SystemTime = std::chrono::system_clock::time_point;

class Clock {
 public:
  virtual ~Clock() = default;
  // Wall-clock time (UTC), for timestamps people read.
  virtual SystemTime now() const = 0;
  // Monotonic seconds since an arbitrary origin, for durations.
  virtual double monotonic_seconds() const = 0;
};

class SystemClock final : public Clock {
 public:
  SystemTime now() const override { return std::chrono::system_clock::now(); }
  double monotonic_seconds() const override {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
  }
};

// Simulated time: starts at a given instant and moves only when advanced.
class ManualClock final : public Clock {
 public:
  explicit ManualClock(SystemTime start) : start_(start) {}
  SystemTime now() const override {
    return start_ + std::chrono::duration_cast<SystemTime::duration>(std::chrono::duration<double>(elapsed_.load()));
  }
  double monotonic_seconds() const override { return elapsed_.load(); }
  void advance(double seconds) { elapsed_.store(elapsed_.load() + seconds); }

 private:
  SystemTime start_;
  std::atomic<double> elapsed_{0.0};
};

}  // namespace cuffwatch::common
