// The simulator-independent half of an episode: the static map (lanes, drivable area), the ego
// route with its stop lines, the agent slot map, observation extraction, driving
// events, comfort and reward (the paper's Table 1 metrics) and the expert controller. SumoSimulator and FakeSimulator fill
// a WorldState each step and let EpisodeCore do the rest, so both produce identical semantics.
// Not thread-safe; owned by one simulator.
#pragma once

#include <memory>
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "common/scene/scene_spec.h"
#include "common/sim/ego_model.h"
#include "common/sim/geometry.h"
#include "common/sim/sim_options.h"
#include "common/sim/simulator.h"

namespace rdar::sim {

// One lane for road tokens. `signal` indexes WorldState::signals (dynamic control at its end),
// -1 when static_control applies.
struct LaneInfo {
  std::string id;
  Polyline centre;
  double width = 3.2;
  scene::LaneKind kind = scene::kLaneCar;
  int signal = -1;
  scene::Control static_control = scene::kCtrlNone;
};

// Lanes, a grid over them, and the drivable area. Built once per network.
class StaticMap {
 public:
  explicit StaticMap(double offroad_tolerance_m) : drivable_(20.0, offroad_tolerance_m), grid_(kCell) {}
  // Adds a lane; car lanes also join the drivable area.
  void AddLane(LaneInfo lane);
  void AddJunction(const std::vector<Vec2>& polygon) { drivable_.AddPolygon(polygon); }
  // Drivable area only (no road token): e.g. a junction-internal car lane.
  void AddDrivableLane(const std::vector<Vec2>& centreline, double width_m) { drivable_.AddLane(centreline, width_m); }
  const std::vector<LaneInfo>& lanes() const { return lanes_; }
  const DrivableArea& drivable() const { return drivable_; }
  // Indices of lanes with a segment possibly within r of p (coarse; callers check distance).
  void LanesNear(const Vec2& p, double r, std::vector<int>* out) const;

 private:
  static constexpr double kCell = 30.0;
  std::vector<LaneInfo> lanes_;
  DrivableArea drivable_;
  BoxGrid grid_;
};

// A stop line on the ego route, at arc length s (the end of an incoming lane).
struct StopLine {
  double s = 0;
  int signal = -1;  // index into WorldState::signals, or -1: static_control
  scene::Control static_control = scene::kCtrlNone;
  std::string lane;  // incoming lane id
  Vec2 point;        // centre of the line
};

// The ego's passage through one junction: the arc length where its internal lanes begin and the
// simulator's lane ids whose paths cross or merge with them (SUMO Lane::getInternalFoes).
struct JunctionPass {
  double s_begin = 0;
  std::vector<std::string> foe_lanes;  // sorted
};
// The expert yields for the next junction only when its entry is this close (m); π^D's
// right-of-way interaction features use the same range.
inline constexpr double kYieldRangeM = 40.0;
// The expert's look-ahead for the nearest agent on its path (m, centre to centre).
inline constexpr double kExpertHorizonM = 80.0;

struct RouteInfo {
  Polyline line;                      // centreline of the lanes the ego follows
  std::vector<StopLine> stops;        // sorted by s
  std::vector<JunctionPass> junctions;  // sorted by s_begin (empty: no right-of-way data, e.g. the fake simulator)
  // (s_begin, m/s), sorted: every lane of the route, junction-internal lanes included (SUMO gives
  // a turn its own lower limit).
  std::vector<std::pair<double, double>> speed_limits;
  std::vector<std::string> edges;
  int turnarounds = 0;  // U-turn links on the route (SUMO link direction 't')
  // The limit in force at s (m/s).
  double SpeedLimitAt(double s) const;
  // The speed allowed at s when every lower limit ahead is to be reached braking at `decel_mps2`:
  // min(SpeedLimitAt(s), min over later limits (s_i, v_i) of sqrt(v_i² + 2·decel·(s_i − s))).
  double AllowedSpeedAt(double s, double decel_mps2) const;
};

// One agent this step (world frame; centre of its box).
struct AgentState {
  std::string key;  // simulator id, unique in the episode
  scene::AgentType type = scene::kTypeCar;
  Pose centre;
  double speed = 0;
  double length = 4.5, width = 1.8;
  // Vehicles in a lane-based simulator (empty otherwise): the lane it is on and, when it is near
  // the end of a normal lane, the junction-internal lane it enters next with its distance to the
  // lane end (m). The expert's right-of-way check reads them.
  std::string lane, next_internal;
  double to_lane_end_m = 1e9;
};

struct WorldState {
  double time = 0;
  std::vector<AgentState> agents;
  std::vector<scene::Control> signals;  // current control of every dynamic signal index
};

// Slot assignment: an agent keeps its slot while present; a slot freed at step t is not given to
// another agent at step t; agent ids are episode-unique per simulator key.
class SlotMap {
 public:
  explicit SlotMap(int max_slots = 128) { Clear(max_slots); }
  void Clear(int max_slots);
  // `present` are the keys observed at `step`, nearest first. Fills slot_of (index into present →
  // slot or -1 when no slot is left).
  void Update(int step, const std::vector<const std::string*>& present, std::vector<int>* slot_of);
  int IdOf(const std::string& key) const;

