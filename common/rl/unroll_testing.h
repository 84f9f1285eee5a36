// Test helper (tests only): builds random but well-formed unrolls — agents appearing, leaving and
// occasionally changing slot, episode ends inside the unroll, k-samples drawn by Gumbel top-k from
// random behaviour scores; about half the episode ends are truncations with a final scene. Pure
// functions of the seed; thread-safe.
#pragma once

#include <algorithm>
#include <random>
#include <vector>

#include "common/rl/model.h"
#include "common/rl/sampling.h"
#include "common/rl/unroll.h"

namespace rdar::rl::testing {

// The small scorer the tests train and drive (16 wide, 2 heads).
inline ModelOptions SmallModelOptions(const std::string& arch) {
  ModelOptions mo;
  mo.arch = arch;
  mo.d_model = 16;
  mo.heads = 2;
  mo.mlp_hidden = 16;
  mo.head_hidden = 16;
  return mo;
}

inline scene::SceneSpec SmallSpec(int max_agents = 8) {
  scene::SceneSpec s;
  s.max_agents = max_agents;
  s.max_road = 4;
  s.road_points = 2;
  s.route_points = 3;
  return s;
}

struct RandomUnrollOptions {
  int T = 6;
  int k_max = 4;
  double p_done = 0.2;        // per step
  double p_leave = 0.15;      // per agent and step
  double p_join = 0.3;        // per empty slot and step
  double p_move = 0.1;        // per step: one agent changes slot (same id)
  double p_truncate = 0.5;    // per episode end: a truncation (with a final scene), else a termination
  uint64_t policy_version = 0;
  uint64_t arch_hash = 0;
};

inline Unroll MakeRandomUnroll(const scene::SceneSpec& spec, const RandomUnrollOptions& o, uint64_t seed) {
  Rng rng(seed);
  Rng trunc_rng(seed ^ 0x7275636e617465ull);  // own stream: the rest of the unroll does not depend on it
  std::uniform_real_distribution<double> ud(0, 1);
  std::normal_distribution<double> nd(0, 1);
  const int n = spec.max_agents, ad = spec.agent_dim();
  Unroll u;
  u.actor_id = "test";
  u.trajectory_seq = seed;
  u.policy_version = o.policy_version;
  u.arch_hash = o.arch_hash;
  u.spec_hash = spec.Hash();
  u.unroll_length = o.T;
  u.k_max = o.k_max;
  std::vector<int32_t> ids(n, -1);
  int32_t next_id = 0;
  uint64_t episode = seed * 1000;
  int k_episode = SampleK(1, o.k_max, rng);
  auto new_episode = [&]() {
    std::fill(ids.begin(), ids.end(), -1);
    for (int i = 0; i < n; ++i) if (ud(rng) < 0.6) ids[i] = next_id++;
    k_episode = SampleK(1, o.k_max, rng);
  };
  new_episode();
  for (int t = 0; t <= o.T; ++t) {
    if (t > 0) {
      if (u.done[t - 1]) {
        ++episode;
        new_episode();
      } else {
        for (int i = 0; i < n; ++i) {
          if (ids[i] >= 0 && ud(rng) < o.p_leave) ids[i] = -1;
          else if (ids[i] < 0 && ud(rng) < o.p_join) ids[i] = next_id++;
        }
        if (ud(rng) < o.p_move) {
          int from = static_cast<int>(ud(rng) * n), to = static_cast<int>(ud(rng) * n);
          if (ids[from] >= 0 && ids[to] < 0) std::swap(ids[from], ids[to]);
        }
      }
    }
    scene::Scene s = scene::Scene::Empty(spec);
    for (int i = 0; i < n; ++i) {
      if (ids[i] < 0) continue;
      s.agent_mask[i] = 1;
      s.agent_ids[i] = ids[i];
      for (int f = 0; f < ad; ++f) s.agent(i, ad)[f] = static_cast<float>(nd(rng));
    }
    for (auto& x : s.ego) x = static_cast<float>(nd(rng));
    for (int r = 0; r < spec.max_road; ++r) {
      s.road_mask[r] = ud(rng) < 0.7;
      if (!s.road_mask[r]) continue;
      for (int f = 0; f < spec.road_dim(); ++f) s.road[r * spec.road_dim() + f] = static_cast<float>(nd(rng));
    }
    for (int r = 0; r < spec.route_points; ++r) {
      s.route_mask[r] = 1;
      s.route[2 * r] = static_cast<float>(nd(rng));
      s.route[2 * r + 1] = static_cast<float>(nd(rng));
    }
    u.scenes.push_back(std::move(s));
    if (t == o.T) break;
    const auto& sc = u.scenes.back();
    Eigen::VectorXd behaviour(n);
    for (int i = 0; i < n; ++i) behaviour[i] = nd(rng);
    auto a = GumbelTopK(behaviour, sc.agent_mask.data(), k_episode, rng);
    u.k.push_back(static_cast<int32_t>(a.size()));
    for (int j = 0; j < o.k_max; ++j) u.sample_idx.push_back(j < static_cast<int>(a.size()) ? a[j] : -1);
    u.behaviour_logp.push_back(static_cast<float>(
        KSampleLogProb(behaviour, sc.agent_mask.data(), a.data(), static_cast<int>(a.size()))));
    u.reward.push_back(static_cast<float>(nd(rng)));
    u.done.push_back(ud(rng) < o.p_done);
    u.truncated.push_back(u.done.back() && ud(trunc_rng) < o.p_truncate);
    if (u.truncated.back()) {
      scene::Scene last = sc;  // the episode's last state: this one, moved on a little
      for (auto& x : last.ego) x += static_cast<float>(0.3 * nd(trunc_rng));
      u.final_scenes.push_back(std::move(last));
    }
    u.episode_id.push_back(episode);
  }
  return u;
}

// A random unroll that a learner of `arch_hash` at `policy_version` accepts (the other options at
// their defaults).
inline Unroll MakeRandomUnrollFor(const scene::SceneSpec& spec, uint64_t arch_hash, uint64_t policy_version, uint64_t seed,
                                  int T, int k_max = RandomUnrollOptions{}.k_max) {
  RandomUnrollOptions o;
  o.T = T;
  o.k_max = k_max;
  o.arch_hash = arch_hash;
  o.policy_version = policy_version;
  return MakeRandomUnroll(spec, o, seed);
}

}  // namespace rdar::rl::testing
