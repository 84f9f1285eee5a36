// A weight snapshot as a plain value (no DDS): model name, architecture hash, version, flat
// float parameters and their checksum — the one in-memory shape of weights outside a model; the
// one check every receiver applies before it uses one (CheckSnapshot: architecture, size,
// checksum, version); and the one weight file format (RDARWTS1), written atomically with a
// whole-file checksum so that a torn or edited file is refused. Files of the older parameter
// format (RDARPRM1) are still read.
// Functions are reentrant; concurrent writers of the same path must be serialised by the caller.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "common/core/files.h"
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

// What a receiver expects of a snapshot. A field left at its zero value is not checked (a
// receiver that holds nothing yet pins it from the first snapshot it accepts).
struct SnapshotExpectation {
  std::string model_name;        // "" = any
  uint64_t arch_hash = 0;        // 0 = any
  size_t num_params = 0;         // 0 = any
  std::optional<uint64_t> newer_than;  // the version must be greater (a store never goes back or repeats)
  std::optional<uint64_t> at_least;    // the version must not be smaller (a user may re-apply the one in use)
};

// The accept path of every receiver (actor, evaluator, parameter server, learner restore,
// rdar_eval), in this order: Mismatch when the model name or architecture differs or the number
// of parameters is not the expected one (a truncated payload), Corruption when the checksum does
// not match the parameters, OutOfRange when the version breaks the version rule. The message
// names the snapshot and both sides.
Status CheckSnapshot(const WeightSnapshotData& s, const SnapshotExpectation& expect);

// Named reason of a refused snapshot, for refusal counters ("refused_<reason>"): "size" when it
// holds another number of parameters than `expected_params` (a truncated payload), else "checksum"
// (Corruption), "version" (OutOfRange: older than the one in use or served), "arch" (Mismatch:
// another model name or architecture), "other".
const char* SnapshotRefusalReason(const Status& refusal, size_t got_params, size_t expected_params);

// File layout (little-endian): "RDARWTS1", u32 format 1, u32 len + model_name, u64 arch_hash,
// u64 version, i64 created_unix_ns, u32 len + producer, u64 n_params, u64 params checksum,
// n_params × f32, u64 Checksum64 of every preceding byte.
Status WriteSnapshotFile(const std::string& path, const WeightSnapshotData& s, Durability durability = Durability::kFsync);
// Reads an RDARWTS1 file, or a parameter file of the older format ("RDARPRM1": u64 len + model
// name, u64 arch hash, u64 count, count × f32, u64 Checksum64 of every preceding byte; read as
// version 0). NotFound / IoError / Corruption (bad magic, truncated, either checksum).
Result<WeightSnapshotData> ReadSnapshotFile(const std::string& path);

// A snapshot file in a folder of them (the parameter server's checkpoints, a run's weights):
// "<model>-v<version, 12 digits>.rdarw".
struct SnapshotFile {
  std::string model;
  uint64_t version = 0;
  std::string path;
};
std::string SnapshotFileName(const std::string& model, uint64_t version);
// The snapshot files of `dir` (only those of `model` when it is not empty), newest version
// first. Names that do not parse are skipped; a missing folder has none. Contents are not read.
std::vector<SnapshotFile> ListSnapshotFiles(const std::string& dir, const std::string& model = "");

}  // namespace rdar
