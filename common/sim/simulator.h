// The simulator seam: reset(scenario, seed) → observation; step(action) →
// observation, reward, events, done. Implementations: SumoSimulator (libsumo in process, one per
// process) and FakeSimulator (deterministic, cheap, for tests of other processes). Knows nothing
// of DDS. Not thread-safe: one thread drives one Simulator.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/core/budget.h"
#include "common/core/status.h"
#include "common/scene/scene_spec.h"
#include "common/sim/ego_model.h"
#include "common/sim/geometry.h"

namespace rdar::sim {

// Who drives the ego. kPolicy: the caller's actions through our bicycle model. kLog: SUMO's own
// driver model (speed factor 1, imperfection 0); actions passed to Step are ignored and each step
// reports the action that reproduces the motion (StepResult::applied_action).
enum class EgoMode { kPolicy, kLog };

struct EpisodeRequest {
  // A .sumocfg, a scenario directory holding scenario.sumocfg, a .net.xml (random demand-less
  // episode), or "net.xml,routes.xml[,more routes]" — for FakeSimulator any name.
  std::string scenario;
  uint64_t seed = 0;                   // SUMO --seed, start-time jitter, ego route choice
  EgoMode mode = EgoMode::kPolicy;
  std::vector<std::string> ego_route;  // optional edge ids of the ego route (else random, seeded)
  double ego_depart_pos_m = -1;        // optional position on the first edge (else seeded)
  int episode_steps = -1;              // optional override of SimOptions::episode_steps
  // The episode may begin in the traffic the previous one left (same scenario and mode, random
  // ego route, the previous episode ended without a simulator error) with a new ego, instead of
  // from the seed's start: a training worker's cheap start (sim_worker.continue_episodes). The
  // seed then chooses only the ego's route, so the episode is not reproducible from its seed.
  // Simulators without such starts ignore it.
  bool continue_traffic = false;
};

// Per-step driving events, computed by our own geometry.
struct DrivingEvents {
  bool collision = false;   // a new overlap of the ego box with an agent box began this step
  bool off_road = false;    // centre or a corner outside car lanes + junction shapes this step
  bool red_light = false;   // the front crossed a stop line whose signal was red
  bool stop_line = false;   // the front crossed a stop/all-way-stop line without having stopped
  double comfort = 1.0;     // 0..1 for this step (1 = within every nuPlan limit)
  double progress_m = 0.0;  // route arc length gained by the front this step, m
  std::string collided_with;  // SUMO id of the agent hit (when collision)
};

// World-frame ego state (for logs, pictures and tests).
struct EgoState {
  EgoKinematics kin;   // centre pose, speed, accel, yaw rate
  Vec2 front;          // front-bumper centre
  double route_s = 0;  // arc length of the front along the route
  double route_lat = 0;  // signed lateral offset of the front from the route centreline, m (left +)
};

struct StepResult {
  int step = 0;         // 0 after Reset
  double sim_time = 0;  // SUMO time, s
  scene::Scene scene;
  double reward = 0;    // of the transition that led here (0 after Reset)
  DrivingEvents events;
  bool done = false;
  // With done: the episode was cut (time limit, simulator error) rather than ended by the ego
  // (collision, off-road, route end). Learning bootstraps from the value of `scene` then; after a
  // simulator error `scene` may be empty (all-zero ego), and the caller's last scene stands in.
  bool truncated = false;
  std::string done_reason;  // "time_limit", "collision", "off_road", "route_end", "sim_error: …"
  EgoState ego;
  // The action that produced this transition (policy: the command; log: the inverse-model action
  // that reproduces SUMO's motion). Pair it with the *previous* observation for behaviour cloning.
  Action applied_action;
  // The expert controller's action at this new state (sim_options.h, ExpertOptions); zero with
  // the expert off (Simulator::SetExpert).
  Action expert_action;
};

// Episode metrics accumulated since Reset.
// Whether an episode ended by time or at its route's end (done_reason "time_limit" / "route_end",
// EpisodeCore), not by an event of its own (collision, off-road) or an error.
inline bool RanItsCourse(const std::string& done_reason) { return done_reason == "time_limit" || done_reason == "route_end"; }

struct EpisodeSummary {
  int steps = 0;
  bool collision = false, off_road = false, red_light = false, stop_line = false;
  double comfort_mean = 1.0;
  double progress_m = 0.0;      // route progress of the front, m
  // Σ_t min(1, Δs_t / (v_lim·dt)): progress in steps' worth of driving at the speed limit (the
  // reward's progress term before its weight and 1/n); lets result files re-score reward weights.
  double limit_progress = 0.0;
  double total_reward = 0.0;
  std::string done_reason;
  // Progress ratio vs the log (SUMO-driven) run of the same scenario and seed: progress_m /
  // log_progress_m, computed by the caller (the log run is an episode with EgoMode::kLog).
};

class Simulator {
 public:
  virtual ~Simulator() = default;
  // Starts an episode. Errors (nothing started; the simulator stays usable): NotFound for a
  // missing scenario file or route edge, InvalidArgument/Corruption for an invalid net, Unavailable
  // if the ego could not be inserted.
  virtual Result<StepResult> Reset(const EpisodeRequest& request) = 0;
  // Advances one step. A bad action (NaN, out of range) → InvalidArgument and nothing happens (the
  // episode continues). No running episode → Aborted. A SUMO error ends the episode: the result
  // has done = true and done_reason "sim_error: <message>".
  virtual Result<StepResult> Step(const Action& action) = 0;
  // The expert controller's action at the current state (any mode). Aborted without an episode,
  // or with the expert off (SetExpert).
  virtual Result<Action> ExpertAction() const = 0;
  // Whether the simulator keeps the expert controller's view (default on): StepResult::expert_action
  // and ExpertAction. Off, expert_action is zero and the simulator need not read the agents that
  // only the expert looks at (EpisodeCore::set_expert): the scene, events and reward of every step
  // are the same. A caller that never uses the expert's action (a sim_worker) turns it off. Takes
  // effect from the next Reset. A simulator may ignore it (its expert stays on).
  virtual void SetExpert(bool on) { (void)on; }
  virtual EpisodeSummary Summary() const = 0;
  virtual const scene::SceneSpec& spec() const = 0;
  virtual bool episode_running() const = 0;
  // Where this simulator's time went so far (cumulative wall seconds per phase: for SUMO "load",
  // "load_state", "warmup_steps", "save_state", "insert_ego", "ego_move", "sumo_step",
  // "read_world", "events"), or nullptr when it keeps none.
  virtual const TimeBudget* budget() const { return nullptr; }
};

}  // namespace rdar::sim
