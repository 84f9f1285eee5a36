// Conversions between the core value types (scene::Scene, flat weights) and the generated IDL
// messages, with the receiving-side checks of the data contract: a scene whose sizes or values do
// not match the local SceneSpec, or a snapshot whose checksum does not match, is refused.
// Pure functions; safe from any thread.
#pragma once

#include <string>
#include <vector>

#include "common/core/status.h"
#include "common/core/weights.h"
#include "common/scene/scene_spec.h"
#include "idl/rdar.h"

namespace rdar::transport {

void SceneToMsg(const scene::Scene& s, msg::SceneTensors* out);
// A scene of `spec` with every agent slot and road point used and made-up values: the largest
// observation the contract allows, for transport benchmarks and test peers.
scene::Scene FullSizeScene(const scene::SceneSpec& spec);
// Copies every field, unchecked (the learner's ValidateUnroll checks unrolls with reasons).
void CopySceneFromMsg(const msg::SceneTensors& m, scene::Scene* out);
// Copies and validates against `spec` (sizes, finiteness, masks, ids).
Status SceneFromMsg(const msg::SceneTensors& m, const scene::SceneSpec& spec, scene::Scene* out);

// Fills a snapshot (checksum computed here).
msg::WeightSnapshot MakeSnapshot(const std::string& model_name, uint64_t arch_hash, uint64_t version,
                                 std::vector<float> params, const std::string& producer, int64_t unix_ns);
void SnapshotToMsg(const WeightSnapshotData& s, msg::WeightSnapshot* out);
WeightSnapshotData SnapshotFromMsg(const msg::WeightSnapshot& m);

// Corruption if the checksum does not match the params; Mismatch if `expected_arch` (≠ 0) differs.
Status VerifySnapshot(const msg::WeightSnapshot& s, uint64_t expected_arch = 0);

}  // namespace rdar::transport
