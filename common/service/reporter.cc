#include "common/service/reporter.h"

#include <time.h>
#include <unistd.h>

namespace rdar::service {

Result<std::unique_ptr<Reporter>> Reporter::Create(transport::Participant& p, std::string role, std::string id,
                                                   const Clock& clock) {
  std::unique_ptr<Reporter> r(new Reporter());
  RDAR_ASSIGN_OR_RETURN(r->tput_, p.MakeWriter<msg::ThroughputPubSubType>(transport::topics::kThroughput,
                                                                          transport::profiles::kStatsWriter));
  RDAR_ASSIGN_OR_RETURN(r->health_, p.MakeWriter<msg::HealthPubSubType>(transport::topics::kHealth,
                                                                        transport::profiles::kStatsWriter));
  r->clock_ = &clock;
  r->role_ = std::move(role);
  r->id_ = std::move(id);
  char host[256] = {0};
  gethostname(host, sizeof(host) - 1);
  r->host_ = host;
  r->pid_ = getpid();
  r->start_s_ = r->last_s_ = clock.NowSeconds();
  return r;
}

void Reporter::Count(const std::string& counter, double n) {
  std::lock_guard<std::mutex> l(mu_);
  totals_[counter] += n;
}

void Reporter::SetBudget(const TimeBudget& budget) {
  std::lock_guard<std::mutex> l(mu_);
  for (const auto& ph : budget.phases()) totals_["t_" + ph.name + "_s"] = ph.seconds;
}

void Reporter::Set(const std::string& gauge, double value) {
  std::lock_guard<std::mutex> l(mu_);
  gauges_[gauge] = value;
}

void Reporter::SetOwner(const std::string& owner) {
  std::lock_guard<std::mutex> l(mu_);
  owner_ = owner;
}

Status Reporter::Report(msg::HealthState state, const std::string& message) {
  msg::Throughput t;
  msg::Health h;
  {
    std::lock_guard<std::mutex> l(mu_);
    const double now = clock_->NowSeconds();
    const double dt = std::max(1e-6, now - last_s_);
    timespec cpu{};
    if (clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &cpu) == 0) totals_["cpu_s"] = static_cast<double>(cpu.tv_sec) + 1e-9 * static_cast<double>(cpu.tv_nsec);
    t.role(role_);
    t.id(id_);
    t.host(host_);
    t.pid(pid_);
    t.seq(++seq_);
    t.uptime_s(now - start_s_);
    for (const auto& [name, total] : totals_) {
      msg::Metric rate, tot;
      rate.name(name + "_per_s");
      rate.value((total - at_last_[name]) / dt);
      tot.name(name + "_total");
      tot.value(total);
      t.metrics().push_back(rate);
      t.metrics().push_back(tot);
      at_last_[name] = total;
    }
    for (const auto& [name, v] : gauges_) {
      msg::Metric g;
      g.name(name);
      g.value(v);
      t.metrics().push_back(g);
    }
    last_s_ = now;
    h.role(role_);
    h.id(id_);
    h.host(host_);
    h.pid(pid_);
    h.state(state);
    h.message(message);
    h.owner(owner_);
    h.unix_ns(clock_->UnixNanos());
  }
  // Stats are best kept fresh, never worth blocking the service: short deadline.
  RDAR_RETURN_IF_ERROR(tput_->Write(t, 0.2));
  return health_->Write(h, 0.2);
}

Status Reporter::MaybeReport(double period_s, msg::HealthState state, const std::string& message) {
  if (clock_->NowSeconds() - last_s_ < period_s) return Status::Ok();
  return Report(state, message);
}

}  // namespace rdar::service
