// The evaluation plan of the rdar_eval command: its options (methods × k values ×
// evaluation scenario seeds, report and picture settings), the deterministic job list derived from
// them (the log run of every scenario seed, then every method at every k, interleaved by seed so a
// partial run covers whole seeds), and the per-process executor that runs one job on a Simulator
// (building each scorer once), and the report folder. Processes and pipes are the command's
// business (worker_pool.h); this file has none of them, so tests run jobs in process.
// Thread-safety: EvalOptions and the job list are plain values; a JobExecutor is single-threaded.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "common/core/config.h"
#include "common/driving/driving_policy.h"
#include "common/eval/runner.h"
#include "common/eval/driving_factory.h"
#include "common/eval/scene_picture.h"
#include "common/eval/scorer.h"
#include "common/eval/scripted_policy.h"
#include "common/sim/sim_options.h"
#include "common/sim/simulator.h"

namespace rdar::eval {

// The episode frames of `pictures:` (one episode drawn step by step).
struct PictureJobOptions {
  std::string method;    // method label ("" = the first method that sweeps k, i.e. filters)
  int k = 10;
  int episode = 0;       // index into the evaluation scenario seeds
  int frames = 25;       // first this many steps are drawn
  int every = 1;         // draw every n-th step
  Status LoadFrom(ConfigSection& s);
};

struct EvalOptions {
  std::string out_dir = "eval_run";            // run folder: episodes.jsonl, report/
  int workers = 2;                             // worker processes (one simulator each)
  std::vector<int> ks = {1, 2, 4, 6, 8, 10, 15, 20};  // agents shown to π^D
  int table_k = 10;                            // k of Table 1
  std::string scenario_sets;                   // sets.yaml of rdar_scenarios (its eval list), or
  std::vector<std::string> scenarios;          // explicit scenarios (any SUMO scenario: .sumocfg, dir, net)…
  int seeds_per_scenario = 5;                  // …with this many episode seeds each…
  long long seed_base = 1000;                  // …seed_base, seed_base+1, …
  int max_episodes = -1;                       // use only the first n scenario seeds (-1: all)
  // The ks other than table_k run on the first curve_episodes scenario seeds only (-1: on all):
  // Table 1 on many episodes, the curves against k on a subset; Fig. 4 uses that subset for every k.
  int curve_episodes = -1;
  // Job order: true runs Table 1's jobs (k = table_k, no filter, the log) of every episode before
  // the other ks, so a run cut short has Table 1 on all its finished pairs; false runs each episode's
  // jobs together (episode-major). Jobs are keyed by name, so switching it keeps finished episodes.
  bool table_first = true;
  int episode_steps = -1;                      // override of sim.episode_steps (-1: keep)
  std::string action = "mode";                 // π^D action: "mode" | "sample"
  std::vector<int> complexity_ns = {8, 16, 32, 64, 96, 128};  // N of the complexity plot
  int complexity_reps = 5;                     // timed repetitions per point
  int retries = 1;                             // re-runs of a job whose worker died
  // SUMO warm-start states (SumoOptions::state_cache_dir) in <out_dir>/state_cache unless the
  // `sumo:` section names a folder: the warm-up of a scenario seed runs once for all methods and k.
  bool state_cache = true;
  PictureJobOptions pictures;
  std::vector<MethodOptions> methods;          // `methods:` list; default: the registry's in_default_plan kinds
  DrivingOptions driving;                      // `driving:` section
  sim::SimOptions sim;                         // `sim:` section (+ top-level `scene:`)
  YAML::Node sumo_node, fake_node;             // `sumo:` / `fake:` sections, read by the command

  // Reads the whole file: an `eval:` section, `methods:`, `driving:`, `sim:`, `scene:`, `sumo:`,
  // `fake:`; unknown keys are errors naming the key.
  static Result<EvalOptions> LoadFile(const std::string& path);
  Status Validate() const;
};

struct Job {
  enum Kind { kLog, kPolicy } kind = kPolicy;
  int method = -1;  // index into EvalOptions::methods (kPolicy)
  int k = kAllAgents;
  std::string scenario;
  uint64_t seed = 0;
  std::string Key(const EvalOptions& o) const;  // EpisodeRecord::Key of its result
};

// The scenario seeds of the options (sets file or explicit list), truncated to max_episodes.
Result<std::vector<std::pair<std::string, uint64_t>>> EvalEpisodes(const EvalOptions& o);
// The records of the curve subset (the first curve_episodes scenario seeds; all if -1).
Result<std::vector<EpisodeRecord>> CurveRecords(const EvalOptions& o, const std::vector<EpisodeRecord>& records);
// Every job, deterministic for given options.
Result<std::vector<Job>> BuildJobs(const EvalOptions& o);

// Checks, before any job runs, what every job needs: each distinct scenario of the plan (through
// `probe`, e.g. sim::ProbeSumoScenario for the SUMO backend; null = not checked), π^D's weights
// (the `driving:` section) and every method's scorer (weight file present and of the configured
// architecture). Returns the first failure as one line naming the scenario or method, its file
// and why — so a bad scenario or a missing weight file stops the command at once instead of
// failing every job.
using ScenarioProbe = std::function<Status(const std::string& scenario)>;
Status Preflight(const EvalOptions& o, const ScenarioProbe& probe);

// The simulator of one worker process: sim.backend with the `fake:` or `sumo:` section (SUMO's
// warm-start states in <out_dir>/state_cache when state_cache is set).
Result<std::unique_ptr<sim::Simulator>> MakeEvalSimulator(const EvalOptions& o);

// The labels of the paired comparison's references: the configured methods whose kind the method
// registry ranks as a reference, in the registry's rank order.
std::vector<std::string> PairedReferences(const EvalOptions& o);

// Writes <out_dir>/report from the records: Table 1 (table1.md, table1.csv; per scenario with the log run: table1_by_scenario.md), paired.csv,
// metrics_vs_k.csv/.png (a figure that cannot be drawn is a warning) and, when complexity_ns is
// set, complexity.csv/.png timing every method that sweeps k.
Status WriteReportFolder(const EvalOptions& o, const std::vector<EpisodeRecord>& records);

// Runs jobs in one process on one simulator; scorers are built on first use.
class JobExecutor {
 public:
  JobExecutor(const EvalOptions& options, sim::Simulator* sim, std::shared_ptr<const driving::DrivingPolicy> policy,
              double driving_flops_per_scene);
  Result<EpisodeRecord> Run(const Job& job);
  // Draws the picture episode into `dir` (frame_000.png …); returns the number of frames.
  Result<int> RunPictures(const std::string& dir);
  Result<RelevanceScorer*> Scorer(int method);

 private:
  const EvalOptions& opt_;
  sim::Simulator* sim_;
  std::shared_ptr<const driving::DrivingPolicy> policy_;
  double flops_;
  std::map<int, std::unique_ptr<RelevanceScorer>> scorers_;
};

}  // namespace rdar::eval
