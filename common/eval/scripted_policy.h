// A rule-based driving policy π^D that reads only the scene tensors (so a relevance filter acts on
// it exactly as on a learned π^D): IDM towards the speed limit behind the nearest *visible* agent
// in the route corridor, holding at red/yellow lights and un-served stop signs, pure pursuit on the
// route polyline. Its distribution over a fixed set of accelerations is a softmax of the squared
// distance to the IDM acceleration, so hiding a leader moves the distribution (attribution sees it)
// and hiding an agent off the corridor changes nothing (JS = 0). It stands in for the trained π^D
// in tests and in evaluation runs until a trained policy is configured (driving.kind: scripted).
// Immutable after construction; thread-safe.
#pragma once

#include <vector>

#include "common/core/config.h"
#include "common/driving/driving_policy.h"
#include "common/scene/features.h"
#include "common/sim/driving_rules.h"
#include "common/sim/ego_model.h"

namespace rdar::eval {

struct ScriptedPolicyOptions {
  std::vector<double> accels = {-6, -4, -2.5, -1.25, 0, 1, 2};  // m/s², the discrete actions
  double sigma_mps2 = 0.6;          // softmax width over |a − a_idm|, m/s²
  sim::IdmParams idm;                // the expert's law and keys (time_headway_s, min_gap_m, ...)
  // Path corridor: keys corridor_half_width_m (vehicles) and pedestrian_corridor_half_width_m,
  // both 1.6 m by default (this driver has always used the vehicle width for pedestrians too).
  scene::CorridorRule corridor{1.6, 1.6};
  double horizon_m = 60.0;                 // leaders considered up to this far along the route, m
  sim::PurePursuit pursuit{6.0, 0.8};      // keys lookahead_min_m, lookahead_time_s
  double max_abs_curvature = 0.45;         // 1/m
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

class ScriptedDrivingPolicy final : public driving::DrivingPolicy {
 public:
  ScriptedDrivingPolicy(const scene::SceneSpec& spec, ScriptedPolicyOptions options = {});
  std::string name() const override { return "scripted_idm"; }
  uint64_t arch_hash() const override { return 0; }
  const scene::SceneSpec& spec() const override { return spec_; }
  int num_actions() const override { return static_cast<int>(opt_.accels.size()); }
  Status Distribution(const std::vector<const scene::Scene*>& scenes, std::vector<driving::ActionProbs>* out) const override;
  sim::Action ActionOf(const scene::Scene& scene, int index) const override;

  // The IDM acceleration the distribution is centred on (m/s²), for tests.
  double TargetAccel(const scene::Scene& scene) const;
  // Rough arithmetic cost of one scene with `present` agents (for complexity reports).
  double FlopsPerScene(int present) const override { return 60.0 * present * spec_.route_points + 200.0; }

 private:
  scene::SceneSpec spec_;
  ScriptedPolicyOptions opt_;
};

}  // namespace rdar::eval
