#include "common/sim/sumo_simulator.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <optional>
#include <set>


#include <fmt/format.h>
#include <libsumo/libsumo.h>

#include "common/core/log.h"
#include "common/sim/abort_context.h"
#include "common/sim/scenario_files.h"
#include "common/sim/stale_back_lanes.h"
#include "common/sim/sumo_home.h"
#include "common/sim/sumo_leaks.h"
#include "common/sim/sumo_road_geometry.h"
#include "common/sim/warm_start.h"

namespace rdar::sim {
namespace fs = std::filesystem;
using scene::Control;

namespace {
std::atomic<bool> g_instance{false};
const char* kEgo = "rdar_ego";
const char* kEgoType = "rdar_ego_type";
std::vector<Vec2> ToVec(const libsumo::TraCIPositionVector& v) {
  std::vector<Vec2> out;
  out.reserve(v.value.size());
  for (const auto& p : v.value) out.emplace_back(p.x, p.y);
  return out;
}

bool AllowsPassenger(const std::vector<std::string>& allowed, const std::vector<std::string>& disallowed) {
  if (!allowed.empty()) return std::find(allowed.begin(), allowed.end(), "passenger") != allowed.end();
  return std::find(disallowed.begin(), disallowed.end(), "passenger") == disallowed.end();
}

Control CharToControl(char c) {
  switch (c) {
    case 'r': case 'u': return scene::kCtrlRed;
    case 'y': case 'Y': return scene::kCtrlYellow;
    case 'g': case 'G': return scene::kCtrlGreen;
    case 's': return scene::kCtrlStopSign;
    case 'w': return scene::kCtrlAllWayStop;
    default: return scene::kCtrlNone;
  }
}

scene::AgentType ClassToType(const std::string& vclass) {
  if (vclass == "pedestrian") return scene::kTypePedestrian;
  if (vclass == "bicycle" || vclass == "moped" || vclass == "motorcycle") return scene::kTypeBicycle;
  if (vclass == "bus" || vclass == "truck" || vclass == "trailer" || vclass == "coach" || vclass == "tram" ||
      vclass == "rail_urban" || vclass == "rail" || vclass == "delivery" || vclass == "evehicle_bus")
    return vclass == "delivery" ? scene::kTypeCar : scene::kTypeTruckBus;
  return scene::kTypeCar;
}

std::string EdgeOfLane(const std::string& lane) {
  const auto p = lane.rfind('_');
  return p == std::string::npos ? lane : lane.substr(0, p);
}

}  // namespace

Result<std::unique_ptr<SumoSimulator>> SumoSimulator::Create(const SimOptions& options, const SumoOptions& sumo) {
  RDAR_RETURN_IF_ERROR(options.Validate());
  RDAR_RETURN_IF_ERROR(sumo.Validate());
  bool expected = false;
  if (!g_instance.compare_exchange_strong(expected, true))
    return Status::Unavailable("a SumoSimulator already exists in this process (libsumo runs one simulation per process)");
  static const bool leak_fixes = [] {
    const bool active = SumoLeakFixesActive();
    if (!active)
      log::Warn("sim: libsumo's leaking file-name transcoding is not replaced in this executable (sumo_leaks.h): every episode start "
                "leaks ~5 KB");
    return active;
  }();
  (void)leak_fixes;
  InstallAbortContextReport();  // a SUMO assertion leaves the episode's context in the log
  // libsumo finds SUMO's schemas through SUMO_HOME, and randomTrips.py lives there. The library
  // does not set it (setenv races with getenv in other threads): mains call SettleSumoHome().
  auto home = SumoHome();
  if (!home.ok()) {
    g_instance = false;
    return home.status();
  }
  return std::unique_ptr<SumoSimulator>(new SumoSimulator(options, sumo, std::move(home).value()));
}

SumoSimulator::SumoSimulator(const SimOptions& options, const SumoOptions& sumo, std::string sumo_home)
    : opt_(options), sumo_(sumo), core_(options), sumo_home_(sumo_home), runner_(std::make_unique<ProcessRunner>()),
      extra_demand_(runner_.get(), std::move(sumo_home)) {}

SumoSimulator::~SumoSimulator() {
  if (loaded_) {
    try {
      libsumo::Simulation::close();
    } catch (const std::exception&) {
    }
  }
  g_instance = false;
}

// The warm start's view of libsumo: loads of the episode's scenario and its state files, timed
// into the budget.
class SumoSimulator::Engine final : public WarmupEngine {
 public:
  Engine(SumoSimulator* sim, const EpisodeRequest& req) : sim_(sim), req_(req) {}
  Status Start(uint64_t seed, const std::string& state_file) override {
    EpisodeRequest r = req_;
    r.seed = seed;
    RDAR_RETURN_IF_ERROR(sim_->LoadScenario(r, state_file));
    sim_->last_reset_state_file_ = state_file;
    return Status::Ok();
  }
  void Steps(int n) override {
    sim_->DefineEgoType();
    auto timed = sim_->budget_.Time("warmup_steps");
    for (int i = 0; i < n; ++i) libsumo::Simulation::step();
  }
  void SaveState(const std::string& file) override {
    auto timed = sim_->budget_.Time("save_state");
    libsumo::Simulation::saveState(file);
  }
  Status FreshState(uint64_t seed, int n, const std::string& file) override {
    auto timed = sim_->budget_.Time("fresh_warmup");
    EpisodeRequest r = req_;
    r.seed = seed;
    return sim_->FreshState(r, n, file);
  }

