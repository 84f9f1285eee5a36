// EpisodeCore pieces: slot map rules, comfort score, options validation.
#include "common/sim/episode_core.h"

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

}  // namespace
}  // namespace rdar::sim
