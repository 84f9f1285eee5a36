// Which frozen driving policy π^D an experiment uses, from the shared `driving:` config section:
// the trained model file (kind: model) or the rule-based stand-in (kind: scripted). One factory
// for the evaluation command, the actors and the evaluators, so they all drive alike.
// Start-up only; the returned policy is immutable and thread-safe.
#pragma once

#include <memory>
#include <string>

#include "common/core/config.h"
#include "common/driving/driving_policy.h"
#include "common/eval/scripted_policy.h"

namespace rdar::eval {

// Which π^D drives: "model" = a frozen π^D file (common/driving/policy_model.h, LoadDrivingPolicy),
// "scripted" = the rule-based stand-in (scripted_policy.h).
struct DrivingOptions {
  std::string kind = "scripted";
  std::string model_file;          // kind = model: the frozen π^D file
  ScriptedPolicyOptions scripted;  // sub-section `scripted`
  double flops_per_scene = -1;     // π^D cost per scene for the attribution FLOP count (-1: policy's own estimate if any)
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};
Result<std::shared_ptr<const driving::DrivingPolicy>> MakeDrivingPolicy(const DrivingOptions& o, const scene::SceneSpec& spec,
                                                                        double* flops_per_scene);

}  // namespace rdar::eval
