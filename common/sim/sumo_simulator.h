// The SUMO-backed Simulator: libsumo in process (one simulation per process — a second instance
// would silently replace the first, so Create() refuses it). Episodes: load with --seed, warm up,
// insert the ego, then step; the ego follows our bicycle model pushed with moveToXY(keepRoute=3)
// in policy mode, or SUMO's driver in log mode. Observation, events and reward come from
// EpisodeCore. Not thread-safe: one thread drives the instance.
#pragma once

#include <map>
#include <memory>
#include <random>
#include <string>
#include <unordered_map>
#include <vector>

#include "common/core/config.h"
#include "common/sim/episode_core.h"
#include "common/sim/simulator.h"

namespace rdar::sim {

struct SumoOptions {
  double time_to_teleport_s = 120;       // SUMO --time-to-teleport (s; <0 disables)
  std::vector<std::string> extra_args;   // appended to the SUMO command line
  bool quiet = true;                     // --no-warnings, --no-step-log
  // Warm-start cache: when non-empty, the state after the warm-up of each (scenario, seed, step
  // length, warm-up steps, SUMO args) is saved there once (saveState, written to a temporary file
  // and renamed, so several processes may share the folder) and every episode — the first one
  // included — starts from load + loadState of it: reproducible and ~50 ms instead of the warm-up.
  std::string state_cache_dir;
  // Warm-up checkpoints (only with state_cache_dir): > 0 makes the warm-ups of one scenario share
  // their work. The traffic an episode starts in then depends on (scenario, seed % warmup_chains)
  // and the start time, not on the whole episode seed: per chain, a saved state every
  // warmup_checkpoint_s of simulated time from sim.warmup_s on, each computed from the previous
  // one (load + loadState + steps, under a file lock, so processes sharing the folder compute each
  // checkpoint once and every process gets the same files). An episode's warm-up then costs at
  // most one interval of steps instead of warmup_s + jitter. Episodes of one chain differ by their
  // start time (warmup_s + the seed's jitter in [0, sim.start_jitter_s)) and the ego's random
  // route. 0 = off: a full warm-up per (scenario, seed), with SUMO --seed = the episode seed.
  double warmup_checkpoint_s = 0;
  int warmup_chains = 1;                 // traffic realisations per scenario (≥ 1)
  // With warm-up checkpoints: true makes an episode start on its chain's newest checkpoint at or
  // before its warm-up time (load with the episode's SUMO --seed + loadState of the checkpoint):
  // no per-seed warm-up steps and no per-seed state file, so a seed's first episode costs what
  // every later one does. Starts per scenario: warmup_chains × (1 + start_jitter_s /
  // warmup_checkpoint_s); episodes from one start differ by the SUMO seed and the ego's route.
  // Changes which traffic a seed starts in (deterministically); false = the per-seed warm-up above.
  bool start_on_checkpoints = false;
  // Agents whose position is farther than this from the ego's centre are not read each step (m;
  // 0 = read every agent of the network). What an episode uses reaches ~180 m at most: the scene
  // radius, the expert's 80 m look-ahead, and agents within their 2.5 s yield horizon of a
  // junction ≤ 40 m ahead; so 0 or ≥ 200. Observations and events are the same either way (test).
  double read_radius_m = 0;
  // Extra vulnerable road users for any scenario (meant for user scenarios — a .sumocfg or
  // net + routes — that bring no cyclists or pedestrians); 0 = off (default). When > 0,
  // randomTrips.py adds one departure every extra_bike_period_s (bicycles, vClass bicycle, on any
  // lane that allows them — car lanes included) / extra_ped_period_s (pedestrians, only when the net
  // has lanes explicitly allowing pedestrians or crossings/walking areas; else skipped with a log
  // line) seconds over the whole network, departing in [begin, begin + extra_demand_duration_s)
  // (begin: the .sumocfg's <begin>, else 0). Generated once per (net file and its mtime, episode
  // seed, periods, begin, duration) into extra_demand_dir (temporary name + rename; shareable by
  // processes) and loaded as extra route files. Deterministic per seed.
  double extra_bike_period_s = 0;       // s between extra bicycle departures (0 = off)
  double extra_ped_period_s = 0;        // s between extra pedestrian departures (0 = off)
  // More city traffic of the same kind (randomTrips.py, same files, seeding and caching): cars
  // (vClass passenger, trips ≥ 200 m) and buses (vClass bus, ≥ 300 m), one departure every period
  // over the whole network; unroutable trips are dropped (--validate). 0 = off.
  double extra_car_period_s = 0;        // s between extra car departures (0 = off)
  double extra_bus_period_s = 0;        // s between extra bus departures (0 = off)
  // Sidewalks, crossings and walking areas guessed by netconvert for a net that has none
  // (city_demand.h NetWithSidewalks; cached in <extra_demand_dir>/nets per net file and mtime) and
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

// A junction link on the network, for building scripted routes (tests, evaluation design).
struct RouteThrough {
  std::vector<std::string> edges;  // run-up edges, the approach edge, the exit edge
  std::string stop_lane;           // incoming lane whose end is the stop line
  Vec2 stop_point;                 // centre of the stop line
  double stop_heading = 0;         // lane heading at the line (rad)
  double approach_length_m = 0;    // length of the approach lane
};

class SumoSimulator final : public Simulator {
 public:
  // FailedPrecondition-like Unavailable if another SumoSimulator lives in this process.
  static Result<std::unique_ptr<SumoSimulator>> Create(const SimOptions& options, const SumoOptions& sumo = {});
  ~SumoSimulator() override;