 private:
  SumoSimulator* sim_;
  const EpisodeRequest& req_;
};

StateStore* SumoSimulator::Store() {
  if (sumo_.state_cache_dir.empty()) return nullptr;
  if (!store_ || store_->dir() != sumo_.state_cache_dir) store_ = std::make_unique<DirectoryStateStore>(sumo_.state_cache_dir);
  return store_.get();
}

Status SumoSimulator::SumoArgs(const EpisodeRequest& r, std::vector<std::string>* out) {
  std::vector<std::string>& args = *out;
  args.clear();
  RDAR_RETURN_IF_ERROR(ScenarioArgs(r.scenario, &args));
  // With warm-up checkpoints an episode starts in its chain's traffic (seed % warmup_chains), so
  // the extra road users that keep departing are the chain's too: the route files its checkpoints
  // were made with, generated once per chain instead of once per episode seed.
  const uint64_t demand_seed = UsesWarmupChains(sumo_) ? WarmupChainOf(r.seed, sumo_) : r.seed;
  RDAR_RETURN_IF_ERROR(extra_demand_.AddTo(sumo_, r.scenario, demand_seed, &args));
  const std::vector<std::string> common = {
      "--step-length", fmt::format("{}", opt_.step_s), "--seed", std::to_string(r.seed % 2147483647),
      "--time-to-teleport", fmt::format("{}", sumo_.time_to_teleport_s), "--no-step-log", "true",
      "--duration-log.disable", "true", "--end", "1e9"};
  args.insert(args.end(), common.begin(), common.end());
  // Collisions are ours to detect (EpisodeCore: box overlap, pedestrians included). SUMO's own
  // check, "warn" with junctions, changed nothing and cost 20–26 % of each SUMO step (SumoOptions).
  if (sumo_.sumo_collision_check)
    args.insert(args.end(), {"--collision.action", "warn", "--collision.check-junctions", "true", "--collision.mingap-factor", "0"});
  else
    args.insert(args.end(), {"--collision.action", "none"});
  if (sumo_.quiet) args.insert(args.end(), {"--no-warnings", "true"});
  args.insert(args.end(), {"--xml-validation", sumo_.xml_validation, "--xml-validation.routes", sumo_.xml_validation});
  // Without --save-state.transportables SUMO's saveState drops every person: a warm start would
  // have no pedestrians until new ones depart (and a different busiest-edge ego start).
  if (!sumo_.state_cache_dir.empty()) args.insert(args.end(), {"--save-state.transportables", "true", "--save-state.rng", "true"});
  args.insert(args.end(), sumo_.extra_args.begin(), sumo_.extra_args.end());
  return Status::Ok();
}

Status SumoSimulator::FreshState(const EpisodeRequest& r, int steps, const std::string& file) {
  std::vector<std::string> args;
  RDAR_RETURN_IF_ERROR(SumoArgs(r, &args));
  // The state after `steps` steps: SUMO's own program, --end replaced, the state saved at that time.
  double begin = 0;
  if (auto f = ResolveScenarioFiles(r.scenario); f.ok()) begin = f->begin_s;
  for (size_t i = 0; i + 1 < args.size(); ++i)
    if (args[i] == "--begin" || args[i] == "-b") begin = std::atof(args[i + 1].c_str());
  // Times in whole milliseconds, as SUMO counts them.
  const long long end_ms = std::llround(begin * 1000) + static_cast<long long>(steps) * std::llround(opt_.step_s * 1000);
  auto seconds = [](long long ms) { return fmt::format("{}.{:03d}", ms / 1000, static_cast<int>(ms % 1000)); };
  const std::string at = seconds(end_ms);
  // sumo saves a state at time T before it simulates the step from T (the state libsumo has after
  // stepping to T), and only if it runs that step: it ends one step later.
  const std::string end = seconds(end_ms + std::llround(opt_.step_s * 1000));
  std::vector<std::string> argv = {FreshSumoProgram()};
  for (size_t i = 0; i < args.size(); ++i) {
    if (args[i] == "--end" && i + 1 < args.size()) {
      ++i;
      continue;
    }
    argv.push_back(args[i]);
  }
  argv.insert(argv.end(), {"--end", end, "--save-state.times", at, "--save-state.files", file});
  auto run = runner_->Run(argv);
  if (!run.ok()) return run.status().WithContext("warm-up in a fresh sumo process");
  std::error_code ec;
  if (run->exit_code != 0 || !fs::exists(file, ec)) {
    std::string tail = run->output;
    if (tail.size() > 600) tail = tail.substr(tail.size() - 600);
    return Status::Internal(fmt::format("warm-up of scenario '{}' (seed {}, {} steps) in a fresh sumo process failed ({}): {}\n{}", r.scenario, r.seed,
                                        steps, run->exit_code != 0 ? fmt::format("exit status {}", run->exit_code) : "no state written",
                                        CommandLine(argv), tail));
  }
  return Status::Ok();
}

std::string SumoSimulator::FreshSumoProgram() const {
  std::error_code ec;
  const std::string home = (fs::path(sumo_home_) / "bin" / "sumo").string();
  return fs::exists(home, ec) ? home : "sumo";
}

Status SumoSimulator::LoadScenario(const EpisodeRequest& r, const std::string& state_file) {
  auto timed = budget_.Time(state_file.empty() ? "load" : "load_state");
  std::vector<std::string> args;
  RDAR_RETURN_IF_ERROR(SumoArgs(r, &args));
  if (!state_file.empty()) {
    // As sumo --load-state starts: the state's vehicles and persons, and of the route files only
    // what departs from the state's time on (WarmupEngine::Start).
    RDAR_ASSIGN_OR_RETURN(const std::string t, StateFileTime(state_file));
    for (size_t i = 0; i + 1 < args.size();) {
      if (args[i] == "--begin" || args[i] == "-b" || args[i] == "--load-state")
        args.erase(args.begin() + static_cast<std::ptrdiff_t>(i), args.begin() + static_cast<std::ptrdiff_t>(i) + 2);
      else
        ++i;
    }
    args.insert(args.end(), {"--load-state", state_file, "--begin", t});
  }
  try {
    libsumo::Simulation::load(args);
    loaded_ = true;
  } catch (const std::exception& e) {
    loaded_key_.clear();
    return Status::InvalidArgument(fmt::format("SUMO could not load scenario '{}'{}: {}", r.scenario,
                                               state_file.empty() ? "" : fmt::format(" from state file '{}'", state_file), e.what()));
  }
  if (loaded_key_ != r.scenario) {
    try {
      RDAR_RETURN_IF_ERROR(BuildMap());
    } catch (const std::exception& e) {
      return Status::Internal(fmt::format("reading network of '{}': {}", r.scenario, e.what()));
    }
    loaded_key_ = r.scenario;
  }
  return Status::Ok();
}

size_t SumoSimulator::AddSweptConnections(const std::vector<std::string>& lanes) {
  // What an ego's body sweeps through each junction connection when SUMO drives it (log episodes:
  // front and rear on the lane centrelines). On OSM junctions a short internal lane may turn by
  // 100–160°, and the rear of a 4.5 m car swings out of every lane and junction shape: the log run
  // was flagged off-road where SUMO drove correctly (3 of 500 city episodes). Added only where the
  // lanes and junction shapes do not already hold the box, grown by the off-road tolerance.
  size_t swept = 0;
  const double L = opt_.ego.length_m;
  auto head = [&](const std::vector<Vec2>& shape, double len, bool from_end) {
    // The first (or last) `len` metres of a lane shape, in driving order.
    std::vector<Vec2> pts = shape;
    if (from_end) std::reverse(pts.begin(), pts.end());
    std::vector<Vec2> out;
    double acc = 0;
    for (size_t i = 0; i < pts.size(); ++i) {
      out.push_back(pts[i]);
      if (i + 1 < pts.size()) acc += (pts[i + 1] - pts[i]).norm();
      if (acc >= len && i + 1 < pts.size()) {
        out.push_back(pts[i + 1]);
        break;
      }
    }
    if (from_end) std::reverse(out.begin(), out.end());
    return out;
  };
  std::set<std::string> car_lanes;
  for (const auto& [edge, v] : edge_car_lanes_) car_lanes.insert(v.begin(), v.end());
  for (const std::string& from : lanes) {  // sorted: the same boxes in every process
    if (from.empty() || from[0] == ':' || !car_lanes.count(from)) continue;
    for (const LinkInfo& li : links_[from]) {
      if (li.via.empty() || li.to.empty() || li.to[0] == ':') continue;
      std::vector<Vec2> pts = head(lane_shape_[from], L, /*from_end=*/true);
      for (const std::string& via : InternalLanesOf(li)) {
        const auto& sh = lane_shape_[via];
        pts.insert(pts.end(), sh.begin(), sh.end());
      }
      const auto tail = head(lane_shape_[li.to], L, /*from_end=*/false);
      pts.insert(pts.end(), tail.begin(), tail.end());
      std::vector<Vec2> clean;
      for (const Vec2& p : pts)
        if (clean.empty() || (p - clean.back()).norm() > 1e-3) clean.push_back(p);
      for (auto& box : SweptBoxesOutside(Polyline(clean), L, opt_.ego.width_m, 0.25, opt_.events.offroad_tolerance_m, map_->drivable())) {
        map_->AddJunction(box);
        ++swept;
      }
    }
  }
  return swept;
}

Status SumoSimulator::BuildMap() {
  const auto build_t0 = std::chrono::steady_clock::now();
  map_ = std::make_unique<StaticMap>(opt_.events.offroad_tolerance_m);
  links_.clear(); lane_length_.clear(); lane_speed_.clear(); lane_width_.clear(); lane_shape_.clear();
  edge_car_lanes_.clear(); car_edges_.clear(); tls_ids_.clear(); tls_signal_of_link_.clear(); signals_.clear();
  signal_of_.clear(); types_.clear(); agent_types_.clear(); lane_preds_.clear();
  person_length_max_ = vehicle_length_max_ = 0;
  near_valid_ = false;
  near_lanes_.clear();
  near_edge_ids_.clear();
  near_grid_.Clear();
  // Signals first: (from, to) lane pairs controlled by a light.
  tls_ids_ = libsumo::TrafficLight::getIDList();
  std::sort(tls_ids_.begin(), tls_ids_.end());
  for (size_t t = 0; t < tls_ids_.size(); ++t) {
    const auto links = libsumo::TrafficLight::getControlledLinks(tls_ids_[t]);
    tls_signal_of_link_.emplace_back(links.size(), -1);
    for (size_t j = 0; j < links.size(); ++j) {
      if (links[j].empty()) continue;
      const int sig = static_cast<int>(signals_.size());
      signals_.emplace_back(static_cast<int>(t), static_cast<int>(j));
      tls_signal_of_link_[t][j] = sig;
      for (const auto& l : links[j]) signal_of_[{l.fromLane, l.toLane}] = sig;
    }
  }
  std::vector<std::string> lanes = libsumo::Lane::getIDList();
  std::sort(lanes.begin(), lanes.end());
  // Links are read once here, before any step (Lane::getLinks on an all-way-stop approach while a
  // foe approaches can abort SUMO — sumo.md).
  for (const std::string& id : lanes) {
    lane_shape_[id] = ToVec(libsumo::Lane::getShape(id));
    lane_length_[id] = libsumo::Lane::getLength(id);
    lane_speed_[id] = libsumo::Lane::getMaxSpeed(id);
    lane_width_[id] = libsumo::Lane::getWidth(id);
    auto& v = links_[id];
    for (const auto& c : libsumo::Lane::getLinks(id)) {
      LinkInfo li;
      li.to = c.approachedLane;
      li.via = c.approachedInternal;
      li.state = c.state.empty() ? 'O' : c.state[0];
      li.dir = c.direction.empty() ? 's' : c.direction[0];
      if (auto it = signal_of_.find({id, c.approachedLane}); it != signal_of_.end()) li.signal = it->second;
      lane_preds_[li.via.empty() ? li.to : li.via].push_back(id);
      v.push_back(li);
    }
    if (id[0] == ':') {
      auto foes = libsumo::Lane::getInternalFoes(id);
      std::sort(foes.begin(), foes.end());
      internal_foes_[id] = std::move(foes);
    }
  }
  // ListNear's index of every lane's box, grown by how far a road user on the lane may be from its
  // centreline: a vehicle or a walking person within the lane's width (the striping model), a rider
  // with its vehicle; on a walking area anywhere inside its polygon, which the shape's box grown by
  // half its diagonal covers.
  std::unordered_map<std::string, int> edge_index;  // edge id → its index in near_edge_ids_
  for (const std::string& id : lanes) {
    const std::vector<Vec2>& shape = lane_shape_[id];
    if (shape.empty()) continue;
    NearLane nl;
    const auto [e, added] = edge_index.emplace(EdgeOfLane(id), static_cast<int>(near_edge_ids_.size()));
    if (added) near_edge_ids_.push_back(e->first);
    nl.edge = e->second;
    nl.x0 = nl.x1 = shape[0].x;
    nl.y0 = nl.y1 = shape[0].y;
    for (const Vec2& q : shape) {
      nl.x0 = std::min(nl.x0, q.x);
      nl.x1 = std::max(nl.x1, q.x);
      nl.y0 = std::min(nl.y0, q.y);
      nl.y1 = std::max(nl.y1, q.y);
    }
    double grow = 0.5 * lane_width_[id] + 2.5;
    if (id[0] == ':' && id.find("_w") != std::string::npos)
      grow = std::max(grow, 0.5 * std::hypot(nl.x1 - nl.x0, nl.y1 - nl.y0) + 2.5);
    nl.x0 -= grow;
    nl.y0 -= grow;
    nl.x1 += grow;
    nl.y1 += grow;
    near_grid_.Add(static_cast<int>(near_lanes_.size()), nl.x0, nl.y0, nl.x1, nl.y1);
    near_lanes_.push_back(std::move(nl));
  }
  for (auto& [lane, from] : lane_preds_) {
    std::sort(from.begin(), from.end());
    from.erase(std::unique(from.begin(), from.end()), from.end());
  }
  for (const std::string& id : lanes) {
    const bool internal = id[0] == ':';
    const auto allowed = libsumo::Lane::getAllowed(id);
    const auto disallowed = libsumo::Lane::getDisallowed(id);
    const bool car = AllowsPassenger(allowed, disallowed);
    const bool ped_only = allowed.size() == 1 && allowed[0] == "pedestrian";
    const bool bike_only = allowed.size() == 1 && allowed[0] == "bicycle";
    LaneInfo L;
    L.id = id;
    L.centre = Polyline(lane_shape_[id]);
    L.width = lane_width_[id];
    if (internal) {
      // Junction-internal lanes are covered by junction shapes; crossings become tokens.
      if (ped_only && id.find("_c") != std::string::npos && id.find("_w") == std::string::npos) {
        L.kind = scene::kLaneCrossing;
        map_->AddLane(std::move(L));
      }
      continue;
    }
    L.kind = car ? scene::kLaneCar : ped_only ? scene::kLaneSidewalk : bike_only ? scene::kLaneBike : scene::kLaneCar;
    if (!car && !ped_only && !bike_only) {
      // e.g. rail or bus-only lanes: not drivable for the ego, not tokens.
      const bool bike = std::find(allowed.begin(), allowed.end(), "bicycle") != allowed.end();
      if (!bike) continue;
      L.kind = scene::kLaneBike;
    }
    // Control at the lane end: the straight link if any, else the first.
    const auto& lk = links_[id];
    const LinkInfo* pick = nullptr;
    for (const auto& l : lk)
      if (l.dir == 's') { pick = &l; break; }
    if (!pick && !lk.empty()) pick = &lk[0];
    if (pick) {
      L.signal = pick->signal;
      if (pick->signal < 0) L.static_control = CharToControl(pick->state) == scene::kCtrlStopSign || CharToControl(pick->state) == scene::kCtrlAllWayStop ? CharToControl(pick->state) : scene::kCtrlNone;
    }
    if (car) edge_car_lanes_[EdgeOfLane(id)].push_back(id);
    map_->AddLane(std::move(L));
  }
  for (auto& [edge, v] : edge_car_lanes_) {
    std::sort(v.begin(), v.end(), [](const std::string& a, const std::string& b) {
      return std::stoi(a.substr(a.rfind('_') + 1)) < std::stoi(b.substr(b.rfind('_') + 1));
    });
    car_edges_.push_back(edge);
  }
  std::sort(car_edges_.begin(), car_edges_.end());
  // Junction shapes and internal car lanes (sumo_road_geometry.h).
  const RoadGeometryStats geo = AddSumoJunctionGeometry(lanes, map_.get());
  if (car_edges_.empty()) return Status::InvalidArgument("network has no lane that passenger cars may use");
  const auto sweep_t0 = std::chrono::steady_clock::now();
  const size_t swept = AddSweptConnections(lanes);
  const double sweep_ms = 1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - sweep_t0).count();
  log::Debug("sim: map built: {} lanes, {} car edges, {} traffic lights, {} signals; drivable: {} junctions ({} degenerate), {} internal lanes, "
             "{} swept boxes ({:.0f} ms of the map's {:.0f} ms)",
             map_->lanes().size(), car_edges_.size(), tls_ids_.size(), signals_.size(), geo.junctions, geo.degenerate_junctions,
             geo.internal_lanes, swept, sweep_ms,
             1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - build_t0).count());
  return Status::Ok();
}

