// rdar_budget: the per-env-step time budget of a deployed run, from the monitor's JSON lines
// (`monitor --jsonl`, or <run_dir>/results/monitor.jsonl of deploy/run.sh): where each role's
// time went per env step, phase by phase, and each role's CPU time per env step.
#include <cstdio>

#include <CLI/CLI.hpp>

#include "services/monitor/budget_table.h"

int main(int argc, char** argv) {
  CLI::App app{"Per-env-step time budget of a deployed RDAR run, from the monitor's JSON lines (monitor --jsonl)"};
  std::string jsonl;
  double from = 0, to = -1;
  app.add_option("jsonl", jsonl, "the monitor's JSON lines file")->required();
  app.add_option("--from", from, "start of the window, monitor seconds (default 0: the first report)");
  app.add_option("--to", to, "end of the window, monitor seconds (default: the last report)");
  CLI11_PARSE(app, argc, argv);
  auto b = rdar::monitor::ComputeBudget(jsonl, from, to);
  if (!b.ok()) {
    std::fprintf(stderr, "rdar_budget: %s\n", b.status().ToString().c_str());
    return 1;
  }
  std::printf("%s", rdar::monitor::FormatBudget(*b).c_str());
  return 0;
}
