// Synthetic town generator (deterministic per seed): netgenerate (grid, spider or random shapes)
// → netconvert patch (traffic lights, all-way stops whose pedestrian crossings get priority — the
// all-way-stop + crossing abort in sumo.md — priority-stop elsewhere), with sidewalks, crossings and
// bike lanes → randomTrips.py demand of cars, trucks, buses, cyclists and pedestrians → a
// scenario.sumocfg. Also the train/eval scenario-set file. Stateless functions; each call runs
// child processes and writes only under its output directory.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"

namespace rdar::sim {

struct TownOptions {
  std::vector<std::string> shapes = {"grid", "spider", "rand"};  // chosen by seed
  double tls_fraction = 0.35;      // share of real junctions (≥ 3 approaches) with traffic lights
  double allway_fraction = 0.2;    // share turned into all-way stops (the rest: priority_stop)
  double density = 1.0;            // multiplies every demand rate
  double car_period_s = 0.35;      // mean s between car departures at density 1 (≈ 30–120
  double truck_period_s = 4.0;     // agents within 60 m of the ego after the default warm-up,
  double bus_period_s = 8.0;       // common/sim/README.md "Density")
  double bike_period_s = 0.8;
  double ped_period_s = 0.3;
  // Demand rates scale with the town's car-lane length / reference_road_m (equal traffic per metre
  // of road: compact spider and random towns otherwise gridlock and crowd the ego with > 120
  // agents); 0 keeps the absolute rates above. 5400 m ≈ a 4 × 4 grid of 100–150 m blocks.
  double reference_road_m = 5400.0;
  // Extra factor on spider towns: their rings put about twice as much road within 60 m of the ego
  // as a grid does, so at equal traffic per metre the ego sees ~30 % more agents (and the rings jam).
  double spider_demand = 0.7;
  double duration_s = 600.0;       // demand departs in [0, duration)
  std::string sumo_home = "/usr/share/sumo";
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

struct TownInfo {
  std::string dir;       // output directory of the town
  std::string sumocfg;   // dir/scenario.sumocfg
  std::string shape;
  int junctions = 0, traffic_lights = 0, allway_stops = 0;
  double car_lane_m = 0;      // total length of the lanes passenger cars may use (internal excluded)
  double demand_scale = 1;    // applied to every rate: density × car_lane_m / reference_road_m
};

// Generates one town into `dir` (created). IoError/Internal with the failing command and its log
// when a tool fails.
Result<TownInfo> GenerateTown(const TownOptions& options, uint64_t seed, const std::string& dir);

// The scenario sets: train towns (any episode seed) and eval towns with fixed episode seeds;
// town seeds of the two sets are disjoint. Written/read as YAML (sets.yaml).
struct ScenarioSets {
  std::vector<std::string> train;                             // scenario dirs (absolute)
  std::vector<std::pair<std::string, uint64_t>> eval;         // (scenario dir, episode seed)
  // A train scenario for an episode seed (uniform over towns).
  const std::string& TrainScenario(uint64_t seed) const { return train[seed % train.size()]; }
};
Status WriteScenarioSets(const ScenarioSets& sets, const std::string& path);
Result<ScenarioSets> ReadScenarioSets(const std::string& path);

}  // namespace rdar::sim
