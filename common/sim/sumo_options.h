// SumoOptions: how the SUMO backend runs (command line, warm-start cache and checkpoints, read
// radius, extra road users), read from a config's sumo: section. A plain value type.
#pragma once

#include <array>

#include <string>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"

namespace rdar::sim {

struct SumoOptions {
  double time_to_teleport_s = 120;       // SUMO --time-to-teleport (s; <0 disables)
  std::vector<std::string> extra_args;   // appended to the SUMO command line
  bool quiet = true;                     // --no-warnings, --no-step-log
  // Warm-start cache: when non-empty, the state after the warm-up of each (scenario, seed, step
  // length, warm-up steps, SUMO args) is saved there once (saveState, written to a temporary file
  // and renamed, so several processes may share the folder) and every episode — the first one
  // included — starts from it (a load with --load-state, WarmupEngine::Start): reproducible, and
  // one load (~180 ms on a generated town with 1200 vehicles running, quiet machine) instead of
  // the warm-up's steps.
  std::string state_cache_dir;
  // Warm-up checkpoints (only with state_cache_dir): > 0 makes the warm-ups of one scenario share
  // their work. The traffic an episode starts in then depends on (scenario, seed % warmup_chains)
  // and the start time, not on the whole episode seed: per chain, a saved state every
  // warmup_checkpoint_s of simulated time from sim.warmup_s on, each computed from the previous
  // one (a start from it + steps, under a file lock, so processes sharing the folder compute each
  // checkpoint once and every process gets the same files). An episode's warm-up then costs at
  // most one interval of steps instead of warmup_s + jitter. Episodes of one chain differ by their
  // start time (warmup_s + the seed's jitter in [0, sim.start_jitter_s)) and the ego's random
  // route. 0 = off: a full warm-up per (scenario, seed), with SUMO --seed = the episode seed.
  double warmup_checkpoint_s = 0;
  int warmup_chains = 1;                 // traffic realisations per scenario (≥ 1)
  // With warm-up checkpoints: true makes an episode start on its chain's newest checkpoint at or
  // before its warm-up time (started from the checkpoint with the episode's SUMO --seed):
  // no per-seed warm-up steps and no per-seed state file, so a seed's first episode costs what
  // every later one does. Starts per scenario: warmup_chains × (1 + start_jitter_s /
  // warmup_checkpoint_s); episodes from one start differ by the SUMO seed and the ego's route.
  // Changes which traffic a seed starts in (deterministically); false = the per-seed warm-up above.
  bool start_on_checkpoints = false;
  // Agents whose position is farther than this from the ego's centre are not read each step (m;
  // 0 = read every agent of the network, one libsumo getter per value). What an episode uses
  // reaches ~180 m at most: the scene radius, the expert's 80 m look-ahead, and agents within their
  // 2.5 s yield horizon of a junction ≤ 40 m ahead; so 0 or ≥ 200. Observations and events are
  // the same either way (test). Within the radius, an agent whose centre is beyond what the
  // episode observes or follows (EpisodeCore::DetailReachM, ~80 m; the scene's 60 m with the
  // expert off, Simulator::SetExpert, as in a sim_worker) matters only by right of way at a
  // junction the expert may weigh next (EpisodeCore::JunctionsInYieldReach; none with the expert
  // off): a person never;
  // a vehicle only on one of such a junction's foe lanes or on a lane with a link into one. Those
  // lanes' vehicles are listed from the lanes (Lane::getLastStepVehicleIDs) and read as far as
  // decides whether they may conflict (speed, then lane and lane position); any other agent beyond
  // the reach is left out after its position (same test; read_world at density 0.30 −26 % for
  // reading no further, then −22 % more for leaving out the vehicles off the junctions' lanes).
  // (libsumo context subscriptions on the ego instead of the getters were measured slower:
  // sim_bench in-process 0.60–0.73 of bare SUMO against 0.82–0.84.) In an episode the road users
  // are listed from the edges within that reach of the ego (SumoSimulator::ListNear), not from the
  // whole town. Test: every such read equals a full read of the same state.
  double read_radius_m = 250;
  // SUMO's own collision check as well (--collision.action warn, junctions included, min-gap
  // factor 0): only to read SUMO's collision list (e.g. libsumo::Simulation::getCollisions in a
  // debugger). Collisions of the episode are detected by EpisodeCore either way, and SUMO's check
  // changes no vehicle, person or event (test); it costs 20–26 % of a SUMO step (measured). false = --collision.action none.
  bool sumo_collision_check = false;
  // SUMO's XML schema validation of route, additional and state files (--xml-validation and
  // --xml-validation.routes): "never" (default), "local" or "auto". Checking every route and state
  // file against its schema cost 17 % of an episode start from a state (measured: 430 → 360 ms on
  // a generated town with 1200 vehicles under load; the start is half of a training worker's time)
  // and changes no road user (test); "local" checks a new scenario's files strictly.
  std::string xml_validation = "never";
  // Extra vulnerable road users for any scenario (meant for user scenarios — a .sumocfg or
  // net + routes — that bring no cyclists or pedestrians); 0 = off (default). When > 0,
  // randomTrips.py adds one departure every extra_bike_period_s (bicycles, vClass bicycle, on any
  // lane that allows them — car lanes included) / extra_ped_period_s (pedestrians, only when the net
  // has lanes explicitly allowing pedestrians or crossings/walking areas; else skipped with a log
  // line) seconds over the whole network, departing in [begin, begin + extra_demand_duration_s)
  // (begin: the .sumocfg's <begin>, else 0). Generated once per (net file content, episode
  // seed, periods, begin, duration) into extra_demand_dir (temporary name + rename; shareable by
  // processes) and loaded as extra route files. Deterministic per seed.
  double extra_bike_period_s = 0;       // s between extra bicycle departures (0 = off)
  double extra_ped_period_s = 0;        // s between extra pedestrian departures (0 = off)
  // More city traffic of the same kind (randomTrips.py, same files, seeding and caching): cars
  // (vClass passenger, trips ≥ 200 m) and buses (vClass bus, ≥ 300 m), one departure every period
  // over the whole network; unroutable trips are dropped (--validate). 0 = off.
  double extra_car_period_s = 0;        // s between extra car departures (0 = off)
  double extra_bus_period_s = 0;        // s between extra bus departures (0 = off)
  // The same demand by density instead (randomTrips.py --insertion-density): departures per hour
  // per km of lane that allows the kind (sidewalks for pedestrians), so that one setting gives
  // a small town and a large city the same traffic per street. 0 = off; a kind takes a period or a
  // density, not both.
  double extra_car_per_km_h = 0;        // extra car departures / h / km of car lane
  double extra_bus_per_km_h = 0;        // extra bus departures / h / km of bus-permitting lane
  double extra_bike_per_km_h = 0;       // extra bicycle departures / h / km of bicycle-permitting lane
  double extra_ped_per_km_h = 0;        // extra pedestrian departures / h / km of pedestrian way
  // Whether any extra road users are asked for (a period or a density of any kind).
  bool HasExtraUsers() const;
  // Sidewalks, crossings and walking areas guessed by netconvert for a net that has none
  // (city_demand.h NetWithSidewalks; cached in <extra_demand_dir>/nets per net file content) and
  // loaded instead of the scenario's net. Extra pedestrians on a net without pedestrian ways are an
  // error unless this is set; a net netconvert cannot rewrite or give sidewalks is an error naming
  // the net.
  bool add_sidewalks = false;
  double extra_demand_duration_s = 3600;  // s of extra departures from the scenario begin
  // "" → <state_cache_dir>/extra_demand when the state cache is on, else <tmp>/rdar_extra_demand.
  std::string extra_demand_dir;
  // Sets state_cache_dir to <folder>/state_cache (absolute) unless one is configured.
  void DefaultStateCacheDir(const std::string& folder);
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// One kind of extra road user SumoOptions can ask for: the stem of its config keys
// (sumo.extra_<name>_period_s, sumo.extra_<name>_per_km_h), the two fields, and how
// randomTrips.py generates it (ExtraDemand).
struct ExtraUserKind {
  const char* name;                // "bike", "ped", "car", "bus": key stem, route-file suffix, trip id prefix rdar_x<name>
  double SumoOptions::*period_s;   // s between departures over the whole network (0 = off)
  double SumoOptions::*per_km_h;   // or departures / h / km of lane the kind may use (0 = off)
  const char* trip_args;           // randomTrips.py options of the kind
  int seed_offset;                 // randomTrips --seed = (episode seed · 31 + offset) mod 2^31−1
  bool pedestrians;                // persons on pedestrian ways (the net must have some)
};
// Every kind: the one list that reading, validation, cache keys and demand generation loop over.
// Order matters to the cache keys (ExtraDemand, WarmStart): a new kind goes at the end.
inline constexpr std::array<ExtraUserKind, 4> kExtraUserKinds = {{
    {"bike", &SumoOptions::extra_bike_period_s, &SumoOptions::extra_bike_per_km_h, "--vehicle-class bicycle", 1, false},
    {"ped", &SumoOptions::extra_ped_period_s, &SumoOptions::extra_ped_per_km_h, "--pedestrians --max-distance 600", 2, true},
    {"car", &SumoOptions::extra_car_period_s, &SumoOptions::extra_car_per_km_h, "--vehicle-class passenger --min-distance 200 --validate", 3,
     false},
    {"bus", &SumoOptions::extra_bus_period_s, &SumoOptions::extra_bus_per_km_h, "--vehicle-class bus --min-distance 300 --validate", 4, false},
}};

}  // namespace rdar::sim
