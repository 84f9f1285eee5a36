// A deterministic, cheap Simulator for tests of the processes that use one (actor, evaluator,
// sim_worker adapter): a straight two-way road with sidewalks, a traffic light (green 0–10 s,
// yellow 10–13 s, red 13–30 s, repeating) at x = 140 m and a stop sign at x = 340 m on the ego's
// lane, cars in both directions and pedestrians that move analytically from the seed, and one
// pedestrian crossing the road at x = 250 m. Same EpisodeCore as SUMO, so observations, events and
// reward have the real semantics; errors can be injected. Not thread-safe.
#pragma once

#include <memory>

#include "common/core/config.h"
#include "common/sim/episode_core.h"
#include "common/sim/simulator.h"

namespace rdar::sim {

struct FakeOptions {
  int num_cars = 40;          // cars on the road (both directions)
  int num_pedestrians = 30;   // pedestrians on the sidewalks
  int fail_at_step = -1;      // ≥ 0: that step ends with done_reason "sim_error: injected"
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

class FakeSimulator final : public Simulator {
 public:
  static Result<std::unique_ptr<FakeSimulator>> Create(const SimOptions& options, const FakeOptions& fake = {});

  Result<StepResult> Reset(const EpisodeRequest& request) override;
  Result<StepResult> Step(const Action& action) override;
  Result<Action> ExpertAction() const override;
  void SetExpert(bool on) override { expert_next_ = on; }
  EpisodeSummary Summary() const override { return core_.summary(); }
  const scene::SceneSpec& spec() const override { return opt_.scene; }
  bool episode_running() const override { return core_.running(); }

  // Road geometry, for scripted tests.
  static constexpr double kLightX = 140.0, kStopX = 340.0, kCrossX = 250.0, kLaneY = -1.6, kLaneWidth = 3.2;
  static constexpr double kRoadBegin = -100.0, kRoadEnd = 700.0;

 private:
  FakeSimulator(const SimOptions& options, const FakeOptions& fake);
  void World(double t, WorldState* w) const;
  SimOptions opt_;
  FakeOptions fake_;
  StaticMap map_;
  RouteInfo route_;
  EpisodeCore core_;
  bool expert_next_ = true;  // SetExpert: applied to core_ at the next Reset
  EgoMode mode_ = EgoMode::kPolicy;
  EgoKinematics ego_;
  WorldState world_;
  uint64_t seed_ = 0;
  double t_ = 0;
};

}  // namespace rdar::sim
