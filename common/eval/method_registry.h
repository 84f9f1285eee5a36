// The evaluation methods in one table: for each method kind (the `kind:` of a config's `methods:`
// entry) its scorer factory, its complexity class, whether it runs at every k, whether it is a
// learned method with an architecture and weights, whether a config without `methods:` gets it,
// and whether it is a reference of the paired comparison. The scorer factory, the option checks,
// the evaluation plan, the rdar_eval command and the report all ask this table instead of naming
// methods. Thread-safety: the table is immutable after static initialisation; every function is
// thread-safe.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "common/core/status.h"
#include "common/driving/driving_policy.h"
#include "common/scene/scene_spec.h"

namespace rdar::eval {

class RelevanceScorer;
struct MethodOptions;

// Builds the scorer of one `methods:` entry. `policy` may be null for methods that do not use π^D;
// driving_flops_per_scene is π^D's configured cost of one scene (-1: unknown).
using ScorerFactory = std::function<Result<std::unique_ptr<RelevanceScorer>>(
    const MethodOptions& m, const scene::SceneSpec& spec, std::shared_ptr<const driving::DrivingPolicy> policy,
    double driving_flops_per_scene)>;

struct MethodInfo {
  std::string kind;
  // "O(1)" (one pass whatever the number N of agents), "O(N)" (a pass per agent), or "-" (no
  // scoring at all).
  std::string complexity;
  // True: runs at every k of the plan. False: shows every agent, so it runs once (k = all), is not
  // timed by the complexity measurement and is not a candidate for the picture episode.
  bool sweeps_k = true;
  // True: the entry has a `model:` architecture and `weights:`; its label is rdar_<arch>.
  bool learned = false;
  // True: part of the methods of a config that has no `methods:` list (in table order).
  bool in_default_plan = false;
  // Order among the references of the paired collision comparison (1 first); 0: not a reference.
  int paired_reference = 0;
  ScorerFactory make;
};

// Every method, in a fixed order.
const std::vector<MethodInfo>& Methods();
// The method of `kind`, or null for an unknown kind.
const MethodInfo* FindMethod(const std::string& kind);
// "rdar | closest | …", for error messages.
std::string MethodKindList();

}  // namespace rdar::eval
