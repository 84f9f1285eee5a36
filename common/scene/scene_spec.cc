#include "common/scene/scene_spec.h"

#include "common/scene/features.h"

#include <cmath>
#include <unordered_set>

#include <fmt/format.h>

#include "common/core/hash.h"

namespace rdar::scene {

Status SceneSpec::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("scene.max_agents", max_agents, 1, 1024));
  RDAR_RETURN_IF_ERROR(CheckRange("scene.agent_radius_m", agent_radius_m, 1, 500));
  RDAR_RETURN_IF_ERROR(CheckRange("scene.max_road", max_road, 1, 1024));
  RDAR_RETURN_IF_ERROR(CheckRange("scene.road_points", road_points, 2, 64));
  RDAR_RETURN_IF_ERROR(CheckRange("scene.road_radius_m", road_radius_m, 1, 500));
  RDAR_RETURN_IF_ERROR(CheckRange("scene.route_points", route_points, 2, 256));
  RDAR_RETURN_IF_ERROR(CheckRange("scene.route_length_m", route_length_m, 1, 2000));
  return Status::Ok();
}

Status SceneSpec::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("max_agents", &max_agents));
  RDAR_RETURN_IF_ERROR(s.Read("agent_radius_m", &agent_radius_m));
  RDAR_RETURN_IF_ERROR(s.Read("max_road", &max_road));
  RDAR_RETURN_IF_ERROR(s.Read("road_points", &road_points));
  RDAR_RETURN_IF_ERROR(s.Read("road_radius_m", &road_radius_m));
  RDAR_RETURN_IF_ERROR(s.Read("route_points", &route_points));
  RDAR_RETURN_IF_ERROR(s.Read("route_length_m", &route_length_m));
  return Status::Ok();
}

uint64_t SceneSpec::Hash() const {
  // FNV-1a over the layout constants; changes whenever a size or feature layout changes.
  uint64_t h = kFnv1aOffset;
  auto mix = [&h](int64_t v) { h = Fnv1aInt64(v, h); };
  mix(1);  // layout version
  mix(max_agents); mix(max_road); mix(road_points); mix(route_points);
  mix(kEgoDim); mix(kAgentDim); mix(road_dim()); mix(kNumControls); mix(kNumAgentTypes); mix(kNumLaneKinds);
  mix(static_cast<int64_t>(agent_radius_m * 1000)); mix(static_cast<int64_t>(road_radius_m * 1000));
  mix(static_cast<int64_t>(route_length_m * 1000));
  mix(static_cast<int64_t>(FeatureTableHash()));  // names, units, scales and clamps of every feature
  return h;
}

bool SceneSpec::operator==(const SceneSpec& o) const { return Hash() == o.Hash(); }

Scene Scene::Empty(const SceneSpec& spec) {
  Scene s;
  s.ego.assign(spec.ego_dim(), 0.f);
  s.agents.assign(static_cast<size_t>(spec.max_agents) * spec.agent_dim(), 0.f);
  s.agent_mask.assign(spec.max_agents, 0);
  s.agent_ids.assign(spec.max_agents, -1);
  s.road.assign(static_cast<size_t>(spec.max_road) * spec.road_dim(), 0.f);
  s.road_mask.assign(spec.max_road, 0);
  s.route.assign(static_cast<size_t>(spec.route_points) * spec.route_dim(), 0.f);
  s.route_mask.assign(spec.route_points, 0);
  return s;
}

namespace {
Status CheckSize(const char* field, size_t got, size_t want) {
  if (got != want) return Status::Mismatch(fmt::format("scene field '{}' has {} values, spec wants {}", field, got, want));
  return Status::Ok();
}
Status CheckFinite(const char* field, const std::vector<float>& v) {
  for (size_t i = 0; i < v.size(); ++i) {
    if (!std::isfinite(v[i])) return Status::InvalidArgument(fmt::format("scene field '{}'[{}] is not finite", field, i));
  }
  return Status::Ok();
}
Status CheckMask(const char* field, const std::vector<uint8_t>& m) {
  for (size_t i = 0; i < m.size(); ++i) {
    if (m[i] > 1) return Status::InvalidArgument(fmt::format("scene field '{}'[{}] = {} is not 0/1", field, i, int(m[i])));
  }
  return Status::Ok();
}
}  // namespace

Status Scene::CheckAgainst(const SceneSpec& spec) const {
  RDAR_RETURN_IF_ERROR(CheckSize("ego", ego.size(), spec.ego_dim()));
  RDAR_RETURN_IF_ERROR(CheckSize("agents", agents.size(), size_t(spec.max_agents) * spec.agent_dim()));
  RDAR_RETURN_IF_ERROR(CheckSize("agent_mask", agent_mask.size(), spec.max_agents));
  RDAR_RETURN_IF_ERROR(CheckSize("agent_ids", agent_ids.size(), spec.max_agents));
  RDAR_RETURN_IF_ERROR(CheckSize("road", road.size(), size_t(spec.max_road) * spec.road_dim()));
  RDAR_RETURN_IF_ERROR(CheckSize("road_mask", road_mask.size(), spec.max_road));
  RDAR_RETURN_IF_ERROR(CheckSize("route", route.size(), size_t(spec.route_points) * spec.route_dim()));
  RDAR_RETURN_IF_ERROR(CheckSize("route_mask", route_mask.size(), spec.route_points));
  RDAR_RETURN_IF_ERROR(CheckFinite("ego", ego));
  RDAR_RETURN_IF_ERROR(CheckFinite("agents", agents));
  RDAR_RETURN_IF_ERROR(CheckFinite("road", road));
  RDAR_RETURN_IF_ERROR(CheckFinite("route", route));
  RDAR_RETURN_IF_ERROR(CheckMask("agent_mask", agent_mask));
  RDAR_RETURN_IF_ERROR(CheckMask("road_mask", road_mask));
  RDAR_RETURN_IF_ERROR(CheckMask("route_mask", route_mask));
  std::unordered_set<int32_t> seen;
  for (int i = 0; i < spec.max_agents; ++i) {
    const bool present = agent_mask[i] == 1;
    if (present && agent_ids[i] < 0) return Status::InvalidArgument(fmt::format("agent slot {} is present but has id {}", i, agent_ids[i]));
    if (!present && agent_ids[i] != -1) return Status::InvalidArgument(fmt::format("agent slot {} is empty but has id {}", i, agent_ids[i]));
    if (present && !seen.insert(agent_ids[i]).second) return Status::InvalidArgument(fmt::format("agent id {} appears in two slots", agent_ids[i]));
    if (!present) {
      const float* a = agent(i, spec.agent_dim());
      for (int f = 0; f < spec.agent_dim(); ++f) {
        if (a[f] != 0.f) return Status::InvalidArgument(fmt::format("agent slot {} is empty but feature {} is {}", i, f, a[f]));
      }
    }
  }
  return Status::Ok();
}

int Scene::num_agents() const {
  int n = 0;
  for (uint8_t m : agent_mask) n += m;
  return n;
}

}  // namespace rdar::scene
