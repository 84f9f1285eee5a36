// Malformed samples a hostile participant sends (tests only): each kind is a copy of a well-formed
// base with one defect, named, with the refusal reason the receiver must count it under (the
// learner's UnrollDefectName, the snapshot refusal reasons of common/core/weights.h). Used by the
// rogue participant tool (rdar_rogue) and by the learner-core test that feeds the same genuine
// stream with and without them. Pure functions; thread-safe.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/core/weights.h"
#include "common/rl/unroll.h"
#include "common/scene/scene_spec.h"

namespace rdar::rogue {

struct BadUnroll {
  std::string kind;     // "spec_hash", "sizes", "nan_reward", "inf_feature", "k_too_large", "index_out_of_range", "duplicate"
  std::string reason;   // UnrollDefectName the learner must count it under
  rl::Unroll unroll;
};

// The malformed variants of `base` (a well-formed unroll the receiver would accept). Every
// variant but "duplicate" gets trajectory_seq = base.trajectory_seq + seq_offset (a number no
// genuine actor uses, so an acceptance would show); "duplicate" is `base` unchanged (a replay).
std::vector<BadUnroll> MalformedUnrolls(const rl::Unroll& base, const scene::SceneSpec& spec, uint64_t seq_offset);

struct BadSnapshot {
  std::string kind;     // "wrong_arch", "bad_checksum", "version_regression", "truncated"
  std::string reason;   // "arch", "checksum", "version", "size"
  WeightSnapshotData snapshot;
};

// The malformed variants of `base` (a snapshot the receivers accepted, version ≥ 1).
std::vector<BadSnapshot> MalformedSnapshots(const WeightSnapshotData& base);

}  // namespace rdar::rogue
