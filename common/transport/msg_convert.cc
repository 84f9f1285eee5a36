#include "common/transport/msg_convert.h"

#include <fmt/format.h>

#include "common/core/checksum.h"

namespace rdar::transport {

scene::Scene FullSizeScene(const scene::SceneSpec& spec) {
  scene::Scene s = scene::Scene::Empty(spec);
  for (int a = 0; a < spec.max_agents; ++a) {
    s.agent_mask[a] = 1;
    s.agent_ids[a] = a;
    for (int f = 0; f < spec.agent_dim(); ++f) s.agent(a, spec.agent_dim())[f] = 0.1f * f + a;
  }
  for (auto& m : s.road_mask) m = 1;
  for (size_t i = 0; i < s.road.size(); ++i) s.road[i] = 0.01f * i;
  return s;
}

void SceneToMsg(const scene::Scene& s, msg::SceneTensors* out) {
  out->ego(s.ego);
  out->agents(s.agents);
  out->agent_mask(s.agent_mask);
  out->agent_ids(s.agent_ids);
  out->road(s.road);
  out->road_mask(s.road_mask);
  out->route(s.route);
  out->route_mask(s.route_mask);
}

void CopySceneFromMsg(const msg::SceneTensors& m, scene::Scene* out) {
  out->ego = m.ego();
  out->agents = m.agents();
  out->agent_mask = m.agent_mask();
  out->agent_ids = m.agent_ids();
  out->road = m.road();
  out->road_mask = m.road_mask();
  out->route = m.route();
  out->route_mask = m.route_mask();
}

Status SceneFromMsg(const msg::SceneTensors& m, const scene::SceneSpec& spec, scene::Scene* out) {
  CopySceneFromMsg(m, out);
  return out->CheckAgainst(spec);
}

msg::WeightSnapshot MakeSnapshot(const std::string& model_name, uint64_t arch_hash, uint64_t version,
                                 std::vector<float> params, const std::string& producer, int64_t unix_ns) {
  msg::WeightSnapshot s;
  s.model_name(model_name);
  s.arch_hash(arch_hash);
  s.version(version);
  s.checksum(ChecksumFloats(params));
  s.params(std::move(params));
  s.producer(producer);
  s.created_unix_ns(unix_ns);
  return s;
}

void SnapshotToMsg(const WeightSnapshotData& s, msg::WeightSnapshot* out) {
  out->model_name(s.model_name);
  out->arch_hash(s.arch_hash);
  out->version(s.version);
  out->params(s.params);
  out->checksum(s.checksum);
  out->created_unix_ns(s.created_unix_ns);
  out->producer(s.producer);
}

WeightSnapshotData SnapshotFromMsg(const msg::WeightSnapshot& m) {
  WeightSnapshotData s;
  s.model_name = m.model_name();
  s.arch_hash = m.arch_hash();
  s.version = m.version();
  s.params = m.params();
  s.checksum = m.checksum();
  s.created_unix_ns = m.created_unix_ns();
  s.producer = m.producer();
  return s;
}

Status VerifySnapshot(const msg::WeightSnapshot& s, uint64_t expected_arch) {
  const uint64_t sum = ChecksumFloats(s.params());
  if (sum != s.checksum()) {
    return Status::Corruption(fmt::format("snapshot '{}' v{}: checksum {:016x} does not match its {} params ({:016x})",
                                          s.model_name(), s.version(), s.checksum(), s.params().size(), sum));
  }
  if (expected_arch != 0 && s.arch_hash() != expected_arch) {
    return Status::Mismatch(fmt::format("snapshot '{}' v{}: architecture hash {:016x}, expected {:016x}",
                                        s.model_name(), s.version(), s.arch_hash(), expected_arch));
  }
  return Status::Ok();
}

}  // namespace rdar::transport
