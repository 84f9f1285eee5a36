#include "tests/rogue/rogue_samples.h"

#include <algorithm>
#include <limits>

namespace rdar::rogue {

std::vector<BadUnroll> MalformedUnrolls(const rl::Unroll& base, const scene::SceneSpec& spec, uint64_t seq_offset) {
  std::vector<BadUnroll> out;
  auto add = [&](const char* kind, const char* reason) -> rl::Unroll& {
    out.push_back({kind, reason, base});
    out.back().unroll.trajectory_seq = base.trajectory_seq + seq_offset + out.size();
    return out.back().unroll;
  };
  add("spec_hash", "spec_hash").spec_hash ^= 0x5a5aull;
  add("sizes", "sizes").reward.pop_back();
  add("nan_reward", "non_finite").reward[0] = std::numeric_limits<float>::quiet_NaN();
  {
    rl::Unroll& u = add("inf_feature", "bad_scene");
    for (int i = 0; i < spec.max_agents; ++i) {
      if (u.scenes[0].agent_mask[i]) {
        u.scenes[0].agent(i, spec.agent_dim())[0] = std::numeric_limits<float>::infinity();
        break;
      }
    }
    u.scenes[0].ego[0] = std::numeric_limits<float>::infinity();  // also when no agent is present
  }
  {
    // k larger than the agents present (and than k_max): the row gets indices up to the new k.
    rl::Unroll& u = add("k_too_large", "k_mismatch");
    u.k[0] = u.scenes[0].num_agents() + 1;
  }
  {
    // A slot index beyond N_max at the first step that selects an agent.
    rl::Unroll& u = add("index_out_of_range", "bad_sample");
    int t = 0;
    while (t + 1 < u.T() && u.k[t] < 1) ++t;
    if (u.k[t] < 1) u.k[t] = 1;  // (then k may exceed the agents present: refused as k_mismatch)
    u.sample_idx[static_cast<size_t>(t) * u.k_max] = spec.max_agents + 7;
  }
  out.push_back({"duplicate", "duplicate", base});
  return out;
}

std::vector<BadSnapshot> MalformedSnapshots(const WeightSnapshotData& base) {
  std::vector<BadSnapshot> out;
  // Versions far ahead (except the regression): only the named defect can be the reason.
  const uint64_t ahead = base.version + 1'000'000;
  out.push_back({"wrong_arch", "arch", base});
  out.back().snapshot.version = ahead;
  out.back().snapshot.arch_hash ^= 0x1234ull;
  out.back().snapshot.model_name += "_other";
  out.back().snapshot.Seal();
  out.push_back({"bad_checksum", "checksum", base});
  out.back().snapshot.version = ahead;
  out.back().snapshot.Seal();
  out.back().snapshot.checksum ^= 1;
  out.push_back({"version_regression", "version", base});
  out.back().snapshot.version = base.version > 0 ? base.version - 1 : 0;
  out.back().snapshot.Seal();
  out.push_back({"truncated", "size", base});
  out.back().snapshot.version = ahead;
  out.back().snapshot.params.resize(base.params.size() / 2);
  out.back().snapshot.Seal();  // a consistent checksum: only the size gives it away
  return out;
}

}  // namespace rdar::rogue
