// Where a process's time goes: named phases with cumulative wall seconds and call counts, for the
// per-env-step time budget (each service reports them as Throughput counters "t_<phase>_s"; the
// budget table divides them by the env steps of the same window: common/service/budget_table.h).
// Phase names are short literals ("sumo_step", "pi_r", ...); a scope timer adds on destruction.
// Not thread-safe: one thread records into a TimeBudget and reads it (copy it to hand it over).
#pragma once

#include <chrono>
#include <string>
#include <utility>
#include <vector>

namespace rdar {

class TimeBudget {
 public:
  struct Phase {
    std::string name;
    double seconds = 0;
    unsigned long long calls = 0;
  };

  // Adds `seconds` to `phase` (created on first use; the order of first use is kept).
  void Add(const char* phase, double seconds) {
    Phase& p = Find(phase);
    p.seconds += seconds;
    ++p.calls;
  }
  double Seconds(const std::string& phase) const {
    for (const Phase& p : phases_)
      if (p.name == phase) return p.seconds;
    return 0;
  }
  const std::vector<Phase>& phases() const { return phases_; }
  void Clear() { phases_.clear(); }

  // Times the enclosing scope into `phase` (wall time, steady clock). Stop() ends it early.
  class Scope {
   public:
    Scope(TimeBudget* b, const char* phase) : b_(b), phase_(phase), t0_(std::chrono::steady_clock::now()) {}
    ~Scope() { Stop(); }
    Scope(const Scope&) = delete;
    Scope& operator=(const Scope&) = delete;
    void Stop() {
      if (!b_) return;
      b_->Add(phase_, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count());
      b_ = nullptr;
    }

   private:
    TimeBudget* b_;
    const char* phase_;
    std::chrono::steady_clock::time_point t0_;
  };
  Scope Time(const char* phase) { return Scope(this, phase); }

 private:
  Phase& Find(const char* phase) {
    for (Phase& p : phases_)
      if (p.name == phase) return p;
    phases_.push_back(Phase{phase, 0, 0});
    return phases_.back();
  }
  std::vector<Phase> phases_;
};

}  // namespace rdar