Result<RouteInfo> SumoSimulator::BuildRoute(const std::vector<std::string>& edges, int* depart_lane) const {
  if (edges.empty()) return Status::InvalidArgument("empty ego route");
  for (const auto& e : edges)
    if (!edge_car_lanes_.count(e)) return Status::NotFound(fmt::format("route edge '{}' does not exist or has no car lane", e));
  const size_t n = edges.size();
  // valid[i]: lanes of edge i from which edge i+1 (…the end) can be reached.
  std::vector<std::vector<std::string>> valid(n);
  valid[n - 1] = edge_car_lanes_.at(edges[n - 1]);
  for (size_t i = n - 1; i-- > 0;) {
    for (const auto& lane : edge_car_lanes_.at(edges[i])) {
      for (const auto& l : links_.at(lane))
        if (std::find(valid[i + 1].begin(), valid[i + 1].end(), l.to) != valid[i + 1].end()) {
          valid[i].push_back(lane);
          break;
        }
    }
    if (valid[i].empty()) return Status::NotFound(fmt::format("ego route is not connected: no car link from edge '{}' to '{}'", edges[i], edges[i + 1]));
  }
  RouteInfo r;
  r.edges = edges;
  std::string lane = valid[0][0];
  *depart_lane = std::stoi(lane.substr(lane.rfind('_') + 1));
  for (size_t i = 0; i < n; ++i) {
    r.speed_limits.emplace_back(r.line.length(), lane_speed_.at(lane));
    for (const Vec2& p : lane_shape_.at(lane)) r.line.Append(p);
    if (i + 1 == n) break;
    const LinkInfo* link = nullptr;
    for (const auto& l : links_.at(lane))
      if (std::find(valid[i + 1].begin(), valid[i + 1].end(), l.to) != valid[i + 1].end()) { link = &l; break; }
    if (link->dir == 't') ++r.turnarounds;
    StopLine sl;
    sl.s = r.line.length();
    sl.lane = lane;
    sl.point = lane_shape_.at(lane).back();
    sl.signal = link->signal;
    const Control c = CharToControl(link->state);
    if (sl.signal >= 0 || c == scene::kCtrlStopSign || c == scene::kCtrlAllWayStop) {
      sl.static_control = sl.signal >= 0 ? scene::kCtrlNone : c;
      r.stops.push_back(sl);
    }
    // Internal lanes through the junction.
    JunctionPass jp;
    jp.s_begin = r.line.length();
    for (const std::string& via : InternalLanesOf(*link)) {
      if (auto it = lane_shape_.find(via); it != lane_shape_.end()) {
        r.speed_limits.emplace_back(r.line.length(), lane_speed_.at(via));
        for (const Vec2& p : it->second) r.line.Append(p);
      }
      if (auto f = internal_foes_.find(via); f != internal_foes_.end())
        jp.foe_lanes.insert(jp.foe_lanes.end(), f->second.begin(), f->second.end());
    }
    std::sort(jp.foe_lanes.begin(), jp.foe_lanes.end());
    jp.foe_lanes.erase(std::unique(jp.foe_lanes.begin(), jp.foe_lanes.end()), jp.foe_lanes.end());
    if (!jp.foe_lanes.empty()) r.junctions.push_back(std::move(jp));
    lane = link->to;
  }
  return r;
}

