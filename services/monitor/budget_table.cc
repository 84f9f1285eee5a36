#include "services/monitor/budget_table.h"

#include <algorithm>
#include <fstream>
#include <map>

#include <fmt/format.h>

#include "common/core/json.h"

namespace rdar::monitor {
namespace {

// First and last throughput report of one process inside the window.
struct ProcessWindow {
  std::string role;
  double t_first = 0, t_last = 0, up_first = 0, up_last = 0;
  std::map<std::string, double> first, last;  // "<counter>_total" → value
  int reports = 0;
};

// Phases timed inside another phase of the same process (the simulator's inside the worker's
// calls into it): shown under their parent, not added to it.
const std::map<std::string, std::string>& Parents() {
  static const std::map<std::string, std::string> m = {
      {"ego_move", "sim_step"}, {"sumo_step", "sim_step"}, {"read_world", "sim_step"}, {"events", "sim_step"},
      {"load", "sim_reset"}, {"load_state", "sim_reset"}, {"warmup_steps", "sim_reset"}, {"save_state", "sim_reset"},
      {"insert_ego", "sim_reset"}};
  return m;
}

bool IsBudgetCounter(const std::string& name) {
  return (name.rfind("t_", 0) == 0 && name.size() > 10 && name.compare(name.size() - 8, 8, "_s_total") == 0) ||
         name == "cpu_s_total" || name == "env_steps_total" || name == "samples_total";
}

}  // namespace

Result<Budget> ComputeBudget(const std::string& jsonl_path, double t0_s, double t1_s) {
  std::ifstream in(jsonl_path);
  if (!in) return Status::NotFound(fmt::format("monitor JSON lines '{}' cannot be read", jsonl_path));
  std::map<std::string, ProcessWindow> procs;  // role/id/pid
  std::string line;
  while (std::getline(in, line)) {
    const Json j = ParseJson(line);
    if (j.is_discarded() || !j.is_object() || j.value("type", "") != "throughput") continue;
    const double t = j.value("time_s", -1.0);
    if (t < t0_s || (t1_s >= 0 && t > t1_s)) continue;
    auto ms = j.find("metrics");
    if (ms == j.end() || !ms->is_object()) continue;
    const std::string key = j.value("role", "") + "/" + j.value("id", "") + "/" + std::to_string(j.value("pid", 0L));
    ProcessWindow& p = procs[key];
    std::map<std::string, double> values;
    for (auto it = ms->begin(); it != ms->end(); ++it)
      if (it->is_number() && IsBudgetCounter(it.key())) values[it.key()] = it->get<double>();
    if (p.reports == 0) {
      p.role = j.value("role", "");
      p.t_first = t;
      p.up_first = j.value("uptime_s", 0.0);
      p.first = values;
    }
    p.t_last = t;
    p.up_last = j.value("uptime_s", 0.0);
    p.last = std::move(values);
    ++p.reports;
  }
  Budget b;
  std::map<std::string, std::map<std::string, double>> by_role;  // role → phase → seconds
  std::map<std::string, double> role_wall;
  double t_min = 1e300, t_max = -1e300;
  for (const auto& [key, p] : procs) {
    if (p.reports < 2) continue;
    ++b.processes;
    t_min = std::min(t_min, p.t_first);
    t_max = std::max(t_max, p.t_last);
    role_wall[p.role] += std::max(0.0, p.up_last - p.up_first);
    for (const auto& [name, v] : p.last) {
      const auto f = p.first.find(name);
      const double d = v - (f == p.first.end() ? 0.0 : f->second);
      if (name == "env_steps_total") {
        if (p.role == "actor") b.env_steps += d;
      } else if (name == "samples_total") {
        if (p.role == "learner") b.samples += d;
      } else if (name == "cpu_s_total") {
        by_role[p.role]["cpu"] += d;
      } else {
        by_role[p.role][name.substr(2, name.size() - 10)] += d;  // t_<phase>_s_total
      }
    }
  }
  if (b.processes == 0) return Status::Unavailable(fmt::format("'{}': no process reported twice in the window", jsonl_path));
  if (b.env_steps <= 0) return Status::Unavailable(fmt::format("'{}': the actors answered no env steps in the window", jsonl_path));
  b.window_s = t_max - t_min;
  for (const auto& role_phases : by_role) {
    const std::string& role = role_phases.first;
    const std::map<std::string, double>& phases = role_phases.second;  // (a named reference: lambdas below capture it)
    // Top-level phases largest first, each followed by its sub-phases (largest first); CPU last.
    auto parent_of = [&phases](const std::string& ph) {
      const auto it = Parents().find(ph);
      return it != Parents().end() && phases.count(it->second) ? it->second : std::string();
    };
    std::vector<std::pair<std::string, double>> sorted(phases.begin(), phases.end());
    std::sort(sorted.begin(), sorted.end(), [&](const auto& a, const auto& c) {
      if ((a.first == "cpu") != (c.first == "cpu")) return c.first == "cpu";
      const std::string pa = parent_of(a.first), pc = parent_of(c.first);
      const std::string ta = pa.empty() ? a.first : pa, tc = pc.empty() ? c.first : pc;
      if (ta != tc) return phases.at(ta) > phases.at(tc);
      if (pa.empty() != pc.empty()) return pa.empty();
      return a.second > c.second;
    });
    const double wall = role_wall[role];
    for (const auto& [phase, sec] : sorted) {
      BudgetRow r;
      r.role = role;
      r.phase = parent_of(phase).empty() ? phase : parent_of(phase) + " › " + phase;
      r.seconds = sec;
      r.ms_per_env_step = 1e3 * sec / b.env_steps;
      r.share = wall > 0 ? sec / wall : 0;
      b.rows.push_back(r);
    }
  }
  return b;
}

std::string FormatBudget(const Budget& b) {
  std::string s = fmt::format(
      "{:.0f} env steps in {:.1f} s ({:.1f}/s) from {} processes; learner samples {:.0f} ({:.1f}/s)\n\n"
      "| role | phase | ms per env step | share of the role's wall time |\n|---|---|---|---|\n",
      b.env_steps, b.window_s, b.env_steps_per_s(), b.processes, b.samples, b.window_s > 0 ? b.samples / b.window_s : 0.0);
  for (const BudgetRow& r : b.rows)
    s += fmt::format("| {} | {} | {:.2f} | {:.1f} % |\n", r.role, r.phase == "cpu" ? "**CPU (process)**" : r.phase,
                     r.ms_per_env_step, 100 * r.share);
  return s;
}

}  // namespace rdar::monitor
