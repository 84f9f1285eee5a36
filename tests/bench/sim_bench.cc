// Simulator benchmark: bare SUMO stepping (libsumo) vs our SumoSimulator step (ego push,
// agents, observation, events, reward) on generated towns of increasing demand; ratio in one run.
// The TraCI-client peer (libtracicpp against a sumo server) is not measured yet.
#include <chrono>
#include <cstdio>
#include <filesystem>

#include <libsumo/libsumo.h>

#include "common/sim/scenario_gen.h"
#include "common/sim/sumo_simulator.h"

using namespace rdar::sim;
using Clock = std::chrono::steady_clock;

int main() {
  SimOptions o;
  o.events.terminate_on_collision = false;
  o.events.terminate_on_offroad = false;
  auto sim = std::move(SumoSimulator::Create(o).value());
  const int kSteps = 250;
  std::printf("| density | agents in sim | agents ≤60 m | bare SUMO steps/s | ours steps/s | ours / bare |\n|---|---|---|---|---|---|\n");
  for (double density : {0.3, 0.7, 1.2}) {
    TownOptions t;
    t.shapes = {"grid"};
    t.density = density;
    t.duration_s = 600;
    const std::string dir = std::string(RDAR_BINARY_DIR) + "/bench_scenarios/grid_d" + std::to_string(int(density * 10));
    if (!std::filesystem::exists(dir + "/scenario.sumocfg")) {
      auto g = GenerateTown(t, 7, dir);
      if (!g.ok()) { std::printf("%s\n", g.status().ToString().c_str()); return 1; }
    }
    EpisodeRequest req{dir, 1};
    req.episode_steps = 100000;
    // Bare: same load + warm-up, then plain steps.
    if (!sim->Reset(req).ok()) return 1;
    const int n_sim = libsumo::Vehicle::getIDCount() + libsumo::Person::getIDCount();
    auto t0 = Clock::now();
    for (int i = 0; i < kSteps; ++i) libsumo::Simulation::step();
    const double bare = kSteps / std::chrono::duration<double>(Clock::now() - t0).count();
    auto r = sim->Reset(req);
    if (!r.ok()) return 1;
    long agents = 0;
    int n = 0;
    t0 = Clock::now();
    for (; n < kSteps; ++n) {
      auto s = sim->Step({0.0, 0.0});
      if (!s.ok() || s->done) break;
      agents += s->scene.num_agents();
    }
    const double ours = n / std::chrono::duration<double>(Clock::now() - t0).count();
    std::printf("| %.1f | %d | %.1f | %.0f | %.0f | %.2f |\n", density, n_sim, n ? double(agents) / n : 0.0, bare, ours, ours / bare);
  }
  return 0;
}
