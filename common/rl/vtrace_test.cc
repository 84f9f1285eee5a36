#include "common/rl/vtrace.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

namespace rdar::rl {
namespace {

// Naive per-step reference (IMPALA eq. 1): v_s = V(x_s) + Σ_{t≥s} (Π_{i=s}^{t−1} γ_i c_i) δ_t, with
// δ_t bootstrapping from V(s_{t+1}), from nothing at a termination, from V(final_t) at a truncation.
VTraceOutput Naive(const VTraceInput& in, const VTraceParams& p) {
  const int T = static_cast<int>(in.reward.size());
  VTraceOutput out;
  out.vs.resize(T);
  out.pg_advantages.resize(T);
  out.rho.resize(T);
  auto ratio = [&](int t) { return std::exp(in.target_logp[t] - in.behaviour_logp[t]); };
  auto gam = [&](int t) { return in.done[t] ? 0.0 : p.discount; };
  auto trunc = [&](int t) { return !in.truncated.empty() && in.truncated[t]; };
  auto next_value = [&](int t) { return trunc(t) ? p.discount * in.final_values[t] : gam(t) * in.values[t + 1]; };
  for (int s = 0; s < T; ++s) {
    double v = in.values[s];
    for (int t = s; t < T; ++t) {
      double prod = 1;
      for (int i = s; i < t; ++i) prod *= gam(i) * std::min(p.c_bar, ratio(i));
      const double delta = std::min(p.rho_bar, ratio(t)) * (in.reward[t] + next_value(t) - in.values[t]);
      v += prod * delta;
    }
    out.vs[s] = v;
    out.rho[s] = std::min(p.rho_bar, ratio(s));
  }
  for (int s = 0; s < T; ++s) {
    const double vn = s + 1 < T ? out.vs[s + 1] : in.values[T];
    const double b = in.done[s] ? next_value(s) : p.discount * vn;
    out.pg_advantages[s] = std::min(p.pg_rho_bar, ratio(s)) * (in.reward[s] + b - in.values[s]);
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

// Ends of both kinds: each done is a termination or (half the time) a truncation with the value of
// its own last state.
VTraceInput WithTruncations(VTraceInput in, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> nd(0, 1);
  const int T = static_cast<int>(in.reward.size());
  in.truncated.assign(T, 0);
  in.final_values.assign(T, 0.0);
  for (int t = 0; t < T; ++t) {
    if (in.done[t] && (rng() & 1)) in.truncated[t] = 1;
    in.final_values[t] = 3 * nd(rng);
  }
  return in;
}

TEST(VTrace, MatchesNaiveReferenceWithTerminationsAndTruncations) {
  int truncations = 0;
  for (uint64_t seed = 1; seed <= 20; ++seed) {
    auto in = WithTruncations(RandomInput(16, true, true, seed), seed * 7);
    for (auto x : in.truncated) truncations += x;
    for (VTraceParams p : {VTraceParams{0.95, 1.0, 0.9, 1.0}, VTraceParams{0.9, 2.0, 1.5, 3.0}}) {
      ExpectEqual(ComputeVTrace(in, p), Naive(in, p));
    }
  }
  EXPECT_GT(truncations, 10);
}

// A truncation at step t gives the steps before it exactly the targets of an unroll that stops at
// t + 1 and bootstraps from the final state's value; a termination gives those of a zero bootstrap.
// (Before truncation was told apart, a time limit bootstrapped from 0 like a crash.)
TEST(VTrace, TruncationBootstrapsFromTheFinalStateAndTerminationFromZero) {
  const VTraceParams p{0.97, 1.0, 1.0, 1.0};
  for (uint64_t seed = 1; seed <= 5; ++seed) {
    VTraceInput in = RandomInput(12, false, true, seed);
    const int cut = 7;  // the episode ends with the transition 7 → 8; a new one starts at scene 8
    in.done[cut] = 1;
    for (bool truncate : {true, false}) {
      VTraceInput x = in;
      x.truncated.assign(12, 0);
      x.final_values.assign(12, 0.0);
      x.truncated[cut] = truncate;
      x.final_values[cut] = 4.5;
      VTraceInput head;  // the first episode alone, ending at the cut
      head.target_logp.assign(in.target_logp.begin(), in.target_logp.begin() + cut + 1);
      head.behaviour_logp.assign(in.behaviour_logp.begin(), in.behaviour_logp.begin() + cut + 1);
      head.reward.assign(in.reward.begin(), in.reward.begin() + cut + 1);
      head.done.assign(cut + 1, 0);
      head.values.assign(in.values.begin(), in.values.begin() + cut + 1);
      head.values.push_back(truncate ? 4.5 : 0.0);
      const auto full = ComputeVTrace(x, p), ref = ComputeVTrace(head, p);
      for (int t = 0; t <= cut; ++t) {
        EXPECT_NEAR(full.vs[t], ref.vs[t], 1e-12) << t << (truncate ? " truncated" : " terminated");
        EXPECT_NEAR(full.pg_advantages[t], ref.pg_advantages[t], 1e-12) << t;
      }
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
