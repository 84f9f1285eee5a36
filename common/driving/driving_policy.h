// The seam of the frozen driving policy π^D: a scene in, a distribution over a
// finite set of driving actions out. Agents whose slot is masked (scene.agent_mask == 0) must have
// no influence at all on the output; a relevance filter therefore hides agents with
// ApplyVisibility() before calling it. The distribution serves the attribution baseline
// (Jensen–Shannon divergence); the action used for driving is its mode or a sample (Choose).
// Implementations must be safe to call concurrently from several threads (they are immutable
// after loading), since actors and evaluators batch scenes from many workers.
#pragma once

#include <cstdint>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "common/core/status.h"
#include "common/scene/scene_spec.h"
#include "common/sim/ego_model.h"

namespace rdar::driving {

// A distribution over a policy's discrete actions: probs[i] ≥ 0, Σ = 1, size num_actions().
using ActionProbs = std::vector<float>;

enum class ActionChoice { kMode, kSample };

class DrivingPolicy {
 public:
  virtual ~DrivingPolicy() = default;
  virtual std::string name() const = 0;
  // Architecture hash of the model (0 for a policy without parameters).
  virtual uint64_t arch_hash() const = 0;
  virtual const scene::SceneSpec& spec() const = 0;
  virtual int num_actions() const = 0;
  // Batched: one distribution per scene. Scenes must match spec() (Mismatch otherwise).
  virtual Status Distribution(const std::vector<const scene::Scene*>& scenes, std::vector<ActionProbs>* out) const = 0;
  // The simulator action of discrete action `index` in `scene` (an action may be relative to the
  // scene, e.g. to the route's curvature ahead).
  virtual sim::Action ActionOf(const scene::Scene& scene, int index) const = 0;
  // The action to drive when `index` was chosen from `probs` (Choose): ActionOf(scene, index) by
  // default; a policy whose bins discretise a continuous label may refine it from the
  // distribution around the chosen bin (NeuralDrivingPolicy, option `decode`).
  virtual sim::Action Decode(const scene::Scene& scene, const ActionProbs& probs, int index) const {
    (void)probs;
    return ActionOf(scene, index);
  }
  // Arithmetic cost (FLOPs, a multiply-add = 2) of one scene with `agents` present agents, for
  // complexity reports (attribution's cost is N + 1 of these); -1 when not known.
  virtual double FlopsPerScene(int agents) const {
    (void)agents;
    return -1;
  }
};

// Picks an action index from a distribution: the mode (ties → lowest index) or a sample.
int Choose(const ActionProbs& probs, ActionChoice choice, std::mt19937_64* rng);

// The one decoding path from π^D's distribution on the (filtered) scene it saw to the action the
// ego drives: Choose, then the policy's Decode. The actor (training), the evaluation runner
// (evaluator service, rdar_eval) and the driving rollouts (drive report, data collection) all call
// this, so the relevance policy is trained and judged against the same driver.
sim::Action DriveAction(const DrivingPolicy& policy, const scene::Scene& visible, const ActionProbs& probs,
                        ActionChoice choice, std::mt19937_64* rng);

// A copy of `scene` in which only the agents in `visible_slots` stay present: every other slot is
// emptied (mask 0, id -1, features zero), exactly as if those agents were not there.
scene::Scene ApplyVisibility(const scene::Scene& scene, const std::vector<int>& visible_slots);

// Jensen–Shannon divergence (natural log, in [0, ln 2]) between two distributions of equal size.
double JensenShannon(const ActionProbs& p, const ActionProbs& q);

}  // namespace rdar::driving