  Result<StepResult> Reset(const EpisodeRequest& request) override;
  Result<StepResult> Step(const Action& action) override;
  Result<Action> ExpertAction() const override;
  EpisodeSummary Summary() const override { return core_.summary(); }
  const scene::SceneSpec& spec() const override { return opt_.scene; }
  bool episode_running() const override { return core_.running(); }
  const TimeBudget* budget() const override { return &budget_; }

  // On the currently loaded network: a route through a link whose control is `c` (kCtrlRed:
  // any traffic light, kCtrlStopSign, kCtrlAllWayStop), straight on if possible, with at least
  // `run_up_m` of approach. NotFound when there is none. Deterministic.
  Result<RouteThrough> FindRouteThrough(scene::Control c, double run_up_m) const;
  // Changes event options (termination rules, stop zone) for the following steps and episodes.
  void SetEventOptions(const EventOptions& e) { opt_.events = e; core_.set_event_options(e); }
  // The network map of the loaded scenario (lanes, drivable area).
  const StaticMap* map() const { return map_.get(); }
  const RouteInfo& route() const { return core_.route(); }
  // Time spent in the last Step inside libsumo's simulationStep (s), for benchmarks.
  double last_sumo_step_s() const { return last_sumo_step_s_; }
  // Changes the warm-start cache folder for the following Resets ("" disables it).
  void SetStateCacheDir(std::string dir) { sumo_.state_cache_dir = std::move(dir); }
  // Changes SumoOptions::warmup_checkpoint_s / warmup_chains for the following Resets.
  void SetWarmupCheckpoints(double interval_s, int chains) {
    sumo_.warmup_checkpoint_s = interval_s;
    sumo_.warmup_chains = chains;
  }
  // Changes SumoOptions::read_radius_m from the next step on.
  void SetReadRadius(double m) { sumo_.read_radius_m = m; }
  // Changes SumoOptions::start_on_checkpoints for the following Resets.
  void SetStartOnCheckpoints(bool on) { sumo_.start_on_checkpoints = on; }
  // Changes the extra cyclist/pedestrian demand (SumoOptions::extra_*) for the following Resets.
  void SetExtraDemand(double bike_period_s, double ped_period_s, double duration_s = 3600) {
    sumo_.extra_bike_period_s = bike_period_s;
    sumo_.extra_ped_period_s = ped_period_s;
    sumo_.extra_demand_duration_s = duration_s;
  }
  // Changes SumoOptions::extra_demand_dir for the following Resets.
  void SetExtraDemandDir(std::string dir) { sumo_.extra_demand_dir = std::move(dir); }
  // Changes the extra cars/buses and sidewalk guessing (SumoOptions) for the following Resets.
  void SetCityDemand(double car_period_s, double bus_period_s, bool add_sidewalks) {
    sumo_.extra_car_period_s = car_period_s;
    sumo_.extra_bus_period_s = bus_period_s;
    if (add_sidewalks != sumo_.add_sidewalks) loaded_key_.clear();  // another net: rebuild the map
    sumo_.add_sidewalks = add_sidewalks;
  }
  // Whether the last Reset started from a cached state file (false: it ran the warm-up).
  bool last_reset_from_cache() const { return last_reset_from_cache_; }
  // SUMO steps the last Reset simulated before inserting the ego (warm-up and checkpoints; 0 when
  // it started from a cached state): what the state cache saves, counted rather than timed.
  int last_reset_warmup_steps() const { return last_reset_warmup_steps_; }
  // Ego insertion attempts of the last Reset (each costs at least one SUMO step).
  int last_reset_insert_attempts() const { return last_reset_insert_attempts_; }

