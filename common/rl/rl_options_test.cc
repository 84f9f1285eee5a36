#include "common/rl/rl_options.h"

#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include "common/rl/model.h"

namespace rdar::rl {
namespace {

TEST(RlOptions, DefaultsAreThePapersAndValid) {
  LearnerOptions o;
  EXPECT_TRUE(o.Validate().ok());
  EXPECT_DOUBLE_EQ(o.learning_rate, 2e-5);
  EXPECT_DOUBLE_EQ(o.loss.critic_weight, 0.1);
  EXPECT_DOUBLE_EQ(o.loss.entropy_weight, 0.2);
  EXPECT_DOUBLE_EQ(o.loss.smooth_weight, 0.05);
  EXPECT_TRUE(SamplingOptions{}.Validate().ok());
  EXPECT_TRUE(ModelOptions{}.Validate().ok());
}

TEST(RlOptions, LoadsNestedKeysAndRejectsUnknownOrOutOfRange) {
  ConfigSection s(YAML::Load("batch_size: 32\nlearning_rate: 1e-4\nloss: {discount: 0.9, entropy_weight: 0.01}\n"),
                  "learner.yaml", "learner");
  LearnerOptions o;
  ASSERT_TRUE(LoadAndValidate(s, &o).ok());
  EXPECT_EQ(o.batch_size, 32);
  EXPECT_DOUBLE_EQ(o.learning_rate, 1e-4);
  EXPECT_DOUBLE_EQ(o.loss.discount, 0.9);
  EXPECT_DOUBLE_EQ(o.loss.entropy_weight, 0.01);

  ConfigSection typo(YAML::Load("loss: {entropy_wieght: 0.01}\n"), "learner.yaml", "learner");
  LearnerOptions o2;
  Status st = LoadAndValidate(typo, &o2);
  EXPECT_FALSE(st.ok());
  EXPECT_NE(st.message().find("entropy_wieght"), std::string::npos) << st;

  ConfigSection bad(YAML::Load("loss: {discount: 1.5}\n"), "learner.yaml", "learner");
  LearnerOptions o3;
  st = LoadAndValidate(bad, &o3);
  EXPECT_TRUE(st.IsOutOfRange()) << st;
  EXPECT_NE(st.message().find("discount"), std::string::npos);

  ConfigSection k(YAML::Load("k_min: 5\nk_max: 3\n"), "actor.yaml", "sampling");
  SamplingOptions so;
  EXPECT_FALSE(LoadAndValidate(k, &so).ok());

  ConfigSection m(YAML::Load("arch: b\nd_model: 32\nheads: 4\n"), "model.yaml", "model");
  ModelOptions mo;
  ASSERT_TRUE(LoadAndValidate(m, &mo).ok());
  EXPECT_EQ(ParseScorerArch(mo.arch).value(), ScorerArch::kAgentEncoder);
  ConfigSection m2(YAML::Load("arch: transformer\n"), "model.yaml", "model");
  EXPECT_FALSE(LoadAndValidate(m2, &mo).ok());
}

}  // namespace
}  // namespace rdar::rl