 private:
  std::vector<std::string> holder_;  // slot → key ("" free)
  std::vector<int> freed_at_;        // slot → step it was freed
  std::unordered_map<std::string, int> slot_;
  std::unordered_map<std::string, int> id_;
  int next_id_ = 0;
};

// Comfort score of one step from the realised motion (1 = within all limits).
double ComfortScore(const ComfortOptions& o, double lon_accel, double lat_accel, double lon_jerk,
                    double jerk_mag, double yaw_rate, double yaw_accel);

class EpisodeCore {
 public:
  explicit EpisodeCore(const SimOptions& options);

  // Starts an episode on `map` (kept by pointer; must outlive the episode).
  void Begin(const StaticMap* map, RouteInfo route, const EgoKinematics& ego, const WorldState& world,
             int episode_steps, double sim_time);
  // After the world advanced one step: events, reward, done and the new observation. `signals_before`
  // are the signal states the ego saw before the step (a crossing is judged against them).
  void Advance(const EgoKinematics& ego, const WorldState& world, const std::vector<scene::Control>& signals_before,
               const Action& applied, StepResult* out);
  // Fills out->scene/ego/expert_action for the current state (used by Begin/Advance); with the
  // expert off (set_expert) expert_action is left zero.
  void Observe(const WorldState& world, StepResult* out);
  // Whether Observe computes the expert's action and the reaches below cover what it looks at
  // (default on). Off (a sim_worker: its answers carry no expert action), DetailReachM is the
  // observation's and the contact test's reach only, and JunctionsInYieldReach gives no junction:
  // the scene, events and reward are the same, and a simulator may read fewer agents. Expert()
  // itself then sees only what was read. Takes effect at once: a simulator changes it only
  // between episodes, before it reads the next one's start (SumoSimulator::Reset).
  void set_expert(bool on) { expert_on_ = on; }
  bool expert() const { return expert_on_; }
  Action Expert(const WorldState& world) const;
  // Simulator::ExpertAction for a simulator whose world is `world`: Expert(world), or Aborted when
  // no episode runs or the expert is off (its view was not read).
  Result<Action> CheckedExpert(const WorldState& world) const;
  // The next junction on the route the front has not entered (index into route.junctions, -1:
  // none), and whether `a` conflicts with the ego's passage through it (expert right of way).
  int NextJunctionIndex() const;
  bool Conflicts(const JunctionPass& j, const AgentState& a) const;
  // Centre distance from the ego's centre (m) beyond which an agent is neither observed (the
  // scene's agent radius), followed by the expert (kExpertHorizonM, when it is on) nor touched
  // (Contacts): beyond it only Conflicts uses it (the expert's, when it is on). A simulator need
  // not read more of such an agent than decides FarAgentMayConflict, nor report it when that is
  // false: the episode is the same.
  double DetailReachM() const;
  // Whether an agent beyond DetailReachM can conflict with the ego's passage through a junction:
  // a vehicle moving at `speed` (m/s) ≥ yield_min_speed_mps, on a junction-internal lane
  // (`internal`) or within its yield horizon of its lane's end (`to_lane_end_m`).
  bool FarAgentMayConflict(double speed, bool internal, double to_lane_end_m) const;
  // The junctions (indices into route().junctions) whose right of way an expert action may weigh
  // from now until the front has advanced to `next` (the ego's state after the coming step): the
  // next junction the front has not entered, within kYieldRangeM, now or after Advance(next, …).
  // Beyond DetailReachM an agent can change the episode only if it Conflicts with one of them.
  // False (and `out` untouched) while no episode runs: then every junction may be weighed. With
  // the expert off, none while an episode runs (true, `out` empty).
  bool JunctionsInYieldReach(const EgoKinematics& next, std::vector<int>* out) const;
  // The junctions whose right of way the observation's conflict flag (the next junction within the
  // scene's road_radius_m) or an expert action (JunctionsInYieldReach) may weigh from now until the
  // front has advanced to `next`. An agent on none of their approach lanes (a foe lane, or a lane
  // with a link via one) never Conflicts, whatever its lane position and route: a simulator need
  // not read those. False (and `out` untouched) while no episode runs.
  bool JunctionsInConflictReach(const EgoKinematics& next, std::vector<int>* out) const;
  // Ends the episode early with a reason (sim error).
  void Fail(const std::string& reason, StepResult* out);

