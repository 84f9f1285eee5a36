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
#include <unordered_set>
#include <vector>

#include "common/core/config.h"
#include "common/sim/command_runner.h"
#include "common/sim/episode_core.h"
#include "common/sim/extra_demand.h"
#include "common/sim/simulator.h"
#include "common/sim/state_store.h"
#include "common/sim/sumo_home.h"
#include "common/sim/sumo_options.h"

namespace rdar::sim {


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
  void SetExpert(bool on) override { expert_next_ = on; }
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
  // Changes the expert's options (right of way, car following) from the next Reset on.
  void SetExpertOptions(const ExpertOptions& e) { opt_.expert = e; core_.set_expert_options(e); }
  // The network map of the loaded scenario (lanes, drivable area).
  const StaticMap* map() const { return map_.get(); }
  const RouteInfo& route() const { return core_.route(); }
  // Time spent in the last Step inside libsumo's simulationStep (s), for benchmarks.
  double last_sumo_step_s() const { return last_sumo_step_s_; }
  // Changes the warm-start cache folder for the following Resets ("" disables it).
  void SetStateCacheDir(std::string dir) { sumo_.state_cache_dir = std::move(dir); }
  // Changes SimOptions::warmup_s / start_jitter_s (s) for the following Resets.
  void SetWarmup(double warmup_s, double start_jitter_s) {
    opt_.warmup_s = warmup_s;
    opt_.start_jitter_s = start_jitter_s;
  }
  // Changes SumoOptions::warmup_checkpoint_s / warmup_chains for the following Resets.
  void SetWarmupCheckpoints(double interval_s, int chains) {
    sumo_.warmup_checkpoint_s = interval_s;
    sumo_.warmup_chains = chains;
  }
  // Changes SumoOptions::read_radius_m from the next step on.
  void SetReadRadius(double m) { sumo_.read_radius_m = m; }
  // Changes SumoOptions::sumo_collision_check for the following Resets.
  void SetSumoCollisionCheck(bool on) { sumo_.sumo_collision_check = on; }
  // Changes SumoOptions::xml_validation from the next Reset on.
  void SetXmlValidation(std::string scheme) { sumo_.xml_validation = std::move(scheme); }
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
  // Changes the extra demand by density (SumoOptions::extra_*_per_km_h) for the following Resets.
  void SetDemandDensity(double car_per_km_h, double bus_per_km_h, double bike_per_km_h, double ped_per_km_h) {
    sumo_.extra_car_per_km_h = car_per_km_h;
    sumo_.extra_bus_per_km_h = bus_per_km_h;
    sumo_.extra_bike_per_km_h = bike_per_km_h;
    sumo_.extra_ped_per_km_h = ped_per_km_h;
  }
  // Whether the last Reset started from a cached state file (false: it ran the warm-up).
  bool last_reset_from_cache() const { return last_reset_from_cache_; }
  // Whether the last Reset began in the previous episode's traffic (EpisodeRequest::continue_traffic).
  bool last_reset_continued() const { return last_reset_continued_; }
  // SUMO steps the last Reset simulated before inserting the ego (warm-up and checkpoints; 0 when
  // it started from a cached state): what the state cache saves, counted rather than timed.
  int last_reset_warmup_steps() const { return last_reset_warmup_steps_; }
  // The warm-up state file the last Reset loaded ("" when it loaded none), e.g. for a benchmark's
  // peer that starts a `sumo` from the same state.
  const std::string& last_reset_state_file() const { return last_reset_state_file_; }
  // Ego insertion attempts of the last Reset (each costs at least one SUMO step).
  int last_reset_insert_attempts() const { return last_reset_insert_attempts_; }
  // Of those, the attempts whose random route the ego could not drive (not one chain of lane links).
  int last_reset_route_refusals() const { return last_reset_route_refusals_; }
  // Of those, the attempts given up because the inserted ego's box overlapped a road user.
  int last_reset_overlap_refusals() const { return last_reset_overlap_refusals_; }
  // Times this episode SUMO's record of the lanes behind the policy ego turned unsafe and was set
  // anew (stale_back_lanes.h; SumoSimulator::Step).
  int ego_back_refreshes() const { return ego_back_refreshes_; }
  // For tests: with `on`, every read of the world that left road users unread (not listed near
  // the ego, or beyond the detail reach off the junctions' approach lanes) is followed by a full
  // read of the same state; a differing agent list counts as a mismatch.
  void SetCheckFarReads(bool on) { check_far_reads_ = on; }
  long far_read_mismatches() const { return far_read_mismatches_; }
  long far_reads_skipped() const { return far_reads_skipped_; }  // agent reads left out, in total
  // Vehicles beyond the detail reach reported because they may conflict at a junction in yield
  // reach, in total (ReadWorld; the reads that the far-agent tests must exercise).
  long far_conflict_reads() const { return far_conflict_reads_; }

