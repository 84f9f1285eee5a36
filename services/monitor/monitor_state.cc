#include "services/monitor/monitor_state.h"

#include <cmath>
#include <set>
#include <sstream>

#include <arpa/inet.h>

#include <fmt/format.h>

#include "common/core/json.h"
#include "common/plot/plot.h"

namespace rdar::monitor {

Status MonitorOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("refresh_s", &refresh_s));
  RDAR_RETURN_IF_ERROR(s.Read("stale_after_s", &stale_after_s));
  RDAR_RETURN_IF_ERROR(s.Read("jsonl_path", &jsonl_path));
  RDAR_RETURN_IF_ERROR(s.Read("csv_path", &csv_path));
  RDAR_RETURN_IF_ERROR(s.Read("plot_path", &plot_path));
  RDAR_RETURN_IF_ERROR(s.Read("plot_period_s", &plot_period_s));
  RDAR_RETURN_IF_ERROR(s.Read("duration_s", &duration_s));
  RDAR_RETURN_IF_ERROR(s.Read("clear_screen", &clear_screen));
  RDAR_RETURN_IF_ERROR(s.Read("metrics_port", &metrics_port));
  RDAR_RETURN_IF_ERROR(s.Read("metrics_bind", &metrics_bind));
  RDAR_RETURN_IF_ERROR(s.Read("metrics_period_s", &metrics_period_s));
  return Status::Ok();
}

Status MonitorOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("monitor.refresh_s", refresh_s, 0.1, 60));
  RDAR_RETURN_IF_ERROR(CheckRange("monitor.stale_after_s", stale_after_s, 0.5, 3600));
  RDAR_RETURN_IF_ERROR(CheckRange("monitor.plot_period_s", plot_period_s, 1, 3600));
  RDAR_RETURN_IF_ERROR(CheckRange("monitor.duration_s", duration_s, 0, 1e7));
  RDAR_RETURN_IF_ERROR(CheckRange("monitor.metrics_port", metrics_port, 0, 65535));
  RDAR_RETURN_IF_ERROR(CheckRange("monitor.metrics_period_s", metrics_period_s, 0.05, 60));
  in_addr addr{};
  if (inet_pton(AF_INET, metrics_bind.c_str(), &addr) != 1) {
    return Status::InvalidArgument(fmt::format("monitor.metrics_bind '{}': expected an IPv4 address such as 127.0.0.1", metrics_bind));
  }
  return Status::Ok();
}

MonitorState::~MonitorState() {
  if (jsonl_) std::fclose(jsonl_);
  if (csv_) std::fclose(csv_);
}

Status MonitorState::OpenSinks() {
  if (!options_.jsonl_path.empty()) {
    jsonl_ = std::fopen(options_.jsonl_path.c_str(), "a");
    if (!jsonl_) return Status::IoError(fmt::format("cannot open monitor.jsonl_path '{}'", options_.jsonl_path));
  }
  if (!options_.csv_path.empty()) {
    csv_ = std::fopen(options_.csv_path.c_str(), "a");
    if (!csv_) return Status::IoError(fmt::format("cannot open monitor.csv_path '{}'", options_.csv_path));
    if (std::ftell(csv_) == 0) std::fprintf(csv_, "time_s,role,id,metric,value\n");
  }
  return Status::Ok();
}

namespace {
std::string CsvNum(double v) { return std::isfinite(v) ? fmt::format("{}", v) : "null"; }
// Seconds rounded to the millisecond, as the lines have always shown them.
double Ms(double s) { return std::round(s * 1000.0) / 1000.0; }
void WriteLine(std::FILE* f, const Json& j) {
  // Non-finite numbers become null, as before.
  std::fprintf(f, "%s\n", JsonLine(j).c_str());
  std::fflush(f);
}
const char* StateName(int s) {
  switch (s) {
    case 0: return "STARTING";
    case 1: return "OK";
    case 2: return "DEGRADED";
    case 3: return "STOPPING";
  }
  return "?";
}
// The throughput metrics WriteCurves draws.
bool Plotted(const std::string& metric) {
  return metric.rfind("loss_", 0) == 0 || metric == "version" || metric == "env_steps_per_s";
}
// Appends (x, y); a full series first keeps every other point (its first point included).
void AppendBounded(std::vector<std::pair<double, double>>& h, double x, double y) {
  if (h.size() >= MonitorState::kMaxCurvePoints) {
    size_t w = 0;
    for (size_t r = 0; r < h.size(); r += 2) h[w++] = h[r];
    h.resize(w);
  }
  h.emplace_back(x, y);
}
}  // namespace

