// TraCI peer for sim_bench (a separate binary: libtracicpp and libsumocpp are not linked into one
// process). Starts a `sumo` server on loopback (libtraci picks a free --remote-port), warms it up
// like SumoSimulator does, inserts an ego on the given route, then per step commands the ego
// (one setSpeed call: the one call our moveToXY push costs; SUMO drives it along the route), steps, and reads the same
// observation inputs: every agent's position (to filter the radius), then angle, speed and type of
// those within it, and every traffic light's state. Mode "getters" does this with plain calls
// (one socket round trip each, as SUMO-RL style toolkits do); mode "context" with one context
// subscription per domain on the ego; mode "context-lanes" the same with each vehicle's lane and
// lane position as well, which our observation also reads (EpisodeCore's right-of-way flag needs
// them: SumoSimulator::ReadWorld), so that the client reads what our worker's observation is
// made of. Prints "steps_per_s X agents_in_view Y". With --serve-in/--serve-out it steps in blocks that
// its caller asks for, so that sim_bench can alternate it with other simulators (--interleave).
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <libsumo/libtraci.h>

#include "common/core/affinity.h"

using Clock = std::chrono::steady_clock;

int main(int argc, char** argv) {
  CLI::App app{"sim_bench TraCI peer"};
  std::string cfg, route, mode = "getters";
  int seed = 1, warm = 600, steps = 250;
  double radius = 60, step_s = 0.2;
  app.add_option("--cfg", cfg, "scenario.sumocfg")->required();
  app.add_option("--route", route, "ego route edges, comma-separated")->required();
  app.add_option("--seed", seed);
  app.add_option("--warm-steps", warm);
  app.add_option("--steps", steps);
  app.add_option("--radius", radius);
  app.add_option("--mode", mode,
                 "getters | context | context-lanes (the vehicles' lane and lane position too) | step (no reading: the sumo "
                 "server's own speed through TraCI) | run (with --serve-in: each block in one simulationStep call to its end time, "
                 "so the server steps on its own, without a round trip per step: the sumo binary's stepping against libsumo's)")
      ->check(CLI::IsMember({"getters", "context", "context-lanes", "step", "run"}));
  std::string state, begin;
  app.add_option("--load-state", state, "start from this SUMO state file (the one the bench's own episode loaded) instead of --warm-steps");
  app.add_option("--begin", begin, "with --load-state: the state's time (s, as in the file), SUMO's --begin: without it the clock starts at 0 "
                                   "and the route files' road users due before the state's time depart again");
  std::string serve_in, serve_out;
  app.add_option("--serve-in", serve_in, "served in blocks: read each block's step count from this file (a FIFO) instead of running --steps; "
                                         "0 or its end stops");
  app.add_option("--serve-out", serve_out, "with --serve-in: write each block's seconds, steps and agents in view here, one line per block");
  int server_cpu = -1, client_cpu = -1;
  app.add_option("--server-cpu", server_cpu, "pin the sumo server to this CPU (an id, as taskset takes; -1: not pinned)");
  app.add_option("--client-cpu", client_cpu, "pin this client to this CPU (-1: not pinned)");
  CLI11_PARSE(app, argc, argv);
  if (mode == "run" && serve_in.empty()) {
    std::fprintf(stderr, "traci peer: --mode run needs --serve-in\n");
    return 2;
  }
  // The server inherits this process's affinity when it is started: pinned to the server's CPU
  // for the start, then this process moves to its own.
  auto pin = [](int cpu) {
    if (cpu < 0) return true;
    if (const rdar::Status st = rdar::PinThisThreadTo(cpu); !st.ok()) {
      std::fprintf(stderr, "traci peer: %s\n", st.ToString().c_str());
      return false;
    }
    return true;
  };
  const auto allowed = rdar::AllowedCpus();
  if (!allowed.ok() || !pin(server_cpu)) return 1;
  std::vector<std::string> edges;
  {
    std::stringstream ss(route);
    for (std::string e; std::getline(ss, e, ',');) edges.push_back(e);
  }
  try {
    std::vector<std::string> cmd = {"sumo", "-c", cfg, "--step-length", std::to_string(step_s), "--seed", std::to_string(seed),
                                    "--collision.action", "none", "--time-to-teleport", "120", "--no-step-log", "true", "--no-warnings", "true",
                                    "--duration-log.disable", "true", "--end", "1e9"};
    if (!state.empty()) cmd.insert(cmd.end(), {"--load-state", state});
    if (!begin.empty()) cmd.insert(cmd.end(), {"--begin", begin});
    libtraci::Simulation::start(cmd);
    if (client_cpu >= 0 ? !pin(client_cpu) : server_cpu >= 0 && !rdar::UnpinThisThread(*allowed).ok()) return 1;
    if (state.empty())
      for (int i = 0; i < warm; ++i) libtraci::Simulation::step();
    std::fprintf(stderr, "traci peer: at t=%.1f s %d vehicles, %d persons, %d more loaded and not yet departed\n", libtraci::Simulation::getTime(),
                 libtraci::Vehicle::getIDCount(), libtraci::Person::getIDCount(), libtraci::Simulation::getMinExpectedNumber() - libtraci::Vehicle::getIDCount() - libtraci::Person::getIDCount());
    libtraci::Route::add("ego_route", edges);
    libtraci::Vehicle::add("ego", "ego_route", "DEFAULT_VEHTYPE", "now", "best", "free", "max");
    // Wait until SUMO has inserted the ego (on a busy first edge it stays pending for a while):
    // otherwise every getPosition("ego") is the invalid position and nothing is "in view".
    bool in = false;
    for (int k = 0; k < 300 && !in; ++k) {
      libtraci::Simulation::step();
      for (const auto& id : libtraci::Vehicle::getIDList()) in |= id == "ego";
    }
    if (!in) {
      std::fprintf(stderr, "traci peer: the ego could not be inserted on its route within 60 s\n");
      libtraci::Simulation::close();
      return 1;
    }
    const bool context = mode == "context" || mode == "context-lanes";
    if (context) {
      const std::vector<int> vars = {libsumo::VAR_POSITION, libsumo::VAR_ANGLE, libsumo::VAR_SPEED, libsumo::VAR_TYPE};
      std::vector<int> vehicle_vars = vars;
      if (mode == "context-lanes") vehicle_vars.insert(vehicle_vars.end(), {libsumo::VAR_LANE_ID, libsumo::VAR_LANEPOSITION});
      libtraci::Vehicle::subscribeContext("ego", libsumo::CMD_GET_VEHICLE_VARIABLE, radius, vehicle_vars);
      libtraci::Vehicle::subscribeContext("ego", libsumo::CMD_GET_PERSON_VARIABLE, radius, vars);
    }
    const std::vector<std::string> tls = libtraci::TrafficLight::getIDList();
    std::map<std::string, std::pair<double, double>> type_size;
    auto size_of = [&](const std::string& type) {
      auto it = type_size.find(type);
      if (it == type_size.end())
        it = type_size.emplace(type, std::make_pair(libtraci::VehicleType::getLength(type), libtraci::VehicleType::getWidth(type))).first;
      return it->second;
    };
    long in_view = 0;
    double checksum = 0;
    // One step: false when the ego has left (its route ended).
    auto one_step = [&]() {
      // One ego command per step, as our push is one moveToXY; setSpeed lets SUMO drive it along
      // the route at ≤ 8 m/s like the bench policy (a moveToXY to its own pose froze it at the
      // insertion spot, so it saw a different scene than ours).
      libtraci::Vehicle::setSpeed("ego", 8.0);
      libtraci::Simulation::step();
      const auto arrived = libtraci::Simulation::getArrivedIDList();
      bool gone = false;
      for (const auto& a : arrived) gone |= a == "ego";
      if (gone) return false;
      if (mode == "step") return true;  // the server's own speed through TraCI: no reading at all
      const auto e = libtraci::Vehicle::getPosition("ego");
      if (context) {
        for (const auto& [id, vars] : libtraci::Vehicle::getContextSubscriptionResults("ego")) {
          if (id == "ego") continue;
          ++in_view;
          const auto* v = dynamic_cast<const libsumo::TraCIDouble*>(vars.at(libsumo::VAR_SPEED).get());
          checksum += (v ? v->value : 0.0) + size_of(vars.at(libsumo::VAR_TYPE)->getString()).first;
          if (const auto lane = vars.find(libsumo::VAR_LANE_ID); lane != vars.end()) {
            const auto* pos = dynamic_cast<const libsumo::TraCIDouble*>(vars.at(libsumo::VAR_LANEPOSITION).get());
            checksum += static_cast<double>(lane->second->getString().size()) + (pos ? pos->value : 0.0);
          }
        }
      } else {
        for (int domain = 0; domain < 2; ++domain) {
          const auto ids = domain == 0 ? libtraci::Vehicle::getIDList() : libtraci::Person::getIDList();
          for (const auto& id : ids) {
            if (id == "ego") continue;
            const auto p = domain == 0 ? libtraci::Vehicle::getPosition(id) : libtraci::Person::getPosition(id);
            if (std::hypot(p.x - e.x, p.y - e.y) > radius) continue;
            ++in_view;
            const double ang = domain == 0 ? libtraci::Vehicle::getAngle(id) : libtraci::Person::getAngle(id);
            const double v = domain == 0 ? libtraci::Vehicle::getSpeed(id) : libtraci::Person::getSpeed(id);
            const std::string type = domain == 0 ? libtraci::Vehicle::getTypeID(id) : libtraci::Person::getTypeID(id);
            checksum += ang + v + size_of(type).first;
          }
        }
      }
      for (const auto& t : tls) checksum += static_cast<double>(libtraci::TrafficLight::getRedYellowGreenState(t).size());
      return true;
    };
    if (!serve_in.empty()) {
      // Served in blocks: each block's size is read from serve_in, its time written to serve_out.
      std::FILE* in = std::fopen(serve_in.c_str(), "r");
      std::FILE* out = in ? std::fopen(serve_out.c_str(), "w") : nullptr;
      if (!in || !out) {
        std::fprintf(stderr, "traci peer: cannot open %s / %s\n", serve_in.c_str(), serve_out.c_str());
        libtraci::Simulation::close();
        return 1;
      }
      for (int block = 0; std::fscanf(in, "%d", &block) == 1 && block > 0;) {
        const long view_before = in_view;
        int n = 0;
        const auto t0 = Clock::now();
        if (mode == "run") {
          libtraci::Simulation::step(libtraci::Simulation::getTime() + block * step_s);
          n = block;
        } else {
          while (n < block && one_step()) ++n;
        }
        std::fprintf(out, "%.9f %d %ld\n", std::chrono::duration<double>(Clock::now() - t0).count(), n, in_view - view_before);
        std::fflush(out);
      }
      std::fclose(out);
      std::fclose(in);
      libtraci::Simulation::close();
      return 0;
    }
    int n = 0;
    const auto t0 = Clock::now();
    while (n < steps && one_step()) ++n;
    const double s = std::chrono::duration<double>(Clock::now() - t0).count();
    libtraci::Simulation::close();
    std::printf("steps_per_s %.2f agents_in_view %.1f steps %d checksum %.0f\n", n / s, n ? double(in_view) / n : 0.0, n, checksum);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "traci peer: %s\n", e.what());
    return 1;
  }
  return 0;
}