 private:
  class Engine;  // WarmupEngine over libsumo
  SumoSimulator(const SimOptions& options, const SumoOptions& sumo, std::string sumo_home);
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
  // A fresh load of episode `r`'s scenario, at its begin or from `state_file` (WarmupEngine::Start);
  // the map is rebuilt when the scenario changed.
  Status LoadScenario(const EpisodeRequest& r, const std::string& state_file = "");
  // SUMO's command line for episode `r` (scenario files, extra demand, options).
  Status SumoArgs(const EpisodeRequest& r, std::vector<std::string>* args);
  // The state after `steps` steps of a fresh load of `r`, written to `file` by the sumo program in
  // a new process (WarmupEngine::FreshState).
  Status FreshState(const EpisodeRequest& r, int steps, const std::string& file);
  std::string FreshSumoProgram() const;
  void DefineEgoType();
  // The warm-start cache of sumo_.state_cache_dir (null when it is ""), made anew when it changes.
  StateStore* Store();
  Status BuildMap();
  // Adds to the drivable area what the ego's body sweeps through every car connection when SUMO
  // drives it (see the .cc); `lanes` sorted. Returns the number of boxes added.
  size_t AddSweptConnections(const std::vector<std::string>& lanes);
  Result<RouteInfo> BuildRoute(const std::vector<std::string>& edges, int* depart_lane) const;
  // The junction-internal lanes a connection drives through, in order (its via lane and the next
  // ones of a split connection), up to 8.
  std::vector<std::string> InternalLanesOf(const LinkInfo& link) const;
  Result<std::vector<std::string>> RandomRoute(std::mt19937_64& rng, int insert_attempt) const;
  Status InsertEgo(const EpisodeRequest& r, std::mt19937_64& rng);
  // `use_shortcuts` false: every road user is listed and decided by its own reads, none left out
  // unread (SetCheckFarReads' reference).
  void ReadWorld(WorldState* w, bool use_shortcuts = true);
  void ReadSignals(std::vector<scene::Control>* s) const;
  EgoKinematics ReadSumoEgo(const EgoKinematics* prev) const;
  const TypeInfo& TypeOf(const std::string& type_id, bool person);
  // SUMO's record of the lanes behind the policy ego (stale_back_lanes.h). NoteEgoBack: SUMO has just
  // set them afresh for the ego at `pos` on `lane`. KeepEgoBackSafe, after each step: on the same
  // internal lane as before the step SUMO left them as they were; when they turned unsafe, has SUMO
  // set them anew (the ego leaves the lane and comes back, two moveTo) — an error if it cannot.
  void NoteEgoBack(const std::string& lane, double pos);
  Status KeepEgoBackSafe();
  // Lengths of the lanes behind `lane` that a car's back reaches `back_m` behind its start, nearest
  // first, along the lanes the ego came by.
  std::vector<double> LanesBehind(const std::string& lane, double back_m) const;

