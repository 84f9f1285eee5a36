// MonitorState::RenderPrometheus: the latest reports as Prometheus text exposition format 0.0.4.
#include <cmath>
#include <map>
#include <set>

#include <fmt/format.h>

#include "services/monitor/monitor_state.h"

namespace rdar::monitor {
namespace {

// A Prometheus metric name from one of ours: [a-zA-Z_:][a-zA-Z0-9_:]*, other characters → '_'.
std::string MetricName(const std::string& s) {
  std::string o;
  for (char c : s) o += (std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == ':') ? c : '_';
  if (o.empty() || std::isdigit(static_cast<unsigned char>(o[0]))) o = "_" + o;
  return o;
}

// A label value escaped as the format requires (backslash, double quote, newline).
std::string LabelValue(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '\\') o += "\\\\";
    else if (c == '"') o += "\\\"";
    else if (c == '\n') o += "\\n";
    else o += c;
  }
  return o;
}

std::string Number(double v) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "+Inf" : "-Inf";
  return fmt::format("{}", v);
}

struct Family {
  std::string type, help;
  std::vector<std::string> samples;  // "{labels} value"
};

}  // namespace

std::string MonitorState::RenderPrometheus(double now_s) const {
  std::map<std::string, Family> fam;
  auto add = [&fam](const std::string& name, const char* type, const std::string& help, const std::string& labels, double v) {
    auto& f = fam[name];
    if (f.type.empty()) {
      f.type = type;
      f.help = help;
    }
    f.samples.push_back("{" + labels + "} " + Number(v));
  };
  for (const auto& [key, row] : rows_) {
    const auto& r = row.last;
    const std::string labels = fmt::format("role=\"{}\",id=\"{}\",host=\"{}\"", LabelValue(r.role), LabelValue(r.id),
                                           LabelValue(row.has_health && !row.health.host.empty() ? row.health.host : r.host));
    std::set<std::string> counters;  // a counter is published as <base>_per_s and <base>_total
    for (const auto& [m, v] : r.metrics) {
      if (m.size() > 6 && m.compare(m.size() - 6, 6, "_per_s") == 0) counters.insert(m.substr(0, m.size() - 6));
    }
    for (const auto& [m, v] : r.metrics) {
      if (m.size() > 6 && m.compare(m.size() - 6, 6, "_per_s") == 0) continue;  // Prometheus derives rates: rate()
      const bool is_total = m.size() > 6 && m.compare(m.size() - 6, 6, "_total") == 0;
      if (is_total && counters.count(m.substr(0, m.size() - 6))) {
        add(MetricName(m), "counter", "RDAR counter '" + m.substr(0, m.size() - 6) + "' since the process started", labels, v);
      } else {
        // A gauge; one named *_total (the learner's loss_total) would read as a counter: drop the suffix.
        const std::string name = is_total ? m.substr(0, m.size() - 6) : m;
        add(MetricName(name), "gauge", "RDAR gauge '" + m + "' (latest report)", labels, v);
      }
    }
    add("process_uptime_seconds", "gauge", "Seconds since the process started (its latest Throughput report)", labels,
        r.uptime_s);
    add("report_age_seconds", "gauge", "Seconds since the monitor last heard from the process", labels,
        now_s - row.last_seen_s);
    add("process_stale", "gauge", "1 when the process has been silent for longer than monitor.stale_after_s", labels,
        now_s - row.last_seen_s > options_.stale_after_s ? 1 : 0);
    if (row.has_health) {
      add("health_state", "gauge", "Latest Health state: 0 starting, 1 ok, 2 degraded, 3 stopping", labels,
          row.health.state);
    }
  }
  for (const auto& [key, e] : evals_) {
    const std::string labels = fmt::format("evaluator=\"{}\",method=\"{}\",k=\"{}\"", LabelValue(e.evaluator_id),
                                           LabelValue(e.method), e.k);
    add("eval_policy_version", "gauge", "Policy version of the latest EvalReport", labels, static_cast<double>(e.version));
    add("eval_episodes", "gauge", "Episodes behind the latest EvalReport", labels, static_cast<double>(e.episodes));
    for (const auto& [m, v] : e.metrics) {
      add(MetricName("eval_" + m), "gauge", "Latest EvalReport metric '" + m + "'", labels, v.value);
    }
  }
  std::string out;
  for (const auto& [name, f] : fam) {
    out += "# HELP " + name + " " + f.help + "\n# TYPE " + name + " " + f.type + "\n";
    for (const auto& s : f.samples) out += name + s + "\n";
  }
  return out;
}

}  // namespace rdar::monitor
