#include "common/testing/scenes.h"

#include <algorithm>
#include <cmath>

namespace rdar::testing {

scene::Scene StraightRoadScene(const scene::SceneSpec& spec, double ego_speed_mps, const std::vector<double>& lane_y_m,
                               double lane_x_begin_m) {
  scene::Scene s = scene::Scene::Empty(spec);
  s.ego[scene::kEgoSpeed] = static_cast<float>(ego_speed_mps);
  s.ego[scene::kEgoLength] = 4.5f;
  s.ego[scene::kEgoWidth] = 1.8f;
  s.ego[scene::kEgoAllowedSpeed] = 13.9f;
  s.ego[scene::kEgoStopLineDist] = spec.road_radius_m;
  s.ego[scene::kEgoControl0 + scene::kCtrlNone] = 1;
  for (int k = 0; k < spec.route_points; ++k) {
    s.route[2 * k] = static_cast<float>(2.25 + spec.route_length_m * k / (spec.route_points - 1));
    s.route_mask[k] = 1;
  }
  const int lanes = std::min(spec.max_road, static_cast<int>(lane_y_m.size()));
  for (int l = 0; l < lanes; ++l) {
    float* r = s.road.data() + static_cast<size_t>(l) * spec.road_dim();
    for (int p = 0; p < spec.road_points; ++p) {
      r[2 * p] = static_cast<float>(lane_x_begin_m + 100.0 * p / (spec.road_points - 1));
      r[2 * p + 1] = static_cast<float>(lane_y_m[l]);
    }
    r[spec.road_width_index()] = 3.2f;
    r[spec.road_kind_index() + scene::kLaneCar] = 1;
    r[spec.road_control_index() + scene::kCtrlNone] = 1;
    s.road_mask[l] = 1;
  }
  return s;
}

void PlaceAgent(const scene::SceneSpec& spec, int slot, int id, double x_m, double y_m, double heading_rad, double speed_mps,
                scene::AgentType type, scene::Scene* s) {
  float* a = s->agent(slot, spec.agent_dim());
  a[scene::kAgX] = static_cast<float>(x_m);
  a[scene::kAgY] = static_cast<float>(y_m);
  a[scene::kAgCosH] = static_cast<float>(std::cos(heading_rad));
  a[scene::kAgSinH] = static_cast<float>(std::sin(heading_rad));
  a[scene::kAgVx] = static_cast<float>(speed_mps * std::cos(heading_rad));
  a[scene::kAgVy] = static_cast<float>(speed_mps * std::sin(heading_rad));
  a[scene::kAgLength] = 4.5f;
  a[scene::kAgWidth] = 1.8f;
  a[scene::kAgType0 + type] = 1.f;
  s->agent_mask[slot] = 1;
  s->agent_ids[slot] = id;
}

scene::Scene RandomScene(const scene::SceneSpec& spec, int n, std::mt19937_64& rng) {
  std::vector<double> lanes;
  for (int l = 0; l < 8; ++l) lanes.push_back(-14 + 4 * l);
  scene::Scene s = StraightRoadScene(spec, 8, lanes, -50);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int i = 0; i < std::min(n, spec.max_agents); ++i) {
    double x, y;
    do {
      x = u(rng) * spec.agent_radius_m;
      y = u(rng) * spec.agent_radius_m;
    } while (x * x + y * y > spec.agent_radius_m * spec.agent_radius_m);
    const double h = u(rng) * M_PI, v = 5 + 5 * u(rng);
    PlaceAgent(spec, i, i, x, y, h, v, static_cast<scene::AgentType>(i % scene::kNumAgentTypes), &s);
  }
  return s;
}

}  // namespace rdar::testing