std::vector<std::string> SumoSimulator::InternalLanesOf(const LinkInfo& link) const {
  std::vector<std::string> out;
  std::string via = link.via;
  for (int guard = 0; !via.empty() && via[0] == ':' && guard < 8; ++guard) {
    out.push_back(via);
    auto lit = links_.find(via);
    if (lit == links_.end() || lit->second.empty()) break;
    const LinkInfo& nx = lit->second[0];
    via = nx.to == link.to ? std::string() : (nx.via.empty() ? nx.to : nx.via);
    if (via == link.to) break;
  }
  return out;
}

Result<std::vector<std::string>> SumoSimulator::RandomRoute(std::mt19937_64& rng, int insert_attempt) const {
  // Start where traffic is: car edges ranked by the agents within the scene radius of their
  // midpoint; the start is drawn from the busiest ego_start_busy_fraction of them.
  std::vector<Vec2> agents;
  for (const auto& v : libsumo::Vehicle::getIDList()) {
    const auto p = libsumo::Vehicle::getPosition(v);
    agents.emplace_back(p.x, p.y);
  }
  for (const auto& v : libsumo::Person::getIDList()) {
    const auto p = libsumo::Person::getPosition(v);
    agents.emplace_back(p.x, p.y);
  }
  const double r2 = static_cast<double>(opt_.scene.agent_radius_m) * opt_.scene.agent_radius_m;
  std::vector<std::pair<int, std::string>> ranked;  // (-count, edge): deterministic order
  for (const auto& e : car_edges_) {
    const Polyline line(lane_shape_.at(edge_car_lanes_.at(e)[0]));
    const Vec2 mid = line.PointAt(line.length() * 0.5);
    int n = 0;
    for (const Vec2& a : agents) n += (a.x - mid.x) * (a.x - mid.x) + (a.y - mid.y) * (a.y - mid.y) <= r2;
    ranked.emplace_back(-n, e);
  }
  std::sort(ranked.begin(), ranked.end());
  // A busy edge may be jammed (no free spot for the ego): every two failed insertions double the
  // fraction, the last attempts take any car edge.
  const double frac = insert_attempt + 2 >= opt_.ego_insert_attempts ? 1.0 : std::min(1.0, opt_.ego_start_busy_fraction * (1 << (insert_attempt / 2)));
  const size_t keep = std::max<size_t>(1, static_cast<size_t>(std::ceil(frac * ranked.size())));
  std::vector<std::string> starts;
  for (size_t i = 0; i < ranked.size() && i < keep; ++i) starts.push_back(ranked[i].second);
  if (insert_attempt + 2 >= opt_.ego_insert_attempts) {
    // Last attempts: a gridlocked town has no free spot on its busy edges; start on the emptiest
    // quarter of the car edges (occupancy of the rightmost car lane) instead.
    std::vector<std::pair<double, std::string>> empty;
    for (const auto& e : car_edges_) empty.emplace_back(libsumo::Lane::getLastStepOccupancy(edge_car_lanes_.at(e)[0]), e);
    std::sort(empty.begin(), empty.end());
    starts.clear();
    for (size_t i = 0; i < empty.size() && i < std::max<size_t>(1, (empty.size() + 3) / 4); ++i) starts.push_back(empty[i].second);
  }
  for (int attempt = 0; attempt < 60; ++attempt) {
    // After 20 failed tries (short dead-end edges), widen to every car edge.
    const std::string from = attempt < 20 ? starts[rng() % starts.size()] : car_edges_[rng() % car_edges_.size()];
    const std::string to = car_edges_[rng() % car_edges_.size()];
    if (from == to) continue;
    const auto st = libsumo::Simulation::findRoute(from, to, kEgoType);
    if (st.edges.size() < 2 || st.length < opt_.min_route_m) continue;
    // SUMO's router joins edges; the ego keeps its lane (no lane changes), so the route must be
    // one chain of lane links. Without this check a multi-lane town lost most insertion attempts
    // (one generated grid every one of its 8) to routes that need a lane change.
    // No U-turns: SUMO's turnaround lanes (dead ends of OSM nets, some junctions) turn with a
    // 1.5–2.5 m radius that SUMO's own vehicles take on rails but a car of the ego's turning
    // circle cannot (DRT osm seed 1007: 170° at κ 0.6 1/m, beyond sim.ego.max_abs_curvature; the
    // expert and π^D left the road there). A route a user gives is taken as it is.
    int lane = 0;
    const auto built = BuildRoute(st.edges, &lane);
    if (!built.ok() || built.value().turnarounds > 0) continue;
    return st.edges;
  }
  return Status::Unavailable(fmt::format("no ego route of at least {} m found", opt_.min_route_m));
}

Status SumoSimulator::InsertEgo(const EpisodeRequest& req, std::mt19937_64& rng) {
  last_reset_insert_attempts_ = 0;
  last_reset_route_refusals_ = 0;
  last_reset_overlap_refusals_ = 0;
  for (int attempt = 0; attempt < opt_.ego_insert_attempts; ++attempt) {
    ++last_reset_insert_attempts_;
    std::vector<std::string> edges = req.ego_route;
    if (edges.empty()) {
      auto rr = RandomRoute(rng, attempt);
      if (!rr.ok()) return rr.status();
      edges = std::move(rr).value();
    }
    int depart_lane = 0;
    auto route = BuildRoute(edges, &depart_lane);
    if (!route.ok()) {
      if (!req.ego_route.empty()) return route.status();
      ++last_reset_route_refusals_;
      log::Debug("sim: ego insertion attempt {}: route from '{}' refused: {}", attempt, edges[0], route.status().ToString());
      continue;
    }
    const std::string first_lane = edges[0] + "_" + std::to_string(depart_lane);
    const double len0 = lane_length_.at(first_lane);
    // Unless a position is requested, SUMO picks a free spot ("free") on the first lane and the
    // highest safe speed ("max"); the policy ego then starts at min(that, depart_speed_mps).
    std::string pos = "free";
    if (req.ego_depart_pos_m >= 0)
      pos = fmt::format("{}", std::clamp(req.ego_depart_pos_m, std::min(opt_.ego.length_m, len0), std::max(len0 - 0.5, 0.0)));
    const std::string rid = fmt::format("rdar_ego_route_{}", route_counter_++);
    libsumo::Route::add(rid, edges);
    // The policy ego's SUMO settings (speed factor, no lane changes, no speed checks) are applied
    // only once it is on the road: set before, the speed factor changed where SUMO's "free" spot
    // put it, so the log run (SUMO drives) and the policy runs of one pair started apart.
    libsumo::Vehicle::add(kEgo, rid, kEgoType, "now", std::to_string(depart_lane), pos, "max");
    // A scripted route has one possible start: leave the ego pending (SUMO retries the insertion
    // every step) for a few steps per attempt, so a passing platoon or a light cycle can clear it.
    const int wait_steps = req.ego_route.empty() ? 1 : 5;
    bool in = false;
    for (int k = 0; k < wait_steps && !in; ++k) {
      libsumo::Simulation::step();
      const auto ids = libsumo::Vehicle::getIDList();
      in = std::find(ids.begin(), ids.end(), kEgo) != ids.end();
    }
    if (!in) {
      log::Debug("sim: ego insertion attempt {} on '{}' (lane {}, {} vehicles there): no free spot", attempt, edges[0], depart_lane,
                 libsumo::Lane::getLastStepVehicleNumber(first_lane));
      libsumo::Vehicle::remove(kEgo);
      if (!req.ego_route.empty() && attempt + 1 >= opt_.ego_insert_attempts) break;
      continue;
    }
    if (req.ego_depart_pos_m < 0 && attempt + 1 < opt_.ego_insert_attempts && libsumo::Vehicle::getLaneID(kEgo) == first_lane &&
        libsumo::Vehicle::getLanePosition(kEgo) < opt_.ego.length_m) {
      // "free" may put the front near the very start of the lane (SUMO allows position 0): the
      // body then hangs behind the lane, off the network on a fringe edge (off-road at the first
      // step) or into the junction. Moving it (moveTo) leaves SUMO's partial-occupation records
      // of the junction lanes stale, and a pedestrian on a crossing there later aborts SUMO
      // (MSVehicle::getBackPositionOnLane assertion). So take it out the regular way and insert it
      // again with its back at the lane start ("base"); if that spot is not free, try another start
      // (a scripted route: the same one a little later). The last attempt takes what "free" gives.
      libsumo::Vehicle::remove(kEgo);
      libsumo::Simulation::step();  // frees the id
      libsumo::Vehicle::add(kEgo, rid, kEgoType, "now", std::to_string(depart_lane), "base", "max");
      libsumo::Simulation::step();
      const auto again = libsumo::Vehicle::getIDList();
      if (std::find(again.begin(), again.end(), kEgo) == again.end()) {
        log::Debug("sim: ego insertion attempt {} on '{}': lane start occupied", attempt, edges[0]);
        libsumo::Vehicle::remove(kEgo);
        continue;
      }
    }
    if (mode_ == EgoMode::kPolicy) {
      libsumo::Vehicle::setSpeedFactor(kEgo, 2.0);
      libsumo::Vehicle::setLaneChangeMode(kEgo, 0);
      libsumo::Vehicle::setSpeedMode(kEgo, 0);
    }
    ego_route_edges_ = edges;
    ego_lanes_seen_.clear();
    ego_back_refreshes_ = 0;
    NoteEgoBack(libsumo::Vehicle::getLaneID(kEgo), libsumo::Vehicle::getLanePosition(kEgo));
    ego_ = ReadSumoEgo(nullptr);
    if (mode_ == EgoMode::kPolicy) ego_.speed = std::min(ego_.speed, opt_.ego.depart_speed_mps);
    ego_.accel = 0;
    ego_.yaw_rate = 0;
    ReadWorld(&world_);
    if (attempt + 1 < opt_.ego_insert_attempts) {
      // SUMO's "free" spot is free of vehicles on the ego's lane, not of every road user: a
      // pedestrian on a crossing, a cyclist or a vehicle in the junction may overlap the ego's
      // box, and the episode would begin with a collision at its first step whatever the driver
      // does (seen with the city demand). Take another start (a scripted route: the same a step later).
      if (const std::vector<std::string> hit = core_.Contacts(ego_, world_); !hit.empty()) {
        ++last_reset_overlap_refusals_;
        log::Debug("sim: ego insertion attempt {} on '{}': the ego's box overlaps '{}' at the start", attempt, edges[0], hit[0]);
        libsumo::Vehicle::remove(kEgo);
        libsumo::Simulation::step();  // frees the id
        continue;
      }
    }
    const int steps = req.episode_steps > 0 ? req.episode_steps : opt_.episode_steps;
    core_.Begin(map_.get(), std::move(route).value(), ego_, world_, steps, world_.time);
    return Status::Ok();
  }
  return Status::Unavailable(fmt::format("could not insert the ego in scenario '{}' after {} attempts", req.scenario, opt_.ego_insert_attempts));
}

