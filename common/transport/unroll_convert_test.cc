#include <gtest/gtest.h>

#include "common/transport/unroll_convert.h"

namespace rdar::transport {
namespace {

TEST(UnrollConvert, RoundTripIsFieldForFieldAndValid) {
  scene::SceneSpec spec;
  rl::Unroll u;
  u.actor_id = "actor/2";
  u.trajectory_seq = 9;
  u.policy_version = 4;
  u.arch_hash = 0x55;
  u.spec_hash = spec.Hash();
  u.unroll_length = 3;
  u.k_max = 2;
  for (int t = 0; t <= 3; ++t) {
    scene::Scene s = scene::Scene::Empty(spec);
    for (int a = 0; a < 3; ++a) {
      s.agent_mask[a] = 1;
      s.agent_ids[a] = a;
      s.agent(a, spec.agent_dim())[0] = t + a;
    }
    u.scenes.push_back(s);
  }
  u.k = {2, 1, 2};
  u.sample_idx = {0, 2, 1, -1, 2, 0};
  u.behaviour_logp = {-1.f, -0.5f, -1.2f};
  u.reward = {0.1f, 0.2f, 0.3f};
  u.done = {0, 0, 1};
  u.truncated = {0, 0, 1};
  u.final_scenes.push_back(u.scenes[2]);
  u.final_scenes[0].ego[0] = 42.f;
  u.episode_id = {7, 7, 7};
  msg::Trajectory m;
  UnrollToMsg(u, &m);
  EXPECT_GT(TrajectoryBytes(m), 4u * 3 * spec.max_agents * spec.agent_dim());
  rl::Unroll back;
  UnrollFromMsg(m, &back);
  EXPECT_EQ(back.actor_id, u.actor_id);
  EXPECT_EQ(back.scenes.size(), 4u);
  EXPECT_EQ(back.scenes[2].agents, u.scenes[2].agents);
  EXPECT_EQ(back.sample_idx, u.sample_idx);
  EXPECT_EQ(back.episode_id, u.episode_id);
  EXPECT_EQ(back.done, u.done);
  EXPECT_EQ(back.truncated, u.truncated);
  ASSERT_EQ(back.final_scenes.size(), 1u);
  EXPECT_EQ(back.final_scenes[0].ego, u.final_scenes[0].ego);
  rl::UnrollExpectations ex;
  ex.spec = spec;
  ex.arch_hash = 0x55;
  ex.learner_version = 4;
  EXPECT_TRUE(rl::ValidateUnroll(back, ex).ok()) << rl::ValidateUnroll(back, ex).status;
  // A corrupted index of an absent agent is caught by the validator after conversion.
  m.sample_idx()[1] = 100;
  UnrollFromMsg(m, &back);
  EXPECT_EQ(rl::ValidateUnroll(back, ex).defect, rl::UnrollDefect::kBadSample);
}

}  // namespace
}  // namespace rdar::transport
