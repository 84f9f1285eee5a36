#include <cmath>

#include <gtest/gtest.h>

#include "common/scene/features.h"
#include "common/scene/scene_spec.h"

#include <set>
#include <string>

namespace rdar::scene {
namespace {

TEST(SceneSpec, DefaultsValidAndHashStable) {
  SceneSpec a, b;
  EXPECT_TRUE(a.Validate().ok());
  EXPECT_EQ(a.Hash(), b.Hash());
  b.max_agents = 64;
  EXPECT_NE(a.Hash(), b.Hash());
  EXPECT_EQ(a.road_dim(), 2 * 10 + 1 + kNumLaneKinds + kNumControls);
}

TEST(Scene, EmptyPassesAndErrorsAreNamed) {
  SceneSpec spec;
  Scene s = Scene::Empty(spec);
  EXPECT_TRUE(s.CheckAgainst(spec).ok());
  s.agent_mask[3] = 1;
  EXPECT_TRUE(s.CheckAgainst(spec).IsInvalidArgument());  // present but id -1
  s.agent_ids[3] = 7;
  EXPECT_TRUE(s.CheckAgainst(spec).ok());
  EXPECT_EQ(s.num_agents(), 1);
  s.agents[5 * spec.agent_dim()] = 1.f;  // empty slot with data
  EXPECT_TRUE(s.CheckAgainst(spec).IsInvalidArgument());
  s.agents[5 * spec.agent_dim()] = 0.f;
  s.ego[0] = std::nanf("");
  Status st = s.CheckAgainst(spec);
  EXPECT_TRUE(st.IsInvalidArgument());
  EXPECT_NE(st.message().find("ego"), std::string::npos);
  s.ego.resize(3);
  EXPECT_TRUE(s.CheckAgainst(spec).IsMismatch());
}

// The feature table names every feature of the layouts once, with a unit and a finite non-zero
// scale, and its hash is part of the spec hash.
TEST(FeatureTable, CoversEveryLayoutOnceWithUnitsAndScales) {
  for (const auto* table : {&EgoFeatures(), &AgentFeatures(), &AgentRouteFeatures()}) {
    std::set<std::string> names;
    for (const FeatureInfo& f : *table) {
      EXPECT_GT(std::string(f.name).size(), 0u);
      EXPECT_GT(std::string(f.unit).size(), 0u) << f.name;
      EXPECT_TRUE(std::isfinite(f.scale) && f.scale != 0) << f.name;
      EXPECT_LT(f.lo, f.hi) << f.name;
      names.insert(f.name);
    }
    EXPECT_EQ(names.size(), table->size()) << "duplicate feature names";
  }
  EXPECT_EQ(EgoFeatures().size(), static_cast<size_t>(kEgoDim));
  EXPECT_EQ(AgentFeatures().size(), static_cast<size_t>(kAgentDim));
  EXPECT_EQ(AgentRouteFeatures().size(), static_cast<size_t>(kAgentRouteDim));
  EXPECT_DOUBLE_EQ(AgentRouteFeatures()[kArS].Input(500.0), 120.0 * AgentRouteFeatures()[kArS].scale);  // clamped
  EXPECT_NE(FeatureTableHash(), 0u);
}

// Route-relative features on a route that turns left by 90° on a radius of 20 m.
TEST(RouteFrame, ProjectsOntoABendAndFlagsTheCorridor) {
  SceneSpec spec;
  spec.max_agents = 4;
  Scene s = Scene::Empty(spec);
  for (int k = 0; k < spec.route_points; ++k) {
    const double a = (M_PI / 2) * k / (spec.route_points - 1);
    s.route[2 * k] = static_cast<float>(20 * std::sin(a));
    s.route[2 * k + 1] = static_cast<float>(20 - 20 * std::cos(a));
    s.route_mask[k] = 1;
  }
  auto put = [&](int slot, double x, double y, double vx, double vy, int type) {
    float* f = s.agent(slot, kAgentDim);
    f[kAgX] = static_cast<float>(x);
    f[kAgY] = static_cast<float>(y);
    f[kAgVx] = static_cast<float>(vx);
    f[kAgVy] = static_cast<float>(vy);
    f[kAgWidth] = 1.8f;
    f[kAgType0 + type] = 1;
    s.agent_mask[slot] = 1;
    s.agent_ids[slot] = slot;
  };
  const double a = M_PI / 4;  // halfway round the bend: arc length 20·π/4 ≈ 15.7 m
  put(0, 20 * std::sin(a), 20 - 20 * std::cos(a), 5 * std::cos(a), 5 * std::sin(a), kTypeCar);  // on the route
  put(1, 17 * std::sin(a), 20 - 17 * std::cos(a), 0, 0, kTypePedestrian);  // 3 m inside the bend
  const RouteFrame frame(s);
  const CorridorRule rule;
  double r[kAgentRouteDim];
  frame.AgentOnRoute(s, 0, rule, r);
  EXPECT_NEAR(r[kArS], 20 * a, 0.15);
  EXPECT_NEAR(r[kArLat], 0.0, 0.05);
  EXPECT_NEAR(r[kArVAlong], 5.0, 0.05);
  EXPECT_EQ(r[kArInCorridor], 1.0);
  frame.AgentOnRoute(s, 1, rule, r);
  EXPECT_NEAR(r[kArLat], 3.0, 0.05);  // left of a left bend is inside it
  EXPECT_EQ(r[kArInCorridor], 0.0);   // 3 m > 1.1 m + 0.9 m
}

}  // namespace
}  // namespace rdar::scene
