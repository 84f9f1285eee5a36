// rdar_log_check: runs the "log" episode (SUMO's own driver in control of the ego) of many seeds
// on each scenario and counts the episodes our event detector flags (off-road, collision, red
// light, stop line), with a diagnosis of every off-road step: which box points left the drivable
// area, the ego's SUMO lane and lateral offset, and whether SUMO itself moved the ego off its lanes
// (teleport, lane outside the drivable area). A detector that agrees with SUMO flags no log
// episode off-road. One simulator in this process; thin main over common/sim and common/eval.
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <libsumo/libsumo.h>

#include "common/core/log.h"
#include "common/eval/plan.h"
#include "common/sim/sumo_simulator.h"

using namespace rdar;

namespace {

struct Counts {
  int episodes = 0, failed = 0, off_road = 0, sumo_left = 0, collision = 0, red = 0, stop = 0, teleports = 0;
  double agents = 0;
  int steps = 0;
};

}  // namespace

int main(int argc, char** argv) {
  (void)rdar::sim::SettleSumoHome();  // before any thread (sumo_home.h): unset SUMO_HOME → /usr/share/sumo; neither → Create says so
  CLI::App app{
      "Runs SUMO-driven ('log') ego episodes on scenarios and reports how many our detector flags off-road (it should be "
      "none unless SUMO itself left the road), with a diagnosis of each off-road step, plus collisions and red lights."};
  std::string config;
  std::vector<std::string> scenarios;
  int episodes = 100;
  long long seed_base = 1000;
  bool verbose = false;
  app.add_option("--config", config, "rdar_eval YAML (its sim:, scene:, sumo: sections are used)")->required()->check(CLI::ExistingFile);
  app.add_option("--scenario", scenarios, "SUMO scenario (.sumocfg, dir, net[,routes]); repeatable")->required();
  app.add_option("--episodes", episodes, "log episodes per scenario (seeds seed_base…)")->check(CLI::Range(1, 1000000));
  app.add_option("--seed-base", seed_base, "first seed");
  app.add_flag("--verbose", verbose, "print a diagnosis line for every off-road step");
  CLI11_PARSE(app, argc, argv);
  log::InitLogging("rdar_log_check");
  auto o = eval::EvalOptions::LoadFile(config);
  if (!o.ok()) {
    fmt::print(stderr, "error: {}\n", o.status().ToString());
    return 2;
  }
  sim::SumoOptions so;
  if (o->sumo_node) {
    ConfigSection s(o->sumo_node, config, "sumo");
    if (Status st = LoadAndValidate(s, &so); !st.ok()) {
      fmt::print(stderr, "error: {}\n", st.ToString());
      return 2;
    }
  }
  if (o->state_cache && so.state_cache_dir.empty()) so.DefaultStateCacheDir(o->out_dir);
  auto simr = sim::SumoSimulator::Create(o->sim, so);
  if (!simr.ok()) {
    fmt::print(stderr, "error: {}\n", simr.status().ToString());
    return 2;
  }
  sim::SumoSimulator* sim = simr.value().get();
  std::map<std::string, Counts> table;
  for (const std::string& sc : scenarios) {
    Counts& c = table[sc];
    for (int e = 0; e < episodes; ++e) {
      sim::EpisodeRequest req;
      req.scenario = sc;
      req.seed = static_cast<uint64_t>(seed_base + e);
      req.mode = sim::EgoMode::kLog;
      req.episode_steps = o->episode_steps;
      auto r = sim->Reset(req);
      if (!r.ok()) {
        ++c.failed;
        fmt::print(stderr, "{} seed {}: reset failed: {}\n", sc, req.seed, r.status().ToString());
        continue;
      }
      ++c.episodes;
      bool left = false, teleported = false;
      sim::StepResult cur = r.value();
      while (!cur.done) {
        auto n = sim->Step({});
        if (!n.ok()) break;
        cur = n.value();
        c.agents += cur.scene.num_agents();
        ++c.steps;
        for (const auto& id : libsumo::Simulation::getStartingTeleportIDList())
          if (id == "rdar_ego") teleported = true;
        if (cur.events.off_road) {
          const sim::OrientedBox box{cur.ego.kin.centre.p, cur.ego.kin.centre.yaw, o->sim.ego.length_m, o->sim.ego.width_m};
          sim::Vec2 corners[4];
          box.Corners(corners);
          const auto& d = sim->map()->drivable();
          std::string out = d.Contains(box.centre) ? "" : "centre ";
          const char* names[4] = {"FL", "RL", "RR", "FR"};
          for (int i = 0; i < 4; ++i)
            if (!d.Contains(corners[i])) out += std::string(names[i]) + " ";
          std::string lane = "?";
          double lat = 0, pos = 0;
          try {
            lane = libsumo::Vehicle::getLaneID("rdar_ego");
            lat = libsumo::Vehicle::getLateralLanePosition("rdar_ego");
            pos = libsumo::Vehicle::getLanePosition("rdar_ego");
          } catch (const std::exception&) {
          }
          // SUMO itself off its lanes: no lane, or a teleport.
          if (lane.empty() || teleported) left = true;
          if (verbose)
            fmt::print("{} seed {} step {}: OFF [{}] lane {} pos {:.1f} lat {:.2f} width {:.2f} centre ({:.1f},{:.1f}) yaw {:.1f}°{}\n",
                       sc, req.seed, cur.step, out, lane, pos, lat, lane.empty() || lane == "?" ? 0.0 : libsumo::Lane::getWidth(lane),
                       box.centre.x, box.centre.y, box.yaw * 180 / M_PI, teleported ? " TELEPORTED" : "");
        }
      }
      const auto s = sim->Summary();
      c.off_road += s.off_road && !left;
      c.sumo_left += s.off_road && left;
      c.collision += s.collision;
      c.red += s.red_light;
      c.stop += s.stop_line;
      c.teleports += teleported;
    }
  }
  fmt::print("| scenario | log episodes | failed resets | off-road (detector) | off-road (SUMO left its lanes) | collision | red light | stop line | ego teleported | agents in scene |\n");
  fmt::print("|---|---|---|---|---|---|---|---|---|---|\n");
  for (const auto& [sc, c] : table)
    fmt::print("| {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.1f} |\n", sc, c.episodes, c.failed, c.off_road, c.sumo_left, c.collision, c.red, c.stop,
               c.teleports, c.steps ? c.agents / c.steps : 0.0);
  return 0;
}
