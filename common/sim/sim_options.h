// Options of the simulator core (episode length, events, reward weights, comfort limits, expert
// controller) with documented units, one loader and one Validate(). Plain values.
#pragma once

#include <string>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"
#include "common/scene/features.h"
#include "common/scene/scene_spec.h"
#include "common/sim/driving_rules.h"
#include "common/sim/ego_model.h"

namespace rdar::sim {

// Event detection.
struct EventOptions {
  double offroad_tolerance_m = 0.3;  // slack added to half a lane width (lane joints, bends)
  double stop_speed_mps = 0.5;       // "stopped" means speed below this…
  double stop_zone_m = 5.0;          // …within this distance before a stop-sign line
  bool terminate_on_collision = true;
  bool terminate_on_offroad = true;
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// nuPlan comfort limits and the weight of each term in the per-step comfort score.
struct ComfortOptions {
  double lon_accel_min_mps2 = -4.05, lon_accel_max_mps2 = 2.40;
  double lat_accel_max_mps2 = 4.89;
  double lon_jerk_max_mps3 = 4.13;
  double jerk_max_mps3 = 8.37;  // magnitude of the (lon, lat) jerk vector
  double yaw_rate_max_rps = 0.95;
  double yaw_accel_max_rps2 = 1.93;
  // weights of: lon accel, lat accel, lon jerk, jerk magnitude, yaw rate, yaw accel
  std::vector<double> weights = {1, 1, 1, 1, 1, 1};
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// The relevance policy's reward: driving quality of π^D, which hiding agents must not improve.
// Per step, with n = the episode's length in steps and v_lim the speed limit at the ego:
//   r_t = progress · min(Δs / (v_lim·dt), progress_cap) / n − comfort · (1 − comfort_t) / n
//         − collision·[new collision] − off_road·[off road] − red_light·[ran a red]
//         − stop_line·[ran a stop sign].
// progress and comfort are per whole episode (an episode at the limit earns `progress`), so one
// collision (collision > progress + comfort, checked) outweighs any progress an ego that sees less
// could gain by driving faster; progress beyond progress_cap × the limit earns nothing.
// The weights were chosen by a sweep on evaluation pairs (common/sim/README.md, "Reward").
struct RewardOptions {
  double progress = 1.0;      // per episode driven at the speed limit
  double progress_cap = 1.0;  // speed / limit beyond which progress earns nothing (≥ 0.1)
  double collision = 2.0;     // per collision (a new contact)
  double off_road = 1.0;      // per step off the drivable area
  double red_light = 1.0;     // per red light run
  double stop_line = 0.5;     // per stop line run without stopping
  double comfort = 0.2;       // per episode of steps with comfort 0
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// Expert controller (documented approximation of SUMO's driver, usable at any state): IDM
// longitudinally (towards the speed limit, a leader in the route corridor, and a virtual obstacle at
// a red/yellow light or an un-served stop line), pure pursuit (PurePursuit) laterally on the route centreline.
struct ExpertOptions {
  IdmParams idm;  // keys time_headway_s, min_gap_m, max_accel_mps2, comfort_decel_mps2 of this section
  double max_decel_mps2 = 6.0;
  // Lower speed limits ahead (a junction's turn, a slower road) are anticipated: the speed allowed
  // at s is the lowest of the limit in force and sqrt(v_i² + 2·limit_decel·(s_i − s)) over every
  // later limit v_i from s_i on (RouteInfo::AllowedSpeedAt), and the expert brakes to keep below
  // it. The scene's ego feature "allowed_speed" is that value, so π^D sees what the expert obeys.
  double limit_decel_mps2 = 1.5;
  // The path corridor (keys corridor_half_width_m for vehicles, pedestrian_corridor_half_width_m).
  // Pedestrians count as an obstacle only this close to the route (pedestrian_m + half their
  // width): the ego's half width plus a margin. The wide car corridor made a pedestrian waiting at
  // a corner of a tight turn a "leader" (SUMO's driver passes it), and the ego then deadlocked there.
  scene::CorridorRule corridor;
  // Right of way at junctions (routes with JunctionPass data): before entering a junction the
  // ego yields (stops at its entry) while a vehicle moving faster than yield_min_speed_mps is on
  // an internal lane that crosses or merges with its own, or will enter one within
  // yield_horizon_s; only while it can still stop at comfort_decel_mps2 × 1.5. 0 disables.
  double yield_horizon_s = 2.5;
  double yield_min_speed_mps = 1.0;
  PurePursuit pursuit;  // lateral law (ego_model.h); keys lookahead_min_m, lookahead_time_s in this section
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// Everything the simulators share.
struct SimOptions {
  // Which simulator every process of the config runs (sim_workers, evaluators, rdar_eval):
  // "sumo" (SUMO through libsumo) | "fake" (FakeSimulator: a scripted straight road, for tests).
  std::string backend = "sumo";
  bool backend_given = false;    // whether the config named sim.backend (set by LoadFrom)
  scene::SceneSpec scene;
  double step_s = 0.2;           // s per step (5 Hz)
  int episode_steps = 50;        // steps per episode (10 s)
  double warmup_s = 120.0;       // simulated s before the ego is inserted…
  double start_jitter_s = 60.0;  // …plus a seed-dependent extra in [0, jitter) (multiples of step_s)
  double min_route_m = 250.0;    // random ego routes at least this long
  int ego_insert_attempts = 8;   // routes tried before Reset gives up
  // Random ego routes start on one of the busiest car edges: edges are ranked by the agents
  // within scene.agent_radius_m of their midpoint at insertion time, and the start is drawn
  // (seeded) from this top fraction (1 = any edge on which a car is running, the old rule).
  double ego_start_busy_fraction = 0.15;
  EgoOptions ego;
  EventOptions events;
  ComfortOptions comfort;
  RewardOptions reward;
  ExpertOptions expert;

  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// The simulator setting under an old name (sim_worker.backend, evaluator.backend, eval.simulator;
// `old_value` "" when the config does not have `old_key`): it becomes so->backend, with a
// deprecation warning naming the new key; InvalidArgument when sim.backend is also given and differs.
Status ApplyDeprecatedBackend(const std::string& old_key, const std::string& old_value, SimOptions* so);

}  // namespace rdar::sim