  const EpisodeSummary& summary() const { return summary_; }
  const RouteInfo& route() const { return route_; }
  const EgoKinematics& ego() const { return ego_; }
  double route_s() const { return s_front_; }
  int step() const { return step_; }
  bool running() const { return running_; }
  const SimOptions& options() const { return opt_; }
  // Takes effect from the next Begin/Advance (tolerance: from the next map build).
  void set_event_options(const EventOptions& e) { opt_.events = e; }
  // Takes effect from the next Begin/Advance.
  void set_expert_options(const ExpertOptions& e) { opt_.expert = e; }
  OrientedBox EgoBox(const EgoKinematics& e) const {
    return {e.centre.p, e.centre.yaw, opt_.ego.length_m, opt_.ego.width_m};
  }
  // The keys of the agents whose boxes overlap the ego's box at `ego` (Advance's collision test:
  // a contact that is new since the previous step is a collision). A start where this is not
  // empty would collide at the first step whatever the ego does.
  std::vector<std::string> Contacts(const EgoKinematics& ego, const WorldState& world) const;

 private:
  // The junctions whose s_begin may come within `reach_m` of the front by `next` (JunctionsIn*Reach).
  bool JunctionsAhead(const EgoKinematics& next, double reach_m, std::vector<int>* out) const;
  double ProjectFront(const EgoKinematics& e, double s_hint) const;
  int NextStopIndex() const;
  scene::Control StopControl(const StopLine& sl, const std::vector<scene::Control>& signals) const;

  SimOptions opt_;
  bool expert_on_ = true;  // set_expert
  const StaticMap* map_ = nullptr;
  RouteInfo route_;
  EgoKinematics ego_;
  double prev_accel_ = 0, prev_lat_accel_ = 0, prev_yaw_rate_ = 0;
  double s_front_ = 0;
  int step_ = 0;
  int episode_steps_ = 50;
  bool running_ = false;
  double time_ = 0;
  std::vector<double> min_speed_in_zone_;  // per stop line
  std::unordered_set<std::string> contacts_;
  SlotMap slots_;
  EpisodeSummary summary_;
  double comfort_sum_ = 0;
  std::vector<int> scratch_lanes_;
};

}  // namespace rdar::sim
