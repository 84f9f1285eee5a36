// The closed-loop evaluation episode (paper §5 "Metrics"): Simulator + frozen π^D + a relevance
// scorer with greedy top-k → per-step records (for pictures) and one EpisodeRecord of the driving
// metrics of the paper's Table 1. Also the "log" run (SUMO's own driver in control of the ego) that gives
// the progress reference, and an in-memory cache of log progress per (scenario, seed). Free of DDS
// and of process management, so the evaluator service and the rdar_eval command share it.
// Thread-safety: RunEpisode uses the simulator, policy and scorer it is given from the calling
// thread only (a Simulator and a scorer are single-threaded). LogProgressCache is internally locked.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include "common/core/json.h"
#include "common/core/status.h"
#include "common/driving/driving_policy.h"
#include "common/eval/scorer.h"
#include "common/sim/simulator.h"

namespace rdar::eval {

// Method name of log runs in result files.
inline constexpr const char* kLogMethod = "log";
// k of a no-filter (or log) episode in result files: every agent shown.
inline constexpr int kAllAgents = -1;

// One finished evaluation episode: its key (method, k, scenario, seed) and its metrics.
struct EpisodeRecord {
  std::string method;        // scorer name, or "log"
  int k = kAllAgents;        // agents shown to π^D; kAllAgents for no filter / log
  std::string scenario;
  uint64_t seed = 0;
  int steps = 0;
  bool collision = false, off_road = false, red_light = false, stop_line = false;
  double comfort_mean = 1.0;   // 0..1
  double progress_m = 0;       // route progress of the ego's front, m
  double limit_progress = -1;  // sim::EpisodeSummary::limit_progress; -1 in files written before it
  double total_reward = 0;
  std::string done_reason;     // "time_limit", "collision", …, "sim_error: …"
  double mean_present = 0;     // agents present per step (mean)
  double mean_visible = 0;     // agents shown to π^D per step (mean)
  double score_s_per_step = 0; // wall time of the scorer per step, s (0 for log)
  double wall_s = 0;           // wall time of the whole episode, s

  // "<method>|<k>|<scenario>|<seed>": unique key in a results file.
  std::string Key() const;
  bool failed() const { return done_reason.rfind("sim_error", 0) == 0; }
};
std::string EpisodeKey(const std::string& method, int k, const std::string& scenario, uint64_t seed);

// One step as seen by an observer: the full observation, the scores, the visible slots, the
// action π^D chose on the filtered scene, and the step result that follows it.
struct StepRecord {
  int step = 0;
  const scene::Scene* scene = nullptr;        // full (unfiltered) observation
  const SlotScores* scores = nullptr;         // null for log runs
  const std::vector<int>* visible = nullptr;  // slots shown to π^D (null for log runs)
  sim::Action action;                         // applied action
  const sim::StepResult* before = nullptr;    // the observation the action was chosen on
};
using StepObserver = std::function<void(const StepRecord&)>;

struct RunnerOptions {
  int k = 10;  // agents shown to π^D (ignored for a shows_all scorer)
  driving::ActionChoice choice = driving::ActionChoice::kMode;  // π^D's action: mode (default) or a sample
  uint64_t action_seed = 0;  // engine seed for kSample (mixed with the episode seed)
  int max_steps = 100000;    // safety cap on steps (the simulator's episode length applies first)
};

// Runs one policy episode. The scorer's BeginEpisode(request.seed) is called first. A simulator
// error at Reset is returned; one during the episode ends it with done_reason "sim_error: …"
// (the record says so, failed() is true).
Result<EpisodeRecord> RunEpisode(sim::Simulator* sim, const driving::DrivingPolicy& policy, RelevanceScorer* scorer,
                                 const sim::EpisodeRequest& request, const RunnerOptions& options,
                                 const StepObserver& observer = {});

// Runs the log episode of (scenario, seed): SUMO's driver in control (request.mode is forced to
// kLog). Method "log", k = kAllAgents.
Result<EpisodeRecord> RunLogEpisode(sim::Simulator* sim, sim::EpisodeRequest request, const StepObserver& observer = {});

// Log progress per (scenario, seed): filled from result files or by running log episodes.
class LogProgressCache {
 public:
  void Put(const std::string& scenario, uint64_t seed, double progress_m);
  bool Get(const std::string& scenario, uint64_t seed, double* progress_m) const;
  // The cached value, or runs the log episode on `sim` and caches it.
  Result<double> GetOrRun(sim::Simulator* sim, const sim::EpisodeRequest& request);
  size_t size() const;

 private:
  mutable std::mutex mu_;
  std::map<std::pair<std::string, uint64_t>, double> progress_;
};

// ---- Result files (JSON lines, one EpisodeRecord per line) ---------------------------------------

// The record as a JSON object (keys in the order above; flags as 0/1), and back. Others add their
// keys to it (the evaluator's version and times); FromJson ignores keys it does not know.
Json ToJson(const EpisodeRecord& r);
Result<EpisodeRecord> FromJson(const Json& j);
std::string ToJsonLine(const EpisodeRecord& r);
// Parses one line; Corruption naming the missing/bad field.
Result<EpisodeRecord> FromJsonLine(const std::string& line);
// Reads every well-formed record of a file (a missing file is an empty list). A torn last line
// (a killed writer) is skipped and counted in *skipped; a bad line elsewhere is Corruption with
// its line number. Later duplicates of a key replace earlier ones.
Result<std::vector<EpisodeRecord>> ReadResults(const std::string& path, int* skipped = nullptr);

}  // namespace rdar::eval
