#include <cmath>

#include <gtest/gtest.h>

#include "common/driving/driving_policy.h"

namespace rdar::driving {
namespace {

TEST(DrivingPolicy, ChooseModeAndSample) {
  ActionProbs p = {0.1f, 0.7f, 0.2f};
  EXPECT_EQ(Choose(p, ActionChoice::kMode, nullptr), 1);
  std::mt19937_64 rng(3);
  int counts[3] = {0, 0, 0};
  for (int i = 0; i < 20000; ++i) counts[Choose(p, ActionChoice::kSample, &rng)]++;
  EXPECT_NEAR(counts[1] / 20000.0, 0.7, 0.02);
  EXPECT_NEAR(counts[0] / 20000.0, 0.1, 0.02);
}

TEST(DrivingPolicy, ApplyVisibilityEmptiesHiddenSlots) {
  scene::SceneSpec spec;
  scene::Scene s = scene::Scene::Empty(spec);
  for (int a = 0; a < 4; ++a) {
    s.agent_mask[a] = 1;
    s.agent_ids[a] = 10 + a;
    s.agent(a, spec.agent_dim())[0] = 1.f + a;
  }
  scene::Scene v = ApplyVisibility(s, {1, 3, 7});
  EXPECT_TRUE(v.CheckAgainst(spec).ok());
  EXPECT_EQ(v.num_agents(), 2);
  EXPECT_EQ(v.agent_ids[1], 11);
  EXPECT_EQ(v.agent_ids[0], -1);
  EXPECT_EQ(v.agent(0, spec.agent_dim())[0], 0.f);
  EXPECT_EQ(v.agent_mask[7], 0);  // an empty slot stays empty
  EXPECT_EQ(v.agent(3, spec.agent_dim())[0], 4.f);
}

TEST(DrivingPolicy, JensenShannonBounds) {
  EXPECT_NEAR(JensenShannon({0.5f, 0.5f}, {0.5f, 0.5f}), 0.0, 1e-9);
  EXPECT_NEAR(JensenShannon({1.f, 0.f}, {0.f, 1.f}), std::log(2.0), 1e-6);
  const double js = JensenShannon({0.9f, 0.1f}, {0.6f, 0.4f});
  EXPECT_GT(js, 0.0);
  EXPECT_NEAR(js, JensenShannon({0.6f, 0.4f}, {0.9f, 0.1f}), 1e-9);
}

}  // namespace
}  // namespace rdar::driving
