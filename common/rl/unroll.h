// One fixed-length unroll of the relevance policy, the DDS-free mirror of the Trajectory topic in
// idl/rdar.idl (field for field), and the validator that decides whether the learner may train on
// it. An unroll has T steps of actions and T+1 scenes; the last scene is the V-trace bootstrap
// state. Plain value; the validator is a pure function (thread-safe).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/core/status.h"
#include "common/scene/scene_spec.h"

namespace rdar::rl {

struct Unroll {
  std::string actor_id;
  uint64_t trajectory_seq = 0;
  uint64_t policy_version = 0;         // version of π^R that produced the actions
  uint64_t arch_hash = 0;              // architecture hash of that π^R
  uint64_t spec_hash = 0;              // SceneSpec::Hash() of the scenes
  uint32_t unroll_length = 0;          // T
  uint32_t k_max = 0;                  // width of one sample_idx row
  std::vector<scene::Scene> scenes;    // T + 1
  std::vector<int32_t> k;              // T: agents selected at step t (≤ present agents, ≤ k_max)
  std::vector<int32_t> sample_idx;     // T × k_max: ordered k-sample slots, -1 padded
  std::vector<float> behaviour_logp;   // T: log μ(a_t | s_t)
  std::vector<float> reward;           // T
  std::vector<uint8_t> done;           // T: 1 if the episode ended at step t (scene t+1 is a new one)
  std::vector<uint8_t> truncated;      // T: 1 if that end was a truncation (time limit, simulator
                                       //    lost), 0 for a termination (collision, off-road, route end)
  std::vector<scene::Scene> final_scenes;  // one per truncated step, in step order: the episode's
                                           // last state, whose value V-trace bootstraps from
  std::vector<uint64_t> episode_id;    // T: episode of scene t

  int T() const { return static_cast<int>(unroll_length); }
  const int32_t* sample(int t) const { return sample_idx.data() + static_cast<size_t>(t) * k_max; }
};

// Why an unroll was refused; the learner counts rejections per reason.
enum class UnrollDefect : int {
  kNone = 0,
  kSizes,        // sequence lengths disagree with T, k_max, or the SceneSpec
  kSpecHash,     // spec_hash is not this learner's SceneSpec
  kArchHash,     // arch_hash is not this learner's model
  kVersion,      // policy_version from the future, or older than the allowed lag
  kBadScene,     // a scene fails Scene::CheckAgainst (NaN, mask, ids, ...)
  kNonFinite,    // NaN/inf reward or behaviour log-probability, or log μ > 0
  kKMismatch,    // k[t] < 0, > k_max, > present agents, or ≠ the number of non-padding indices
  kBadSample,    // an index out of range, of an absent agent, or a duplicate; padding not at the end
  kBadDone,      // done/truncated not 0/1, truncated without done, final scenes ≠ truncations,
                 // or the episode id changes without a done
  kDuplicate,    // (actor_id, trajectory_seq) already accepted: a replay (Learner::Submit)
  kTooLarge,     // the serialized sample exceeds the receiver's size limit (learner service)
  kNumDefects
};

const char* UnrollDefectName(UnrollDefect d);

// What the receiver expects of an unroll.
struct UnrollExpectations {
  scene::SceneSpec spec;
  uint64_t arch_hash = 0;
  uint64_t learner_version = 0;      // unrolls with a newer policy_version are refused
  int64_t max_policy_lag = 0;        // refuse policy_version < learner_version − lag; 0 = any age
  int expected_length = 0;           // required T; 0 = any T ≥ 1
};

struct UnrollVerdict {
  UnrollDefect defect = UnrollDefect::kNone;
  Status status;                     // Ok, or the reason with field and index
  bool ok() const { return defect == UnrollDefect::kNone; }
};

UnrollVerdict ValidateUnroll(const Unroll& u, const UnrollExpectations& expect);

}  // namespace rdar::rl
