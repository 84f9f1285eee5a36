// The one scene specification: tensor sizes and feature layouts shared by the IDL
// messages, the simulator's observation extraction and every model's input dimensions. A Scene
// is one step's fixed-size, masked tensors, stored row-major in flat float vectors so that IDL
// conversion is a copy and models can Eigen::Map it. Plain values; no internal synchronisation.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"

namespace rdar::scene {

// Signal / stop-line control kinds (one-hot in ego and road features).
enum Control : int { kCtrlRed = 0, kCtrlYellow, kCtrlGreen, kCtrlStopSign, kCtrlAllWayStop, kCtrlNone, kNumControls };

// Agent types (one-hot in agent features).
enum AgentType : int { kTypeCar = 0, kTypeTruckBus, kTypeBicycle, kTypePedestrian, kNumAgentTypes };

// Lane kinds (one-hot in road features).
enum LaneKind : int { kLaneCar = 0, kLaneBike, kLaneSidewalk, kLaneCrossing, kNumLaneKinds };

// Ego feature layout (units: SI, ego frame).
enum EgoFeature : int {
  kEgoSpeed = 0,         // m/s
  kEgoAccel,             // m/s², longitudinal
  kEgoYawRate,           // rad/s
  kEgoLength,            // m
  kEgoWidth,             // m
  kEgoAllowedSpeed,      // m/s: the limit in force, lower where a lower limit ahead must be
                         // reached braking at sim.expert.limit_decel_mps2 (RouteInfo::AllowedSpeedAt)
  kEgoStopLineDist,      // m along the route to the next stop line (capped at the road radius)
  kEgoControl0,          // kNumControls one-hot: control at that stop line
  kEgoHasStopped = kEgoControl0 + kNumControls,  // 1 if the ego already stopped (< 0.5 m/s) for it
  kEgoJunctionDist,      // m along the route to the entry of the next junction it has not entered (capped at the road radius)
  kEgoDim
};

// Agent feature layout (ego frame: x forward, y left; m, m/s, rad as cos/sin).
enum AgentFeature : int {
  kAgX = 0, kAgY, kAgCosH, kAgSinH, kAgVx, kAgVy, kAgLength, kAgWidth,
  kAgType0,  // kNumAgentTypes one-hot
  // 1 if the agent is a vehicle moving through (or about to enter, within the expert's yield
  // horizon) a junction-internal lane that crosses or merges with the ego's path through the next
  // junction (map + lane association; sim/README.md "Right of way"). Hidden with the agent.
  kAgConflict = kAgType0 + kNumAgentTypes,
  kAgentDim
};

// The type of an agent's feature row: the largest entry of its one-hot (kTypeCar when all are 0).
inline int AgentTypeOf(const float* agent) {
  int best = 0;
  for (int t = 1; t < kNumAgentTypes; ++t)
    if (agent[kAgType0 + t] > agent[kAgType0 + best]) best = t;
  return best;
}

struct SceneSpec {
  int max_agents = 128;         // N_max agent slots
  float agent_radius_m = 60.f;  // agents within this distance of the ego are observed
  int max_road = 64;            // L_max lane-centreline polyline tokens
  int road_points = 10;         // points per road polyline
  float road_radius_m = 60.f;   // lanes within this distance are observed
  int route_points = 20;        // points of the route ahead
  float route_length_m = 100.f; // route points span this distance ahead

  int ego_dim() const { return kEgoDim; }
  int agent_dim() const { return kAgentDim; }
  // points (x,y) × road_points, lane width, lane-kind one-hot, control at its end one-hot.
  int road_dim() const { return road_points * 2 + 1 + kNumLaneKinds + kNumControls; }
  int road_width_index() const { return road_points * 2; }
  int road_kind_index() const { return road_points * 2 + 1; }
  int road_control_index() const { return road_points * 2 + 1 + kNumLaneKinds; }
  int route_dim() const { return 2; }  // per route point: x, y

  Status Validate() const;
  Status LoadFrom(ConfigSection& s);
  // Stable 64-bit hash of every size and layout constant: receivers compare it.
  uint64_t Hash() const;
  bool operator==(const SceneSpec& o) const;
};

struct Scene {
  std::vector<float> ego;             // ego_dim
  std::vector<float> agents;          // max_agents × agent_dim, zeros in empty slots
  std::vector<uint8_t> agent_mask;    // max_agents; 1 = present
  std::vector<int32_t> agent_ids;     // max_agents; episode-unique id of the slot's agent, -1 empty
  std::vector<float> road;            // max_road × road_dim
  std::vector<uint8_t> road_mask;     // max_road
  std::vector<float> route;           // route_points × 2
  std::vector<uint8_t> route_mask;    // route_points

  // All-zero scene of the spec's sizes, every mask 0 and every id -1.
  static Scene Empty(const SceneSpec& spec);
  // Sizes match the spec, every value finite, masks 0/1, ids ≥ 0 exactly where the mask is 1 and
  // unique, empty slots zero. Errors name the field and index.
  Status CheckAgainst(const SceneSpec& spec) const;
  int num_agents() const;
  float* agent(int slot, int agent_dim) { return agents.data() + static_cast<size_t>(slot) * agent_dim; }
  const float* agent(int slot, int agent_dim) const { return agents.data() + static_cast<size_t>(slot) * agent_dim; }
};

}  // namespace rdar::scene
