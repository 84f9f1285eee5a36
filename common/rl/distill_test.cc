// Distillation warm start: the Plackett–Luce likelihood and its gradient against definitions, and
// a small scorer that learns a teacher's ranking from scenes it has never seen ranked.
#include "common/rl/distill.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "common/rl/unroll_testing.h"
#include "common/testing/scenes.h"

namespace rdar::rl {
namespace {

TEST(PlackettLuce, NllIsMinusTheLogOfTheSequentialDrawProbabilities) {
  const float s[5] = {0.3f, -1.0f, 2.0f, 0.0f, 5.0f};
  const uint8_t mask[5] = {1, 1, 1, 1, 0};  // slot 4 absent: never in a normaliser
  const std::vector<int> order = {2, 0, 3};
  const double e0 = std::exp(0.3), e1 = std::exp(-1.0), e2 = std::exp(2.0), e3 = 1.0;
  const double p = e2 / (e0 + e1 + e2 + e3) * e0 / (e0 + e1 + e3) * e3 / (e1 + e3);
  float g[5] = {0, 0, 0, 0, 0};
  EXPECT_NEAR(PlackettLuceNll(s, mask, 5, order, g), -std::log(p), 1e-6);  // float logits (0.3f)
  // Gradient against central differences (in double through the float logits' neighbourhood).
  for (int i = 0; i < 4; ++i) {
    float sp[5], sm[5];
    std::copy(s, s + 5, sp);
    std::copy(s, s + 5, sm);
    sp[i] += 1e-3f;
    sm[i] -= 1e-3f;
    const double fd = (PlackettLuceNll(sp, mask, 5, order, nullptr) - PlackettLuceNll(sm, mask, 5, order, nullptr)) / 2e-3;
    EXPECT_NEAR(g[i], fd, 2e-3) << "slot " << i;
  }
  EXPECT_EQ(g[4], 0.f);
  // The full order of every present slot: the last draw is certain, and the NLL of a list that
  // follows the logits is below that of the reversed one.
  EXPECT_LT(PlackettLuceNll(s, mask, 5, {2, 0, 3, 1}, nullptr), PlackettLuceNll(s, mask, 5, {1, 3, 0, 2}, nullptr));
}

TEST(PlackettLuce, TopKOverlapCountsSharedSlots) {
  const float s[4] = {3, 2, 1, 0};
  const uint8_t mask[4] = {1, 1, 1, 1};
  EXPECT_DOUBLE_EQ(TopKOverlap(s, mask, 4, {0, 1, 2, 3}, 2), 1.0);
  EXPECT_DOUBLE_EQ(TopKOverlap(s, mask, 4, {0, 3, 1, 2}, 2), 0.5);
  EXPECT_DOUBLE_EQ(TopKOverlap(s, mask, 4, {3, 2, 1, 0}, 2), 0.0);
  const uint8_t two[4] = {0, 1, 0, 1};
  EXPECT_DOUBLE_EQ(TopKOverlap(s, two, 4, {3, 1}, 10), 1.0);  // k above the present count
}

// The teacher ranks agents by how far ahead along +x they are (those behind last): a ranking the
// untrained scorer does not know. After distillation, held-out scenes' top-3 agree far more.
TEST(Distill, LearnsATeachersRankingOnHeldOutScenes) {
  const scene::SceneSpec spec = testing::SmallSpec(8);
  auto model = RdarModel::Create(testing::SmallModelOptions("agent_features"), spec);
  ASSERT_TRUE(model.ok()) << model.status();
  std::mt19937_64 rng(5);
  std::vector<scene::Scene> scenes;
  std::vector<std::vector<int>> orders;
  for (int i = 0; i < 600; ++i) {
    scenes.push_back(rdar::testing::RandomScene(spec, 3 + i % 6, rng));
    const scene::Scene& s = scenes.back();
    std::vector<int> present;
    for (int k = 0; k < spec.max_agents; ++k)
      if (s.agent_mask[k]) present.push_back(k);
    std::sort(present.begin(), present.end(), [&](int a, int b) {
      return s.agent(a, spec.agent_dim())[scene::kAgX] > s.agent(b, spec.agent_dim())[scene::kAgX];
    });
    orders.push_back(present);
  }
  std::vector<const scene::Scene*> ptrs;
  for (const auto& s : scenes) ptrs.push_back(&s);
  nn::Params<float> params = (*model)->InitParams();
  DistillOptions o;
  o.epochs = 1;
  o.eval_k = 3;
  o.val_fraction = 0.2;
  o.learning_rate = 3e-3;
  o.batch_size = 32;
  auto before = Distill(**model, &params, ptrs, orders, [&] { DistillOptions z = o; z.learning_rate = 1e-9; return z; }());
  ASSERT_TRUE(before.ok()) << before.status();
  params = (*model)->InitParams();
  o.epochs = 12;
  std::vector<double> curve;
  auto after = Distill(**model, &params, ptrs, orders, o, [&](const DistillEpoch& e) { curve.push_back(e.val_nll); });
  ASSERT_TRUE(after.ok()) << after.status();
  ASSERT_EQ(curve.size(), 12u);
  const DistillEpoch& last = after->back();
  EXPECT_LT(last.val_nll, 0.6 * before->back().val_nll);
  EXPECT_GT(last.val_overlap, 0.85) << "untrained: " << before->back().val_overlap;
  EXPECT_LT(before->back().val_overlap, 0.75);
}

TEST(Distill, RefusesOrdersThatNameAbsentAgents) {
  const scene::SceneSpec spec = testing::SmallSpec(8);
  auto model = RdarModel::Create(testing::SmallModelOptions("full_scene"), spec);
  ASSERT_TRUE(model.ok());
  std::mt19937_64 rng(1);
  const scene::Scene a = rdar::testing::RandomScene(spec, 3, rng), b = rdar::testing::RandomScene(spec, 3, rng);
  nn::Params<float> params = (*model)->InitParams();
  const auto st = Distill(**model, &params, {&a, &b}, {{0, 1}, {0, 7}}, DistillOptions{});
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.status().message().find("slot 7"), std::string::npos) << st.status();
}

}  // namespace
}  // namespace rdar::rl