Result<StepResult> SumoSimulator::Reset(const EpisodeRequest& req) {
  if (req.episode_steps == 0 || req.episode_steps < -1)
    return Status::InvalidArgument(fmt::format("episode_steps = {}: expected > 0 or -1 (default)", req.episode_steps));
  if (core_.running()) {
    StepResult dropped;
    core_.Fail("reset", &dropped);
  }
  mode_ = req.mode;
  core_.set_expert(expert_next_);
  agent_types_.clear();
  junction_approach_.clear();  // the new episode's route has other junctions
  yield_lanes_.valid = conflict_lanes_.valid = false;
  near_valid_ = false;
  RecordEpisodeStart(req.scenario, req.seed, mode_ == EgoMode::kPolicy);
  const bool go_on = req.continue_traffic && can_continue_ && req.scenario == running_scenario_ && req.mode == running_mode_ &&
                     req.ego_route.empty() && req.ego_depart_pos_m < 0;
  can_continue_ = false;  // until this start has succeeded
  last_reset_continued_ = false;
  last_reset_from_cache_ = false;
  last_reset_warmup_steps_ = 0;
  last_reset_state_file_.clear();
  try {
    if (go_on && libsumo::Simulation::getMinExpectedNumber() > 0) {
      // The traffic the previous episode left, without its ego (the id is free after a step).
      auto timed = budget_.Time("continue_start");
      const auto ids = libsumo::Vehicle::getIDList();
      if (std::find(ids.begin(), ids.end(), kEgo) != ids.end()) {
        libsumo::Vehicle::remove(kEgo);
        libsumo::Simulation::step();
      }
      last_reset_continued_ = true;
    } else {
      // Warm-up: fixed part plus a seed-dependent jitter, in whole steps.
      const int jitter_steps = static_cast<int>(opt_.start_jitter_s / opt_.step_s);
      const uint64_t mix = req.seed * 0x9E3779B97F4A7C15ull + 0x632BE59BD9B4E5ull;
      const int warm = static_cast<int>(opt_.warmup_s / opt_.step_s) + (jitter_steps > 0 ? static_cast<int>((mix >> 17) % jitter_steps) : 0);
      // From a cached state or a warm-up (warm_start.h), through this process's libsumo.
      Engine engine(this, req);
      RecordPhase(SimPhase::kWarmStart);
      RDAR_ASSIGN_OR_RETURN(const WarmStartResult started, WarmStart(opt_, sumo_, Store(), &engine).Run(req.scenario, req.seed, warm));
      last_reset_from_cache_ = started.from_cache;
      last_reset_warmup_steps_ = started.warmup_steps;
      DefineEgoType();
    }
    std::mt19937_64 rng(req.seed ^ 0xA5A5A5A5ull);
    auto timed = budget_.Time("insert_ego");
    RecordPhase(SimPhase::kInsertEgo);
    RDAR_RETURN_IF_ERROR(InsertEgo(req, rng));
    RecordStep({0, world_.time, ego_.centre.p.x, ego_.centre.p.y, ego_.centre.yaw, ego_.speed});
  } catch (const std::exception& e) {
    return Status::Internal(fmt::format("SUMO error while starting an episode of '{}': {}", req.scenario, e.what()));
  }
  can_continue_ = true;
  running_scenario_ = req.scenario;
  running_mode_ = req.mode;
  StepResult out;
  out.step = 0;
  out.sim_time = world_.time;
  core_.Observe(world_, &out);
  return out;
}

void SumoSimulator::DefineEgoType() {
  // The ego's type: SUMO's default car with our size and a perfect driver (log mode). Defined
  // again after loadState, which may or may not restore dynamically added types.
  const auto types = libsumo::VehicleType::getIDList();
  if (std::find(types.begin(), types.end(), kEgoType) == types.end()) libsumo::VehicleType::copy("DEFAULT_VEHTYPE", kEgoType);
  libsumo::VehicleType::setLength(kEgoType, opt_.ego.length_m);
  libsumo::VehicleType::setWidth(kEgoType, opt_.ego.width_m);
  libsumo::VehicleType::setImperfection(kEgoType, 0.0);
  libsumo::VehicleType::setSpeedFactor(kEgoType, 1.0);
  libsumo::VehicleType::setSpeedDeviation(kEgoType, 0.0);
}

EgoKinematics SumoSimulator::ReadSumoEgo(const EgoKinematics* prev) const {
  EgoKinematics k;
  const auto p = libsumo::Vehicle::getPosition(kEgo);
  k.centre.yaw = SumoAngleToYaw(libsumo::Vehicle::getAngle(kEgo));
  k.centre.p = CentreFromFront(Vec2(p.x, p.y), k.centre.yaw, opt_.ego.length_m);
  k.speed = libsumo::Vehicle::getSpeed(kEgo);
  if (prev) {
    k.accel = (k.speed - prev->speed) / opt_.step_s;
    k.yaw_rate = WrapAngle(k.centre.yaw - prev->centre.yaw) / opt_.step_s;
  }
  return k;
}

const SumoSimulator::TypeInfo& SumoSimulator::TypeOf(const std::string& type_id, bool person) {
  auto it = types_.find(type_id);
  if (it != types_.end()) return it->second;
  TypeInfo t;
  // A concrete type (a road user's own): reading it draws no random number.
  t.length = libsumo::VehicleType::getLength(type_id);
  t.width = libsumo::VehicleType::getWidth(type_id);
  t.type = person ? scene::kTypePedestrian : ClassToType(libsumo::VehicleType::getVehicleClass(type_id));
  double& longest = person ? person_length_max_ : vehicle_length_max_;
  longest = std::max(longest, t.length);
  return types_.emplace(type_id, t).first->second;
}

void SumoSimulator::ReadSignals(std::vector<Control>* s) const {
  s->assign(signals_.size(), scene::kCtrlNone);
  for (size_t t = 0; t < tls_ids_.size(); ++t) {
    const std::string st = libsumo::TrafficLight::getRedYellowGreenState(tls_ids_[t]);
    const auto& m = tls_signal_of_link_[t];
    for (size_t j = 0; j < m.size() && j < st.size(); ++j)
      if (m[j] >= 0) (*s)[m[j]] = CharToControl(st[j]);
  }
}

