#include "common/rl/loss.h"

#include <cmath>

#include <gtest/gtest.h>

#include "common/rl/sampling.h"
#include "common/rl/unroll_testing.h"
#include "common/rl/vtrace.h"

namespace rdar::rl {
namespace {

struct Batch {
  std::vector<Unroll> unrolls;
  std::vector<const Unroll*> ptrs;
  std::vector<UnrollForward> fwd;
};

Batch MakeBatch(int B, int T, uint64_t seed, double p_done = 0.2) {
  Batch b;
  auto spec = testing::SmallSpec(7);
  Rng rng(seed);
  std::normal_distribution<double> nd(0, 1);
  for (int i = 0; i < B; ++i) {
    testing::RandomUnrollOptions o;
    o.T = T;
    o.p_done = p_done;
    o.p_move = 0.5;
    b.unrolls.push_back(testing::MakeRandomUnroll(spec, o, seed * 100 + i));
  }
  for (auto& u : b.unrolls) {
    b.ptrs.push_back(&u);
    UnrollForward f;
    f.logits.resize(spec.max_agents, T);
    for (int t = 0; t < T; ++t)
      for (int a = 0; a < spec.max_agents; ++a) f.logits(a, t) = 1.5 * nd(rng);
    f.values.resize(T + 1);
    for (int t = 0; t <= T; ++t) f.values[t] = nd(rng);
    f.final_values.resize(static_cast<Eigen::Index>(u.final_scenes.size()));
    for (Eigen::Index i = 0; i < f.final_values.size(); ++i) f.final_values[i] = nd(rng);
    b.fwd.push_back(std::move(f));
  }
  return b;
}

// Gradients of the loss with the V-trace targets frozen vs central finite differences of it.
void CheckGradients(const LossOptions& opt, uint64_t seed) {
  Batch b = MakeBatch(3, 6, seed);
  auto targets = ComputeTargets(b.ptrs, b.fwd, opt);
  LossGradients g;
  LossTerms L0 = ComputeRdarLossWithTargets(b.ptrs, b.fwd, targets, opt, &g);
  ASSERT_TRUE(std::isfinite(L0.total));
  const double h = 1e-6;
  double max_err = 0;
  for (size_t u = 0; u < b.fwd.size(); ++u) {
    auto& f = b.fwd[u];
    for (int t = 0; t < f.logits.cols(); ++t) {
      for (int a = 0; a < f.logits.rows(); ++a) {
        const double x = f.logits(a, t);
        f.logits(a, t) = x + h;
        const double up = ComputeRdarLossWithTargets(b.ptrs, b.fwd, targets, opt, nullptr).total;
        f.logits(a, t) = x - h;
        const double dn = ComputeRdarLossWithTargets(b.ptrs, b.fwd, targets, opt, nullptr).total;
        f.logits(a, t) = x;
        const double fd = (up - dn) / (2 * h);
        EXPECT_NEAR(g.logits[u](a, t), fd, 1e-7) << "unroll " << u << " t " << t << " agent " << a;
        max_err = std::max(max_err, std::abs(g.logits[u](a, t) - fd));
        if (!b.unrolls[u].scenes[t].agent_mask[a]) { EXPECT_EQ(g.logits[u](a, t), 0.0); }
      }
    }
    for (int t = 0; t < f.values.size(); ++t) {
      const double x = f.values[t];
      f.values[t] = x + h;
      const double up = ComputeRdarLossWithTargets(b.ptrs, b.fwd, targets, opt, nullptr).total;
      f.values[t] = x - h;
      const double dn = ComputeRdarLossWithTargets(b.ptrs, b.fwd, targets, opt, nullptr).total;
      f.values[t] = x;
      EXPECT_NEAR(g.values[u][t], (up - dn) / (2 * h), 1e-7) << "value " << t;
    }
  }
  EXPECT_LT(max_err, 1e-7);
}

TEST(RdarLoss, GradientOfEachTermMatchesFiniteDifferences) {
  LossOptions only;
  only.critic_weight = only.entropy_weight = only.smooth_weight = 0;
  CheckGradients(only, 1);  // policy only
  only.critic_weight = 1;
  CheckGradients(only, 2);  // + critic
  LossOptions ent;
  ent.critic_weight = 0;
  ent.smooth_weight = 0;
  ent.entropy_weight = 1;
  CheckGradients(ent, 3);
  LossOptions sm;
  sm.critic_weight = 0;
  sm.entropy_weight = 0;
  sm.smooth_weight = 3;
  CheckGradients(sm, 4);
}

TEST(RdarLoss, FullGradientMatchesFiniteDifferencesWithDefaultsAndOffPolicyClipping) {
  LossOptions opt;  // paper weights
  opt.rho_bar = 0.8;
  opt.c_bar = 0.7;
  CheckGradients(opt, 5);
  CheckGradients(LossOptions{}, 6);
}

// Return normalisation's units (ValueNorm): V-trace runs on mean + scale · v and its targets come
// back in the critic's units, the advantages divided by the scale; the identity is the paper's
// critic bit for bit, and a problem whose rewards and values are scaled by c has, with scale c,
// exactly the targets and advantages of the unscaled one.
TEST(RdarLoss, ValueNormGivesTheTargetsInTheCriticsUnits) {
  LossOptions opt;
  opt.rho_bar = 0.8;
  Batch b = MakeBatch(3, 7, 41);
  const auto ref = ComputeTargets(b.ptrs, b.fwd, opt);
  const auto same = ComputeTargets(b.ptrs, b.fwd, opt, ValueNorm{0, 1});
  const ValueNorm vn{2.5, 4.0};
  // The same values in reward units, stored normalised.
  std::vector<UnrollForward> nf = b.fwd;
  for (auto& f : nf) {
    f.values = (f.values.array() - vn.mean) / vn.scale;
    f.final_values = (f.final_values.array() - vn.mean) / vn.scale;
  }
  const auto norm = ComputeTargets(b.ptrs, nf, opt, vn);
  // Rewards and values × c, scale c.
  const double c = 37.0;
  std::vector<Unroll> scaled = b.unrolls;
  std::vector<const Unroll*> sp;
  for (auto& u : scaled) {
    for (float& r : u.reward) r *= static_cast<float>(c);
    sp.push_back(&u);
  }
  const auto big = ComputeTargets(sp, b.fwd, opt, ValueNorm{0, c});
  long n = 0;
  for (size_t u = 0; u < ref.size(); ++u)
    for (size_t t = 0; t < ref[u].vs.size(); ++t, ++n) {
      EXPECT_EQ(same[u].vs[t], ref[u].vs[t]);
      EXPECT_EQ(same[u].pg_advantages[t], ref[u].pg_advantages[t]);
      EXPECT_NEAR(norm[u].vs[t], (ref[u].vs[t] - vn.mean) / vn.scale, 1e-12) << u << " " << t;
      EXPECT_NEAR(norm[u].pg_advantages[t], ref[u].pg_advantages[t] / vn.scale, 1e-12);
      EXPECT_EQ(norm[u].rho[t], ref[u].rho[t]);
      // (the scaled rewards are floats: relative rounding ~6e-8)
      EXPECT_NEAR(big[u].vs[t], ref[u].vs[t], 1e-6 * (1 + std::abs(ref[u].vs[t])));
      EXPECT_NEAR(big[u].pg_advantages[t], ref[u].pg_advantages[t], 1e-6 * (1 + std::abs(ref[u].pg_advantages[t])));
    }
  EXPECT_EQ(n, 21);
}

TEST(RdarLoss, TermsAreReportedAndCombined) {
  Batch b = MakeBatch(4, 8, 9);
  LossOptions opt;
  LossTerms L = ComputeRdarLoss(b.ptrs, b.fwd, opt, nullptr);
  EXPECT_EQ(L.steps, 32);
  EXPECT_NEAR(L.total, L.policy + 0.1 * L.critic + 0.2 * L.entropy + 0.05 * L.smooth, 1e-12);
  EXPECT_GT(L.critic, 0);
  EXPECT_LT(L.entropy, 0);  // −H ≤ 0
  EXPECT_NEAR(L.mean_entropy, -L.entropy, 1e-12);
  EXPECT_GT(L.smooth, 0);
  EXPECT_GT(L.mean_rho, 0);
  EXPECT_LE(L.mean_rho, 1.0 + 1e-12);
  // The policy term is −mean[log π · Â] with Â from V-trace.
  auto targets = ComputeTargets(b.ptrs, b.fwd, opt);
  double pol = 0;
  for (size_t u = 0; u < b.ptrs.size(); ++u)
    for (int t = 0; t < 8; ++t) pol -= targets[u].target_logp[t] * targets[u].pg_advantages[t] / 32.0;
  EXPECT_NEAR(L.policy, pol, 1e-12);
}

TEST(RdarLoss, EntropyIsMinusLogNAtUniformScores) {
  Batch b = MakeBatch(1, 5, 10);
  for (auto& f : b.fwd) f.logits.setConstant(0.7);
  LossTerms L = ComputeRdarLoss(b.ptrs, b.fwd, LossOptions{}, nullptr);
  double want = 0;
  for (int t = 0; t < 5; ++t) {
    const int n = b.unrolls[0].scenes[t].num_agents();
    if (n > 0) want -= std::log(static_cast<double>(n)) / 5.0;
  }
  EXPECT_NEAR(L.entropy, want, 1e-12);
  // Uniform p is the minimiser of −H: its gradient vanishes.
  LossOptions ent;
  ent.critic_weight = ent.smooth_weight = 0;
  auto targets = ComputeTargets(b.ptrs, b.fwd, ent);
  for (auto& tg : targets) std::fill(tg.pg_advantages.begin(), tg.pg_advantages.end(), 0.0);
  LossGradients g;
  ComputeRdarLossWithTargets(b.ptrs, b.fwd, targets, ent, &g);
  EXPECT_LT(g.logits[0].cwiseAbs().maxCoeff(), 1e-12);
}

TEST(RdarLoss, AbsentAgentsDoNotMatter) {
  Batch b = MakeBatch(2, 6, 11);
  LossOptions opt;
  LossGradients g;
  LossTerms L0 = ComputeRdarLoss(b.ptrs, b.fwd, opt, &g);
  for (size_t u = 0; u < b.fwd.size(); ++u)
    for (int t = 0; t < 6; ++t)
      for (int a = 0; a < b.fwd[u].logits.rows(); ++a)
        if (!b.unrolls[u].scenes[t].agent_mask[a]) b.fwd[u].logits(a, t) = 1e3 * (a + 1);
  LossTerms L1 = ComputeRdarLoss(b.ptrs, b.fwd, opt, nullptr);
  EXPECT_DOUBLE_EQ(L0.total, L1.total);
}

TEST(RdarLoss, SmoothingMatchesAgentIdsAndStopsAtEpisodeEnds) {
  // Two steps, three slots. Agent id 5 moves from slot 0 to slot 2; id 6 stays in slot 1;
  // slot 2 at step 0 holds id 7, which leaves.
  auto spec = testing::SmallSpec(3);
  Unroll u;
  u.unroll_length = 2;
  u.k_max = 1;
  u.spec_hash = spec.Hash();
  for (int t = 0; t < 3; ++t) u.scenes.push_back(scene::Scene::Empty(spec));
  auto put = [&](int t, int slot, int id) { u.scenes[t].agent_mask[slot] = 1; u.scenes[t].agent_ids[slot] = id; };
  put(0, 0, 5); put(0, 1, 6); put(0, 2, 7);
  put(1, 1, 6); put(1, 2, 5);
  put(2, 1, 6);
  u.k = {1, 1};
  u.sample_idx = {0, 1};
  u.behaviour_logp = {-1, -1};
  u.reward = {0, 0};
  u.done = {0, 0};
  u.truncated = {0, 0};
  u.episode_id = {1, 1};
  UnrollForward f;
  f.logits.resize(3, 2);
  f.logits << 0.0, 9.0,
              1.0, 0.3,
              2.0, -0.4;
  f.values = Eigen::VectorXd::Zero(3);
  LossOptions opt;
  LossTerms L = ComputeRdarLoss({&u}, {f}, opt, nullptr);
  const uint8_t* m0 = u.scenes[0].agent_mask.data();
  const uint8_t* m1 = u.scenes[1].agent_mask.data();
  Eigen::VectorXd p0 = MaskedSoftmax(f.logits.col(0), m0), p1 = MaskedSoftmax(f.logits.col(1), m1);
  const double want = std::pow(p1[1] - p0[1], 2) + std::pow(p1[2] - p0[0], 2);
  EXPECT_EQ(L.smooth_pairs, 1);
  EXPECT_NEAR(L.smooth, want, 1e-12);
  // Across an episode end there is no pair.
  u.done[0] = 1;
  u.episode_id = {1, 2};
  L = ComputeRdarLoss({&u}, {f}, opt, nullptr);
  EXPECT_EQ(L.smooth_pairs, 0);
  EXPECT_EQ(L.smooth, 0.0);
}

}  // namespace
}  // namespace rdar::rl
