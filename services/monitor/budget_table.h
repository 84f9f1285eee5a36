// The per-env-step time budget of a deployed run, from the monitor's JSON lines (monitor
// --jsonl): every process reports its phases as counters "t_<phase>_s" and its CPU time as
// "cpu_s"; over a window of monitor time the budget is, per role and phase, the seconds spent
// (summed over the role's processes) divided by the env steps the actors answered in the window.
// Pure functions over files and values; thread-compatible.
#pragma once

#include <string>
#include <vector>

#include "common/core/status.h"

namespace rdar::monitor {

struct BudgetRow {
  std::string role;   // "sim_worker", "actor", "learner", ...
  std::string phase;  // "sumo_step", ... ; "cpu" = the processes' CPU time; "wall" = their uptime
  double seconds = 0;          // summed over the role's processes in the window
  double ms_per_env_step = 0;  // seconds / env steps × 1000
  double share = 0;            // of the role's wall time (processes × window), 0..1
};

struct Budget {
  double window_s = 0;     // monitor time covered
  double env_steps = 0;    // answered by the actors in the window
  double samples = 0;      // consumed by the learner in the window
  int processes = 0;       // that reported in the window
  std::vector<BudgetRow> rows;  // per role: phases (largest first), then "cpu"
  double env_steps_per_s() const { return window_s > 0 ? env_steps / window_s : 0; }
};

// The budget over monitor time [t0_s, t1_s] (t1_s < 0: to the last report). NotFound for a missing
// file, Unavailable when the window has fewer than two reports per process or no env steps.
Result<Budget> ComputeBudget(const std::string& jsonl_path, double t0_s = 0, double t1_s = -1);

// The budget as a Markdown table (role, phase, ms per env step, share of the role's wall time).
std::string FormatBudget(const Budget& b);

}  // namespace rdar::monitor
