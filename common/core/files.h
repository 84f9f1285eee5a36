// Whole-file reads and atomic whole-file writes, for every file RDAR writes that must never be
// seen half-written (weights, optimizer state, checkpoint markers, datasets, models): the bytes go
// to "<path>.tmp", are flushed and fsynced, and the temp file is renamed over `path` (atomic on
// POSIX), then the folder is fsynced. Re-entrant; concurrent writers of one path must be
// serialised by the caller.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/core/status.h"

namespace rdar {

// kFsync: the file survives a machine crash once the call returns; kRenameOnly: it survives the
// writer's own crash (the rename is atomic) but skips the two fsyncs, for files rewritten often
// whose loss on power failure only costs the work since the last durable copy.
enum class Durability { kFsync, kRenameOnly };

// Creates the parent folder when missing. IoError naming the file (and "disk full?" on a short
// write); the temp file is removed on failure.
Status WriteFileAtomic(const std::string& path, const void* data, size_t bytes, Durability d = Durability::kFsync);
inline Status WriteFileAtomic(const std::string& path, const std::vector<uint8_t>& bytes, Durability d = Durability::kFsync) {
  return WriteFileAtomic(path, bytes.data(), bytes.size(), d);
}
inline Status WriteFileAtomic(const std::string& path, const std::string& bytes, Durability d = Durability::kFsync) {
  return WriteFileAtomic(path, bytes.data(), bytes.size(), d);
}

// NotFound when absent; IoError when it cannot be read (e.g. a folder).
Result<std::vector<uint8_t>> ReadFileBytes(const std::string& path);

}  // namespace rdar
