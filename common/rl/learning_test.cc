// "Learning works": a synthetic contextual bandit. Each scene has 8–12 agents; the two
// pedestrians IN FRONT of the ego (x > 0) are the relevant ones, among distractors that share one
// of the two features (pedestrians behind, vehicles in front). The reward of a step is the fraction
// of relevant agents inside the k-sample. Actors sample with Gumbel top-k from the current
// weights; the learner trains with the paper's loss weights (larger lr than the paper's); the
// greedy top-2 selection must come to pick the relevant agents, for each architecture. The curve
// is printed.
#include <cstdio>
#include <random>

#include <gtest/gtest.h>

#include "common/rl/learner.h"
#include "common/rl/sampling.h"
#include "common/rl/unroll_testing.h"

namespace rdar::rl {
namespace {

constexpr int kTargets = 2;

scene::Scene BanditScene(const scene::SceneSpec& spec, Rng& rng) {
  std::uniform_real_distribution<double> ud(0, 1);
  const int n = spec.max_agents, ad = spec.agent_dim();
  scene::Scene s = scene::Scene::Empty(spec);
  const int present = 8 + static_cast<int>(ud(rng) * (n - 8 + 1));
  std::vector<int> slots(n);
  for (int i = 0; i < n; ++i) slots[i] = i;
  std::shuffle(slots.begin(), slots.end(), rng);
  for (int j = 0; j < present; ++j) {
    const int i = slots[j];
    s.agent_mask[i] = 1;
    s.agent_ids[i] = j;
    float* a = s.agent(i, ad);
    // j < 2: relevant (pedestrian ahead); j < 4: pedestrian behind; else a vehicle anywhere.
    const bool ped = j < 4;
    const bool ahead = j < 2 || (!ped && ud(rng) < 0.5);
    a[scene::kAgX] = static_cast<float>((ahead ? 1 : -1) * (3 + 30 * ud(rng)));
    a[scene::kAgY] = static_cast<float>(-10 + 20 * ud(rng));
    const double h = 6.283 * ud(rng);
    a[scene::kAgCosH] = static_cast<float>(std::cos(h));
    a[scene::kAgSinH] = static_cast<float>(std::sin(h));
    a[scene::kAgVx] = static_cast<float>(ped ? ud(rng) : 10 * ud(rng));
    a[scene::kAgLength] = ped ? 0.5f : 4.5f;
    a[scene::kAgWidth] = ped ? 0.5f : 1.8f;
    a[scene::kAgType0 + (ped ? scene::kTypePedestrian : static_cast<int>(ud(rng) * 3))] = 1;
    // Scale positions to O(1) like a real feature normaliser would.
    a[scene::kAgX] /= 10;
    a[scene::kAgY] /= 10;
  }
  s.ego[scene::kEgoSpeed] = static_cast<float>(ud(rng));
  for (int r = 0; r < spec.route_points; ++r) {
    s.route_mask[r] = 1;
    s.route[2 * r] = static_cast<float>(r);
  }
  return s;
}

// The relevant agents are those with id < kTargets.
double Hits(const scene::Scene& s, const std::vector<int>& sel) {
  int h = 0;
  for (int i : sel) h += s.agent_ids[i] < kTargets;
  return static_cast<double>(h) / kTargets;
}

double GreedyHitRate(const RdarModel& m, const nn::Params<float>& p, const std::vector<scene::Scene>& eval) {
  std::vector<const scene::Scene*> ptrs;
  for (const auto& s : eval) ptrs.push_back(&s);
  nn::MatF logits;
  m.Score(p, PackScenes<float>(m.spec(), ptrs), &logits);
  double hits = 0;
  for (size_t b = 0; b < eval.size(); ++b) {
    Eigen::VectorXd phi = logits.row(b).cast<double>().transpose();
    hits += Hits(eval[b], GreedyTopK(phi, eval[b].agent_mask.data(), kTargets));
  }
  return hits / eval.size();
}

// The small model of these tests, of architecture `arch`.
ModelOptions BanditModel(const std::string& arch) {
  ModelOptions mo;
  mo.arch = arch;
  mo.d_model = 16;
  mo.heads = 2;
  mo.mlp_hidden = 32;
  mo.latent_tokens = 4;
  mo.head_hidden = 16;
  return mo;
}

// One actor unroll of lo.unroll_length independent bandit steps (done every step), sampled with
// Gumbel top-k from L's current weights, k per "scenario" in [2, 3]; its rewards are added to
// *reward_sum.
Unroll BanditUnroll(const Learner& L, const LearnerOptions& lo, uint64_t seq, Rng& rng, double* reward_sum) {
  const RdarModel& m = L.model();
  const scene::SceneSpec& spec = m.spec();
  Unroll u;
  u.actor_id = "bandit";
  u.trajectory_seq = seq;
  u.policy_version = L.version();
  u.arch_hash = m.arch_hash();
  u.spec_hash = spec.Hash();
  u.unroll_length = lo.unroll_length;
  u.k_max = 3;
  for (int t = 0; t <= lo.unroll_length; ++t) u.scenes.push_back(BanditScene(spec, rng));
  std::vector<const scene::Scene*> ptrs;
  for (int t = 0; t < lo.unroll_length; ++t) ptrs.push_back(&u.scenes[t]);
  nn::MatF logits;
  m.Score(L.params(), PackScenes<float>(spec, ptrs), &logits);
  for (int t = 0; t < lo.unroll_length; ++t) {
    const int k = SampleK(2, 3, rng);
    Eigen::VectorXd phi = logits.row(t).cast<double>().transpose();
    KSample a = SampleAction(phi, u.scenes[t].agent_mask.data(), k, rng);
    u.k.push_back(static_cast<int32_t>(a.agents.size()));
    for (int j = 0; j < 3; ++j) u.sample_idx.push_back(j < static_cast<int>(a.agents.size()) ? a.agents[j] : -1);
    u.behaviour_logp.push_back(static_cast<float>(a.logp));
    u.reward.push_back(static_cast<float>(Hits(u.scenes[t], a.agents)));
    *reward_sum += u.reward.back();
    u.done.push_back(1);
    u.truncated.push_back(0);
    u.episode_id.push_back(u.trajectory_seq * 10 + t);
  }
  return u;
}

class LearningWorks : public ::testing::TestWithParam<std::string> {};

TEST_P(LearningWorks, GreedyTopKConvergesToTheRelevantAgents) {
  scene::SceneSpec spec = testing::SmallSpec(12);
  const ModelOptions mo = BanditModel(GetParam());
  LearnerOptions lo;
  lo.batch_size = 8;
  lo.learning_rate = 3e-3;  // paper: 2e-5 over millions of steps; the test has a few hundred
  lo.unroll_length = 4;
  auto created = Learner::Create(lo, mo, spec);
  ASSERT_TRUE(created.ok()) << created.status();
  Learner& L = **created;
  const RdarModel& m = L.model();

  Rng rng(2024);
  std::vector<scene::Scene> eval;
  for (int i = 0; i < 200; ++i) eval.push_back(BanditScene(spec, rng));
  const double start = GreedyHitRate(m, L.params(), eval);
  std::printf("[%s] update  greedy_hit  mean_reward  policy  critic  entropy(H)  smooth\n", mo.arch.c_str());
  std::printf("[%s] %6d  %10.3f\n", mo.arch.c_str(), 0, start);
  const int kUpdates = 150;
  double hit = start;
  uint64_t seq = 0;
  for (int it = 1; it <= kUpdates; ++it) {
    double reward_sum = 0;
    for (int b = 0; b < lo.batch_size; ++b) {
      Unroll u = BanditUnroll(L, lo, seq++, rng, &reward_sum);
      auto v = L.Submit(std::move(u));
      ASSERT_TRUE(v.ok()) << v.status;
    }
    auto st = L.Update();
    ASSERT_TRUE(st.ok()) << st.status();
    if (it <= 30 ? it % 3 == 0 : it % 30 == 0) {
      hit = GreedyHitRate(m, L.params(), eval);
      std::printf("[%s] %6d  %10.3f  %11.3f  %6.3f  %6.3f  %10.3f  %6.4f\n", mo.arch.c_str(), it, hit,
                  reward_sum / (lo.batch_size * lo.unroll_length), st->loss.policy, st->loss.critic,
                  st->loss.mean_entropy, st->loss.smooth);
    }
  }
  std::fflush(stdout);
  EXPECT_LT(start, 0.5);   // untrained: near chance (2 of ~10 picked)
  EXPECT_GT(hit, 0.9);     // trained: the greedy top-2 are the relevant agents
  EXPECT_EQ(L.version(), static_cast<uint64_t>(kUpdates));
}

// The bandit above, `fresh` updates of fresh unrolls with `lo`; with lo.replay_ratio > 0 the
// replay updates ReplayDue allows run after each fresh one. Returns the greedy hit rate.
double BanditRun(const std::string& arch, LearnerOptions lo, int fresh, uint64_t seed) {
  scene::SceneSpec spec = testing::SmallSpec(12);
  auto L = std::move(Learner::Create(lo, BanditModel(arch), spec).value());
  Rng rng(seed);
  std::vector<scene::Scene> eval;
  for (int i = 0; i < 200; ++i) eval.push_back(BanditScene(spec, rng));
  uint64_t seq = 0;
  double rewards = 0;
  for (int it = 0; it < fresh; ++it) {
    for (int b = 0; b < lo.batch_size; ++b) EXPECT_TRUE(L->Submit(BanditUnroll(*L, lo, seq++, rng, &rewards)).ok());
    EXPECT_TRUE(L->Update().ok());
    while (L->ReplayDue()) EXPECT_TRUE(L->ReplayUpdate().ok());
  }
  return GreedyHitRate(L->model(), L->params(), eval);
}

TEST(Replay, ReusesSamplesForMoreLearningPerFreshSample) {
  // Sample efficiency on the bandit, with the same fresh samples: a few dozen fresh updates are
  // too few for the single pass; replaying each batch (V-trace corrects the older behaviour
  // policy) learns more from them. Printed for three seeds; the mean must be clearly higher.
  LearnerOptions lo;
  lo.batch_size = 8;
  lo.learning_rate = 3e-3;
  lo.unroll_length = 4;
  LearnerOptions re = lo;
  re.replay_ratio = 3;
  re.replay_buffer_unrolls = 64;
  const int kFresh = 30;
  double single = 0, replay = 0;
  for (uint64_t seed : {11, 12, 13}) {
    const double a = BanditRun("agent_encoder", lo, kFresh, seed), b = BanditRun("agent_encoder", re, kFresh, seed);
    std::printf("[replay] seed %llu, %d fresh updates: greedy hit single pass %.3f, replay ratio 3 %.3f\n",
                static_cast<unsigned long long>(seed), kFresh, a, b);
    single += a / 3;
    replay += b / 3;
  }
  std::fflush(stdout);
  EXPECT_GT(replay, single + 0.05);
}

TEST(Replay, RunsOnlyWhenDueOnABoundedBufferOfTrainedUnrolls) {
  scene::SceneSpec spec = testing::SmallSpec(12);
  const ModelOptions mo = testing::SmallModelOptions("agent_encoder");
  LearnerOptions lo;
  lo.batch_size = 2;
  lo.learning_rate = 1e-3;
  uint64_t seed = 7;
  auto make = [&](const Learner& l) { return testing::MakeRandomUnrollFor(spec, l.model().arch_hash(), l.version(), seed++, 4, 3); };
  {  // Off (the faithful single pass): never due, and refused.
    auto l = std::move(Learner::Create(lo, mo, spec).value());
    for (int i = 0; i < 2; ++i) ASSERT_TRUE(l->Submit(make(*l)).ok());
    ASSERT_TRUE(l->Update().ok());
    EXPECT_FALSE(l->ReplayDue());
    EXPECT_TRUE(l->ReplayUpdate().status().IsUnavailable());
    EXPECT_EQ(l->stats().replay_buffered, 0u);
  }
  lo.replay_ratio = 1.5;
  lo.replay_buffer_unrolls = 3;
  auto l = std::move(Learner::Create(lo, mo, spec).value());
  EXPECT_FALSE(l->ReplayDue()) << "nothing trained yet";
  for (int i = 0; i < 4; ++i) ASSERT_TRUE(l->Submit(make(*l)).ok());
  ASSERT_TRUE(l->Update().ok());
  ASSERT_TRUE(l->Update().ok());
  EXPECT_EQ(l->stats().replay_buffered, 3u) << "the last 3 trained unrolls";
  int replays = 0;
  for (; l->ReplayDue() && replays < 10; ++replays) {
    const uint64_t v = l->version();
    auto st = l->ReplayUpdate();
    ASSERT_TRUE(st.ok()) << st.status();
    EXPECT_TRUE(st->replay);
    EXPECT_EQ(st->version, v + 1);
    EXPECT_EQ(st->samples, 2 * 4);
  }
  EXPECT_EQ(replays, 3) << "1.5 replay updates per fresh update, 2 fresh updates";
  EXPECT_EQ(l->stats().replay_updates, 3u);
  EXPECT_EQ(l->stats().updates, 5u);
  EXPECT_EQ(l->stats().replay_buffered, 3u) << "replay takes nothing out";
  // Unrolls beyond max_policy_lag leave the buffer: too few for a batch.
  LearnerOptions lagged = lo;
  lagged.max_policy_lag = 1;
  auto m = std::move(Learner::Create(lagged, mo, spec).value());
  for (int round = 0; round < 2; ++round) {  // two unrolls of v0, then two of v1
    for (int i = 0; i < 2; ++i) ASSERT_TRUE(m->Submit(make(*m)).ok());
    ASSERT_TRUE(m->Update().ok());
  }
  ASSERT_TRUE(m->ReplayUpdate().ok()) << "at v2 the v0 unroll is dropped, the two of v1 make a batch";
  EXPECT_EQ(m->stats().replay_buffered, 2u);
  EXPECT_TRUE(m->ReplayUpdate().status().IsUnavailable()) << "at v3 the v1 unrolls are 2 behind too";
  EXPECT_EQ(m->stats().replay_buffered, 0u);
  LearnerOptions bad = lo;
  bad.replay_buffer_unrolls = 1;
  EXPECT_NE(bad.Validate().ToString().find("replay_buffer_unrolls"), std::string::npos);
  bad = lo;
  bad.replay_ratio = 20;
  EXPECT_NE(bad.Validate().ToString().find("replay_ratio"), std::string::npos);
}

INSTANTIATE_TEST_SUITE_P(Archs, LearningWorks, ::testing::Values("agent_features", "agent_encoder", "full_scene"));

// Return normalisation (an extension): after an update the critic's units are the running moments
// of the v-targets (with decay 1: exactly the batch's mean and standard deviation in reward units),
// and the value head's last layer is rescaled so that V in reward units stays what it was (with a
// learning rate of 1e-12 the Adam step itself changes nothing that matters). Off, the units stay
// the identity.
TEST(ReturnNorm, TracksTheTargetsAndKeepsTheValuesInRewardUnits) {
  scene::SceneSpec spec = testing::SmallSpec(12);
  const ModelOptions mo = testing::SmallModelOptions("full_scene");
  LearnerOptions lo;
  lo.batch_size = 2;
  lo.learning_rate = 1e-12;
  lo.return_norm = true;
  lo.return_norm_decay = 1;
  auto l = std::move(Learner::Create(lo, mo, spec).value());
  std::vector<Unroll> batch;
  for (uint64_t seed : {3, 4}) {
    batch.push_back(testing::MakeRandomUnrollFor(spec, l->model().arch_hash(), 0, seed, 6));
    for (float& r : batch.back().reward) r = 40.0f + 25.0f * r;  // returns far from N(0, 1)
  }
  const std::vector<const Unroll*> ptrs{&batch[0], &batch[1]};
  std::vector<const scene::Scene*> probe;
  for (const auto& s : batch[0].scenes) probe.push_back(&s);
  auto values = [&](const nn::Params<float>& p) {
    nn::Mat<float> logits, v;
    l->model().Forward<float>(p, PackScenes<float>(spec, probe), &logits, &v, nullptr, true);
    return v;
  };
  std::vector<UnrollTargets> tg;
  l->LossAndGradient<float>(l->params(), ptrs, nullptr, nullptr, &tg);
  double s1 = 0, s2 = 0, n = 0;
  for (const auto& t : tg)
    for (double v : t.vs) s1 += v, s2 += v * v, ++n;
  const double mean = s1 / n, sd = std::sqrt(s2 / n - mean * mean);
  ASSERT_GT(sd, 5.0);
  const nn::Mat<float> before = values(l->params());
  l->TrainOn(ptrs);
  EXPECT_NEAR(l->value_norm().mean, mean, 1e-6 * std::abs(mean));  // float forward passes
  EXPECT_NEAR(l->value_norm().scale, sd, 1e-6 * sd);
  const nn::Mat<float> raw = values(l->params());
  for (int i = 0; i < before.rows(); ++i) {
    EXPECT_NEAR(l->value_norm().mean + l->value_norm().scale * raw(i, 0), before(i, 0), 1e-4 * (1 + std::abs(before(i, 0)))) << i;
    EXPECT_GT(std::abs(raw(i, 0) - before(i, 0)), 1.0) << "the raw output moved to the new units";
  }
  // Off: the identity, whatever the rewards.
  lo.return_norm = false;
  auto off = std::move(Learner::Create(lo, mo, spec).value());
  off->TrainOn(ptrs);
  EXPECT_EQ(off->value_norm().mean, 0.0);
  EXPECT_EQ(off->value_norm().scale, 1.0);
  LearnerOptions bad = lo;
  bad.return_norm_decay = 0;
  EXPECT_NE(bad.Validate().ToString().find("return_norm_decay"), std::string::npos);
}

}  // namespace
}  // namespace rdar::rl
