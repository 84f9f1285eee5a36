#include "common/core/status.h"

namespace rdar {

const char* ErrorKindName(ErrorKind kind) {
  switch (kind) {
    case ErrorKind::kOk: return "OK";
    case ErrorKind::kInvalidArgument: return "InvalidArgument";
    case ErrorKind::kNotFound: return "NotFound";
    case ErrorKind::kIoError: return "IoError";
    case ErrorKind::kCorruption: return "Corruption";
    case ErrorKind::kMismatch: return "Mismatch";
    case ErrorKind::kOutOfRange: return "OutOfRange";
    case ErrorKind::kUnavailable: return "Unavailable";
    case ErrorKind::kTimeout: return "Timeout";
    case ErrorKind::kAborted: return "Aborted";
    case ErrorKind::kInternal: return "Internal";
    case ErrorKind::kPermissionDenied: return "PermissionDenied";
  }
  return "Unknown";
}

std::string Status::ToString() const {
  if (ok()) return "OK";
  return std::string(ErrorKindName(kind_)) + ": " + message_;
}

Status Status::WithContext(const std::string& context) const {
  if (ok()) return *this;
  return Status(kind_, context + ": " + message_);
}

}  // namespace rdar
