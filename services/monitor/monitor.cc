// monitor: subscribes to the experiment's Throughput, Health and EvalReport topics and shows a
// live table (in place on a terminal), optionally writing JSON lines, CSV and learning curves, and
// serving every process's counters to Prometheus (monitor.metrics_port).
#include <cstdio>

#include <unistd.h>

#include "common/core/clock.h"
#include "common/core/log.h"
#include "common/service/service.h"
#include "common/transport/dds.h"
#include "idl/rdarPubSubTypes.h"
#include "services/monitor/metrics_http.h"
#include "services/monitor/monitor_state.h"

namespace rdar::monitor {
namespace {

class MonitorService final : public service::Service {
 public:
  static Result<std::unique_ptr<service::Service>> Build(service::ServiceContext& ctx, const MonitorOptions& overrides,
                                                         bool have_overrides) {
    MonitorOptions opt;
    RDAR_RETURN_IF_ERROR(LoadAndValidate(*ctx.section, &opt));
    if (have_overrides) {
      if (overrides.duration_s > 0) opt.duration_s = overrides.duration_s;
      if (!overrides.jsonl_path.empty()) opt.jsonl_path = overrides.jsonl_path;
      if (!overrides.plot_path.empty()) opt.plot_path = overrides.plot_path;
      if (!overrides.csv_path.empty()) opt.csv_path = overrides.csv_path;
      if (overrides.metrics_port > 0) opt.metrics_port = overrides.metrics_port;
      if (overrides.metrics_bind != "127.0.0.1") opt.metrics_bind = overrides.metrics_bind;
      RDAR_RETURN_IF_ERROR(opt.Validate());
    }
    auto svc = std::unique_ptr<MonitorService>(new MonitorService(opt));
    RDAR_RETURN_IF_ERROR(svc->state_.OpenSinks());
    if (opt.metrics_port > 0) {
      RDAR_ASSIGN_OR_RETURN(svc->metrics_, MetricsHttpServer::Start(opt.metrics_bind, opt.metrics_port));
      log::Info("Prometheus metrics on http://{}:{}/metrics", opt.metrics_bind, opt.metrics_port);
    }
    RDAR_ASSIGN_OR_RETURN(svc->participant_, transport::Participant::Create(ctx.experiment, ctx.name()));
    using transport::profiles::kStatsReader;
    RDAR_ASSIGN_OR_RETURN(svc->tput_, svc->participant_->MakeReader<msg::ThroughputPubSubType>(transport::topics::kThroughput, kStatsReader));
    RDAR_ASSIGN_OR_RETURN(svc->health_, svc->participant_->MakeReader<msg::HealthPubSubType>(transport::topics::kHealth, kStatsReader));
    RDAR_ASSIGN_OR_RETURN(svc->eval_, svc->participant_->MakeReader<msg::EvalReportPubSubType>(transport::topics::kEvalReport, kStatsReader));
    svc->prefix_ = ctx.experiment.topic_prefix;
    return std::unique_ptr<service::Service>(std::move(svc));
  }

  Status Run(const service::StopFlag& stop) override {
    const Clock& clock = SystemClock::Get();
    const double start = clock.NowSeconds();
    double next_render = start, next_plot = start + opt_.plot_period_s, next_metrics = start;
    const bool tty = isatty(STDOUT_FILENO) && opt_.clear_screen;
    msg::Throughput t;
    msg::Health h;
    msg::EvalReport e;
    while (!stop.requested()) {
      tput_->Wait(0.05);
      const double now = clock.NowSeconds() - start;
      while (tput_->Take(&t)) {
        ProcessReport r{t.role(), t.id(), t.host(), t.pid(), t.uptime_s(), {}};
        for (const auto& m : t.metrics()) r.metrics[m.name()] = m.value();
        state_.Ingest(r, now);
      }
      while (health_->Take(&h)) {
        state_.Ingest(HealthReport{h.role(), h.id(), h.host(), h.message(), h.owner(), h.pid(), static_cast<int>(h.state())}, now);
      }
      while (eval_->Take(&e)) {
        EvalSummary s{e.evaluator_id(), e.method(), e.policy_version(), e.k(), e.episodes(), {}};
        for (const auto& m : e.metrics()) s.metrics[m.name()] = EvalMetric{m.value(), m.ci_low(), m.ci_high(), m.count()};
        state_.Ingest(s, now);
      }
      if (metrics_ && clock.NowSeconds() >= next_metrics) {
        next_metrics = clock.NowSeconds() + opt_.metrics_period_s;
        metrics_->Publish(state_.RenderPrometheus(now));
      }
      if (clock.NowSeconds() >= next_render) {
        next_render += opt_.refresh_s;
        const std::string table = state_.Render(now);
        if (tty) std::fputs("\033[H\033[2J", stdout);
        std::printf("RDAR monitor — experiment '%s' — %.0f s%s\n%s%s", prefix_.c_str(), now, tty ? "" : "", table.c_str(),
                    tty ? "" : "\n");
        std::fflush(stdout);
      }
      if (!opt_.plot_path.empty() && clock.NowSeconds() >= next_plot) {
        next_plot += opt_.plot_period_s;
        Status p = state_.WriteCurves(opt_.plot_path);
        if (!p.ok() && !p.IsUnavailable()) log::Warn("{}", p.ToString());
      }
      if (opt_.duration_s > 0 && clock.NowSeconds() - start >= opt_.duration_s) break;
    }
    if (!opt_.plot_path.empty()) {
      Status p = state_.WriteCurves(opt_.plot_path);
      if (!p.ok() && !p.IsUnavailable()) log::Warn("{}", p.ToString());
    }
    return Status::Ok();
  }

 private:
  explicit MonitorService(MonitorOptions opt) : opt_(opt), state_(opt) {}
  MonitorOptions opt_;
  MonitorState state_;
  std::string prefix_;
  std::unique_ptr<MetricsHttpServer> metrics_;
  std::unique_ptr<transport::Participant> participant_;
  std::unique_ptr<transport::Reader<msg::ThroughputPubSubType>> tput_;
  std::unique_ptr<transport::Reader<msg::HealthPubSubType>> health_;
  std::unique_ptr<transport::Reader<msg::EvalReportPubSubType>> eval_;
};

}  // namespace
}  // namespace rdar::monitor

int main(int argc, char** argv) {
  rdar::monitor::MonitorOptions over;
  return rdar::service::ServiceMain(
      argc, argv,
      {"monitor",
       "RDAR monitor: live table of every process's throughput, health, weight version and loss terms, and the "
       "last evaluation; optionally JSON lines, CSV and learning curves (PNG).",
       [&over](CLI::App& app) {
         app.add_option("--duration-s", over.duration_s, "stop after this many seconds (default: until Ctrl-C)");
         app.add_option("--jsonl", over.jsonl_path, "append every report as a JSON line to this file");
         app.add_option("--csv", over.csv_path, "append metric rows to this CSV file");
         app.add_option("--plot", over.plot_path, "redraw learning curves to this PNG");
         app.add_option("--metrics-port", over.metrics_port,
                        "serve Prometheus metrics on http://<metrics_bind>:PORT/metrics (config: monitor.metrics_port)");
         app.add_option("--metrics-bind", over.metrics_bind,
                        "address of the metrics endpoint (default 127.0.0.1; config: monitor.metrics_bind)");
       },
       [&over](rdar::service::ServiceContext& ctx) { return rdar::monitor::MonitorService::Build(ctx, over, true); }});
}
