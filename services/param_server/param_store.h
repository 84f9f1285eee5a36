// The parameter server's core, without DDS: the single source of truth for one model's weights.
// Accepts submitted snapshots (checksum verified, architecture and parameter count fixed by the
// first accepted or restored snapshot, versions strictly increasing; the latest one again from its
// producer with the same weights is a repeat, accepted and not stored twice), writes each accepted one as a checkpoint
// file (atomic, checksummed, the last `keep_checkpoints` kept) and restores the newest valid
// checkpoint on start, refusing corrupted files with a clear reason and falling back to older
// ones. Thread-safe: every method takes an internal mutex.
#pragma once

#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"
#include "common/core/weights.h"

namespace rdar::param_server {

struct ParamStoreOptions {
  // Folder of checkpoint files "<model>-v<version>.rdarw"; "" = "<run_dir>/weights".
  std::string checkpoint_dir;
  // Number of newest checkpoint files kept; older ones are deleted. 1..10000.
  int keep_checkpoints = 5;
  // Only snapshots of this model are accepted; "" = the first one accepted fixes it.
  std::string model_name;
  // Seconds between Throughput/Health reports. 0.05..60.
  double report_period_s = 1.0;

  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

struct ParamStoreCounters {
  uint64_t accepted = 0;
  uint64_t repeats = 0;            // the latest version again, same weights and producer: accepted, not stored again
  uint64_t rejected_checksum = 0;
  uint64_t rejected_arch = 0;
  uint64_t rejected_stale = 0;     // version not newer than the latest
  uint64_t rejected_size = 0;      // another parameter count than the latest (truncated payload)
  uint64_t checkpoint_errors = 0;
  uint64_t refused_files = 0;      // corrupted checkpoint files met during Restore
  uint64_t restored_version = 0;   // 0 = nothing restored
};

class ParamStore {
 public:
  explicit ParamStore(ParamStoreOptions options);

  // Loads the newest valid checkpoint of the folder (none is fine). Corrupted files are refused:
  // each reason is appended to `*refusals` (if given), counted, and the next older one is tried.
  Status Restore(std::vector<std::string>* refusals = nullptr);
  // Accepts or rejects a submitted snapshot; accepted ones are checkpointed before returning (a
  // repeat of the latest is accepted as it is: counters().repeats). Errors: Corruption (checksum),
  // Mismatch (model/architecture/size), OutOfRange (version older, or the latest's with other weights),
  // IoError (checkpoint could not be written; the snapshot is then not accepted).
  Status Submit(const WeightSnapshotData& s);
  std::optional<WeightSnapshotData> Latest() const;
  ParamStoreCounters counters() const;
  const ParamStoreOptions& options() const { return options_; }
  // Path of the checkpoint file of a version.
  std::string CheckpointPath(const std::string& model, uint64_t version) const;

 private:
  Status Prune();
  ParamStoreOptions options_;
  mutable std::mutex mu_;
  std::optional<WeightSnapshotData> latest_;
  std::string model_;
  uint64_t arch_ = 0;
  ParamStoreCounters counters_;
};

}  // namespace rdar::param_server
