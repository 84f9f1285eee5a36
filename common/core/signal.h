// A sticky wake-up signal between threads: Notify() from any thread (e.g. a DDS listener when a
// sample arrives), WaitFor() in the consumer's loop returns at once if anything was notified
// since its last return, else sleeps until a notification or the timeout. Lets a polling loop
// sleep while idle without missing a sample that arrives between its poll and its wait.
// Thread-safe.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>

namespace rdar {

class WakeSignal {
 public:
  void Notify() {
    {
      std::lock_guard<std::mutex> l(mu_);
      ++count_;
    }
    cv_.notify_all();
  }
  // True if woken by a notification (now or since the last return), false on timeout.
  bool WaitFor(double timeout_s) {
    std::unique_lock<std::mutex> l(mu_);
    const bool woke = cv_.wait_for(l, std::chrono::duration<double>(timeout_s), [this] { return count_ != seen_; });
    seen_ = count_;
    return woke;
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  uint64_t count_ = 0, seen_ = 0;
};

}  // namespace rdar
