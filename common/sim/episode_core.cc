#include "common/sim/episode_core.h"

#include <algorithm>
#include <cmath>

namespace rdar::sim {
namespace {
// Centre distance (m) within which Contacts tests an agent's box against the ego's.
double ContactReachM(const SimOptions& o) { return o.ego.length_m + 20.0; }
}  // namespace

using scene::Control;

void StaticMap::AddLane(LaneInfo lane) {
  const int idx = static_cast<int>(lanes_.size());
  const auto& pts = lane.centre.points();
  for (size_t i = 0; i + 1 < pts.size(); ++i)
    grid_.Add(idx, std::min(pts[i].x, pts[i + 1].x), std::min(pts[i].y, pts[i + 1].y), std::max(pts[i].x, pts[i + 1].x),
              std::max(pts[i].y, pts[i + 1].y));
  if (lane.kind == scene::kLaneCar) drivable_.AddLane(pts, lane.width);
  lanes_.push_back(std::move(lane));
}

void StaticMap::LanesNear(const Vec2& p, double r, std::vector<int>* out) const { grid_.Near(p, r, out); }

double RouteInfo::SpeedLimitAt(double s) const {
  double v = speed_limits.empty() ? 13.89 : speed_limits.front().second;
  for (const auto& [s0, lim] : speed_limits) {
    if (s0 > s) break;
    v = lim;
  }
  return v;
}

double RouteInfo::AllowedSpeedAt(double s, double decel_mps2) const {
  double v = SpeedLimitAt(s);
  for (const auto& [s0, lim] : speed_limits)
    if (s0 > s && lim < v) v = std::min(v, std::sqrt(lim * lim + 2.0 * decel_mps2 * (s0 - s)));
  return v;
}

void SlotMap::Clear(int max_slots) {
  holder_.assign(max_slots, std::string());
  freed_at_.assign(max_slots, -1000);
  slot_.clear();
  id_.clear();
  next_id_ = 0;
}

void SlotMap::Update(int step, const std::vector<const std::string*>& present, std::vector<int>* slot_of) {
  std::unordered_set<std::string_view> now;
  now.reserve(present.size() * 2);
  for (const std::string* k : present) now.insert(*k);
  for (size_t s = 0; s < holder_.size(); ++s) {
    if (!holder_[s].empty() && !now.count(holder_[s])) {
      slot_.erase(holder_[s]);
      holder_[s].clear();
      freed_at_[s] = step;
    }
  }
  slot_of->assign(present.size(), -1);
  for (size_t i = 0; i < present.size(); ++i)
    if (auto it = slot_.find(*present[i]); it != slot_.end()) (*slot_of)[i] = it->second;
  size_t next_free = 0;
  for (size_t i = 0; i < present.size(); ++i) {
    if ((*slot_of)[i] >= 0) continue;
    while (next_free < holder_.size() && (!holder_[next_free].empty() || freed_at_[next_free] >= step)) ++next_free;
    if (next_free >= holder_.size()) break;
    holder_[next_free] = *present[i];
    slot_[*present[i]] = static_cast<int>(next_free);
    (*slot_of)[i] = static_cast<int>(next_free);
    if (!id_.count(*present[i])) id_[*present[i]] = next_id_++;
  }
}

int SlotMap::IdOf(const std::string& key) const {
  auto it = id_.find(key);
  return it == id_.end() ? -1 : it->second;
}

double ComfortScore(const ComfortOptions& o, double lon_accel, double lat_accel, double lon_jerk, double jerk_mag,
                    double yaw_rate, double yaw_accel) {
  // Each term: 1 inside its limit, falling linearly to 0 at twice the limit.
  auto term = [](double excess, double limit) { return excess <= 0 ? 1.0 : std::max(0.0, 1.0 - excess / limit); };
  const double t[6] = {
      lon_accel >= 0 ? term(lon_accel - o.lon_accel_max_mps2, o.lon_accel_max_mps2)
                     : term(o.lon_accel_min_mps2 - lon_accel, -o.lon_accel_min_mps2),
      term(std::abs(lat_accel) - o.lat_accel_max_mps2, o.lat_accel_max_mps2),
      term(std::abs(lon_jerk) - o.lon_jerk_max_mps3, o.lon_jerk_max_mps3),
      term(std::abs(jerk_mag) - o.jerk_max_mps3, o.jerk_max_mps3),
      term(std::abs(yaw_rate) - o.yaw_rate_max_rps, o.yaw_rate_max_rps),
      term(std::abs(yaw_accel) - o.yaw_accel_max_rps2, o.yaw_accel_max_rps2)};
  double num = 0, den = 0;
  for (int i = 0; i < 6; ++i) {
    num += o.weights[i] * t[i];
    den += o.weights[i];
  }
  return num / den;
}

EpisodeCore::EpisodeCore(const SimOptions& options) : opt_(options), slots_(options.scene.max_agents) {}

void EpisodeCore::Begin(const StaticMap* map, RouteInfo route, const EgoKinematics& ego, const WorldState& world,
                        int episode_steps, double sim_time) {
  map_ = map;
  route_ = std::move(route);
  ego_ = ego;
  prev_accel_ = ego.accel;
  prev_lat_accel_ = ego.speed * ego.yaw_rate;
  prev_yaw_rate_ = ego.yaw_rate;
  s_front_ = std::max(0.0, route_.line.Project(FrontOf(ego.centre, opt_.ego.length_m)).s);
  step_ = 0;
  episode_steps_ = episode_steps;
  running_ = true;
  time_ = sim_time;
  min_speed_in_zone_.assign(route_.stops.size(), 1e9);
  contacts_.clear();
  slots_.Clear(opt_.scene.max_agents);
  summary_ = EpisodeSummary();
  comfort_sum_ = 0;
}

std::vector<std::string> EpisodeCore::Contacts(const EgoKinematics& ego, const WorldState& world) const {
  const OrientedBox box = EgoBox(ego);
  const double reach = ContactReachM(opt_);
  std::vector<std::string> keys;
  for (const AgentState& a : world.agents) {
    if ((a.centre.p - box.centre).norm() > reach) continue;
    if (BoxesOverlap(box, {a.centre.p, a.centre.yaw, a.length, a.width})) keys.push_back(a.key);
  }
  return keys;
}

double EpisodeCore::ProjectFront(const EgoKinematics& e, double s_hint) const {
  const double reach = 10.0 + 3.0 * e.speed * opt_.step_s;
  return route_.line.Project(FrontOf(e.centre, opt_.ego.length_m), s_hint - 5.0, s_hint + reach).s;
}

Control EpisodeCore::StopControl(const StopLine& sl, const std::vector<Control>& signals) const {
  if (sl.signal >= 0 && sl.signal < static_cast<int>(signals.size())) return signals[sl.signal];
  return sl.static_control;
}

int EpisodeCore::NextStopIndex() const {
  for (size_t i = 0; i < route_.stops.size(); ++i)
    if (route_.stops[i].s > s_front_) return static_cast<int>(i);
  return -1;
}

void EpisodeCore::Advance(const EgoKinematics& ego, const WorldState& world, const std::vector<Control>& signals_before,
                          const Action& applied, StepResult* out) {
  const double dt = opt_.step_s;
  DrivingEvents ev;
  ++step_;
  time_ = world.time;
  const double s_prev = s_front_;
  const double s_new = std::max(s_prev, ProjectFront(ego, s_prev));
  ev.progress_m = s_new - s_prev;

  for (size_t i = 0; i < route_.stops.size(); ++i) {
    const StopLine& sl = route_.stops[i];
    if (CrossedLine(s_prev, s_new, sl.s)) {
      const Control c = StopControl(sl, signals_before);
      if (c == scene::kCtrlRed) ev.red_light = true;
      if ((c == scene::kCtrlStopSign || c == scene::kCtrlAllWayStop) && min_speed_in_zone_[i] >= opt_.events.stop_speed_mps)
        ev.stop_line = true;
    }
    if (s_new >= sl.s - opt_.events.stop_zone_m && s_new < sl.s)
      min_speed_in_zone_[i] = std::min(min_speed_in_zone_[i], ego.speed);
  }

  const OrientedBox box = EgoBox(ego);
  std::unordered_set<std::string> now;
  for (std::string& key : Contacts(ego, world)) {
    if (!contacts_.count(key) && !ev.collision) {
      ev.collision = true;
      ev.collided_with = key;
    }
    now.insert(std::move(key));
  }
  contacts_ = std::move(now);
  ev.off_road = !map_->drivable().ContainsBox(box);

  const double lat = ego.speed * ego.yaw_rate;
  const double jerk_lon = (ego.accel - prev_accel_) / dt;
  const double jerk_lat = (lat - prev_lat_accel_) / dt;
  ev.comfort = ComfortScore(opt_.comfort, ego.accel, lat, jerk_lon, std::hypot(jerk_lon, jerk_lat), ego.yaw_rate,
                            (ego.yaw_rate - prev_yaw_rate_) / dt);
  prev_accel_ = ego.accel;
  prev_lat_accel_ = lat;
  prev_yaw_rate_ = ego.yaw_rate;

  const RewardOptions& w = opt_.reward;
  const double v_ref = std::max(1.0, route_.SpeedLimitAt(s_prev));
  const double per_step = 1.0 / std::max(1, episode_steps_);
  const double at_limit = ev.progress_m / (v_ref * dt);
  double r = per_step * (w.progress * std::min(at_limit, w.progress_cap) - w.comfort * (1.0 - ev.comfort));
  summary_.limit_progress += std::min(at_limit, 1.0);
  if (ev.collision) r -= w.collision;
  if (ev.off_road) r -= w.off_road;
  if (ev.red_light) r -= w.red_light;
  if (ev.stop_line) r -= w.stop_line;

  ego_ = ego;
  s_front_ = s_new;
  out->step = step_;
  out->sim_time = time_;
  out->reward = r;
  out->events = ev;
  out->applied_action = applied;
  out->done = false;
  out->done_reason.clear();
  if (ev.collision && opt_.events.terminate_on_collision) out->done_reason = "collision";
  else if (ev.off_road && opt_.events.terminate_on_offroad) out->done_reason = "off_road";
  else if (s_new >= route_.line.length() - 1.0) out->done_reason = "route_end";
  else if (step_ >= episode_steps_) out->done_reason = "time_limit";
  out->done = !out->done_reason.empty();
  out->truncated = out->done_reason == "time_limit";

  summary_.steps = step_;
  summary_.collision |= ev.collision;
  summary_.off_road |= ev.off_road;
  summary_.red_light |= ev.red_light;
  summary_.stop_line |= ev.stop_line;
  comfort_sum_ += ev.comfort;
  summary_.comfort_mean = comfort_sum_ / step_;
  summary_.progress_m += ev.progress_m;
  summary_.total_reward += r;
  if (out->done) {
    summary_.done_reason = out->done_reason;
    running_ = false;
  }
  Observe(world, out);
}

void EpisodeCore::Fail(const std::string& reason, StepResult* out) {
  out->done = true;
  out->truncated = reason.rfind("sim_error", 0) == 0;
  out->done_reason = reason;
  summary_.done_reason = reason;
  running_ = false;
}

void EpisodeCore::Observe(const WorldState& world, StepResult* out) {
  const scene::SceneSpec& spec = opt_.scene;
  scene::Scene& sc = out->scene;
  if (sc.ego.size() != static_cast<size_t>(spec.ego_dim()) || sc.agents.size() != static_cast<size_t>(spec.max_agents) * spec.agent_dim() ||
      sc.road.size() != static_cast<size_t>(spec.max_road) * spec.road_dim() || sc.route.size() != static_cast<size_t>(spec.route_points) * 2) {
    sc = scene::Scene::Empty(spec);
  } else {
    std::fill(sc.ego.begin(), sc.ego.end(), 0.f);
    std::fill(sc.agents.begin(), sc.agents.end(), 0.f);
    std::fill(sc.agent_mask.begin(), sc.agent_mask.end(), 0);
    std::fill(sc.agent_ids.begin(), sc.agent_ids.end(), -1);
    std::fill(sc.road.begin(), sc.road.end(), 0.f);
    std::fill(sc.road_mask.begin(), sc.road_mask.end(), 0);
    std::fill(sc.route.begin(), sc.route.end(), 0.f);
    std::fill(sc.route_mask.begin(), sc.route_mask.end(), 0);
  }
  const Frame frame{ego_.centre};

  // Ego.
  sc.ego[scene::kEgoSpeed] = static_cast<float>(ego_.speed);
  sc.ego[scene::kEgoAccel] = static_cast<float>(ego_.accel);
  sc.ego[scene::kEgoYawRate] = static_cast<float>(ego_.yaw_rate);
  sc.ego[scene::kEgoLength] = static_cast<float>(opt_.ego.length_m);
  sc.ego[scene::kEgoWidth] = static_cast<float>(opt_.ego.width_m);
  sc.ego[scene::kEgoAllowedSpeed] = static_cast<float>(route_.AllowedSpeedAt(s_front_, opt_.expert.limit_decel_mps2));
  const int ns = NextStopIndex();
  Control next_ctrl = scene::kCtrlNone;
  double dist = spec.road_radius_m;
  bool stopped = false;
  if (ns >= 0 && route_.stops[ns].s - s_front_ <= spec.road_radius_m) {
    dist = route_.stops[ns].s - s_front_;
    next_ctrl = StopControl(route_.stops[ns], world.signals);
    stopped = min_speed_in_zone_[ns] < opt_.events.stop_speed_mps;
  }
  sc.ego[scene::kEgoStopLineDist] = static_cast<float>(dist);
  sc.ego[scene::kEgoControl0 + next_ctrl] = 1.f;
  sc.ego[scene::kEgoHasStopped] = stopped ? 1.f : 0.f;
  const int jn = NextJunctionIndex();
  const JunctionPass* junction = jn >= 0 && route_.junctions[jn].s_begin - s_front_ <= spec.road_radius_m ? &route_.junctions[jn] : nullptr;
  sc.ego[scene::kEgoJunctionDist] = static_cast<float>(junction ? std::max(0.0, junction->s_begin - s_front_) : spec.road_radius_m);

  // Agents within the radius, nearest to the ego's path first: the key is the smaller of the
  // distance to the ego and the distance to the route ahead (front bumper … + radius). When more
  // than N_max agents are in range only the first N_max are observed (an agent that drops out loses
  // its slot). Plain first-come slots kept a car stopped 35 m ahead on the route out of a scene
  // already full of pedestrians on the sidewalks, so the ego (and π^D) saw it only at 15 m.
  const double radius = spec.agent_radius_m, r2 = radius * radius;
  std::vector<std::pair<double, int>> near;
  near.reserve(world.agents.size());
  for (size_t i = 0; i < world.agents.size(); ++i) {
    const Vec2 d = world.agents[i].centre.p - ego_.centre.p;
    const double d2 = d.dot(d);
    if (d2 > r2) continue;
    double key = std::sqrt(d2);
    if (route_.line.length() > 0) {
      const auto pr = route_.line.Project(world.agents[i].centre.p, s_front_, s_front_ + radius);
      key = std::min(key, pr.distance);
    }
    near.emplace_back(key, static_cast<int>(i));
  }
  std::sort(near.begin(), near.end(), [&](const auto& a, const auto& b) {
    return a.first != b.first ? a.first < b.first : world.agents[a.second].key < world.agents[b.second].key;
  });
  if (static_cast<int>(near.size()) > spec.max_agents) near.resize(spec.max_agents);
  std::vector<const std::string*> keys;
  keys.reserve(near.size());
  for (const auto& n : near) keys.push_back(&world.agents[n.second].key);
  std::vector<int> slot_of;
  slots_.Update(step_, keys, &slot_of);
  const int ad = spec.agent_dim();
  for (size_t j = 0; j < near.size(); ++j) {
    const int slot = slot_of[j];
    if (slot < 0) continue;
    const AgentState& a = world.agents[near[j].second];
    float* f = sc.agent(slot, ad);
    const Vec2 p = frame.ToLocal(a.centre.p);
    const double h = frame.YawToLocal(a.centre.yaw);
    const Vec2 v = frame.RotToLocal(Vec2(std::cos(a.centre.yaw), std::sin(a.centre.yaw)) * a.speed);
    f[scene::kAgX] = static_cast<float>(p.x);
    f[scene::kAgY] = static_cast<float>(p.y);
    f[scene::kAgCosH] = static_cast<float>(std::cos(h));
    f[scene::kAgSinH] = static_cast<float>(std::sin(h));
    f[scene::kAgVx] = static_cast<float>(v.x);
    f[scene::kAgVy] = static_cast<float>(v.y);
    f[scene::kAgLength] = static_cast<float>(a.length);
    f[scene::kAgWidth] = static_cast<float>(a.width);
    f[scene::kAgType0 + a.type] = 1.f;
    f[scene::kAgConflict] = junction && Conflicts(*junction, a) ? 1.f : 0.f;
    sc.agent_mask[slot] = 1;
    sc.agent_ids[slot] = slots_.IdOf(a.key);
  }

  // Road tokens: nearest lanes, the part within the radius resampled.
  if (map_) {
    const double rr = spec.road_radius_m;
    map_->LanesNear(ego_.centre.p, rr, &scratch_lanes_);
    std::vector<std::pair<double, std::pair<int, double>>> cand;  // distance, (lane, s)
    for (int li : scratch_lanes_) {
      const auto pr = map_->lanes()[li].centre.Project(ego_.centre.p);
      if (pr.distance <= rr) cand.push_back({pr.distance, {li, pr.s}});
    }
    std::sort(cand.begin(), cand.end());
    const int rd = spec.road_dim();
    const int n = std::min<int>(static_cast<int>(cand.size()), spec.max_road);
    for (int t = 0; t < n; ++t) {
      const LaneInfo& L = map_->lanes()[cand[t].second.first];
      const double s = cand[t].second.second, len = L.centre.length();
      const double reach = std::sqrt(std::max(0.0, rr * rr - cand[t].first * cand[t].first));
      const double s0 = std::clamp(s - reach, 0.0, len), s1 = std::clamp(s + reach, 0.0, len);
      float* f = sc.road.data() + static_cast<size_t>(t) * rd;
      const auto pts = L.centre.Resample(s0, s1, spec.road_points);
      for (int k = 0; k < spec.road_points; ++k) {
        const Vec2 q = frame.ToLocal(pts[k]);
        f[2 * k] = static_cast<float>(q.x);
        f[2 * k + 1] = static_cast<float>(q.y);
      }
      f[spec.road_width_index()] = static_cast<float>(L.width);
      f[spec.road_kind_index() + L.kind] = 1.f;
      const Control c = (L.signal >= 0 && L.signal < static_cast<int>(world.signals.size())) ? world.signals[L.signal] : L.static_control;
      f[spec.road_control_index() + c] = 1.f;
      sc.road_mask[t] = 1;
    }
  }

  // Route ahead of the front bumper.
  const double len = route_.line.length();
  for (int k = 0; k < spec.route_points; ++k) {
    const double s = s_front_ + spec.route_length_m * k / (spec.route_points - 1);
    if (s > len) break;
    const Vec2 q = frame.ToLocal(route_.line.PointAt(s));
    sc.route[2 * k] = static_cast<float>(q.x);
    sc.route[2 * k + 1] = static_cast<float>(q.y);
    sc.route_mask[k] = 1;
  }

  out->ego.kin = ego_;
  out->ego.front = FrontOf(ego_.centre, opt_.ego.length_m);
  out->ego.route_s = s_front_;
  out->ego.route_lat = route_.line.Project(out->ego.front, s_front_ - 2.0, s_front_ + 2.0).lateral;
  out->expert_action = expert_on_ ? Expert(world) : Action{};
}

Result<Action> EpisodeCore::CheckedExpert(const WorldState& world) const {
  if (!running_) return Status::Aborted("no episode is running: call Reset first");
  if (!expert_on_) return Status::Aborted("the expert is off (SetExpert(false)): this episode read only what the observation needs");
  return Expert(world);
}

int EpisodeCore::NextJunctionIndex() const {
  for (size_t i = 0; i < route_.junctions.size(); ++i)
    if (route_.junctions[i].s_begin >= s_front_ - 0.2) return static_cast<int>(i);
  return -1;
}

double EpisodeCore::DetailReachM() const {
  return std::max({static_cast<double>(opt_.scene.agent_radius_m), expert_on_ ? kExpertHorizonM : 0.0, ContactReachM(opt_)});
}

bool EpisodeCore::FarAgentMayConflict(double speed, bool internal, double to_lane_end_m) const {
  const ExpertOptions& e = opt_.expert;
  return e.yield_horizon_s > 0 && speed >= e.yield_min_speed_mps && (internal || to_lane_end_m < speed * e.yield_horizon_s);
}

bool EpisodeCore::JunctionsAhead(const EgoKinematics& next, double reach_m, std::vector<int>* out) const {
  if (!running_) return false;
  out->clear();
  // The front's arc length never decreases (Advance) and grows at most by ProjectFront's reach.
  const double from = s_front_ - 0.2, to = s_front_ + 10.0 + 3.0 * next.speed * opt_.step_s + reach_m;
  for (size_t i = 0; i < route_.junctions.size() && route_.junctions[i].s_begin <= to + 0.2; ++i)  // sorted by s_begin
    if (route_.junctions[i].s_begin >= from) out->push_back(static_cast<int>(i));
  return true;
}

bool EpisodeCore::JunctionsInYieldReach(const EgoKinematics& next, std::vector<int>* out) const {
  if (expert_on_) return JunctionsAhead(next, kYieldRangeM, out);
  if (running_) out->clear();
  return running_;
}

bool EpisodeCore::JunctionsInConflictReach(const EgoKinematics& next, std::vector<int>* out) const {
  return JunctionsAhead(next, std::max(kYieldRangeM, static_cast<double>(opt_.scene.road_radius_m)), out);
}

bool EpisodeCore::Conflicts(const JunctionPass& j, const AgentState& a) const {
  const ExpertOptions& e = opt_.expert;
  if (a.lane.empty() || e.yield_horizon_s <= 0 || a.speed < e.yield_min_speed_mps) return false;
  if (std::binary_search(j.foe_lanes.begin(), j.foe_lanes.end(), a.lane)) return true;
  return !a.next_internal.empty() && a.to_lane_end_m < a.speed * e.yield_horizon_s &&
         std::binary_search(j.foe_lanes.begin(), j.foe_lanes.end(), a.next_internal);
}

Action EpisodeCore::Expert(const WorldState& world) const {
  const ExpertOptions& e = opt_.expert;
  const double v = ego_.speed;
  const double v0 = std::max(1.0, route_.AllowedSpeedAt(s_front_, e.limit_decel_mps2));
  // Nearest obstacle ahead along the route: (gap from the front, its speed along the route).
  double gap = 1e9, v_lead = 0, s0 = e.idm.min_gap_m;
  const double horizon = kExpertHorizonM;
  for (const AgentState& a : world.agents) {
    if ((a.centre.p - ego_.centre.p).norm() > horizon) continue;
    const auto pr = route_.line.Project(a.centre.p, s_front_ - 2.0, s_front_ + horizon);
    if (pr.s <= s_front_ - 1.0 || std::abs(pr.lateral) > e.corridor.HalfWidthFor(a.type == scene::kTypePedestrian, a.width)) continue;
    const double g = pr.s - a.length / 2 - s_front_;
    if (g < gap) {
      gap = g;
      v_lead = std::max(0.0, a.speed * std::cos(a.centre.yaw - route_.line.HeadingAt(pr.s)));
    }
  }
  const int ns = NextStopIndex();
  if (ns >= 0) {
    const StopLine& sl = route_.stops[ns];
    const Control c = StopControl(sl, world.signals);
    const double g = sl.s - s_front_;
    bool hold = false;
    if (c == scene::kCtrlRed) hold = true;
    if (c == scene::kCtrlYellow) hold = HoldsAtYellow(e.idm, v, g);
    if (c == scene::kCtrlStopSign || c == scene::kCtrlAllWayStop) hold = min_speed_in_zone_[ns] >= opt_.events.stop_speed_mps;
    if (hold && g < gap) {
      gap = g;
      v_lead = 0;
      s0 = kHoldGapM;
    }
  }
  // Right of way: the next junction the front has not entered yet.
  if (const int jn = NextJunctionIndex(); jn >= 0 && e.yield_horizon_s > 0) {
    const JunctionPass& j = route_.junctions[jn];
    const double g = j.s_begin - s_front_;
    const bool can_stop = v * v / (2 * 1.5 * e.idm.comfort_decel_mps2) <= g + 0.5;
    if (g <= kYieldRangeM && can_stop && g < gap &&
        std::any_of(world.agents.begin(), world.agents.end(), [&](const AgentState& a) { return Conflicts(j, a); })) {
      gap = g;
      v_lead = 0;
      s0 = kHoldGapM;
    }
  }
  double acc = gap < 1e8 ? IdmAccel(e.idm, v, v0, gap, v_lead, s0) : IdmFreeAccel(e.idm, v, v0);
  // Standing close behind a standing obstacle: wait, do not inch up (driving_rules.h kMoveUpGapM).
  if (gap < 1e8 && WaitsStanding(v, gap, v_lead, s0)) acc = std::min(acc, -kHoldBrakeMps2);
  // Lower limits ahead: above the anticipated speed, brake as hard as reaching the binding limit
  // at its start needs (IDM alone, with v0 = the allowed speed, lags behind the braking curve).
  double acc_limit = acc;
  if (v > v0)
    for (const auto& [s_i, v_i] : route_.speed_limits)
      if (s_i > s_front_ && v > v_i) acc_limit = std::min(acc_limit, -(v * v - v_i * v_i) / (2.0 * std::max(0.5, s_i - s_front_)));
  Action a;
  a.accel = std::clamp(std::min(acc, acc_limit), std::max(-e.max_decel_mps2, opt_.ego.accel_min_mps2), std::min(e.idm.max_accel_mps2, opt_.ego.accel_max_mps2));
  // Near standstill a brake is a firm one (driving_rules.h kHoldBrakeMps2; the speed stops at 0).
  // A label of 0 there let the ego creep on at a few cm/s, e.g. 0.5 m past a red light's line in
  // 12 s, or into the car ahead; a label of exactly −v/dt (≈ 0) let π^D do the same.
  // It stops in one step: −max(kHoldBrakeMps2, v/dt), whatever harder braking IDM asked for.
  if (v < kHoldBelowMps && a.accel < 0) a.accel = -std::max(kHoldBrakeMps2, v / opt_.step_s);
  // Pure pursuit from the box centre to the route point one lookahead ahead (ego_model.h).
  const double ld = e.pursuit.Lookahead(v);
  const Vec2 target = Frame{ego_.centre}.ToLocal(route_.line.PointAt(s_front_ - opt_.ego.length_m / 2 + ld));
  const double k = PursuitCurvature(target);
  a.curvature = std::clamp(k, -0.9 * opt_.ego.max_abs_curvature, 0.9 * opt_.ego.max_abs_curvature);
  return a;
}

}  // namespace rdar::sim