  SimOptions opt_;
  SumoOptions sumo_;
  EpisodeCore core_;
  bool expert_next_ = true;  // SetExpert: applied to core_ at the next Reset
  std::string loaded_key_;  // scenario whose map is built
  std::unique_ptr<StaticMap> map_;
  std::unordered_map<std::string, std::vector<LinkInfo>> links_;
  // Lane → the lanes a vehicle enters it from (links_ backwards: a link's internal lane if it has
  // one, else its lane), sorted.
  std::unordered_map<std::string, std::vector<std::string>> lane_preds_;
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
  // This episode's agents (vehicle id, "p:" + person id) → their entry of types_ (a type is fixed
  // for an agent's life; cleared with every Reset and map).
  std::unordered_map<std::string, const TypeInfo*> agent_types_;
  // Per junction of this episode's route (empty until ReadWorld needs them; cleared by Reset):
  // the lanes on which a vehicle may conflict there, sorted: its foe lanes and the lanes with a
  // link into one.
  std::vector<std::vector<std::string>> junction_approach_;
  // Some junctions of the route (indices into junction_approach_) and their approach lanes, sorted,
  // each once; rebuilt by UpdateApproachLanes only when the junctions change (they change a few
  // times per episode, the reads happen every step) or junction_approach_ was rebuilt.
  struct JunctionLanes {
    std::vector<int> junctions;
    std::vector<std::string> lanes;
    bool valid = false;
  };
  // `u` for these `junctions`.
  void UpdateApproachLanes(const std::vector<int>& junctions, JunctionLanes* u) const;
  // ReadWorld's: the junctions in yield reach (EpisodeCore::JunctionsInYieldReach) with their
  // approach lanes, and the vehicles on those lanes; the junctions in conflict reach
  // (EpisodeCore::JunctionsInConflictReach) with theirs: only a vehicle on one of those has its
  // lane position and route read.
  std::vector<int> reach_scratch_;
  JunctionLanes yield_lanes_, conflict_lanes_;
  std::unordered_set<std::string> approach_vehicles_;
  // The road users near the ego, from the edges around it (ReadWorld in an episode): every lane's
  // box, grown by how far a road user on it may be from its centreline (BuildMap), in a grid.
  struct NearLane {
    int edge;               // its edge's index in near_edge_ids_
    double x0, y0, x1, y1;  // the grown box
  };
  static constexpr double kNearCellM = 50.0;
  std::vector<NearLane> near_lanes_;
  std::vector<std::string> near_edge_ids_;  // the edges of near_lanes_, each once
  BoxGrid near_grid_{kNearCellM};  // near_lanes_ indices
  std::vector<int> near_candidates_;  // EdgesNear's scratch
  // The edges (near_edge_ids_ indices) of the lanes whose grown box is within r of p, each once.
  void EdgesNear(const Vec2& p, double r, std::vector<int>* edges);
  // The vehicles (but the ego) and the persons on those edges, with every approach vehicle
  // (approach_vehicles_) and every parked one (parked_), each list sorted by id as
  // Vehicle::getIDList and Person::getIDList sort them.
  void ListNear(const Vec2& p, double r, std::vector<std::string>* vehicles, std::vector<std::string>* persons);
  std::vector<int> near_edges_;
  std::vector<std::string> near_vehicle_ids_, near_person_ids_;
  // ReadWorld's near listing: whether every road user of this episode was typed (the longest
  // types bound the query of ListNear) and the parked vehicles found, and the simulation time of
  // the last near read (the departures and parking changes of every step since are applied).
  bool near_valid_ = false;
  double near_time_ = 0;
  std::unordered_set<std::string> parked_;  // vehicles parked off their lane (not on any edge's list)
  double vehicle_length_max_ = 0, person_length_max_ = 0;  // the longest type of any road user typed (TypeOf), m
  bool check_far_reads_ = false;
  long far_read_mismatches_ = 0, far_reads_skipped_ = 0, far_conflict_reads_ = 0;
  std::unique_ptr<DirectoryStateStore> store_;
  std::string sumo_home_;
  std::unique_ptr<CommandRunner> runner_;  // runs randomTrips.py for extra_demand_, sumo for FreshState
  ExtraDemand extra_demand_;
  EgoMode mode_ = EgoMode::kPolicy;
  EgoKinematics ego_;
  WorldState world_;
  int route_counter_ = 0;
  // The policy ego's front lane after the last step, how far its back reached behind that lane's
  // start when SUMO last set the ego's further lanes, and their lengths then (stale_back_lanes.h).
  struct EgoBack {
    std::string lane;
    double back_m = 0;
    std::vector<double> behind_m;
  };
  EgoBack ego_back_;
  std::vector<std::string> ego_route_edges_;  // this episode's
  std::vector<std::string> ego_lanes_seen_;   // front lanes of this episode, in order, no repeats
  int ego_back_refreshes_ = 0;                // KeepEgoBackSafe's moveTo pairs, this episode
  double last_sumo_step_s_ = 0;
  TimeBudget budget_;
  bool last_reset_from_cache_ = false;
  bool last_reset_continued_ = false;
  // The simulation holds a started episode's traffic that a continue_traffic Reset may go on
  // with: of this scenario and mode (false after a failed start or a simulator error).
  bool can_continue_ = false;
  std::string running_scenario_;
  EgoMode running_mode_ = EgoMode::kPolicy;
  int last_reset_warmup_steps_ = 0;
  std::string last_reset_state_file_;
  int last_reset_insert_attempts_ = 0;
  int last_reset_route_refusals_ = 0;
  int last_reset_overlap_refusals_ = 0;
  bool loaded_ = false;
};

}  // namespace rdar::sim