 private:
  SumoSimulator(const SimOptions& options, const SumoOptions& sumo);
  struct LinkInfo {
    std::string to, via;
    char state = 'O';
    char dir = 's';
    int signal = -1;
  };
  struct TypeInfo {
    double length, width;
    scene::AgentType type;
  };
  Status LoadScenario(const EpisodeRequest& r);
  // Adds the extra bicycle/pedestrian route files (generated on first use) to the SUMO args.
  Status AddExtraDemand(const EpisodeRequest& r, std::vector<std::string>* args);
  void DefineEgoType();
  // libsumo's loadState / n warm-up steps / saveState (atomic rename), timed into the budget.
  void LoadState(const std::string& file);
  void WarmSteps(int n);
  Status SaveState(const std::string& file);
  // Cache file of the state after `warm_steps` of warm-up; `tag` tells episode states ("s", per
  // seed) from checkpoints ("c", per chain).
  std::string StatePath(const std::string& scenario, const char* tag, uint64_t seed, int warm_steps) const;
  // Leaves the simulation `warm` steps into chain `seed % warmup_chains`, loaded from the newest
  // checkpoint at or before it (computing missing checkpoints first) plus the remaining steps.
  Status WarmFromCheckpoints(const EpisodeRequest& req, int base_steps, int warm);
  // Leaves the simulation at the seed's own warm-up state (cached per seed when the cache is on).
  Status StartFromSeedState(const EpisodeRequest& req, int base_steps, int warm);
  // Path of the newest checkpoint at or before `warm` of the request's chain, computing missing
  // ones first under the chain's file lock (*computed: whether this call ran SUMO for it, which
  // leaves the simulation in another state).
  Result<std::string> EnsureCheckpoint(const EpisodeRequest& req, int base_steps, int warm, bool* computed);
  Status BuildMap();
  Result<RouteInfo> BuildRoute(const std::vector<std::string>& edges, int* depart_lane) const;
  Result<std::vector<std::string>> RandomRoute(std::mt19937_64& rng, int insert_attempt) const;
  Status InsertEgo(const EpisodeRequest& r, std::mt19937_64& rng);
  void ReadWorld(WorldState* w);
  void ReadSignals(std::vector<scene::Control>* s) const;
  EgoKinematics ReadSumoEgo(const EgoKinematics* prev) const;
  const TypeInfo& TypeOf(const std::string& type_id, bool person);

  SimOptions opt_;
  SumoOptions sumo_;
  EpisodeCore core_;
  std::string loaded_key_;  // scenario whose map is built
  std::unique_ptr<StaticMap> map_;
  std::unordered_map<std::string, std::vector<LinkInfo>> links_;
  // Internal lane → the internal lanes that cross or merge with it (Lane::getInternalFoes, read
  // at load time), sorted; the expert's right-of-way data (JunctionPass).
  std::unordered_map<std::string, std::vector<std::string>> internal_foes_;
  std::unordered_map<std::string, double> lane_length_, lane_speed_, lane_width_;
  std::unordered_map<std::string, std::vector<Vec2>> lane_shape_;
  std::unordered_map<std::string, std::vector<std::string>> edge_car_lanes_;  // rightmost first
  std::vector<std::string> car_edges_;
  std::vector<std::string> tls_ids_;
  std::vector<std::vector<int>> tls_signal_of_link_;  // tls → link index → signal
  std::vector<std::pair<int, int>> signals_;          // signal → (tls, link index)
  std::map<std::pair<std::string, std::string>, int> signal_of_;  // (from, to lane) → signal
  std::unordered_map<std::string, TypeInfo> types_;
  std::unordered_map<std::string, std::vector<std::string>> extra_routes_;  // demand key → route files
  EgoMode mode_ = EgoMode::kPolicy;
  EgoKinematics ego_;
  WorldState world_;
  int route_counter_ = 0;
  double last_sumo_step_s_ = 0;
  TimeBudget budget_;
  bool last_reset_from_cache_ = false;
  int last_reset_warmup_steps_ = 0;
  int last_reset_insert_attempts_ = 0;
  bool loaded_ = false;
};

}  // namespace rdar::sim