void MonitorState::Record(const std::string& key, const std::string& metric, double t, double v) {
  if (!Plotted(metric)) return;
  AppendBounded(history_[key + "|" + metric], t, v);
}

size_t MonitorState::CurvePoints() const {
  size_t n = 0;
  for (const auto& [k, h] : history_) n += h.size();
  for (const auto& [k, h] : eval_history_) n += h.size();
  return n;
}

void MonitorState::Ingest(const ProcessReport& r, double now_s) {
  const std::string key = r.role + "/" + r.id;
  auto& row = rows_[key];
  row.last = r;
  row.last_seen_s = now_s;
  for (const auto& [m, v] : r.metrics) {
    Record(key, m, now_s, v);
    if (csv_) std::fprintf(csv_, "%.3f,%s,%s,%s,%s\n", now_s, r.role.c_str(), r.id.c_str(), m.c_str(), CsvNum(v).c_str());
  }
  if (jsonl_) {
    Json j = {{"type", "throughput"}, {"time_s", Ms(now_s)}, {"role", r.role}, {"id", r.id},
                                {"host", r.host}, {"pid", r.pid}, {"uptime_s", Ms(r.uptime_s)}};
    Json& metrics = j["metrics"] = Json::object();
    for (const auto& [m, v] : r.metrics) metrics[m] = v;
    WriteLine(jsonl_, j);
  }
  if (csv_) std::fflush(csv_);
}

void MonitorState::Ingest(const HealthReport& h, double now_s) {
  const std::string key = h.role + "/" + h.id;
  auto& row = rows_[key];
  row.health = h;
  row.has_health = true;
  row.last_seen_s = now_s;
  if (row.last.role.empty()) {
    row.last.role = h.role;
    row.last.id = h.id;
    row.last.host = h.host;
    row.last.pid = h.pid;
  }
  if (jsonl_) {
    WriteLine(jsonl_, Json{{"type", "health"}, {"time_s", Ms(now_s)}, {"role", h.role}, {"id", h.id},
                                             {"state", StateName(h.state)}, {"message", h.message}, {"owner", h.owner}});
  }
}

void MonitorState::Ingest(const EvalSummary& e, double now_s) {
  evals_[e.method + "/" + std::to_string(e.k)] = e;
  for (const auto& [m, v] : e.metrics) {
    AppendBounded(eval_history_[e.method + " k=" + std::to_string(e.k) + "|" + m], static_cast<double>(e.version), v.value);
  }
  if (jsonl_) {
    Json j = {{"type", "eval"}, {"time_s", Ms(now_s)}, {"evaluator", e.evaluator_id}, {"version", e.version},
                                {"method", e.method}, {"k", e.k}, {"episodes", e.episodes}};
    Json& metrics = j["metrics"] = Json::object();
    for (const auto& [m, v] : e.metrics)
      metrics[m] = {{"value", v.value}, {"ci_low", v.low}, {"ci_high", v.high}, {"count", v.count}};
    WriteLine(jsonl_, j);
  }
}

double MonitorState::Metric(const std::string& role, const std::string& id, const std::string& name) const {
  auto it = rows_.find(role + "/" + id);
  if (it == rows_.end()) return std::nan("");
  auto m = it->second.last.metrics.find(name);
  return m == it->second.last.metrics.end() ? std::nan("") : m->second;
}

int MonitorState::ProcessCount(const std::string& role) const {
  int n = 0;
  for (const auto& [k, r] : rows_) n += role.empty() || r.last.role == role;
  return n;
}

std::vector<std::string> MonitorState::StaleProcesses(double now_s) const {
  std::vector<std::string> out;
  for (const auto& [k, r] : rows_) {
    if (now_s - r.last_seen_s > options_.stale_after_s) out.push_back(k);
  }
  return out;
}

