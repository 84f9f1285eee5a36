// A clock behind an interface so tests can fake time (staleness, timeouts, rates). SystemClock
// is stateless and thread-safe; a FakeClock may be advanced from one thread and read from others.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>

namespace rdar {

class Clock {
 public:
  virtual ~Clock() = default;
  // Monotonic time in seconds (arbitrary origin).
  virtual double NowSeconds() const = 0;
  // Wall-clock time, ns since the Unix epoch (for timestamps in messages and files).
  virtual int64_t UnixNanos() const = 0;
};

class SystemClock final : public Clock {
 public:
  double NowSeconds() const override {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
  }
  int64_t UnixNanos() const override {
    return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
  }
  static SystemClock& Get() {
    static SystemClock c;
    return c;
  }
};

class FakeClock final : public Clock {
 public:
  double NowSeconds() const override { return t_.load(); }
  int64_t UnixNanos() const override { return static_cast<int64_t>(t_.load() * 1e9); }
  void Advance(double seconds) { t_.store(t_.load() + seconds); }

 private:
  std::atomic<double> t_{1000.0};
};

}  // namespace rdar
