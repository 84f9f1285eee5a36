// Publishes a process's Throughput (named metrics) and Health on the experiment's stats topics,
// for the monitor. Rates are computed from counters: call Count("env_steps", n) as work happens
// and Report() about once a second; it publishes "<name>_per_s" for every counter plus the gauges
// set with Set(). Thread-safe: Count/Set from any thread; Report from one thread.
#pragma once

#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "common/core/budget.h"
#include "common/core/clock.h"
#include "common/core/status.h"
#include "common/transport/dds.h"
#include "idl/rdarPubSubTypes.h"

namespace rdar::service {

class Reporter {
 public:
  static Result<std::unique_ptr<Reporter>> Create(transport::Participant& p, std::string role, std::string id,
                                                  const Clock& clock = SystemClock::Get());

  void Count(const std::string& counter, double n);
  // The phases of a cumulative time budget as counters "t_<phase>_s" (totals, so the rates are
  // seconds per second); every report also carries the process's CPU time as counter "cpu_s".
  void SetBudget(const TimeBudget& budget);
  void Set(const std::string& gauge, double value);
  void SetOwner(const std::string& owner);
  // Publishes Throughput (rates since the last report, totals, gauges) and Health.
  Status Report(msg::HealthState state = msg::HEALTH_OK, const std::string& message = "");
  // Report() if at least `period_s` passed since the last one.
  Status MaybeReport(double period_s = 1.0, msg::HealthState state = msg::HEALTH_OK, const std::string& message = "");

 private:
  Reporter() = default;
  std::unique_ptr<transport::Writer<msg::ThroughputPubSubType>> tput_;
  std::unique_ptr<transport::Writer<msg::HealthPubSubType>> health_;
  const Clock* clock_ = nullptr;
  std::string role_, id_, host_, owner_;
  long pid_ = 0;
  double start_s_ = 0, last_s_ = 0;
  unsigned long long seq_ = 0;
  std::mutex mu_;
  std::map<std::string, double> totals_, at_last_, gauges_;
};

}  // namespace rdar::service
