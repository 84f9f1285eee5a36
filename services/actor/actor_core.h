// The actor's core, without DDS: drives several simulators at once through
// EnvEndpoints — while some simulate it infers for the others, batching π^R and π^D over every
// endpoint that answered — samples k per scenario and the k-sample by Gumbel top-k, assembles
// unrolls of T steps (T+1 scenes) tagged with the behaviour policy version, and takes new weights
// between steps without pausing. An endpoint that errs or stalls is dropped with its partial
// unroll: no trajectory ever holds a half-recorded episode segment of a lost worker.
// Thread-safety: none; one thread calls every method (the actor service's loop).
#pragma once

#include <map>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "common/core/budget.h"
#include "common/core/clock.h"
#include "common/core/config.h"
#include "common/core/weights.h"
#include "common/driving/driving_policy.h"
#include "common/nn/params.h"
#include "common/rl/model.h"
#include "common/rl/unroll.h"
#include "services/actor/env_endpoint.h"

namespace rdar::actor {

struct ActorOptions {
  std::string scenario_set = "train";  // scenario set name sent with every reset
  long long seed = 1;                  // RNG seed (mixed with the actor id): k, Gumbel noise, seeds
  long long scenario_seeds = 1000;     // scenario seeds drawn uniformly from [0, scenario_seeds)
  double stall_timeout_s = 20.0;       // an endpoint silent this long on a request is dropped, s
  // A request unanswered this long is sent again, unchanged (same request_seq: the sim_worker
  // answers a repeat from its last answer, nothing is done twice); each further resend waits twice
  // as long, up to 2 s (or this, if longer). The command topics are best-effort
  // (configs/qos/rdar_qos.xml), so a lost command or answer costs this wait, not the episode. s.
  double resend_after_s = 0.2;
  std::string driving_action = "mode"; // π^D action: "mode" | "sample"
  int max_workers = 8;                 // sim_workers this actor claims at most (M)
  double report_period_s = 1.0;        // s between Throughput/Health reports (service)
  std::string sent_log;                // "" = none; else "<actor_id> <trajectory_seq>" per published
                                       // trajectory, one a line (service; audit, tests)
  // Extension (a) of the issue "RDAR learns what matters", not the paper's method: dense
  // counterfactual shaping. Each step's reward minus this weight × the Jensen–Shannon divergence
  // (nats, in [0, ln 2]) between π^D's action distributions on the filtered and on the full scene,
  // so the scorer is told at once when what it hides changes the driver's decision. Reward units
  // per nat; 0 (the default) = off, the faithful method. It costs a second π^D pass per step.
  double divergence_shaping = 0;

  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

struct ActorStats {
  uint64_t env_steps = 0, episodes = 0, unrolls = 0, dropped_endpoints = 0, reset_failures = 0;
  uint64_t version = 0;
  int endpoints = 0;
  double mean_episode_return = 0;  // over the last 100 finished episodes
  uint64_t collisions = 0;         // episodes ended by a collision
  uint64_t snapshots_refused = 0;  // weight snapshots that failed the architecture/checksum check
};

class ActorCore {
 public:
  ActorCore(const ActorOptions& options, std::shared_ptr<const rl::RdarModel> model,
            std::shared_ptr<const driving::DrivingPolicy> driver, int k_min, int k_max, int unroll_length,
            std::string actor_id, const Clock& clock = SystemClock::Get());

  // New weights (taken before the next inference), checked against the actor's own model: Mismatch
  // for another model name, architecture hash or size, Corruption for a wrong checksum, OutOfRange
  // for a version older than the one in use (a regression). A refused snapshot is counted
  // (stats().snapshots_refused) and the weights in use stay.
  Status SetWeights(const WeightSnapshotData& snapshot);
  bool has_weights() const { return has_weights_; }
  uint64_t version() const { return version_; }

  // Starts an episode on a new endpoint (its reset is sent at once).
  Status AddEndpoint(std::unique_ptr<EnvEndpoint> ep);
  // Drops an endpoint and everything it had not yet published.
  void RemoveEndpoint(const std::string& id, const Status& why);
  bool HasEndpoint(const std::string& id) const { return slots_.count(id) > 0; }
  std::vector<std::string> EndpointIds() const;

  // One pass: polls every endpoint; for those with a fresh observation runs π^R (batched),
  // samples k-samples, runs π^D on the filtered scenes (batched) and sends the actions. Appends
  // finished unrolls to *out. Returns the number of env steps answered in this pass.
  int Tick(std::vector<rl::Unroll>* out);

  ActorStats stats() const;
  // Wall seconds of Tick's phases: "poll" (taking answers, assembling unrolls), "pi_r" (packing
  // and scoring), "topk" (Gumbel top-k, visibility), "pi_d", "assemble_send" (decoding, recording
  // the step, sending the actions).
  const TimeBudget& budget() const { return budget_; }

 private:
  struct Slot {
    std::unique_ptr<EnvEndpoint> ep;
    bool awaiting = false;
    bool awaiting_reset = false;
    bool has_scene = false;      // buf.scenes.back() is the current state, not yet acted on
    int k = 1;
    uint64_t episode = 0;
    double episode_return = 0;
    rl::Unroll buf;
    uint64_t first_version = 0;
    int reset_failures = 0;      // consecutive; the endpoint is dropped after kMaxResetFailures
    double pending_shaping = 0;  // divergence_shaping's term of the action awaiting its answer
  };
  static constexpr int kMaxResetFailures = 3;
  void StartEpisode(Slot* s);
  void NewBuffer(Slot* s, scene::Scene first);
  void Emit(Slot* s, std::vector<rl::Unroll>* out);
  void OnAnswer(Slot* s, EnvObservation&& o, std::vector<rl::Unroll>* out);

  ActorOptions opt_;
  std::shared_ptr<const rl::RdarModel> model_;
  std::shared_ptr<const driving::DrivingPolicy> driver_;
  int k_min_, k_max_, T_;
  std::string actor_id_;
  const Clock* clock_;
  nn::Params<float> params_;
  bool has_weights_ = false;
  uint64_t version_ = 0;
  std::mt19937_64 rng_;
  std::map<std::string, Slot> slots_;
  uint64_t next_episode_ = 1;
  uint64_t next_seq_ = 0;  // trajectory_seq of the next unroll (starts at the clock's µs)
  ActorStats stats_;
  TimeBudget budget_;
  std::vector<double> returns_;
};

}  // namespace rdar::actor