void SumoSimulator::EdgesNear(const Vec2& p, double r, std::vector<int>* edges) {
  near_grid_.Near(p, r, &near_candidates_);
  edges->clear();
  for (int k : near_candidates_) {
    const NearLane& nl = near_lanes_[static_cast<size_t>(k)];
    const double dx = std::max({nl.x0 - p.x, 0.0, p.x - nl.x1}), dy = std::max({nl.y0 - p.y, 0.0, p.y - nl.y1});
    if (dx * dx + dy * dy <= r * r) edges->push_back(nl.edge);
  }
  std::sort(edges->begin(), edges->end());
  edges->erase(std::unique(edges->begin(), edges->end()), edges->end());
}

void SumoSimulator::ListNear(const Vec2& p, double r, std::vector<std::string>* vehicles, std::vector<std::string>* persons) {
  EdgesNear(p, r, &near_edges_);
  vehicles->clear();
  persons->clear();
  for (int e : near_edges_) {
    const std::string& edge = near_edge_ids_[static_cast<size_t>(e)];
    for (const std::string& id : libsumo::Edge::getLastStepVehicleIDs(edge))
      if (id != kEgo) vehicles->push_back(id);
    for (const std::string& id : libsumo::Edge::getLastStepPersonIDs(edge)) persons->push_back(id);
  }
  for (const std::string& id : approach_vehicles_) vehicles->push_back(id);
  for (const std::string& id : parked_) vehicles->push_back(id);
  for (auto* v : {vehicles, persons}) {
    std::sort(v->begin(), v->end());
    v->erase(std::unique(v->begin(), v->end()), v->end());
  }
}

void SumoSimulator::UpdateApproachLanes(const std::vector<int>& junctions, JunctionLanes* u) const {
  if (u->valid && u->junctions == junctions) return;
  u->junctions = junctions;
  u->lanes.clear();
  for (int j : junctions) {
    const auto& lanes = junction_approach_[static_cast<size_t>(j)];
    u->lanes.insert(u->lanes.end(), lanes.begin(), lanes.end());
  }
  if (junctions.size() > 1) {  // (one junction's list is sorted and unique already)
    std::sort(u->lanes.begin(), u->lanes.end());
    u->lanes.erase(std::unique(u->lanes.begin(), u->lanes.end()), u->lanes.end());
  }
  u->valid = true;
}

