// The monitor's core, without DDS: the latest Throughput/Health of every process (by role and
// id), the last EvalReport of every (method, k), and metric histories for learning curves.
// Renders the live table, marks processes that stopped reporting, writes JSON/CSV lines and
// curves as PNG. Not thread-safe: one thread ingests and renders.
//
// Metric names the table knows (others are listed in the detail column):
//   counters (published as <name>_per_s and <name>_total by service::Reporter):
//     env_steps, episodes, trajectories, bytes_out, bytes_in, updates, samples, snapshots_out
//   gauges: version, policy_lag, queue_depth, loss_total, loss_policy, loss_critic,
//     loss_entropy, loss_smooth, workers
//   refusals: counters "refused" and "refused_<reason>" (bad samples refused by a process, by
//     reason) are summed up in the detail column: "refused 12 (owned 10, bad_command 2)"
#pragma once

#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"

namespace rdar::monitor {

struct MonitorOptions {
  double refresh_s = 1.0;        // table refresh period, s (0.1..60)
  double stale_after_s = 5.0;    // a process silent this long is marked STALE, s (0.5..3600)
  std::string jsonl_path;        // "" = none; else every report appended as one JSON line
  std::string csv_path;          // "" = none; else "time_s,role,id,metric,value" rows
  std::string plot_path;         // "" = none; else learning curves redrawn as PNG
  double plot_period_s = 10.0;   // s between PNG redraws (1..3600)
  double duration_s = 0;         // 0 = until SIGINT/SIGTERM; else stop after this long, s
  int metrics_port = 0;          // 0 = off; else serve Prometheus text on http://<metrics_bind>:<port>/metrics (1..65535)
  std::string metrics_bind = "127.0.0.1";  // address the metrics endpoint binds to (an IPv4 literal)
  double metrics_period_s = 0.5; // s between refreshes of the served metrics (0.05..60)
  bool clear_screen = true;      // redraw in place (ANSI) when stdout is a terminal

  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

struct ProcessReport {
  std::string role, id, host;
  long pid = 0;
  double uptime_s = 0;
  std::map<std::string, double> metrics;
};

struct HealthReport {
  std::string role, id, host, message, owner;
  long pid = 0;
  int state = 0;  // 0 starting, 1 ok, 2 degraded, 3 stopping
};

struct EvalMetric {
  double value = 0, low = 0, high = 0;
  unsigned long count = 0;
};

struct EvalSummary {
  std::string evaluator_id, method;
  unsigned long long version = 0;
  long k = 0;
  unsigned long episodes = 0;
  std::map<std::string, EvalMetric> metrics;
};

class MonitorState {
 public:
  explicit MonitorState(MonitorOptions options) : options_(std::move(options)) {}
  ~MonitorState();

  // `now_s` is the monitor's clock (seconds); reports are stamped with it.
  void Ingest(const ProcessReport& r, double now_s);
  void Ingest(const HealthReport& h, double now_s);
  void Ingest(const EvalSummary& e, double now_s);

  // The live table as text (no ANSI codes).
  std::string Render(double now_s) const;
  // The latest reports in the Prometheus text exposition format (0.0.4): every process's
  // "<name>_total" counters as counters and its gauges, plus process_uptime_seconds,
  // report_age_seconds, process_stale and health_state, all labelled role/id/host; the latest
  // EvalReport metrics as eval_<metric>{evaluator,method,k}. Rates ("_per_s") are left to
  // Prometheus (rate()). A gauge named "*_total" (loss_total) is exported without the suffix.
  std::string RenderPrometheus(double now_s) const;
  // Processes silent for longer than stale_after_s.
  std::vector<std::string> StaleProcesses(double now_s) const;
  // Number of distinct processes ever seen, optionally of one role.
  int ProcessCount(const std::string& role = "") const;
  // Latest value of a metric of role/id, or NaN.
  double Metric(const std::string& role, const std::string& id, const std::string& name) const;
  const std::map<std::string, EvalSummary>& evals() const { return evals_; }

  // Learning curves (learner loss terms and version, env steps/s per actor, eval metrics per
  // policy version) to a PNG.
  Status WriteCurves(const std::string& path) const;
  // Points held for the curves, over all series. Only the plotted metrics are kept, each series
  // at most kMaxCurvePoints (when full, every other point is dropped: the whole run stays drawn
  // at half the resolution), so memory stays flat however long the run.
  static constexpr size_t kMaxCurvePoints = 4096;
  size_t CurvePoints() const;
  // Opens the JSONL/CSV sinks of the options (IoError naming the path when it cannot).
  Status OpenSinks();

 private:
  struct Row {
    ProcessReport last;
    HealthReport health;
    bool has_health = false;
    double last_seen_s = 0;
  };
  void Record(const std::string& key, const std::string& metric, double t, double v);

  MonitorOptions options_;
  std::map<std::string, Row> rows_;  // "role/id"
  std::map<std::string, EvalSummary> evals_;  // "method/k"
  std::map<std::string, std::vector<std::pair<double, double>>> history_;  // "role/id|metric"
  std::map<std::string, std::vector<std::pair<double, double>>> eval_history_;  // "method k|metric" by version
  std::FILE* jsonl_ = nullptr;
  std::FILE* csv_ = nullptr;
};

}  // namespace rdar::monitor
