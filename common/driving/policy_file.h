// The frozen π^D model file: the options that rebuild the network, the scene spec it was trained
// for, and its weights, which load through the one accept path of weights (nn::ImportSnapshot).
// Re-entrant; concurrent writers of one path must be serialised by the caller.
#pragma once

#include <memory>
#include <string>

#include "common/core/status.h"
#include "common/driving/policy_model.h"

namespace rdar::driving {

// Frozen model file (little-endian): "RDARPID1", u32 format 1, u32 len + options YAML
// (DrivingModelOptions::ToYaml), u64 scene-spec hash, then a WeightSnapshotData body as in
// common/core/weights.h (model name "driving_policy", arch hash, params, params checksum), and a
// final u64 Checksum64 of every preceding byte. Written atomically
// (common/core/files.h).
Status SaveDrivingPolicy(const DrivingModel& model, const nn::Params<float>& params, const std::string& path);
// NotFound / IoError / Corruption (bad magic, truncated, checksum) / Mismatch (scene spec or
// architecture differs from the options stored in the file). `spec` is the spec the caller
// will feed (default spec when omitted).
Result<std::shared_ptr<const NeuralDrivingPolicy>> LoadNeuralDrivingPolicy(const std::string& path,
                                                                          const scene::SceneSpec& spec = {});
// The seam-level loader the actor, evaluator and tools use.
Result<std::shared_ptr<const DrivingPolicy>> LoadDrivingPolicy(const std::string& path, const scene::SceneSpec& spec = {});

}  // namespace rdar::driving
