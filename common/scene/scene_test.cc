#include <cmath>

#include <gtest/gtest.h>

#include "common/scene/scene_spec.h"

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

}  // namespace
}  // namespace rdar::scene
