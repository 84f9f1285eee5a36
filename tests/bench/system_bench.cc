// System benchmark: env steps/s of the deployed system (param server, learner, one
// actor with M = 1, 2, 4 SUMO sim_workers, monitor; the learner trains throughout) against bare
// libsumo stepping of the same towns on the same cores, measured just before and just after each row
// (the ratio is against their mean); the
// policy-lag distribution seen by the learner (median, max); and the time from a snapshot's
// publication by the learner to its use in the actor and the evaluator (median, max).
// Configurations (--configs): A actors × M sim_workers each, evaluator on or off (default 1×2, 1×2 with
// the evaluator, 2×2); each row also prints the time budget per env step of every role (phases and
// CPU time, from the processes' own counters: services/monitor/budget_table.h).
// Usage: system_bench [seconds per configuration, default 60] [--configs 1x2 1x2e 2x2 1x2c 1x2r] [--per-seed-starts]
//        [--shared-memory]
#include <algorithm>
#include <cctype>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <map>
#include <thread>

#include <libsumo/libsumo.h>

#include "common/core/json.h"

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "common/sim/scenario_gen.h"
#include "common/sim/sumo_simulator.h"
#include "services/monitor/budget_table.h"
#include "common/testing/testing.h"

using namespace rdar;

namespace {

struct Series {
  std::vector<double> v;
  double Median() const {
    if (v.empty()) return 0;
    auto c = v;
    std::sort(c.begin(), c.end());
    return c[c.size() / 2];
  }
  double Max() const { return v.empty() ? 0 : *std::max_element(v.begin(), v.end()); }
};

// Calls f(line) for each throughput line of processes of `role` in the monitor's JSON lines.
template <typename F>
void ForThroughput(const std::string& jsonl, const std::string& role, F f) {
  std::ifstream in(jsonl);
  std::string line;
  while (std::getline(in, line)) {
    const Json j = ParseJson(line);
    if (j.is_discarded() || !j.is_object() || j.value("type", "") != "throughput" || j.value("role", "") != role) continue;
    f(j);
  }
}
// Metric `m` of a throughput line, or none.
bool MetricOf(const Json& j, const std::string& m, double* v) {
  auto ms = j.find("metrics");
  if (ms == j.end() || !ms->is_object()) return false;
  auto x = ms->find(m);
  if (x == ms->end() || !x->is_number()) return false;
  *v = x->get<double>();
  return true;
}

// Values of metric m for processes of `role` over monitor time [t0, t1].
Series Collect(const std::string& jsonl, const std::string& role, const std::string& m, double t0, double t1) {
  Series s;
  ForThroughput(jsonl, role, [&](const Json& j) {
    const double t = j.value("time_s", -1.0);
    double v = 0;
    if (t >= t0 && t <= t1 && MetricOf(j, m, &v)) s.v.push_back(v);
  });
  return s;
}

// Total of counter m (from <m>_total) summed over processes of `role`, at the last report <= t.
double TotalAt(const std::string& jsonl, const std::string& role, const std::string& m, double t) {
  std::map<std::string, double> last;
  ForThroughput(jsonl, role, [&](const Json& j) {
    double v = 0;
    if (j.value("time_s", 1e300) <= t && MetricOf(j, m + "_total", &v)) last[j.value("id", "")] = v;
  });
  double s = 0;
  for (auto& [k, v] : last) s += v;
  return s;
}

double BareSumoStepsPerSecond(const std::vector<std::string>& cfgs, int steps) {
  double total_s = 0;
  int total = 0;
  for (const auto& cfg : cfgs) {
    libsumo::Simulation::load({"-c", cfg, "--step-length", "0.2", "--no-warnings", "--no-step-log", "--begin", "0"});
    for (int i = 0; i < 300; ++i) libsumo::Simulation::step();  // warm-up (60 s): traffic present
    const auto a = std::chrono::steady_clock::now();
    for (int i = 0; i < steps; ++i) libsumo::Simulation::step();
    total_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - a).count();
    total += steps;
  }
  libsumo::Simulation::close();
  return total / total_s;
}

