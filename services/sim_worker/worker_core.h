// The sim_worker protocol without DDS: ownership (claimed by the first RESET, refused to other
// actors, freed by RELEASE or an owner silent for owner_timeout_s), scenario-set resolution, and
// exactly one Observation per DriveCommand (echoing worker_id, actor_id, request_seq, episode_id).
// A command that repeats the request_seq of the owner's last answered one (the actor sends it again
// when the answer was lost: the command topics are best-effort) is answered with that same answer,
// nothing done twice. The service (sim_worker.cc) only moves messages between the topics and this class.
// Not thread-safe: one thread drives a WorkerCore (and its Simulator).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <utility>

#include "common/core/budget.h"
#include "common/core/config.h"
#include "common/core/status.h"
#include "common/sim/fake_simulator.h"
#include "common/sim/scenario_gen.h"
#include "common/sim/simulator.h"
#include "common/sim/sumo_simulator.h"
#include "idl/rdar.h"

namespace rdar::sim_worker {

// The `sim_worker:` config section (the simulator options come from the shared `sim:` section).
struct WorkerOptions {
  // The old name of sim.backend ("" when absent; mapped with a deprecation warning).
  std::string legacy_backend;
  // sets.yaml written by rdar_scenarios. Empty: <run_dir>/scenarios/sets.yaml, generated on first
  // start (sumo backend) from `town` with default_* towns; the fake backend needs none.
  std::string scenarios;
  double owner_timeout_s = 10.0;     // an owner silent this long loses the worker
  double report_period_s = 0.5;      // Health/Throughput period
  int default_train_towns = 3;       // towns of the generated default set
  int default_eval_towns = 2;
  int default_eval_seeds = 4;        // episode seeds per default eval town
  uint64_t default_master_seed = 1;  // as rdar_scenarios --seed
  // Warm-start cache (sumo backend): episode starts load a saved post-warm-up state per
  // (town, seed) instead of re-running the warm-up. Folder: sumo.state_cache_dir, or
  // <run_dir>/state_cache when that is empty. false: every reset runs the warm-up.
  bool state_cache = true;
  // Cheap starts for training: after a train episode started from its seed's start, up to this
  // many following train episodes begin in the traffic the previous one left, in the same town,
  // with a new ego on a route their seed draws (EpisodeRequest::continue_traffic; SumoSimulator
  // skips the load of a saved state, ~200 ms, for a removal and an insertion, ~10 ms). Their
  // traffic is then not reproducible from the seed; eval and scenario-path episodes always start
  // from their seed. 0: every episode starts from its seed.
  int continue_episodes = 0;
  // Old places of the top-level `sumo:` and `fake:` sections (which the evaluator reads too):
  // still read, with a deprecation warning; an error when both places are given.
  sim::SumoOptions sumo;             // nested `sumo:` section
  sim::FakeOptions fake;             // nested `fake:` section
  bool sumo_given = false, fake_given = false;
  sim::TownOptions town;             // nested `town:` section (towns of the default set)
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// Resolves a RESET's (scenario_set, scenario_seed) to a scenario and an episode seed.
// "train": town train[seed % n], episode seed = seed. "eval": eval[seed % n] (town, fixed seed).
// Anything else: a user scenario path (.sumocfg, a scenario dir, a .net.xml or "net,routes"),
// episode seed = seed; NotFound if a file it names does not exist. Without sets (fake backend),
// "train"/"eval" pass through as names. Immutable after construction.
class ScenarioCatalog {
 public:
  ScenarioCatalog() = default;
  explicit ScenarioCatalog(sim::ScenarioSets sets) : sets_(std::move(sets)), have_sets_(true) {}
  Result<std::pair<std::string, uint64_t>> Resolve(const std::string& set, uint64_t seed) const;
  bool have_sets() const { return have_sets_; }
  const sim::ScenarioSets& sets() const { return sets_; }

 private:
  sim::ScenarioSets sets_;
  bool have_sets_ = false;
};

// The default scenario sets of a worker started without `scenarios`: <run_dir>/scenarios/sets.yaml,
// generated once (towns as rdar_scenarios --seed default_master_seed would make them). Safe when
// several workers start together: an exclusive flock on <run_dir>/scenarios.lock serialises them,
// and the set is generated in a temporary folder renamed into place, so a killed generator never
// leaves a half set behind. Returns the path of sets.yaml.
Result<std::string> EnsureDefaultScenarioSets(const WorkerOptions& options, const std::string& run_dir);

class WorkerCore {
 public:
  struct Counters {
    uint64_t commands = 0, env_steps = 0, episodes = 0, resets = 0, refused = 0, sim_errors = 0, expired = 0;
    uint64_t repeated = 0;    // commands answered again from the last answer (a resent request)
    int agents_in_view = 0;   // of the last answered scene
    double step_ms = 0;       // wall time of the last Step/Reset call into the simulator
    double reset_ms = 0;
  };

  WorkerCore(std::string worker_id, std::unique_ptr<sim::Simulator> sim, ScenarioCatalog catalog, double owner_timeout_s);
  // WorkerOptions::continue_episodes (≥ 0) for the following resets.
  void set_continue_episodes(int n) { continue_episodes_ = n; }

  // Answers one command into *out (always fully overwritten; its sequences keep their capacity).
  // `now_s` is a monotonic time. The owner's command with the request_seq of its last answered one
  // gets that answer again (Counters::repeated); every other command is carried out.
  void Handle(const msg::DriveCommand& cmd, double now_s, msg::Observation* out);
  // Frees the worker (dropping its episode) if the owner sent nothing for owner_timeout_s.
  // Returns true if it did.
  bool ExpireOwner(double now_s);

  const std::string& owner() const { return owner_; }
  const std::string& worker_id() const { return id_; }
  bool episode_running() const { return sim_->episode_running(); }
  const Counters& counters() const { return counters_; }
  // Wall seconds in the simulator's Reset ("sim_reset") and Step ("sim_step") calls and in
  // filling the answers ("fill"); the simulator's own phases are in simulator().budget().
  const TimeBudget& budget() const { return budget_; }
  sim::Simulator& simulator() { return *sim_; }

 private:
  // Answers with refusal code `why` and the status in words (counted as refused).
  void Refuse(const Status& s, msg::Refusal why, msg::Observation* out);
  void Carry(const msg::DriveCommand& cmd, double now_s, msg::Observation* out);
  void Fill(const sim::StepResult& r, msg::Observation* out);
  void Release();

  std::string id_;
  std::unique_ptr<sim::Simulator> sim_;
  ScenarioCatalog catalog_;
  double owner_timeout_s_;
  uint64_t spec_hash_;
  std::string owner_;          // "" = free
  double owner_last_s_ = 0;
  uint64_t episode_id_ = 0;
  bool have_episode_ = false;  // an episode of the owner was started (and not dropped)
  int continue_episodes_ = 0;
  // The train town of the last start from a seed, and how many episodes went on in its traffic
  // since ("" once another kind of episode or a failed start came between).
  std::string continue_town_;
  int continued_ = 0;
  // The last answer to the owner (or to the actor whose RELEASE it was), kept to answer a resend
  // of that request; last_actor_ "" when none.
  std::string last_actor_;
  uint64_t last_seq_ = 0;
  msg::Observation last_answer_;
  Counters counters_;
  TimeBudget budget_;
};

}  // namespace rdar::sim_worker