void SumoSimulator::ReadWorld(WorldState* w, bool use_shortcuts) {
  w->time = libsumo::Simulation::getTime();
  w->agents.clear();
  // Agents farther than sumo.read_radius_m from the ego are not read (one position call each
  // instead of six getters): nothing the episode computes reaches that far.
  const double r2 = sumo_.read_radius_m > 0 ? sumo_.read_radius_m * sumo_.read_radius_m : -1;
  const Vec2 ego_at = ego_.centre.p;
  // `rel`: an agent's front position relative to the ego's centre.
  auto far = [&](const Vec2& rel) { return r2 > 0 && rel.dot(rel) > r2; };
  // A vehicle's or person's type is fixed for its life (nothing here sets it): read once per episode.
  auto type_of = [this](const std::string& key, const std::string& id, bool person) -> const TypeInfo& {
    const auto it = agent_types_.find(key);
    if (it != agent_types_.end()) return *it->second;
    const TypeInfo& t = TypeOf(person ? libsumo::Person::getTypeID(id) : libsumo::Vehicle::getTypeID(id), person);
    agent_types_.emplace(key, &t);
    return t;
  };
  // Every vehicle of SUMO's list, listed once, when needed.
  std::vector<std::string> listed;
  bool have_list = false;
  auto all_vehicles = [&]() -> const std::vector<std::string>& {
    if (!have_list) listed = libsumo::Vehicle::getIDList();
    have_list = true;
    return listed;
  };
  // Within the radius, an agent whose centre is beyond the core's detail reach matters only if it
  // may conflict at the ego's next junction (EpisodeCore::DetailReachM, FarAgentMayConflict): a
  // person never; a vehicle is read no further than that decides, and left out when it cannot.
  // (With read_radius_m 0 every agent is read in full: the test's reference.)
  const double detail_m = r2 > 0 ? core_.DetailReachM() : 1e300;
  // `dist`: the front's distance from the ego's centre; the agent's centre is within length / 2
  // of the front, so dist − length / 2 is a lower bound of its distance.
  auto beyond_detail = [&](double dist, double length) { return dist - 0.5 * length > detail_m; };
  // `shortcuts`: in an episode, the road users are listed from the edges around the ego (ListNear,
  // below) and the vehicles beyond the detail reach off the junctions' approach lanes are left out
  // unread; false: every road user is listed and decided by its own reads (SetCheckFarReads'
  // reference, which must give the same world).
  const bool shortcuts = r2 > 0 && use_shortcuts;
  const long skipped_before = far_reads_skipped_;
  // Beyond the detail reach a vehicle matters only by right of way at a junction the next expert
  // actions may weigh (EpisodeCore::JunctionsInYieldReach): Conflicts needs it on one of the
  // junction's foe lanes, or on a lane with a link into one. Those lanes' vehicles are listed from
  // the lanes themselves; any other vehicle beyond the reach is neither read further nor reported.
  // The reference read (use_shortcuts false) decides by the vehicle's own lane instead, so the
  // check compares both.
  const bool by_junction = r2 > 0 && core_.JunctionsInYieldReach(ego_, &reach_scratch_);
  if (by_junction) {
    // The route's junctions are this episode's: their approach lanes are found once per episode.
    const auto& junctions = core_.route().junctions;
    if (junction_approach_.size() != junctions.size()) {
      junction_approach_.assign(junctions.size(), {});
      for (size_t j = 0; j < junctions.size(); ++j) {
        std::vector<std::string>& lanes = junction_approach_[j];
        for (const std::string& foe : junctions[j].foe_lanes) {
          lanes.push_back(foe);
          const auto pr = lane_preds_.find(foe);
          if (pr == lane_preds_.end()) continue;
          for (const std::string& from : pr->second) {
            if (from.empty() || from[0] == ':') continue;
            const auto lk = links_.find(from);
            if (lk != links_.end() && std::any_of(lk->second.begin(), lk->second.end(), [&](const LinkInfo& l) { return l.via == foe; }))
              lanes.push_back(from);
          }
        }
        std::sort(lanes.begin(), lanes.end());
        lanes.erase(std::unique(lanes.begin(), lanes.end()), lanes.end());
      }
      yield_lanes_.valid = conflict_lanes_.valid = false;
    }
    UpdateApproachLanes(reach_scratch_, &yield_lanes_);
    // Within the detail reach, a vehicle's lane position and route matter only on these lanes
    // (EpisodeCore::Conflicts); elsewhere they are left unread, in the reference read as well.
    (void)core_.JunctionsInConflictReach(ego_, &reach_scratch_);  // (true: an episode runs)
    UpdateApproachLanes(reach_scratch_, &conflict_lanes_);
    approach_vehicles_.clear();
    if (shortcuts)
      for (const std::string& lane : yield_lanes_.lanes)
        for (std::string& v : libsumo::Lane::getLastStepVehicleIDs(lane)) approach_vehicles_.insert(std::move(v));
  }
  const bool near = shortcuts && by_junction;  // (ListNear below)
  // In an episode (the junctions the expert may weigh are known), the road users are listed from
  // the edges around the ego instead (ListNear): every vehicle and person whose centre is within
  // the detail reach has its front within the reach + half the longest type of the ego's centre,
  // on one of those edges (a vehicle parked off its lane is in parked_); beyond that reach only
  // the approach vehicles may count, and they are listed too. Every road user is typed when the
  // listing starts (once per episode) and every departing one as it departs; parking starts and
  // ends are applied as they happen. A gap in the reads (more than one step) starts it afresh.
  // Without an episode (the ego's insertion) every road user is listed.
  if (near) {
    const double dt = w->time - near_time_;
    if (!near_valid_ || dt <= 0 || dt > 1.5 * opt_.step_s) {
      parked_.clear();
      for (const std::string& id : all_vehicles()) {
        if (id == kEgo) continue;
        (void)type_of(id, id, false);
        if ((libsumo::Vehicle::getStopState(id) & 2) != 0) parked_.insert(id);  // parking: off its lane
      }
      for (const std::string& id : libsumo::Person::getIDList()) (void)type_of("p:" + id, id, true);
      near_valid_ = true;
    } else {
      for (const std::string& id : libsumo::Simulation::getDepartedIDList())
        if (id != kEgo) (void)type_of(id, id, false);
      for (const std::string& id : libsumo::Simulation::getDepartedPersonIDList()) (void)type_of("p:" + id, id, true);
      for (const std::string& id : libsumo::Simulation::getParkingStartingVehiclesIDList()) parked_.insert(id);
      if (!parked_.empty()) {  // (nothing to end or remove otherwise: two list reads saved per step)
        for (const std::string& id : libsumo::Simulation::getParkingEndingVehiclesIDList()) parked_.erase(id);
        for (const std::string& id : libsumo::Simulation::getArrivedIDList()) parked_.erase(id);
      }
    }
    near_time_ = w->time;
    ListNear(ego_at, detail_m + 0.5 * std::max(vehicle_length_max_, person_length_max_) + 1.0, &near_vehicle_ids_, &near_person_ids_);
    if (check_far_reads_) {
      // (The check below compares with a full read whenever something was left out.)
      far_reads_skipped_ += std::max<long>(0, libsumo::Vehicle::getIDCount() - 1 - static_cast<long>(near_vehicle_ids_.size()));
      far_reads_skipped_ += std::max<long>(0, libsumo::Person::getIDCount() - static_cast<long>(near_person_ids_.size()));
    }
  } else {
    near_valid_ = false;
  }
  for (const std::string& id : near ? near_vehicle_ids_ : all_vehicles()) {
    if (id == kEgo) continue;
    const auto p = libsumo::Vehicle::getPosition(id);
    const TypeInfo& t = type_of(id, id, false);
    const Vec2 rel = Vec2(p.x, p.y) - ego_at;
    const double dist = rel.norm();
    if (far(rel)) continue;
    // What the far test below read already (each getter is called once per agent and step).
    std::optional<double> speed, lane_pos;
    std::optional<std::string> lane;
    if (beyond_detail(dist, t.length)) {
      if (by_junction && shortcuts && !approach_vehicles_.count(id)) {
        ++far_reads_skipped_;  // (left out unread: the check below compares with the reference)
        continue;
      }
      speed = libsumo::Vehicle::getSpeed(id);
      if (!core_.FarAgentMayConflict(*speed, true, 0)) continue;  // too slow, or no right of way
      lane = libsumo::Vehicle::getLaneID(id);
      if (lane->empty()) continue;
      // (With the shortcuts a vehicle off those lanes was left out above; the reference read
      // decides by its own lane.)
      if (by_junction && !shortcuts && !std::binary_search(yield_lanes_.lanes.begin(), yield_lanes_.lanes.end(), *lane)) continue;
      if ((*lane)[0] != ':') {
        const auto len = lane_length_.find(*lane);
        if (len == lane_length_.end() || !links_.count(*lane)) continue;  // no next junction link: no conflict
        lane_pos = libsumo::Vehicle::getLanePosition(id);
        if (!core_.FarAgentMayConflict(*speed, false, len->second - *lane_pos)) continue;
      }
      if (use_shortcuts) ++far_conflict_reads_;
    }
    AgentState a;
    a.key = id;
    a.type = t.type;
    a.length = t.length;
    a.width = t.width;
    a.centre.yaw = SumoAngleToYaw(libsumo::Vehicle::getAngle(id));
    a.centre.p = CentreFromFront(Vec2(p.x, p.y), a.centre.yaw, a.length);
    a.speed = speed ? *speed : libsumo::Vehicle::getSpeed(id);
    a.lane = lane ? std::move(*lane) : libsumo::Vehicle::getLaneID(id);
    // (Off the approach lanes of the junctions in conflict reach, Conflicts needs neither.)
    const bool may_conflict = !by_junction || std::binary_search(conflict_lanes_.lanes.begin(), conflict_lanes_.lanes.end(), a.lane);
    if (may_conflict && !a.lane.empty() && a.lane[0] != ':') {
      const auto len = lane_length_.find(a.lane);
      const auto lk = links_.find(a.lane);
      if (len != lane_length_.end() && lk != links_.end()) {
        a.to_lane_end_m = len->second - (lane_pos ? *lane_pos : libsumo::Vehicle::getLanePosition(id));
        if (a.to_lane_end_m < a.speed * opt_.expert.yield_horizon_s) {
          // The link it takes towards the next edge of its route (read only when it is within the
          // expert's yield horizon of the lane end: EpisodeCore::Conflicts ignores it otherwise).
          const auto route = libsumo::Vehicle::getRoute(id);
          const int ri = libsumo::Vehicle::getRouteIndex(id);
          if (ri >= 0 && ri + 1 < static_cast<int>(route.size())) {
            const std::string& next = route[static_cast<size_t>(ri) + 1];
            for (const LinkInfo& l : lk->second)
              if (EdgeOfLane(l.to) == next) {
                a.next_internal = l.via;
                break;
              }
          }
        }
      }
    }
    w->agents.push_back(std::move(a));
  }
  // Persons beyond the detail reach do not count (below): in an episode they are those ListNear
  // found; else every person.
  std::vector<std::string> all_persons;
  if (!near) all_persons = libsumo::Person::getIDList();
  const std::vector<std::string>& person_ids = near ? near_person_ids_ : all_persons;
  for (const std::string& id : person_ids) {
    const auto p = libsumo::Person::getPosition(id);
    AgentState a;
    a.key = "p:" + id;
    const TypeInfo& t = type_of(a.key, id, true);
    const Vec2 rel = Vec2(p.x, p.y) - ego_at;
    const double dist = rel.norm();
    // A person has no lane: beyond the detail reach, no right-of-way conflict either.
    if (far(rel) || beyond_detail(dist, t.length)) continue;
    a.type = t.type;
    a.length = t.length;
    a.width = t.width;
    a.centre.yaw = SumoAngleToYaw(libsumo::Person::getAngle(id));
    a.centre.p = CentreFromFront(Vec2(p.x, p.y), a.centre.yaw, a.length);
    a.speed = libsumo::Person::getSpeed(id);
    w->agents.push_back(std::move(a));
  }
  ReadSignals(&w->signals);
  if (check_far_reads_ && shortcuts && far_reads_skipped_ > skipped_before) {
    WorldState full;
    ReadWorld(&full, false);
    auto same = [](const AgentState& x, const AgentState& y) {
      return x.key == y.key && x.centre.p.x == y.centre.p.x && x.centre.p.y == y.centre.p.y && x.speed == y.speed && x.lane == y.lane &&
             x.next_internal == y.next_internal && x.to_lane_end_m == y.to_lane_end_m;
    };
    if (full.agents.size() != w->agents.size() || !std::equal(full.agents.begin(), full.agents.end(), w->agents.begin(), same)) {
      ++far_read_mismatches_;
      log::Warn("sim: far-agent reading check: {} agents read, {} in a full read at t = {:.1f} s", w->agents.size(), full.agents.size(), w->time);
    }
  }
}

void SumoSimulator::NoteEgoBack(const std::string& lane, double pos) {
  if (!lane.empty() && (ego_lanes_seen_.empty() || ego_lanes_seen_.back() != lane)) ego_lanes_seen_.push_back(lane);
  ego_back_.lane = lane;
  ego_back_.back_m = opt_.ego.length_m - pos;
  ego_back_.behind_m = lane.empty() ? std::vector<double>() : LanesBehind(lane, ego_back_.back_m);
}

std::vector<double> SumoSimulator::LanesBehind(const std::string& lane, double back_m) const {
  std::vector<double> out;
  std::string cur = lane;
  for (double left = back_m; left > 0 && out.size() < 32;) {
    auto it = lane_preds_.find(cur);
    if (it == lane_preds_.end() || it->second.empty()) break;
    // An internal lane has one; a normal lane one per approach: the one the ego was seen on, else
    // one from the ego's route (SUMO picks the approach from the route's previous edge), else the
    // shortest (more lane starts within the car's length: the cautious guess).
    const std::vector<std::string>& from = it->second;
    auto seen = [&](const std::string& l) { return std::find(ego_lanes_seen_.begin(), ego_lanes_seen_.end(), l) != ego_lanes_seen_.end(); };
    auto on_route = [&](std::string l) {
      for (int guard = 0; !l.empty() && l[0] == ':' && guard < 8; ++guard) {
        auto p = lane_preds_.find(l);
        if (p == lane_preds_.end() || p->second.empty()) return false;
        l = p->second[0];
      }
      return std::find(ego_route_edges_.begin(), ego_route_edges_.end(), EdgeOfLane(l)) != ego_route_edges_.end();
    };
    const std::string* pick = nullptr;
    for (const auto& l : from)
      if (seen(l)) { pick = &l; break; }
    for (int pass = 0; pass < 2 && !pick; ++pass)
      for (const auto& l : from)
        if ((pass == 1 || on_route(l)) && (!pick || lane_length_.at(l) < lane_length_.at(*pick))) pick = &l;
    out.push_back(lane_length_.at(*pick));
    left -= out.back();
    cur = *pick;
  }
  return out;
}

