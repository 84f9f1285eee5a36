// EpisodeCore pieces: slot map rules, comfort score, options validation.
#include "common/sim/episode_core.h"

#include <cmath>
#include <string>

#include <gtest/gtest.h>

namespace rdar::sim {
namespace {

std::vector<const std::string*> Ptrs(const std::vector<std::string>& v) {
  std::vector<const std::string*> p;
  for (const auto& s : v) p.push_back(&s);
  return p;
}

TEST(SlotMap, StableSlotsUniqueIdsNoImmediateReuse) {
  SlotMap m(3);
  std::vector<int> slot;
  std::vector<std::string> a = {"a", "b", "c"};
  m.Update(0, Ptrs(a), &slot);
  EXPECT_EQ(slot, (std::vector<int>{0, 1, 2}));
  // Order changes, b leaves, d arrives: a and c keep their slots, d may not take b's freed slot.
  std::vector<std::string> b = {"c", "d", "a"};
  m.Update(1, Ptrs(b), &slot);
  EXPECT_EQ(slot[0], 2);
  EXPECT_EQ(slot[2], 0);
  EXPECT_EQ(slot[1], -1);  // slot 1 was freed at this step, no other free slot
  m.Update(2, Ptrs(b), &slot);
  EXPECT_EQ(slot[1], 1);   // one step later it may be reused
  EXPECT_EQ(m.IdOf("a"), 0);
  EXPECT_EQ(m.IdOf("b"), 1);
  EXPECT_EQ(m.IdOf("d"), 3);  // ids are never reused
}

TEST(Comfort, InsideLimitsIsOneOutsideDecays) {
  ComfortOptions o;
  EXPECT_DOUBLE_EQ(ComfortScore(o, 1.0, 1.0, 1.0, 2.0, 0.3, 0.5), 1.0);
  const double one_bad = ComfortScore(o, -6.0, 0, 0, 0, 0, 0);  // braking beyond -4.05
  EXPECT_LT(one_bad, 1.0);
  EXPECT_GT(one_bad, 5.0 / 6.0 - 1e-9);
  EXPECT_NEAR(ComfortScore(o, 0, 0, 0, 0, 2 * 0.95, 0), 5.0 / 6.0, 1e-12);  // yaw rate at 2× limit → term 0
  o.weights = {0, 0, 0, 0, 1, 0};
  EXPECT_NEAR(ComfortScore(o, 0, 0, 0, 0, 1.425, 0), 0.5, 1e-12);
}

TEST(SimOptions, DefaultsValidateAndErrorsNameKeys) {
  SimOptions o;
  EXPECT_TRUE(o.Validate().ok()) << o.Validate();
  o.episode_steps = 0;
  Status s = o.Validate();
  EXPECT_TRUE(s.IsOutOfRange());
  EXPECT_NE(s.message().find("sim.episode_steps"), std::string::npos);
  SimOptions p;
  p.comfort.weights = {1, 2};
  EXPECT_FALSE(p.Validate().ok());
}

TEST(SimOptions, LoadFromYamlRejectsUnknownKey) {
  YAML::Node n = YAML::Load("episode_steps: 80\nreward: {collision: 3}\nego: {length_m: 5}\n");
  ConfigSection s(n, "sim.yaml", "sim");
  SimOptions o;
  ASSERT_TRUE(LoadAndValidate(s, &o).ok());
  EXPECT_EQ(o.episode_steps, 80);
  EXPECT_DOUBLE_EQ(o.reward.collision, 3);
  EXPECT_DOUBLE_EQ(o.ego.length_m, 5);
  YAML::Node bad = YAML::Load("reward: {colision: 3}\n");
  ConfigSection sb(bad, "sim.yaml", "sim");
  SimOptions ob;
  Status st = LoadAndValidate(sb, &ob);
  EXPECT_FALSE(st.ok());
  EXPECT_NE(st.message().find("colision"), std::string::npos) << st;
}

// More agents in range than slots: the ones nearest to the ego's path are observed. A car stopped
// 35 m ahead on the route is seen although 20 pedestrians beside and behind the ego are nearer to
// it (first-come slots hid such a car until 15 m); the farthest pedestrians are left out.
TEST(EpisodeCore, FullSceneKeepsTheAgentsNearestToThePath) {
  SimOptions o;
  o.scene.max_agents = 8;
  EpisodeCore core(o);
  RouteInfo route;
  route.line = Polyline({Vec2(0, 0), Vec2(300, 0)});
  route.speed_limits = {{0.0, 13.9}};
  EgoKinematics ego;
  ego.centre = Pose{Vec2(2.75, 0), 0.0};  // front bumper at s = 5
  ego.speed = 10;
  WorldState world;
  for (int i = 0; i < 20; ++i) {  // pedestrians 6–15 m beside / behind the ego
    AgentState a;
    a.key = "ped" + std::to_string(i);
    a.type = scene::kTypePedestrian;
    a.centre = Pose{Vec2(2.75 - 6.0 + 0.5 * i, (i % 2 ? 1 : -1) * (6.0 + 0.4 * i)), 0.0};
    a.length = 0.3;
    a.width = 0.5;
    world.agents.push_back(a);
  }
  AgentState car;
  car.key = "car_ahead";
  car.centre = Pose{Vec2(40.0, 0.2), 0.0};
  world.agents.push_back(car);
  core.Begin(nullptr, route, ego, world, 10, 0.0);
  StepResult r;
  core.Observe(world, &r);
  ASSERT_EQ(r.scene.num_agents(), 8);
  bool car_seen = false;
  for (int k = 0; k < o.scene.max_agents; ++k) {
    if (!r.scene.agent_mask[k]) continue;
    const float* f = r.scene.agent(k, o.scene.agent_dim());
    if (f[scene::kAgType0 + scene::kTypeCar] > 0.5f) {
      car_seen = true;
      EXPECT_NEAR(f[scene::kAgX], 40.0 - 2.75, 1e-3);
    } else {
      EXPECT_LT(std::hypot(f[scene::kAgX], f[scene::kAgY]), 10.5);  // only the nearest pedestrians
    }
  }
  EXPECT_TRUE(car_seen);
}

}  // namespace
}  // namespace rdar::sim
