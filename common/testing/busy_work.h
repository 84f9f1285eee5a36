// Busy work standing in for a simulator step in transport benchmarks (dds_peer's --work-us, the
// TCP server of transport_bench): the time passes on the CPU, reading one cache line after another
// of a large buffer, so that the code running after it finds cold caches, as after a SUMO step.
// Not thread-safe: one user per object.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace rdar::testing {

class MemoryWalk {
 public:
  // `bytes`: the buffer walked (0: For does nothing).
  explicit MemoryWalk(size_t bytes) : buf_(bytes / sizeof(uint64_t), 1) {}
  // Busy for `us` µs (nothing when us ≤ 0 or the buffer is empty).
  void For(double us) {
    if (us <= 0 || buf_.empty()) return;
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double, std::micro>(us);
    while (std::chrono::steady_clock::now() < until)
      for (int k = 0; k < 64; ++k, at_ = (at_ + 8) % buf_.size()) sum_ += buf_[at_];
  }
  // What the walk read (print or use it, so that the walk is not optimised out).
  uint64_t sum() const { return sum_; }

 private:
  std::vector<uint64_t> buf_;
  size_t at_ = 0;
  uint64_t sum_ = 0;
};

}  // namespace rdar::testing