// One measured configuration: actors × sim_workers per actor, evaluator on or off.
struct Config {
  int actors = 1, workers = 2;
  bool evaluator = false;
  bool sumo_collision_check = false;  // the sim_workers' SUMO also runs its own collision check (as before 2026-12-22)
  bool pinned = false;                // each sim_worker's simulator thread on its own CPU (sim_worker --cpu i)
  bool go_on = false;                 // sim_worker.continue_episodes 4: training episodes go on in the previous one's traffic
  std::string Name() const {
    return fmt::format("{}×{}{}{}{}{}", actors, workers, evaluator ? " +eval" : "", sumo_collision_check ? " +SUMO collision check" : "",
                       pinned ? " pinned" : "", go_on ? " +continued starts" : "");
  }
};

Config ParseConfig(const std::string& s) {
  Config c;
  const auto x = s.find('x');
  c.actors = std::atoi(s.substr(0, x).c_str());
  c.workers = x == std::string::npos ? 2 : std::atoi(s.substr(x + 1).c_str());
  std::string flags = x == std::string::npos ? "" : s.substr(x + 1);
  while (!flags.empty() && std::isdigit(static_cast<unsigned char>(flags.front()))) flags.erase(0, 1);
  c.evaluator = flags.find('e') != std::string::npos;
  c.sumo_collision_check = flags.find('c') != std::string::npos;
  c.pinned = flags.find('p') != std::string::npos;
  c.go_on = flags.find('r') != std::string::npos;
  if (c.actors < 1 || c.workers < 1 || flags.find_first_not_of("ecpr") != std::string::npos) {
    std::fprintf(stderr, "bad configuration '%s': expected AxM plus flags e (evaluator on), c (SUMO's own collision check), p (sim_workers pinned: --cpu) and r (sim_worker.continue_episodes 4), e.g. 1x2, 1x2e, 2x2, 1x2c, 1x2p, 1x2r\n", s.c_str());
    std::exit(2);
  }
  return c;
}

}  // namespace

