// Synthetic scenes built by hand, for tests and for timing scorers (the evaluation report's
// complexity figure): an ego on a straight road with its route ahead, and agents placed by
// position or at random. Free functions on caller-owned values; thread-safe.
#pragma once

#include <random>
#include <vector>

#include "common/scene/scene_spec.h"

namespace rdar::testing {

// An ego driving at `ego_speed_mps` (4.5 × 1.8 m, speed limit 13.9 m/s, no stop line within the
// road radius) with its route straight ahead along +x, and straight car lanes (3.2 m wide, no
// control at their end) at the given lateral offsets `lane_y_m`, each from x = `lane_x_begin_m`
// over 100 m. Lanes beyond spec.max_road are left out. No agents.
scene::Scene StraightRoadScene(const scene::SceneSpec& spec, double ego_speed_mps, const std::vector<double>& lane_y_m,
                               double lane_x_begin_m);

// Writes a 4.5 × 1.8 m agent of `type` into `slot` (ego frame: position in m, heading in rad,
// speed in m/s along the heading), marks it present with identity `id`.
void PlaceAgent(const scene::SceneSpec& spec, int slot, int id, double x_m, double y_m, double heading_rad, double speed_mps,
                scene::AgentType type, scene::Scene* s);

// min(n, max_agents) agents uniformly in the agent radius, random headings, speeds in [0, 10]
// m/s, types cycling through the agent types, in slots 0..n-1, on StraightRoadScene(spec, 8,
// 8 lanes 4 m apart from y = -14 m, x from -50 m). Deterministic for a given rng state.
scene::Scene RandomScene(const scene::SceneSpec& spec, int n, std::mt19937_64& rng);

}  // namespace rdar::testing
