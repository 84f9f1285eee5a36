// EpisodeCore pieces: slot map rules, comfort score, options validation.
#include "common/sim/episode_core.h"

#include <cmath>
#include <string>

#include <gtest/gtest.h>

namespace rdar::sim {
namespace {

std::vector<const std::string*> Ptrs(const std::vector<std::string>& v) {
  std::vector<const std::string*> p;
  for (const auto& s : v) p.push_back(&s);
  return p;
}

TEST(SlotMap, StableSlotsUniqueIdsNoImmediateReuse) {
  SlotMap m(3);
  std::vector<int> slot;
  std::vector<std::string> a = {"a", "b", "c"};
  m.Update(0, Ptrs(a), &slot);
  EXPECT_EQ(slot, (std::vector<int>{0, 1, 2}));
  // Order changes, b leaves, d arrives: a and c keep their slots, d may not take b's freed slot.
  std::vector<std::string> b = {"c", "d", "a"};
  m.Update(1, Ptrs(b), &slot);
  EXPECT_EQ(slot[0], 2);
  EXPECT_EQ(slot[2], 0);
  EXPECT_EQ(slot[1], -1);  // slot 1 was freed at this step, no other free slot
  m.Update(2, Ptrs(b), &slot);
  EXPECT_EQ(slot[1], 1);   // one step later it may be reused
  EXPECT_EQ(m.IdOf("a"), 0);
  EXPECT_EQ(m.IdOf("b"), 1);
  EXPECT_EQ(m.IdOf("d"), 3);  // ids are never reused
}

TEST(Comfort, InsideLimitsIsOneOutsideDecays) {
  ComfortOptions o;
  EXPECT_DOUBLE_EQ(ComfortScore(o, 1.0, 1.0, 1.0, 2.0, 0.3, 0.5), 1.0);
  const double one_bad = ComfortScore(o, -6.0, 0, 0, 0, 0, 0);  // braking beyond -4.05
  EXPECT_LT(one_bad, 1.0);
  EXPECT_GT(one_bad, 5.0 / 6.0 - 1e-9);
  EXPECT_NEAR(ComfortScore(o, 0, 0, 0, 0, 2 * 0.95, 0), 5.0 / 6.0, 1e-12);  // yaw rate at 2× limit → term 0
  o.weights = {0, 0, 0, 0, 1, 0};
  EXPECT_NEAR(ComfortScore(o, 0, 0, 0, 0, 1.425, 0), 0.5, 1e-12);
}

TEST(SimOptions, DefaultsValidateAndErrorsNameKeys) {
  SimOptions o;
  EXPECT_TRUE(o.Validate().ok()) << o.Validate();
  o.episode_steps = 0;
  Status s = o.Validate();
  EXPECT_TRUE(s.IsOutOfRange());
  EXPECT_NE(s.message().find("sim.episode_steps"), std::string::npos);
  SimOptions p;
  p.comfort.weights = {1, 2};
  EXPECT_FALSE(p.Validate().ok());
}

TEST(SimOptions, LoadFromYamlRejectsUnknownKey) {
  YAML::Node n = YAML::Load("episode_steps: 80\nreward: {collision: 3}\nego: {length_m: 5}\n");
  ConfigSection s(n, "sim.yaml", "sim");
  SimOptions o;
  ASSERT_TRUE(LoadAndValidate(s, &o).ok());
  EXPECT_EQ(o.episode_steps, 80);
  EXPECT_DOUBLE_EQ(o.reward.collision, 3);
  EXPECT_DOUBLE_EQ(o.ego.length_m, 5);
  YAML::Node bad = YAML::Load("reward: {colision: 3}\n");
  ConfigSection sb(bad, "sim.yaml", "sim");
  SimOptions ob;
  Status st = LoadAndValidate(sb, &ob);
  EXPECT_FALSE(st.ok());
  EXPECT_NE(st.message().find("colision"), std::string::npos) << st;
}

// More agents in range than slots: the ones nearest to the ego's path are observed. A car stopped
// 35 m ahead on the route is seen although 20 pedestrians beside and behind the ego are nearer to
// it (first-come slots hid such a car until 15 m); the farthest pedestrians are left out.
// 300 m straight east from the origin, speed limit 13.9 m/s.
RouteInfo StraightRoute() {
  RouteInfo route;
  route.line = Polyline({Vec2(0, 0), Vec2(300, 0)});
  route.speed_limits = {{0.0, 13.9}};
  return route;
}

TEST(EpisodeCore, FullSceneKeepsTheAgentsNearestToThePath) {
  SimOptions o;
  o.scene.max_agents = 8;
  EpisodeCore core(o);
  RouteInfo route = StraightRoute();
  EgoKinematics ego;
  ego.centre = Pose{Vec2(2.75, 0), 0.0};  // front bumper at s = 5
  ego.speed = 10;
  WorldState world;
  for (int i = 0; i < 20; ++i) {  // pedestrians 6–15 m beside / behind the ego
    AgentState a;
    a.key = "ped" + std::to_string(i);
    a.type = scene::kTypePedestrian;
    a.centre = Pose{Vec2(2.75 - 6.0 + 0.5 * i, (i % 2 ? 1 : -1) * (6.0 + 0.4 * i)), 0.0};
    a.length = 0.3;
    a.width = 0.5;
    world.agents.push_back(a);
  }
  AgentState car;
  car.key = "car_ahead";
  car.centre = Pose{Vec2(40.0, 0.2), 0.0};
  world.agents.push_back(car);
  core.Begin(nullptr, route, ego, world, 10, 0.0);
  StepResult r;
  core.Observe(world, &r);
  ASSERT_EQ(r.scene.num_agents(), 8);
  bool car_seen = false;
  for (int k = 0; k < o.scene.max_agents; ++k) {
    if (!r.scene.agent_mask[k]) continue;
    const float* f = r.scene.agent(k, o.scene.agent_dim());
    if (f[scene::kAgType0 + scene::kTypeCar] > 0.5f) {
      car_seen = true;
      EXPECT_NEAR(f[scene::kAgX], 40.0 - 2.75, 1e-3);
    } else {
      EXPECT_LT(std::hypot(f[scene::kAgX], f[scene::kAgY]), 10.5);  // only the nearest pedestrians
    }
  }
  EXPECT_TRUE(car_seen);
}


// Contacts is Advance's collision test (Advance takes a new contact for a collision): what overlaps
// the ego's box at the start, which SumoSimulator refuses, would be a collision at the first step.
TEST(EpisodeCore, ContactsAreTheAgentsOverlappingTheEgoBox) {
  SimOptions o;
  EpisodeCore core(o);
  EgoKinematics ego;
  ego.centre = Pose{Vec2(2.75, 0), 0.0};
  WorldState world;
  auto agent = [&](const std::string& key, double x, double y, double len, double wid) {
    AgentState a;
    a.key = key;
    a.centre = Pose{Vec2(x, y), 0.0};
    a.length = len;
    a.width = wid;
    world.agents.push_back(a);
  };
  agent("ped_on_the_bonnet", 4.5, 0.5, 0.3, 0.5);
  agent("ped_beside", 2.75, o.ego.width_m / 2 + 0.4, 0.3, 0.5);
  agent("car_ahead", 2.75 + o.ego.length_m + 0.2 + 2.0, 0, 4.0, 1.8);  // 0.2 m gap
  EXPECT_EQ(core.Contacts(ego, world), std::vector<std::string>{"ped_on_the_bonnet"});
  world.agents.erase(world.agents.begin());
  EXPECT_TRUE(core.Contacts(ego, world).empty());
}


// A route: 30 m straight east, a quarter circle of radius 8 m turning right, 30 m straight south.
RouteInfo TightRightTurn() {
  RouteInfo route;
  std::vector<Vec2> pts = {Vec2(0, 0)};
  for (int i = 0; i <= 30; ++i) pts.emplace_back(30.0 + 8.0 * std::sin(i * M_PI / 60), -8.0 + 8.0 * std::cos(i * M_PI / 60));
  pts.emplace_back(38.0, -40.0);
  route.line = Polyline(pts);
  route.speed_limits = {{0.0, 7.0}};
  return route;
}

TEST(EpisodeCore, ExpertTracksATightTurnWithoutCuttingTheCorner) {
  SimOptions o;
  const RouteInfo route = TightRightTurn();
  EgoKinematics ego;
  ego.centre = Pose{Vec2(2.75, 0), 0.0};
  ego.speed = 7.0;
  const WorldState world;
  double worst = 0, turned = 0;
  for (int step = 0; step < 45; ++step) {  // 7 m/s × 9 s: through the turn and onto the straight
    EpisodeCore core(o);
    core.Begin(nullptr, route, ego, world, 100, 0.0);
    const Action a = core.Expert(world);
    ego = StepEgo(ego, a, o.step_s, o.ego);
    // The centre's distance from the path (the route line is the front bumper's path; the centre
    // follows the same line).
    worst = std::max(worst, route.line.Project(ego.centre.p).distance);
    turned = ego.centre.yaw;
  }
  EXPECT_NEAR(turned, -M_PI / 2, 0.05);
  // Pure pursuit with a 6 m lookahead (the expert's old default) cuts this corner by 0.36 m; the
  // 3 m default by < 0.1 m.
  EXPECT_LT(worst, 0.2) << "max distance of the ego centre from the path";
}

TEST(RouteInfo, AllowedSpeedAnticipatesLowerLimitsAhead) {
  RouteInfo route;
  route.speed_limits = {{0.0, 13.9}, {100.0, 5.0}, {120.0, 13.9}, {200.0, 10.0}};
  EXPECT_DOUBLE_EQ(route.SpeedLimitAt(99.0), 13.9);
  EXPECT_DOUBLE_EQ(route.SpeedLimitAt(110.0), 5.0);
  // 40 m before the 5 m/s turn at 1.5 m/s²: sqrt(25 + 2·1.5·40) = sqrt(145).
  EXPECT_NEAR(route.AllowedSpeedAt(60.0, 1.5), std::sqrt(145.0), 1e-12);
  EXPECT_DOUBLE_EQ(route.AllowedSpeedAt(0.0, 1.5), 13.9);     // far enough: the limit in force
  EXPECT_DOUBLE_EQ(route.AllowedSpeedAt(110.0, 1.5), 5.0);    // inside the turn
  EXPECT_NEAR(route.AllowedSpeedAt(190.0, 1.5), std::sqrt(100.0 + 30.0), 1e-12);  // the next drop
  EXPECT_DOUBLE_EQ(route.AllowedSpeedAt(250.0, 1.5), 10.0);   // past the last change
}

// A junction turn with its own lower limit (SUMO gives internal lanes one): the expert arriving at
// the road's limit brakes before the turn and enters it at the turn's limit, not at 13.9 m/s (which
// took it off the road on an OSM net: DRT seed 1007, the turn's limit 3.6 m/s).
TEST(EpisodeCore, ExpertEntersATurnAtTheTurnsLimit) {
  SimOptions o;
  RouteInfo route = StraightRoute();
  route.speed_limits = {{0.0, 13.9}, {120.0, 4.0}, {140.0, 13.9}};
  EgoKinematics ego;
  ego.centre = Pose{Vec2(2.75, 0), 0.0};  // front at s = 5
  ego.speed = 13.9;
  const WorldState world;
  double max_decel = 0, speed_at_turn = -1;
  for (int step = 0; step < 200 && speed_at_turn < 0; ++step) {
    EpisodeCore core(o);
    core.Begin(nullptr, route, ego, world, 1000, 0.0);
    const Action a = core.Expert(world);
    max_decel = std::max(max_decel, -a.accel);
    ego = StepEgo(ego, a, o.step_s, o.ego);
    if (ego.centre.p.x + o.ego.length_m / 2 >= 120.0) speed_at_turn = ego.speed;
  }
  ASSERT_GE(speed_at_turn, 0) << "the ego never reached the turn";
  EXPECT_LE(speed_at_turn, 4.0 + 0.3);
  EXPECT_GT(speed_at_turn, 2.5) << "it should not stop before the turn";
  EXPECT_LE(max_decel, o.expert.idm.comfort_decel_mps2) << "a planned slow-down, not an emergency stop";
}

TEST(EpisodeCore, ExpertYieldsToAVehicleOnAConflictingInternalLane) {
  SimOptions o;
  RouteInfo route = StraightRoute();
  route.junctions.push_back({40.0, {":J_2_0", ":J_3_0"}});
  EgoKinematics ego;
  ego.centre = Pose{Vec2(17.75, 0), 0.0};  // front at s = 20: 20 m before the junction
  ego.speed = 8.0;
  auto accel_with = [&](const AgentState* a, const EgoKinematics& e) {
    WorldState w;
    if (a) w.agents.push_back(*a);
    EpisodeCore core(o);
    core.Begin(nullptr, route, e, w, 100, 0.0);
    return core.Expert(w).accel;
  };
  const double free_accel = accel_with(nullptr, ego);
  EXPECT_GT(free_accel, 0.0);
  AgentState foe;  // crossing the junction from the north, far off the ego's corridor
  foe.key = "foe";
  foe.centre = Pose{Vec2(47.0, 12.0), -M_PI / 2};
  foe.speed = 6.0;
  foe.lane = ":J_3_0";
  EXPECT_LT(accel_with(&foe, ego), -0.5) << "a moving vehicle inside a conflicting internal lane";
  foe.speed = 0.2;
  EXPECT_DOUBLE_EQ(accel_with(&foe, ego), free_accel) << "a standing one is a leader only if it is in the corridor";
  foe.speed = 6.0;
  foe.lane = ":J_9_0";
  EXPECT_DOUBLE_EQ(accel_with(&foe, ego), free_accel) << "not a foe lane";
  foe.lane = "north_0";  // about to enter a foe lane: within 2.5 s, or not
  foe.next_internal = ":J_2_0";
  foe.to_lane_end_m = 9.0;
  EXPECT_LT(accel_with(&foe, ego), -0.5);
  foe.to_lane_end_m = 30.0;
  EXPECT_DOUBLE_EQ(accel_with(&foe, ego), free_accel);
  foe.to_lane_end_m = 9.0;
  EgoKinematics late = ego;  // 3 m before the junction at 12 m/s: committed, no stop possible
  late.centre = Pose{Vec2(34.75, 0), 0.0};
  late.speed = 12.0;
  EXPECT_DOUBLE_EQ(accel_with(&foe, late), accel_with(nullptr, late));
  o.expert.yield_horizon_s = 0;  // disabled
  foe.lane = ":J_3_0";
  EXPECT_DOUBLE_EQ(accel_with(&foe, ego), free_accel);
}

TEST(EpisodeCore, JunctionsInYieldReachHoldEveryJunctionTheExpertWeighs) {
  // A simulator reads vehicles beyond the detail reach only at these junctions: each junction
  // the expert may yield for at the next step (NextJunctionIndex within kYieldRangeM) must be
  // among those listed before the step, and junctions behind the front or far ahead are not.
  SimOptions o;
  RouteInfo route = StraightRoute();
  for (double s : {10.0, 40.0, 80.0, 95.0, 150.0, 260.0}) route.junctions.push_back({s, {":J_" + std::to_string(int(s)) + "_0"}});
  EgoKinematics ego;
  ego.centre = Pose{Vec2(17.75, 0), 0.0};  // front at s = 20
  ego.speed = 8.0;
  StaticMap map(o.events.offroad_tolerance_m);
  LaneInfo lane;
  lane.id = "road_0";
  lane.centre = route.line;
  map.AddLane(lane);
  EpisodeCore core(o);
  std::vector<int> in_reach;
  EXPECT_FALSE(core.JunctionsInYieldReach(ego, &in_reach)) << "no episode running: every junction may count";
  const WorldState world;
  core.Begin(&map, route, ego, world, 1000, 0.0);
  ASSERT_TRUE(core.JunctionsInYieldReach(ego, &in_reach));
  EXPECT_EQ(in_reach, (std::vector<int>{1})) << "s = 40 only: 10 is behind, 80 beyond 20 + 10 + 3 × 1.6 + 40";
  EgoKinematics fast = ego;
  fast.speed = 20.0;
  ASSERT_TRUE(core.JunctionsInYieldReach(fast, &in_reach));
  EXPECT_EQ(in_reach, (std::vector<int>{1, 2})) << "a faster next state may bring s = 80 into reach";
  // Driving along the route at up to 20 m/s: every junction the expert weighs after a step was listed before it.
  int weighed = 0;
  for (int step = 0; step < 60 && core.running(); ++step) {
    EgoKinematics next = ego;
    next.speed = std::min(20.0, ego.speed + 1.0);
    next.centre.p.x += next.speed * o.step_s;
    ASSERT_TRUE(core.JunctionsInYieldReach(next, &in_reach));
    StepResult r;
    core.Advance(next, world, {}, {1.0, 0.0}, &r);
    ego = next;
    const int jn = core.NextJunctionIndex();
    if (jn < 0 || route.junctions[static_cast<size_t>(jn)].s_begin - core.route_s() > kYieldRangeM) continue;
    ++weighed;
    EXPECT_NE(std::find(in_reach.begin(), in_reach.end(), jn), in_reach.end()) << "step " << step << ", junction " << jn;
  }
  EXPECT_GT(weighed, 20);
}

TEST(EpisodeCore, ObservationFlagsTheAgentsTheExpertYieldsTo) {
  SimOptions o;
  RouteInfo route = StraightRoute();
  route.junctions.push_back({40.0, {":J_3_0"}});
  EgoKinematics ego;
  ego.centre = Pose{Vec2(17.75, 0), 0.0};  // front at s = 20
  ego.speed = 8.0;
  WorldState world;
  AgentState foe, other;
  foe.key = "foe";
  foe.centre = Pose{Vec2(47.0, 12.0), -M_PI / 2};
  foe.speed = 6.0;
  foe.lane = ":J_3_0";
  other = foe;
  other.key = "other";
  other.centre.p = Vec2(30.0, 15.0);
  other.lane = ":J_9_0";
  world.agents = {foe, other};
  EpisodeCore core(o);
  core.Begin(nullptr, route, ego, world, 100, 0.0);
  StepResult r;
  core.Observe(world, &r);
  EXPECT_NEAR(r.scene.ego[scene::kEgoJunctionDist], 20.0, 1e-4);
  int flagged = 0, seen = 0;
  for (int k = 0; k < o.scene.max_agents; ++k) {
    if (!r.scene.agent_mask[k]) continue;
    ++seen;
    const float* f = r.scene.agent(k, o.scene.agent_dim());
    const bool is_foe = std::abs(f[scene::kAgX] - (47.0 - 17.75)) < 1e-3;
    EXPECT_EQ(f[scene::kAgConflict], is_foe ? 1.f : 0.f);
    flagged += f[scene::kAgConflict] > 0.5f;
  }
  EXPECT_EQ(seen, 2);
  EXPECT_EQ(flagged, 1);
  // Past the junction entry: no next junction, nothing flagged.
  ego.centre = Pose{Vec2(45.0, 0), 0.0};
  EpisodeCore after(o);
  after.Begin(nullptr, route, ego, world, 100, 0.0);
  after.Observe(world, &r);
  EXPECT_EQ(r.scene.ego[scene::kEgoJunctionDist], static_cast<float>(o.scene.road_radius_m));
  for (int k = 0; k < o.scene.max_agents; ++k) {
    if (r.scene.agent_mask[k]) {
      EXPECT_EQ(r.scene.agent(k, o.scene.agent_dim())[scene::kAgConflict], 0.f);
    }
  }
}
TEST(EpisodeCore, ExpertBrakesToAStandstillInsteadOfCreeping) {
  SimOptions o;
  RouteInfo route = StraightRoute();
  EgoKinematics ego;
  ego.centre = Pose{Vec2(2.75, 0), 0.0};
  WorldState world;
  AgentState car;  // standing 1 m ahead of the front bumper
  car.key = "car";
  car.centre = Pose{Vec2(5.0 + 1.0 + 2.25, 0), 0.0};
  world.agents.push_back(car);
  for (const double v : {0.04, 0.3, 2.0}) {
    ego.speed = v;
    EpisodeCore core(o);
    core.Begin(nullptr, route, ego, world, 100, 0.0);
    const Action a = core.Expert(world);
    EXPECT_LT(a.accel, 0.0) << "v = " << v;
    if (v < 0.5) {
      EXPECT_DOUBLE_EQ(StepEgo(ego, a, o.step_s, o.ego).speed, 0.0) << "v = " << v << ": stops in one step, no creeping";
    }
  }
  ego.speed = 0.0;
  EpisodeCore core(o);
  core.Begin(nullptr, route, ego, world, 100, 0.0);
  // Standing: the label is the firm hold (a bin of π^D's grid, not a value next to 0 that its
  // decoding turned into a creep), and the speed stays 0.
  const Action hold = core.Expert(world);
  EXPECT_EQ(hold.accel, -kHoldBrakeMps2);
  EXPECT_EQ(StepEgo(ego, hold, o.step_s, o.ego).speed, 0.0);
}

// A standing driver waits close behind a standing obstacle instead of inching up to it
// (driving_rules.h kMoveUpGapM): the creep π^D learned from IDM's +1.5 m/s² label 1 m before a
// red light's line took it over the line at walking pace. Further away, it moves up.
TEST(EpisodeCore, ExpertWaitsAtARedLightInsteadOfInchingUp) {
  SimOptions o;
  EgoKinematics ego;
  ego.centre = Pose{Vec2(2.75, 0), 0.0};  // front bumper at s = 5
  ego.speed = 0.0;
  WorldState world;
  for (const double gap : {0.3, 1.0, 2.0, kHoldGapM + kMoveUpGapM + 0.5, 6.0}) {
    RouteInfo route = StraightRoute();
    StopLine red;
    red.s = 5.0 + gap;
    red.static_control = scene::kCtrlRed;
    route.stops.push_back(red);
    EpisodeCore core(o);
    core.Begin(nullptr, route, ego, world, 100, 0.0);
    const Action a = core.Expert(world);
    if (gap < kHoldGapM + kMoveUpGapM) {
      EXPECT_EQ(a.accel, -kHoldBrakeMps2) << "red line " << gap << " m ahead: waits";
    } else {
      EXPECT_GT(a.accel, 0.5) << "red line " << gap << " m ahead: moves up";
    }
  }
  // Behind a standing car the same: waits within s0 + kMoveUpGapM, moves up beyond; and follows
  // a car that drives off at once.
  for (const double gap : {3.0, o.expert.idm.min_gap_m + kMoveUpGapM + 1.0}) {
    for (const double v_lead : {0.0, 3.0}) {
      WorldState w;
      AgentState car;
      car.key = "car";
      car.centre = Pose{Vec2(5.0 + gap + 2.25, 0), 0.0};
      car.speed = v_lead;
      w.agents.push_back(car);
      EpisodeCore core(o);
      core.Begin(nullptr, StraightRoute(), ego, w, 100, 0.0);
      const Action a = core.Expert(w);
      if (v_lead == 0.0 && gap < o.expert.idm.min_gap_m + kMoveUpGapM) {
        EXPECT_EQ(a.accel, -kHoldBrakeMps2) << "standing car " << gap << " m ahead";
      } else {
        EXPECT_GT(a.accel, 0.0) << "car " << gap << " m ahead at " << v_lead << " m/s";
      }
    }
  }
  EXPECT_TRUE(WaitsStanding(0.0, 1.0, 0.0, kHoldGapM));
  EXPECT_FALSE(WaitsStanding(kHoldBelowMps, 1.0, 0.0, kHoldGapM));  // moving: IDM brakes it
  EXPECT_FALSE(WaitsStanding(0.0, 1.0, 1.0, kHoldGapM));            // the leader drives off
}

// The IDM law shared by the expert, the scripted driver and the driving policy's features.
TEST(DrivingRules, IdmEquilibriaAndHeadway) {
  IdmParams p;
  EXPECT_DOUBLE_EQ(IdmFreeAccel(p, 0.0, 10.0), p.max_accel_mps2);  // standing start: full acceleration
  EXPECT_DOUBLE_EQ(IdmFreeAccel(p, 10.0, 10.0), 0.0);              // at the desired speed
  EXPECT_LT(IdmFreeAccel(p, 12.0, 10.0), 0.0);                     // above it: slows down
  // Standing at the standstill gap behind a standing obstacle is an equilibrium.
  EXPECT_NEAR(IdmAccel(p, 0.0, 10.0, p.min_gap_m, 0.0, p.min_gap_m), 0.0, 1e-12);
  // Far behind a leader as fast as the ego: almost the free-road value.
  EXPECT_NEAR(IdmAccel(p, 8.0, 10.0, 1e4, 8.0, p.min_gap_m), IdmFreeAccel(p, 8.0, 10.0), 1e-3);
  // A longer desired headway brakes harder for the same gap; closing in brakes harder than following.
  IdmParams slow = p;
  slow.time_headway_s = 2.5;
  EXPECT_LT(IdmAccel(slow, 8.0, 10.0, 20.0, 8.0, p.min_gap_m), IdmAccel(p, 8.0, 10.0, 20.0, 8.0, p.min_gap_m));
  EXPECT_LT(IdmAccel(p, 8.0, 10.0, 20.0, 0.0, p.min_gap_m), IdmAccel(p, 8.0, 10.0, 20.0, 8.0, p.min_gap_m));
  // Yellow: hold when stopping needs less than the comfortable deceleration (10 m/s: 100/(2·20) = 2.5 < 3).
  EXPECT_TRUE(HoldsAtYellow(p, 10.0, 20.0));
  EXPECT_FALSE(HoldsAtYellow(p, 10.0, 10.0));
  EXPECT_TRUE(p.Validate("sim.expert.").ok());
  slow.time_headway_s = 0.0;
  const Status bad = slow.Validate("sim.expert.");
  EXPECT_FALSE(bad.ok());
  EXPECT_NE(bad.message().find("sim.expert.time_headway_s"), std::string::npos) << bad;
}

// The expert follows sim.expert's IDM parameters: a longer headway brakes harder behind a slower car.
TEST(EpisodeCore, ExpertReadsItsIdmParameters) {
  RouteInfo route = StraightRoute();
  EgoKinematics ego;
  ego.centre = Pose{Vec2(2.75, 0), 0.0};
  ego.speed = 8.0;
  WorldState world;
  AgentState car;  // 15 m ahead of the front bumper, at 4 m/s
  car.key = "car";
  car.centre = Pose{Vec2(5.0 + 15.0 + 2.25, 0), 0.0};
  car.speed = 4.0;
  world.agents.push_back(car);
  auto accel = [&](double headway) {
    SimOptions o;
    o.expert.idm.time_headway_s = headway;
    EpisodeCore core(o);
    core.Begin(nullptr, route, ego, world, 100, 0.0);
    return core.Expert(world).accel;
  };
  EXPECT_LT(accel(2.0), accel(1.0));
}

}  // namespace
}  // namespace rdar::sim
