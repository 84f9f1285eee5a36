// A weight snapshot as a plain value (no DDS): model name, architecture hash, version, flat
// float parameters and their checksum; and its checkpoint file format, written atomically
// (temp file, fsync, rename) with a whole-file checksum so that a torn or edited file is refused.
// Functions are reentrant; concurrent writers of the same path must be serialised by the caller.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/core/status.h"

namespace rdar {

struct WeightSnapshotData {
  std::string model_name;
  uint64_t arch_hash = 0;
  uint64_t version = 0;
  std::vector<float> params;
  uint64_t checksum = 0;         // Checksum64 of params' bytes
  int64_t created_unix_ns = 0;
  std::string producer;

  // Sets checksum from params.
  void Seal();
  // Corruption if checksum does not match params.
  Status Verify() const;
};

// Named reason of a refused snapshot, for refusal counters ("refused_<reason>"): "size" when it
// holds another number of parameters than `expected_params` (a truncated payload), else "checksum"
// (Corruption), "version" (OutOfRange: older than the one in use or served), "arch" (Mismatch:
// another model name or architecture), "other".
const char* SnapshotRefusalReason(const Status& refusal, size_t got_params, size_t expected_params);

// File layout (little-endian): "RDARWTS1", u32 format 1, u32 len + model_name, u64 arch_hash,
// u64 version, i64 created_unix_ns, u32 len + producer, u64 n_params, u64 params checksum,
// n_params × f32, u64 Checksum64 of every preceding byte.
Status WriteSnapshotFile(const std::string& path, const WeightSnapshotData& s);
Result<WeightSnapshotData> ReadSnapshotFile(const std::string& path);

}  // namespace rdar
