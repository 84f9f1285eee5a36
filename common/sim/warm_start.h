// How a SUMO episode gets to its start state: a warm-up from the fresh load, or a saved state from
// the warm-start cache (SumoOptions::state_cache_dir) — per seed, or on the shared checkpoint
// chains of warmup_checkpoint_s / start_on_checkpoints — computing and publishing missing states
// under the store's claims so that processes sharing a cache compute each state once and all use
// the same files. The simulation is reached through WarmupEngine and the files through
// StateStore, the two seams tests fake. Not thread-safe: one thread runs a WarmStart.
#pragma once

#include <cstdint>
#include <string>

#include "common/core/status.h"
#include "common/sim/sim_options.h"
#include "common/sim/state_store.h"
#include "common/sim/sumo_options.h"

namespace rdar::sim {

// The simulation a WarmStart drives: the episode's scenario, reloaded with a given SUMO seed.
// Start and FreshState report errors as values; the others SUMO's errors as exceptions
// (libsumo's way), which WarmStart lets through.
class WarmupEngine {
 public:
  virtual ~WarmupEngine() = default;
  // A fresh load of the episode's scenario with SUMO --seed `seed`: at the scenario's begin when
  // `state_file` is empty, else at the state saved in it, as `sumo --load-state FILE --begin T`
  // starts (T the state's time). Not load + loadState: that keeps every vehicle the route files
  // have due before T (measured: 23 on a generated town at 120 s), and they all depart at once at
  // the episode's start. An unreadable state file is an error.
  virtual Status Start(uint64_t seed, const std::string& state_file) = 0;
  // Defines the ego's vehicle type, then simulates `n` steps (n ≥ 0).
  virtual void Steps(int n) = 0;
  // Saves the simulation state into `file`.
  virtual void SaveState(const std::string& file) = 0;
  // Writes into `file` the state after `n` steps from a fresh load with SUMO --seed `seed`,
  // computed where nothing simulated before can leave a trace (SumoSimulator: a new `sumo`
  // process). A warm-up from a fresh load inside a process that has simulated before is not
  // reproducible (measured: the same chain's traffic differed with what the process ran first);
  // one from a loaded state file is. Leaves the engine's own simulation as it was.
  virtual Status FreshState(uint64_t seed, int n, const std::string& file) = 0;
};

struct WarmStartResult {
  bool from_cache = false;  // the start state came from a cached state file
  int warmup_steps = 0;     // steps simulated for it (warm-up and checkpoints)
};

// Whether episode starts go through the warm-up checkpoint chains (sumo.warmup_checkpoint_s > 0
// with a state cache), and the chain — the traffic realisation — an episode seed starts in.
inline bool UsesWarmupChains(const SumoOptions& sumo) { return sumo.warmup_checkpoint_s > 0 && !sumo.state_cache_dir.empty(); }
inline uint64_t WarmupChainOf(uint64_t seed, const SumoOptions& sumo) {
  return seed % static_cast<uint64_t>(sumo.warmup_chains > 0 ? sumo.warmup_chains : 1);
}

// Name of the cache file of the state after `warm_steps` of warm-up of `scenario` (`tag` "s": per
// episode seed, "c": per checkpoint chain, "lock": a chain's claim): <scenario file name>_<tag>
// <seed>_<hash>.xml, the hash over the scenario's content (ScenarioContentHash), the options
// that change the state, and the format version. Stable across processes, builds and copies.
std::string StateName(const std::string& scenario, const char* tag, uint64_t seed, int warm_steps, const SimOptions& opt,
                      const SumoOptions& sumo);
// The same with the scenario's ScenarioContentHash given (it re-reads a .sumocfg: ~0.2 ms).
std::string StateName(const std::string& scenario, uint64_t content_hash, const char* tag, uint64_t seed, int warm_steps,
                      const SimOptions& opt, const SumoOptions& sumo);

// The simulation time a SUMO state file was saved at (its <snapshot time="…"> attribute, as SUMO
// wrote it, e.g. "240.00"): the --begin of a start from it. NotFound / Corruption name the file.
Result<std::string> StateFileTime(const std::string& file);

class WarmStart {
 public:
  // `store` null: no cache (every episode warms up from its load). Neither is owned.
  WarmStart(const SimOptions& opt, const SumoOptions& sumo, StateStore* store, WarmupEngine* engine)
      : opt_(opt), sumo_(sumo), store_(store), engine_(engine) {}

  // Leaves the engine at the start state of an episode of `scenario` with `seed` whose warm-up is
  // `warm` steps, started (WarmupEngine::Start) with `seed`. Errors from the engine's Start and
  // the store; SUMO errors in steps and saves as exceptions.
  Result<WarmStartResult> Run(const std::string& scenario, uint64_t seed, int warm);

 private:
  // `scenario` is Run's: its content hash is taken once per Run (content_).
  std::string Name(const std::string& scenario, const char* tag, uint64_t seed, int warm_steps) const {
    return StateName(scenario, content_, tag, seed, warm_steps, opt_, sumo_);
  }
  int BaseSteps() const { return static_cast<int>(opt_.warmup_s / opt_.step_s); }
  int CheckpointEvery() const;
  Status Save(const std::string& name);
  // Publishes state `name` as engine_->FreshState(seed, n).
  Status SaveFresh(const std::string& name, uint64_t seed, int n);
  // The seed's own warm-up state (cached per seed when there is a store).
  Status StartFromSeedState(const std::string& scenario, uint64_t seed, int warm);
  // Leaves the simulation `warm` steps into chain `seed % warmup_chains`, loaded from the newest
  // checkpoint at or before it (computing missing checkpoints first) plus the remaining steps.
  Status WarmFromCheckpoints(const std::string& scenario, uint64_t seed, int warm);
  // Path of the newest checkpoint at or before `warm` of the seed's chain, computing missing ones
  // first under the chain's claim (*computed: whether this call ran the simulation for it, which
  // leaves the engine in another state).
  Result<std::string> EnsureCheckpoint(const std::string& scenario, uint64_t seed, int warm, bool* computed);

  const SimOptions& opt_;
  const SumoOptions& sumo_;
  StateStore* store_;
  WarmupEngine* engine_;
  WarmStartResult result_;
  uint64_t content_ = 0;  // ScenarioContentHash of Run's scenario
};

}  // namespace rdar::sim