int main(int argc, char** argv) {
  (void)rdar::sim::SettleSumoHome();  // before any thread (sumo_home.h): unset SUMO_HOME → /usr/share/sumo; neither → Create says so
  CLI::App app{"system_bench: env steps/s of the deployed system (learner training) against bare SUMO stepping of the same towns, "
               "measured in one run, with the per-env-step time budget of every role"};
  double secs = 60;
  std::vector<std::string> configs = {"1x2", "1x2e", "2x2"};
  bool per_seed = false;
  app.add_option("seconds", secs, "measured seconds per configuration (after a warm-up)");
  app.add_option("--configs", configs,
                 "configurations AxM[e][c][p][r]: A actors with M sim_workers each, e = evaluator on, c = SUMO's own collision check on "
                 "(sumo.sumo_collision_check, the setting before 2026-12-22), p = sim_workers pinned, r = sim_worker.continue_episodes 4 "
                 "(training episodes go on in the previous one's traffic)");
  app.add_flag("--per-seed-starts", per_seed, "per-seed warm-up states instead of starts on the warm-up checkpoints");
  bool shared_memory = false;
  app.add_flag("--shared-memory", shared_memory, "experiment.shared_memory: true (Fast DDS SHM next to UDP; off by default)");
  CLI11_PARSE(app, argc, argv);
  const std::string dir = testing::MakeTempDir("sysbench");
  std::printf("system_bench: towns into %s ...\n", dir.c_str());
  std::fflush(stdout);
  sim::TownOptions town;
  sim::ScenarioSets sets;
  for (int i = 0; i < 2; ++i) {
    auto t = sim::GenerateTown(town, 900 + i, dir + "/town" + std::to_string(i));
    if (!t.ok()) {
      std::fprintf(stderr, "%s\n", t.status().ToString().c_str());
      return 1;
    }
    sets.train.push_back(t->dir);
    sets.eval.emplace_back(t->dir, 1);
  }
  if (!sim::WriteScenarioSets(sets, dir + "/sets.yaml").ok()) return 1;
  std::vector<std::string> cfgs;
  for (auto& d : sets.train) cfgs.push_back(d + "/scenario.sumocfg");
  // One state cache for every configuration, filled before the first: a training run lasts hours,
  // its warm-up checkpoints are computed in its first minutes.
  const std::string cache = dir + "/state_cache";
  auto sumo_yaml = [&](bool collision_check) {
    return fmt::format("sumo: {{state_cache_dir: {}, warmup_checkpoint_s: 10, warmup_chains: 4, start_on_checkpoints: {}, sumo_collision_check: {}}}\n",
                       cache, per_seed ? "false" : "true", collision_check ? "true" : "false");
  };
  {
    sim::SimOptions so;
    so.warmup_s = 60;
    so.start_jitter_s = 20;
    sim::SumoOptions su;
    su.state_cache_dir = cache;
    su.warmup_checkpoint_s = 10;
    su.warmup_chains = 4;
    su.start_on_checkpoints = !per_seed;
    auto sim = sim::SumoSimulator::Create(so, su);
    if (!sim.ok()) return 1;
    std::printf("system_bench: filling the warm-up checkpoints ...\n");
    std::fflush(stdout);
    for (const auto& d : sets.train)
      for (uint64_t seed = 0; seed < (per_seed ? 0u : 24u); ++seed) (void)(*sim)->Reset({d, seed});
  }

  struct Row {
    Config c;
    double steps_per_s, lag_med, lag_max, actor_ms_med, actor_ms_max, eval_ms_med, eval_ms_max, samples_per_s;
    // Bare SUMO measured just before and just after the row: on a shared host whose speed changes,
    // the row is compared with the mean of the two, and their ratio shows how far the host moved.
    double bare_before = 0, bare_after = 0;
    std::string budget;
  };
  std::vector<Row> rows;
  for (const std::string& spec : configs) {
    const Config c = ParseConfig(spec);
    const double bare_before = BareSumoStepsPerSecond(cfgs, 300);
    auto ex = testing::LoopbackExperiment("sysbench" + std::to_string(rows.size()));
    const std::string cfg = ex.run_dir + "/exp.yaml", jsonl = ex.run_dir + "/monitor.jsonl";
    testing::WriteFile(cfg, "experiment:\n  domain_id: " + std::to_string(ex.domain_id) + "\n  topic_prefix: " + ex.topic_prefix +
                                "\n  run_dir: " + ex.run_dir + (shared_memory ? "\n  shared_memory: true" : "") +
                                "\nrdar:\n  unroll_length: 16\n  sampling: {k_min: 2, k_max: 12}\n"
                                "  model: {arch: full_scene, d_model: 32, heads: 4, mlp_hidden: 64, head_hidden: 32}\n"
                                "learner: {batch_size: 4, learning_rate: 3.0e-4, publish_every: 1, report_period_s: 0.5}\n"
                                "actor: {max_workers: " + std::to_string(c.workers) + ", report_period_s: 0.5}\n"
                                "sim_worker: {scenarios: " + dir + "/sets.yaml, report_period_s: 0.5" + (c.go_on ? ", continue_episodes: 4" : "") + "}\n"
                                "sim: {backend: sumo, warmup_s: 60, start_jitter_s: 20}\n" +
                                sumo_yaml(c.sumo_collision_check) +
                                "evaluator: {scenario_sets: " + dir + "/sets.yaml, episodes: 2, k: [6], report_period_s: 0.5}\n");
    std::vector<testing::ChildProcess> procs;
    auto start = [&](const std::string& role, const std::string& id, std::vector<std::string> extra = {}) {
      std::vector<std::string> argv = {testing::BinaryPath(role), "--config=" + cfg, "--id=" + id};
      argv.insert(argv.end(), extra.begin(), extra.end());
      procs.emplace_back(argv, ex.run_dir + "/" + role + "-" + id + ".log");
    };
    procs.emplace_back(std::vector<std::string>{testing::BinaryPath("monitor"), "--config=" + cfg, "--jsonl=" + jsonl},
                       ex.run_dir + "/monitor.log");
    start("param_server", "0");
    start("learner", "0");
    for (int a = 0; a < c.actors; ++a) {
      for (int w = 0; w < c.workers; ++w) {
        std::vector<std::string> extra;
        if (c.pinned) extra = {"--cpu=" + std::to_string(a * c.workers + w)};
        start("sim_worker", fmt::format("a{}w{}", a, w), extra);
      }
      start("actor", std::to_string(a));
    }
    if (c.evaluator) start("evaluator", "0");
    // Warm-up: until the actors have stepped for a while, then the measured window.
    const auto t_begin = std::chrono::steady_clock::now();
    double t0 = -1;
    while (std::chrono::steady_clock::now() - t_begin < std::chrono::seconds(180)) {
      std::this_thread::sleep_for(std::chrono::milliseconds(500));
      if (TotalAt(jsonl, "actor", "env_steps", 1e9) > 100 * c.actors) {
        t0 = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_begin).count();
        break;
      }
    }
    if (t0 < 0) {
      std::fprintf(stderr, "%s: the actors never stepped; see %s\n", c.Name().c_str(), ex.run_dir.c_str());
      return 1;
    }
    std::this_thread::sleep_for(std::chrono::duration<double>(secs));
    for (auto& p : procs) p.Stop(SIGTERM, 20);
    // Monitor time ≈ bench time since start (the monitor started first).
    const double t1 = t0 + secs;
    const double steps = TotalAt(jsonl, "actor", "env_steps", t1) - TotalAt(jsonl, "actor", "env_steps", t0);
    Row r;
    r.c = c;
    r.steps_per_s = steps / secs;
    r.bare_before = bare_before;
    r.bare_after = BareSumoStepsPerSecond(cfgs, 300);
    auto lag = Collect(jsonl, "learner", "policy_lag", t0, t1);
    auto lagmax = Collect(jsonl, "learner", "policy_lag_max", t0, t1);
    auto ad = Collect(jsonl, "actor", "weights_delay_ms", t0, t1);
    auto ed = Collect(jsonl, "evaluator", "weights_delay_ms", t0, t1);
    r.lag_med = lag.Median();
    r.lag_max = lagmax.Max();
    r.actor_ms_med = ad.Median();
    r.actor_ms_max = ad.Max();
    r.eval_ms_med = ed.Median();
    r.eval_ms_max = ed.Max();
    auto b = monitor::ComputeBudget(jsonl, t0, t1);
    r.samples_per_s = b.ok() ? b->samples / std::max(1e-9, b->window_s) : 0;
    r.budget = b.ok() ? monitor::FormatBudget(*b) : b.status().ToString() + "\n";
    rows.push_back(r);
    std::printf("%s: %.1f env steps/s over %.0f s\n", c.Name().c_str(), r.steps_per_s, secs);
    std::fflush(stdout);
  }
  std::printf("\nRDAR system benchmark (2 SUMO towns, learner training, %s starts; %.0f s per row; bare SUMO measured just before and "
              "just after each row, the row against their mean; after / before shows how far the host's speed moved meanwhile)\n\n",
              per_seed ? "per-seed" : "checkpoint", secs);
  std::printf("| actors × sim_workers | env steps/s (system) | bare SUMO steps/s (1 process) before / after | ratio | after / before | learner samples/s | policy lag median / max | snapshot→actor ms median / max | snapshot→evaluator ms median / max |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|\n");
  for (const auto& r : rows) {
    const double bare = 0.5 * (r.bare_before + r.bare_after);
    std::printf("| %s | %.1f | %.1f / %.1f | %.3f | %.2f | %.1f | %.1f / %.0f | %.1f / %.1f | %s |\n", r.c.Name().c_str(), r.steps_per_s,
                r.bare_before, r.bare_after, r.steps_per_s / bare, r.bare_after / r.bare_before, r.samples_per_s, r.lag_med, r.lag_max,
                r.actor_ms_med, r.actor_ms_max,
                r.c.evaluator ? fmt::format("{:.0f} / {:.0f}", r.eval_ms_med, r.eval_ms_max).c_str() : "-");
  }
  for (const auto& r : rows) std::printf("\n### Time budget, %s\n\n%s", r.c.Name().c_str(), r.budget.c_str());
  return 0;
}