Status SumoSimulator::KeepEgoBackSafe() {
  const std::string lane = libsumo::Vehicle::getLaneID(kEgo);
  const double pos = libsumo::Vehicle::getLanePosition(kEgo);
  if (lane.empty() || lane[0] != ':' || lane != ego_back_.lane) {
    // Off the road, on a normal lane (the step's regular move went to the target) or on another
    // lane than before the step (SUMO moved or re-inserted the ego): SUMO set them afresh.
    NoteEgoBack(lane, pos);
    return Status::Ok();
  }
  if (BackLaneStartsPassed(ego_back_.behind_m, ego_back_.back_m, opt_.ego.length_m - pos) < 2) return Status::Ok();
  // Unsafe: have SUMO insert the ego again where it is. moveTo on the lane the vehicle is on only
  // sets its position (libsumo Vehicle::moveTo), so leave the lane to the next one and come back.
  const auto lk = links_.find(lane);
  if (lk == links_.end() || lk->second.empty())
    return Status::Aborted(fmt::format("SUMO's record of the lanes behind the ego on '{}' went stale and the lane has no successor to refresh it", lane));
  const LinkInfo& out = lk->second[0];
  libsumo::Vehicle::moveTo(kEgo, out.via.empty() ? out.to : out.via, 0);
  libsumo::Vehicle::moveTo(kEgo, lane, pos);
  ++ego_back_refreshes_;
  log::Debug("sim: ego's back lanes refreshed on '{}' at {:.2f} m (SUMO's record was from {:.2f} m)", lane, pos, opt_.ego.length_m - ego_back_.back_m);
  NoteEgoBack(lane, pos);
  return Status::Ok();
}

Result<StepResult> SumoSimulator::Step(const Action& action) {
  if (!core_.running()) return Status::Aborted("no episode is running: call Reset first");
  if (mode_ == EgoMode::kPolicy) RDAR_RETURN_IF_ERROR(opt_.ego.CheckAction(action));
  StepResult out;
  const std::vector<Control> signals_before = world_.signals;
  try {
    EgoKinematics next;
    Action applied = action;
    StepRecord record{core_.step() + 1, world_.time, ego_.centre.p.x, ego_.centre.p.y, ego_.centre.yaw, ego_.speed};
    if (mode_ == EgoMode::kPolicy) {
      next = StepEgo(ego_, action, opt_.step_s, opt_.ego);
      const Vec2 f = FrontOf(next.centre, opt_.ego.length_m);
      const double angle = YawToSumoAngle(next.centre.yaw);
      auto timed = budget_.Time("ego_move");
      record.has_push = true;
      record.push_x = f.x;
      record.push_y = f.y;
      record.push_angle_deg = angle;
      RecordStep(record);
      libsumo::Vehicle::moveToXY(kEgo, "", 0, f.x, f.y, angle, 3);
    } else {
      RecordStep(record);
    }
    const auto t0 = std::chrono::steady_clock::now();
    libsumo::Simulation::step();
    last_sumo_step_s_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    budget_.Add("sumo_step", last_sumo_step_s_);
    auto read_timed = budget_.Time("read_world");
    const auto arrived = libsumo::Simulation::getArrivedIDList();
    const bool gone = std::find(arrived.begin(), arrived.end(), kEgo) != arrived.end();
    // Whether the ego is still in SUMO's vehicle list (Vehicle::getIDList: visible, i.e. on the
    // road, parking, or moved by TraCI in the last step), without listing every vehicle: the
    // policy ego is moved by moveToXY at every step, so it is visible while it exists; another
    // ego while it is on a lane or parking. (The far-read check compares with the list.)
    bool present = false;
    if (!gone) {
      try {
        const std::string lane = libsumo::Vehicle::getLaneID(kEgo);  // throws if SUMO removed it
        present = mode_ == EgoMode::kPolicy || !lane.empty() || (libsumo::Vehicle::getStopState(kEgo) & 2) != 0;
      } catch (const libsumo::TraCIException&) {
        present = false;
      }
      if (check_far_reads_) {
        const auto ids = libsumo::Vehicle::getIDList();
        if (present != (std::find(ids.begin(), ids.end(), kEgo) != ids.end())) {
          ++far_read_mismatches_;
          log::Warn("sim: ego presence check: {} without the vehicle list, {} in it at t = {:.1f} s", present, !present,
                    libsumo::Simulation::getTime());
        }
      }
    }
    // The episode ends at this step without an ego move to score: observe the world and fail it.
    auto end_episode = [&](const std::string& reason) {
      if (reason.rfind("sim_error", 0) == 0) can_continue_ = false;  // the next episode starts afresh
      ReadWorld(&world_);
      read_timed.Stop();
      auto events_timed = budget_.Time("events");
      core_.Observe(world_, &out);
      core_.Fail(reason, &out);
      out.step = core_.step();
      return out;
    };
    if (!present) return end_episode(gone ? "route_end" : "sim_error: SUMO removed the ego (teleport or collision removal)");
    if (mode_ == EgoMode::kPolicy) {
      if (Status st = KeepEgoBackSafe(); !st.ok()) {
        log::Warn("sim: episode ended: {}", st.message());
        return end_episode(fmt::format("sim_error: {}", st.message()));
      }
    }
    if (mode_ == EgoMode::kLog) {
      next = ReadSumoEgo(&ego_);
      applied = InverseEgo(ego_, next, opt_.step_s);
    }
    ego_ = next;
    ReadWorld(&world_);
    read_timed.Stop();
    auto events_timed = budget_.Time("events");
    core_.Advance(ego_, world_, signals_before, applied, &out);
  } catch (const std::exception& e) {
    can_continue_ = false;
    core_.Fail(fmt::format("sim_error: {}", e.what()), &out);
    out.step = core_.step();
    log::Warn("sim: episode ended by a SUMO error: {}", e.what());
  }
  return out;
}

Result<Action> SumoSimulator::ExpertAction() const { return core_.CheckedExpert(world_); }

Result<RouteThrough> SumoSimulator::FindRouteThrough(Control c, double run_up_m) const {
  if (!map_) return Status::Aborted("no scenario loaded");
  std::vector<std::string> lanes;
  for (const auto& [lane, v] : links_) lanes.push_back(lane);
  std::sort(lanes.begin(), lanes.end());
  for (int want_straight = 1; want_straight >= 0; --want_straight) {
    for (const std::string& lane : lanes) {
      if (lane[0] == ':') continue;
      const std::string edge = EdgeOfLane(lane);
      auto el = edge_car_lanes_.find(edge);
      if (el == edge_car_lanes_.end() || el->second.empty() || el->second[0] != lane) continue;  // rightmost car lane
      for (const LinkInfo& l : links_.at(lane)) {
        if (want_straight && l.dir != 's') continue;
        const bool match = c == scene::kCtrlRed || c == scene::kCtrlGreen || c == scene::kCtrlYellow ? l.signal >= 0
                                                                                                       : (l.signal < 0 && CharToControl(l.state) == c);
        if (!match || l.to.empty() || l.to[0] == ':') continue;
        const std::string out_edge = EdgeOfLane(l.to);
        if (!edge_car_lanes_.count(out_edge) || lane_length_.at(l.to) < 30) continue;
        // Run-up: prepend straight predecessors until run_up_m is covered.
        std::vector<std::string> edges = {edge, out_edge};
        double run = lane_length_.at(lane);
        std::string cur = lane;
        for (int guard = 0; run < run_up_m && guard < 5; ++guard) {
          std::string pred;
          for (const std::string& cand : lanes) {
            if (cand[0] == ':') continue;
            const auto ce = edge_car_lanes_.find(EdgeOfLane(cand));
            if (ce == edge_car_lanes_.end() || ce->second[0] != cand) continue;
            for (const LinkInfo& pl : links_.at(cand))
              if (pl.to == cur && pl.dir == 's') pred = cand;
            if (!pred.empty()) break;
          }
          if (pred.empty()) break;
          edges.insert(edges.begin(), EdgeOfLane(pred));
          run += lane_length_.at(pred);
          cur = pred;
        }
        if (run < run_up_m) continue;
        RouteThrough rt;
        rt.edges = edges;
        rt.stop_lane = lane;
        const auto& sh = lane_shape_.at(lane);
        rt.stop_point = sh.back();
        const Vec2 d = sh.back() - sh[sh.size() - 2];
        rt.stop_heading = std::atan2(d.y, d.x);
        rt.approach_length_m = lane_length_.at(lane);
        return rt;
      }
    }
  }
  return Status::NotFound(fmt::format("no car link with control {} (and {} m of run-up) on this network", static_cast<int>(c), run_up_m));
}

}  // namespace rdar::sim
