#include "common/rdar/vtrace.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

namespace rdar::rl {
namespace {

// Naive per-step reference (IMPALA eq. 1): v_s = V(x_s) + Σ_{t≥s} (Π_{i=s}^{t−1} γ_i c_i) δ_t.
VTraceOutput Naive(const VTraceInput& in, const VTraceParams& p) {
  const int T = static_cast<int>(in.reward.size());
  VTraceOutput out;
  out.vs.resize(T);
  out.pg_advantages.resize(T);
  out.rho.resize(T);
  auto ratio = [&](int t) { return std::exp(in.target_logp[t] - in.behaviour_logp[t]); };
  auto gam = [&](int t) { return in.done[t] ? 0.0 : p.discount; };
  for (int s = 0; s < T; ++s) {
    double v = in.values[s];
    for (int t = s; t < T; ++t) {
      double prod = 1;
      for (int i = s; i < t; ++i) prod *= gam(i) * std::min(p.c_bar, ratio(i));
      const double delta = std::min(p.rho_bar, ratio(t)) * (in.reward[t] + gam(t) * in.values[t + 1] - in.values[t]);
      v += prod * delta;
    }
    out.vs[s] = v;
    out.rho[s] = std::min(p.rho_bar, ratio(s));
  }
  for (int s = 0; s < T; ++s) {
    const double vn = s + 1 < T ? out.vs[s + 1] : in.values[T];
    out.pg_advantages[s] = std::min(p.pg_rho_bar, ratio(s)) * (in.reward[s] + gam(s) * vn - in.values[s]);
  }
  return out;
}

VTraceInput RandomInput(int T, bool with_dones, bool off_policy, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> nd(0, 1);
  std::uniform_real_distribution<double> ud(0, 1);
  VTraceInput in;
  for (int t = 0; t < T; ++t) {
    in.behaviour_logp.push_back(-3 + nd(rng));
    in.target_logp.push_back(off_policy ? in.behaviour_logp.back() + 0.8 * nd(rng) : in.behaviour_logp.back());
    in.reward.push_back(nd(rng));
    in.done.push_back(with_dones && ud(rng) < 0.2);
  }
  for (int t = 0; t <= T; ++t) in.values.push_back(2 * nd(rng));
  return in;
}

void ExpectEqual(const VTraceOutput& a, const VTraceOutput& b) {
  ASSERT_EQ(a.vs.size(), b.vs.size());
  for (size_t t = 0; t < a.vs.size(); ++t) {
    EXPECT_NEAR(a.vs[t], b.vs[t], 1e-10) << t;
    EXPECT_NEAR(a.pg_advantages[t], b.pg_advantages[t], 1e-10) << t;
    EXPECT_NEAR(a.rho[t], b.rho[t], 1e-12) << t;
  }
}

TEST(VTrace, MatchesNaiveReferenceOffPolicyWithClipping) {
  for (bool dones : {false, true}) {
    for (uint64_t seed = 1; seed <= 10; ++seed) {
      auto in = RandomInput(16, dones, true, seed);
      VTraceParams p{0.95, 1.0, 0.9, 1.0};
      ExpectEqual(ComputeVTrace(in, p), Naive(in, p));
      VTraceParams loose{0.9, 2.0, 1.5, 3.0};
      ExpectEqual(ComputeVTrace(in, loose), Naive(in, loose));
    }
  }
}

TEST(VTrace, ClippingIsActive) {
  auto in = RandomInput(8, false, true, 3);
  in.target_logp[2] = in.behaviour_logp[2] + 5;   // ratio e^5
  in.target_logp[3] = in.behaviour_logp[3] + 800;  // would overflow without log-space clipping
  VTraceParams p{0.9, 1.0, 1.0, 1.0};
  auto out = ComputeVTrace(in, p);
  EXPECT_EQ(out.rho[2], 1.0);
  EXPECT_EQ(out.rho[3], 1.0);
  for (double v : out.vs) EXPECT_TRUE(std::isfinite(v));
  VTraceParams unclipped{0.9, 1e9, 1e9, 1e9};
  EXPECT_GT(std::abs(ComputeVTrace(in, unclipped).vs[2] - out.vs[2]), 1e-6);
}

// On-policy with ρ̄ = c̄ = 1, v_s is the n-step return to the unroll end (or the episode end).
TEST(VTrace, OnPolicyReducesToNStepReturns) {
  for (bool dones : {false, true}) {
    for (uint64_t seed = 1; seed <= 5; ++seed) {
      const int T = 12;
      auto in = RandomInput(T, dones, false, seed);
      VTraceParams p{0.9, 1.0, 1.0, 1.0};
      auto out = ComputeVTrace(in, p);
      for (int s = 0; s < T; ++s) {
        double g = 0, disc = 1;
        int t = s;
        bool ended = false;
        for (; t < T; ++t) {
          g += disc * in.reward[t];
          if (in.done[t]) { ended = true; break; }
          disc *= p.discount;
        }
        if (!ended) g += disc * in.values[T];
        EXPECT_NEAR(out.vs[s], g, 1e-10) << "seed " << seed << " s " << s;
      }
    }
  }
}

TEST(VTrace, EpisodeEndCutsBootstrap) {
  VTraceInput in;
  in.reward = {1, 2, 3};
  in.done = {0, 1, 0};
  in.target_logp = in.behaviour_logp = {-1, -1, -1};
  in.values = {10, 20, 30, 40};
  auto out = ComputeVTrace(in, {0.5, 1, 1, 1});
  EXPECT_NEAR(out.vs[2], 3 + 0.5 * 40, 1e-12);
  EXPECT_NEAR(out.vs[1], 2, 1e-12);  // no bootstrap across the episode end
  EXPECT_NEAR(out.vs[0], 1 + 0.5 * 2, 1e-12);
  EXPECT_NEAR(out.pg_advantages[1], 2 - 20, 1e-12);
}

}  // namespace
}  // namespace rdar::rl
