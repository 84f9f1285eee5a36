#include "common/rl/unroll.h"

#include <cmath>
#include <limits>

#include <algorithm>

#include <gtest/gtest.h>

#include "common/rl/unroll_testing.h"

namespace rdar::rl {
namespace {

class UnrollValidation : public ::testing::Test {
 protected:
  void SetUp() override {
    spec_ = testing::SmallSpec();
    testing::RandomUnrollOptions o;
    o.T = 8;
    o.policy_version = 5;
    o.arch_hash = 0xabc;
    good_ = testing::MakeRandomUnroll(spec_, o, 7);
    expect_.spec = spec_;
    expect_.arch_hash = 0xabc;
    expect_.learner_version = 7;
    expect_.expected_length = 8;
  }
  UnrollDefect Check(const Unroll& u) {
    auto v = ValidateUnroll(u, expect_);
    if (!v.ok()) {
      EXPECT_FALSE(v.status.ok());
      EXPECT_FALSE(v.status.message().empty());
    }
    return v.defect;
  }
  // First step with at least two present agents and k ≥ 2.
  int StepWithTwo() const {
    for (int t = 0; t < good_.T(); ++t) if (good_.k[t] >= 2) return t;
    return -1;
  }
  scene::SceneSpec spec_;
  Unroll good_;
  UnrollExpectations expect_;
};

TEST_F(UnrollValidation, AcceptsWellFormed) {
  auto v = ValidateUnroll(good_, expect_);
  EXPECT_TRUE(v.ok()) << v.status;
  EXPECT_STREQ(UnrollDefectName(v.defect), "none");
}

TEST_F(UnrollValidation, RejectsWrongSizes) {
  Unroll u = good_;
  u.scenes.pop_back();
  EXPECT_EQ(Check(u), UnrollDefect::kSizes);
  u = good_;
  u.reward.push_back(0);
  EXPECT_EQ(Check(u), UnrollDefect::kSizes);
  u = good_;
  u.sample_idx.pop_back();
  EXPECT_EQ(Check(u), UnrollDefect::kSizes);
  u = good_;
  u.scenes[3].agents.pop_back();
  EXPECT_EQ(Check(u), UnrollDefect::kBadScene);
  expect_.expected_length = 9;
  EXPECT_EQ(Check(good_), UnrollDefect::kSizes);
}

TEST_F(UnrollValidation, RejectsHashesAndVersions) {
  Unroll u = good_;
  u.spec_hash ^= 1;
  EXPECT_EQ(Check(u), UnrollDefect::kSpecHash);
  u = good_;
  u.arch_hash = 1;
  EXPECT_EQ(Check(u), UnrollDefect::kArchHash);
  u = good_;
  u.policy_version = 8;  // from the future
  EXPECT_EQ(Check(u), UnrollDefect::kVersion);
  EXPECT_TRUE(ValidateUnroll(u, expect_).status.IsMismatch());
  expect_.max_policy_lag = 1;  // 7 − 5 = 2 > 1: stale
  EXPECT_EQ(Check(good_), UnrollDefect::kVersion);
  expect_.max_policy_lag = 2;
  EXPECT_EQ(Check(good_), UnrollDefect::kNone);
}

TEST_F(UnrollValidation, RejectsNonFinite) {
  Unroll u = good_;
  u.reward[2] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(Check(u), UnrollDefect::kNonFinite);
  u = good_;
  u.behaviour_logp[1] = std::numeric_limits<float>::infinity();
  EXPECT_EQ(Check(u), UnrollDefect::kNonFinite);
  u = good_;
  u.behaviour_logp[1] = 0.5f;  // a probability above 1
  EXPECT_EQ(Check(u), UnrollDefect::kNonFinite);
  u = good_;
  u.scenes[8].ego[0] = std::numeric_limits<float>::quiet_NaN();  // the bootstrap scene too
  EXPECT_EQ(Check(u), UnrollDefect::kBadScene);
}

TEST_F(UnrollValidation, RejectsBadSamples) {
  const int t = StepWithTwo();
  ASSERT_GE(t, 0);
  const size_t row = static_cast<size_t>(t) * good_.k_max;
  Unroll u = good_;
  u.sample_idx[row + 1] = u.sample_idx[row];  // duplicate
  EXPECT_EQ(Check(u), UnrollDefect::kBadSample);
  u = good_;
  int absent = -1;
  for (int i = 0; i < spec_.max_agents; ++i) if (!u.scenes[t].agent_mask[i]) absent = i;
  ASSERT_GE(absent, 0);
  u.sample_idx[row] = absent;
  EXPECT_EQ(Check(u), UnrollDefect::kBadSample);
  u = good_;
  u.sample_idx[row] = spec_.max_agents;
  EXPECT_EQ(Check(u), UnrollDefect::kBadSample);
  u = good_;
  u.sample_idx[row] = -1;
  EXPECT_EQ(Check(u), UnrollDefect::kBadSample);
}

TEST_F(UnrollValidation, RejectsKMismatch) {
  const int t = StepWithTwo();
  ASSERT_GE(t, 0);
  Unroll u = good_;
  u.k[t] -= 1;  // one index more than k
  EXPECT_EQ(Check(u), UnrollDefect::kKMismatch);
  u = good_;
  u.k[t] = static_cast<int32_t>(u.k_max) + 1;
  EXPECT_EQ(Check(u), UnrollDefect::kKMismatch);
  u = good_;
  u.k[t] = -1;
  EXPECT_EQ(Check(u), UnrollDefect::kKMismatch);
}

TEST_F(UnrollValidation, RejectsBadDone) {
  Unroll u = good_;
  u.done[0] = 2;
  EXPECT_EQ(Check(u), UnrollDefect::kBadDone);
  u = good_;
  int t = 0;
  while (t + 1 < u.T() && u.done[t]) ++t;
  ASSERT_LT(t + 1, u.T());
  for (int s = t + 1; s < u.T(); ++s) u.episode_id[s] += 77;  // episode changes without done
  EXPECT_EQ(Check(u), UnrollDefect::kBadDone);
}

TEST_F(UnrollValidation, RejectsTruncationsThatDisagreeWithDonesOrFinalScenes) {
  // Find an unroll with a truncation and a step that is not an end.
  testing::RandomUnrollOptions o;
  o.T = 8;  // the fixture's expected length
  o.p_done = 0.3;
  o.arch_hash = 0xabc;
  Unroll u;
  for (uint64_t seed = 1;; ++seed) {
    u = testing::MakeRandomUnroll(spec_, o, seed);
    if (!u.final_scenes.empty() && std::count(u.done.begin(), u.done.end(), 0) > 0) break;
    ASSERT_LT(seed, 200u);
  }
  ASSERT_EQ(Check(u), UnrollDefect::kNone);
  const Unroll good = u;
  const int open = static_cast<int>(std::find(u.done.begin(), u.done.end(), 0) - u.done.begin());
  u.truncated[open] = 1;  // a truncation without an episode end
  u.final_scenes.push_back(u.scenes[open]);
  EXPECT_EQ(Check(u), UnrollDefect::kBadDone);
  u = good;
  u.final_scenes.pop_back();  // a truncation without its final scene
  EXPECT_EQ(Check(u), UnrollDefect::kBadDone);
  u = good;
  u.final_scenes[0].ego[0] = std::nanf("");
  EXPECT_EQ(Check(u), UnrollDefect::kBadScene);
  u = good;
  u.truncated.pop_back();
  EXPECT_EQ(Check(u), UnrollDefect::kSizes);
}

}  // namespace
}  // namespace rdar::rl
