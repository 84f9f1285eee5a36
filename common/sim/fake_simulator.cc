#include "common/sim/fake_simulator.h"

#include <cmath>
#include <random>

#include <fmt/format.h>

namespace rdar::sim {

Status FakeOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("num_cars", &num_cars));
  RDAR_RETURN_IF_ERROR(s.Read("num_pedestrians", &num_pedestrians));
  RDAR_RETURN_IF_ERROR(s.Read("fail_at_step", &fail_at_step));
  return s.Finish();
}
Status FakeOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("fake.num_cars", num_cars, 0, 1000));
  RDAR_RETURN_IF_ERROR(CheckRange("fake.num_pedestrians", num_pedestrians, 0, 1000));
  RDAR_RETURN_IF_ERROR(CheckRange("fake.fail_at_step", fail_at_step, -1, 1e9));
  return Status::Ok();
}

Result<std::unique_ptr<FakeSimulator>> FakeSimulator::Create(const SimOptions& options, const FakeOptions& fake) {
  RDAR_RETURN_IF_ERROR(options.Validate());
  RDAR_RETURN_IF_ERROR(fake.Validate());
  return std::unique_ptr<FakeSimulator>(new FakeSimulator(options, fake));
}

FakeSimulator::FakeSimulator(const SimOptions& options, const FakeOptions& fake)
    : opt_(options), fake_(fake), map_(options.events.offroad_tolerance_m), core_(options) {
  auto lane = [&](const char* id, double y, bool east, double width, scene::LaneKind kind, int signal, scene::Control ctrl) {
    LaneInfo L;
    L.id = id;
    L.centre = east ? Polyline({{kRoadBegin, y}, {kRoadEnd, y}}) : Polyline({{kRoadEnd, y}, {kRoadBegin, y}});
    L.width = width;
    L.kind = kind;
    L.signal = signal;
    L.static_control = ctrl;
    map_.AddLane(std::move(L));
  };
  lane("east_0", kLaneY, true, kLaneWidth, scene::kLaneCar, 0, scene::kCtrlNone);
  lane("west_0", -kLaneY, false, kLaneWidth, scene::kLaneCar, -1, scene::kCtrlNone);
  lane("east_bike", -3.7, true, 1.0, scene::kLaneBike, -1, scene::kCtrlNone);
  lane("walk_s", -5.2, true, 2.0, scene::kLaneSidewalk, -1, scene::kCtrlNone);
  lane("walk_n", 5.2, false, 2.0, scene::kLaneSidewalk, -1, scene::kCtrlNone);
  LaneInfo cross;
  cross.id = "crossing";
  cross.centre = Polyline({{kCrossX, -6.2}, {kCrossX, 6.2}});
  cross.width = 4.0;
  cross.kind = scene::kLaneCrossing;
  map_.AddLane(std::move(cross));
  route_.line = Polyline({{kRoadBegin, kLaneY}, {kRoadEnd, kLaneY}});
  route_.speed_limits = {{0.0, 13.89}};
  route_.edges = {"east"};
  StopLine light;
  light.s = kLightX - kRoadBegin;
  light.signal = 0;
  light.lane = "east_0";
  light.point = {kLightX, kLaneY};
  StopLine stop;
  stop.s = kStopX - kRoadBegin;
  stop.static_control = scene::kCtrlStopSign;
  stop.lane = "east_0";
  stop.point = {kStopX, kLaneY};
  route_.stops = {light, stop};
}