std::string MonitorState::Render(double now_s) const {
  auto get = [](const Row& r, const char* name) {
    auto it = r.last.metrics.find(name);
    return it == r.last.metrics.end() ? std::nan("") : it->second;
  };
  auto cell = [](double v, const char* fmtspec = "{:.1f}") {
    return std::isfinite(v) ? fmt::format(fmt::runtime(fmtspec), v) : std::string("-");
  };
  std::ostringstream o;
  o << fmt::format("{:<18} {:<9} {:>5} {:>9} {:>8} {:>7} {:>8} {:>8} {:>9} {:>7} {:>5} {:>6}  {}\n", "PROCESS", "STATE",
                   "AGE", "steps/s", "eps/s", "traj/s", "MB/s", "upd/s", "samples/s", "version", "lag", "queue",
                   "detail");
  for (const auto& [key, r] : rows_) {
    const double age = now_s - r.last_seen_s;
    std::string state = r.has_health ? StateName(r.health.state) : "-";
    if (age > options_.stale_after_s) state = "STALE";
    const double mbs = (std::isfinite(get(r, "bytes_out_per_s")) ? get(r, "bytes_out_per_s") : 0) +
                       (std::isfinite(get(r, "bytes_in_per_s")) ? get(r, "bytes_in_per_s") : 0);
    std::string detail;
    const double lt = get(r, "loss_total");
    if (std::isfinite(lt)) {
      detail += fmt::format("loss {:.4g} (pol {:.3g} crit {:.3g} ent {:.3g} smo {:.3g}) ", lt, get(r, "loss_policy"),
                            get(r, "loss_critic"), get(r, "loss_entropy"), get(r, "loss_smooth"));
    }
    if (const double refused = get(r, "refused_total"); std::isfinite(refused) && refused > 0) {
      // Refused samples by reason (counters "refused_<reason>"): "refused 12 (owned 10, bad_command 2) ".
      std::string why;
      for (const auto& [name, v] : r.last.metrics) {
        if (name.rfind("refused_", 0) != 0 || name == "refused_total" || name.size() < 15 ||
            name.compare(name.size() - 6, 6, "_total") != 0 || v <= 0)
          continue;
        why += fmt::format("{}{} {:.0f}", why.empty() ? "" : ", ", name.substr(8, name.size() - 14), v);
      }
      detail += fmt::format("refused {:.0f} ({}) ", refused, why);
    }
    if (r.has_health && !r.health.owner.empty()) detail += "owner " + r.health.owner + " ";
    if (r.has_health && !r.health.message.empty()) detail += r.health.message;
    o << fmt::format("{:<18} {:<9} {:>5.1f} {:>9} {:>8} {:>7} {:>8} {:>8} {:>9} {:>7} {:>5} {:>6}  {}\n", key.substr(0, 18),
                     state, age, cell(get(r, "env_steps_per_s")), cell(get(r, "episodes_per_s"), "{:.2f}"),
                     cell(get(r, "trajectories_per_s")), cell(mbs / 1e6, "{:.2f}"), cell(get(r, "updates_per_s"), "{:.2f}"),
                     cell(get(r, "samples_per_s"), "{:.0f}"), cell(get(r, "version"), "{:.0f}"),
                     cell(get(r, "policy_lag"), "{:.1f}"), cell(get(r, "queue_depth"), "{:.0f}"), detail);
  }
  if (rows_.empty()) o << "(no process has reported yet)\n";
  if (!evals_.empty()) {
    o << "\nLAST EVALUATION (per method and k)\n";
    for (const auto& [key, e] : evals_) {
      o << fmt::format("{:<16} v{:<6} episodes {:<5}", key, e.version, e.episodes);
      for (const auto& [m, v] : e.metrics) o << fmt::format("  {} {:.3g} [{:.3g}, {:.3g}]", m, v.value, v.low, v.high);
      o << "\n";
    }
  }
  return o.str();
}

Status MonitorState::WriteCurves(const std::string& path) const {
  plot::Figure fig;
  fig.title = "RDAR learning curves";
  plot::Panel loss{"learner loss terms", "monitor time [s]", "value", {}, false};
  plot::Panel version{"policy version", "monitor time [s]", "version", {}, false};
  plot::Panel steps{"env steps/s", "monitor time [s]", "steps/s", {}, false};
  plot::Panel eval{"evaluation vs policy version", "version", "rate / ratio", {}, false};
  for (const auto& [key, h] : history_) {
    const auto bar = key.find('|');
    const std::string proc = key.substr(0, bar), metric = key.substr(bar + 1);
    plot::Series s{proc + " " + metric, {}, {}, {}, {}};
    for (const auto& [t, v] : h) {
      s.x.push_back(t);
      s.y.push_back(v);
    }
    if (metric.rfind("loss_", 0) == 0) loss.series.push_back(s);
    else if (metric == "version") version.series.push_back(s);
    else if (metric == "env_steps_per_s") steps.series.push_back(s);
  }
  for (const auto& [key, h] : eval_history_) {
    plot::Series s{key, {}, {}, {}, {}};
    s.name.replace(s.name.find('|'), 1, " ");
    for (const auto& [v, val] : h) {
      s.x.push_back(v);
      s.y.push_back(val);
    }
    eval.series.push_back(s);
  }
  for (auto* p : {&loss, &version, &steps, &eval}) {
    if (!p->series.empty()) fig.panels.push_back(*p);
  }
  if (fig.panels.empty()) return Status::Unavailable("no metrics received yet: nothing to plot");
  return plot::WritePng(fig, path);
}

}  // namespace rdar::monitor
