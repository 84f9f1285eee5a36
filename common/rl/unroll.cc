#include "common/rl/unroll.h"

#include <cmath>

#include <fmt/format.h>

namespace rdar::rl {

const char* UnrollDefectName(UnrollDefect d) {
  switch (d) {
    case UnrollDefect::kNone: return "none";
    case UnrollDefect::kSizes: return "sizes";
    case UnrollDefect::kSpecHash: return "spec_hash";
    case UnrollDefect::kArchHash: return "arch_hash";
    case UnrollDefect::kVersion: return "version";
    case UnrollDefect::kBadScene: return "bad_scene";
    case UnrollDefect::kNonFinite: return "non_finite";
    case UnrollDefect::kKMismatch: return "k_mismatch";
    case UnrollDefect::kBadSample: return "bad_sample";
    case UnrollDefect::kBadDone: return "bad_done";
    case UnrollDefect::kDuplicate: return "duplicate";
    case UnrollDefect::kTooLarge: return "too_large";
    case UnrollDefect::kNumDefects: break;
  }
  return "unknown";
}

namespace {
UnrollVerdict Reject(UnrollDefect d, Status s) { return UnrollVerdict{d, std::move(s)}; }
UnrollVerdict Reject(UnrollDefect d, const std::string& msg) {
  return UnrollVerdict{d, d == UnrollDefect::kSpecHash || d == UnrollDefect::kArchHash || d == UnrollDefect::kVersion
                              ? Status::Mismatch(msg)
                              : Status::InvalidArgument(msg)};
}
}  // namespace

UnrollVerdict ValidateUnroll(const Unroll& u, const UnrollExpectations& e) {
  const std::string who = fmt::format("unroll {}#{}", u.actor_id, u.trajectory_seq);
  const int T = u.T();
  const size_t uT = u.unroll_length;
  if (T < 1) return Reject(UnrollDefect::kSizes, who + ": unroll_length is 0");
  if (e.expected_length > 0 && T != e.expected_length)
    return Reject(UnrollDefect::kSizes, fmt::format("{}: unroll_length {} but the learner expects {}", who, T, e.expected_length));
  if (u.scenes.size() != uT + 1)
    return Reject(UnrollDefect::kSizes, fmt::format("{}: {} scenes for T = {} (want T+1)", who, u.scenes.size(), T));
  auto check_len = [&](const char* f, size_t got, size_t want) -> UnrollVerdict {
    if (got != want) return Reject(UnrollDefect::kSizes, fmt::format("{}: field '{}' has {} values, want {}", who, f, got, want));
    return {};
  };
  for (auto v : {check_len("k", u.k.size(), uT), check_len("sample_idx", u.sample_idx.size(), uT * u.k_max),
                 check_len("behaviour_logp", u.behaviour_logp.size(), uT), check_len("reward", u.reward.size(), uT),
                 check_len("done", u.done.size(), uT), check_len("truncated", u.truncated.size(), uT),
                 check_len("episode_id", u.episode_id.size(), uT)}) {
    if (!v.ok()) return v;
  }
  if (u.spec_hash != e.spec.Hash())
    return Reject(UnrollDefect::kSpecHash, fmt::format("{}: spec_hash {:x} but the learner's spec is {:x}", who, u.spec_hash, e.spec.Hash()));
  if (u.arch_hash != e.arch_hash)
    return Reject(UnrollDefect::kArchHash, fmt::format("{}: arch_hash {:x} but the learner's model is {:x}", who, u.arch_hash, e.arch_hash));
  if (u.policy_version > e.learner_version)
    return Reject(UnrollDefect::kVersion, fmt::format("{}: policy_version {} is newer than the learner's {}", who, u.policy_version, e.learner_version));
  if (e.max_policy_lag > 0 && e.learner_version - u.policy_version > static_cast<uint64_t>(e.max_policy_lag))
    return Reject(UnrollDefect::kVersion, fmt::format("{}: policy_version {} lags the learner's {} by more than {}", who,
                                                      u.policy_version, e.learner_version, e.max_policy_lag));
  for (int t = 0; t <= T; ++t) {
    Status s = u.scenes[t].CheckAgainst(e.spec);
    if (!s.ok()) return Reject(UnrollDefect::kBadScene, s.WithContext(fmt::format("{}: scene {}", who, t)));
  }
  size_t truncations = 0;
  for (int t = 0; t < T; ++t) {
    if (u.truncated[t] > 1 || (u.truncated[t] && !u.done[t]))
      return Reject(UnrollDefect::kBadDone, fmt::format("{}: truncated[{}] = {} with done {}", who, t, int(u.truncated[t]), int(u.done[t])));
    truncations += u.truncated[t];
  }
  if (u.final_scenes.size() != truncations)
    return Reject(UnrollDefect::kBadDone, fmt::format("{}: {} final scenes for {} truncations", who, u.final_scenes.size(), truncations));
  for (size_t i = 0; i < u.final_scenes.size(); ++i) {
    Status s = u.final_scenes[i].CheckAgainst(e.spec);
    if (!s.ok()) return Reject(UnrollDefect::kBadScene, s.WithContext(fmt::format("{}: final scene {}", who, i)));
  }
  const int n = e.spec.max_agents;
  for (int t = 0; t < T; ++t) {
    if (!std::isfinite(u.reward[t])) return Reject(UnrollDefect::kNonFinite, fmt::format("{}: reward[{}] is not finite", who, t));
    if (!std::isfinite(u.behaviour_logp[t]) || u.behaviour_logp[t] > 1e-4f)
      return Reject(UnrollDefect::kNonFinite, fmt::format("{}: behaviour_logp[{}] = {} is not a finite log-probability", who, t, u.behaviour_logp[t]));
    if (u.done[t] > 1) return Reject(UnrollDefect::kBadDone, fmt::format("{}: done[{}] = {} is not 0/1", who, t, int(u.done[t])));
    if (t + 1 < T && !u.done[t] && u.episode_id[t + 1] != u.episode_id[t])
      return Reject(UnrollDefect::kBadDone, fmt::format("{}: episode_id changes at step {} without done", who, t + 1));
    const auto& sc = u.scenes[t];
    const int present = sc.num_agents();
    const int kt = u.k[t];
    if (kt < 0 || kt > static_cast<int>(u.k_max) || kt > present)
      return Reject(UnrollDefect::kKMismatch, fmt::format("{}: k[{}] = {} with k_max {} and {} present agents", who, t, kt, u.k_max, present));
    const int32_t* row = u.sample(t);
    std::vector<uint8_t> seen(n, 0);
    for (int j = 0; j < static_cast<int>(u.k_max); ++j) {
      const int32_t a = row[j];
      if (j >= kt) {
        if (a != -1) return Reject(UnrollDefect::kKMismatch, fmt::format("{}: sample_idx[{}][{}] = {} beyond k = {} (want -1)", who, t, j, a, kt));
        continue;
      }
      if (a < 0 || a >= n) return Reject(UnrollDefect::kBadSample, fmt::format("{}: sample_idx[{}][{}] = {} out of range", who, t, j, a));
      if (!sc.agent_mask[a]) return Reject(UnrollDefect::kBadSample, fmt::format("{}: sample_idx[{}][{}] = {} is an absent agent", who, t, j, a));
      if (seen[a]) return Reject(UnrollDefect::kBadSample, fmt::format("{}: sample_idx[{}] selects agent {} twice", who, t, a));
      seen[a] = 1;
    }
  }
  return {};
}

}  // namespace rdar::rl