void FakeSimulator::World(double t, WorldState* w) const {
  w->time = t;
  w->agents.clear();
  std::mt19937_64 rng(seed_ * 7919 + 17);
  std::uniform_real_distribution<double> u(0, 1);
  const double span = kRoadEnd - kRoadBegin;
  auto wrap = [&](double x) { return kRoadBegin + std::fmod(std::fmod(x - kRoadBegin, span) + span, span); };
  for (int i = 0; i < fake_.num_cars; ++i) {
    const bool east = i % 2 == 0;
    // Eastbound traffic starts ahead of the ego (x ≥ 30 m) at 10 m/s and leaves at the road end; westbound traffic is anywhere at 6–12 m/s.
    const double x0 = east ? 30.0 + u(rng) * (kRoadEnd - 30.0) : kRoadBegin + u(rng) * span;
    const double v = east ? 10.0 : 6.0 + 6.0 * u(rng);
    AgentState a;
    a.key = fmt::format("car{}", i);
    a.type = i % 7 == 3 ? scene::kTypeTruckBus : i % 5 == 1 ? scene::kTypeBicycle : scene::kTypeCar;
    a.length = a.type == scene::kTypeTruckBus ? 10.0 : a.type == scene::kTypeBicycle ? 1.6 : 4.5;
    a.width = a.type == scene::kTypeTruckBus ? 2.5 : a.type == scene::kTypeBicycle ? 0.65 : 1.8;
    // Eastbound traffic leaves at the road end (never comes up behind the ego); westbound wraps.
    if (east && x0 + v * t > kRoadEnd) continue;
    const double x = east ? x0 + v * t : wrap(x0 - v * t);
    a.centre.p = {x, east ? (a.type == scene::kTypeBicycle ? -3.7 : kLaneY) : -kLaneY};
    a.centre.yaw = east ? 0.0 : M_PI;
    a.speed = v;
    w->agents.push_back(a);
  }
  for (int i = 0; i < fake_.num_pedestrians; ++i) {
    const bool north = i % 2 == 0;
    const double x0 = kRoadBegin + u(rng) * span, v = 1.0 + 0.6 * u(rng);
    const bool fwd = u(rng) < 0.5;
    AgentState a;
    a.key = fmt::format("p:ped{}", i);
    a.type = scene::kTypePedestrian;
    a.length = 0.3;
    a.width = 0.5;
    a.centre.p = {wrap(x0 + (fwd ? 1 : -1) * v * t), north ? 5.2 : -5.2};
    a.centre.yaw = fwd ? 0.0 : M_PI;
    a.speed = v;
    w->agents.push_back(a);
  }
  // The crossing pedestrian: steps onto the road at t = 6 s, walks north at 1.2 m/s.
  AgentState c;
  c.key = "p:crosser";
  c.type = scene::kTypePedestrian;
  c.length = 0.3;
  c.width = 0.5;
  const double y = std::min(6.2, -6.2 + 1.2 * std::max(0.0, t - 6.0));
  c.centre.p = {kCrossX, y};
  c.centre.yaw = M_PI / 2;
  c.speed = t > 6.0 && y < 6.2 ? 1.2 : 0.0;
  w->agents.push_back(c);
  // The light: green 0–10 s, yellow 10–13 s, red 13–30 s.
  const double ph = std::fmod(t, 30.0);
  w->signals = {ph < 10 ? scene::kCtrlGreen : ph < 13 ? scene::kCtrlYellow : scene::kCtrlRed};
}

Result<StepResult> FakeSimulator::Reset(const EpisodeRequest& req) {
  if (req.episode_steps == 0 || req.episode_steps < -1)
    return Status::InvalidArgument(fmt::format("episode_steps = {}: expected > 0 or -1 (default)", req.episode_steps));
  if (!req.ego_route.empty() && !(req.ego_route.size() == 1 && req.ego_route[0] == "east"))
    return Status::NotFound(fmt::format("route edge '{}' does not exist (the fake road has one edge, 'east')", req.ego_route[0]));
  mode_ = req.mode;
  core_.set_expert(expert_next_);
  seed_ = req.seed;
  t_ = 0;
  ego_ = EgoKinematics();
  ego_.centre.p = {req.ego_depart_pos_m >= 0 ? kRoadBegin + req.ego_depart_pos_m : 0.0, kLaneY};
  ego_.speed = opt_.ego.depart_speed_mps;
  World(t_, &world_);
  core_.Begin(&map_, route_, ego_, world_, req.episode_steps > 0 ? req.episode_steps : opt_.episode_steps, t_);
  StepResult out;
  core_.Observe(world_, &out);
  return out;
}

Result<StepResult> FakeSimulator::Step(const Action& action) {
  if (!core_.running()) return Status::Aborted("no episode is running: call Reset first");
  Action a = action;
  if (mode_ == EgoMode::kPolicy) {
    RDAR_RETURN_IF_ERROR(opt_.ego.CheckAction(action));
  } else {
    a = core_.Expert(world_);
  }
  StepResult out;
  if (fake_.fail_at_step >= 0 && core_.step() + 1 == fake_.fail_at_step) {
    core_.Observe(world_, &out);
    core_.Fail("sim_error: injected", &out);
    out.step = core_.step();
    return out;
  }
  const std::vector<scene::Control> before = world_.signals;
  ego_ = StepEgo(ego_, a, opt_.step_s, opt_.ego);
  t_ += opt_.step_s;
  World(t_, &world_);
  core_.Advance(ego_, world_, before, a, &out);
  return out;
}

Result<Action> FakeSimulator::ExpertAction() const { return core_.CheckedExpert(world_); }

}  // namespace rdar::sim
