// Errors as values across module boundaries (LevelDB's Status, absl::Status): a named kind plus a
// one-line message. Status and Result<T> are plain values; distinct objects may be used from
// different threads freely, one object needs external synchronisation like any std type.
#pragma once

#include <cassert>
#include <optional>
#include <ostream>
#include <string>
#include <utility>
#include <variant>

namespace rdar {

enum class ErrorKind {
  kOk = 0,
  kInvalidArgument,  // a caller-supplied value is wrong (config key, NaN command, bad size)
  kNotFound,         // a file, key, route or peer does not exist
  kIoError,          // the OS refused a read/write
  kCorruption,       // data failed its checksum or does not parse
  kMismatch,         // architecture hash / scene spec / version does not match
  kOutOfRange,       // a numeric value is outside its documented range
  kUnavailable,      // a peer or resource is not there (yet); retry may help
  kTimeout,          // a deadline passed
  kAborted,          // an operation was stopped (shutdown, episode ended)
  kPermissionDenied, // the resource belongs to another client (a sim_worker owned by another actor)
  kInternal,         // a bug or an unexpected library failure
};

const char* ErrorKindName(ErrorKind kind);

class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(ErrorKind kind, std::string message) : kind_(kind), message_(std::move(message)) {}

  static Status Ok() { return Status(); }
  static Status InvalidArgument(std::string m) { return {ErrorKind::kInvalidArgument, std::move(m)}; }
  static Status NotFound(std::string m) { return {ErrorKind::kNotFound, std::move(m)}; }
  static Status IoError(std::string m) { return {ErrorKind::kIoError, std::move(m)}; }
  static Status Corruption(std::string m) { return {ErrorKind::kCorruption, std::move(m)}; }
  static Status Mismatch(std::string m) { return {ErrorKind::kMismatch, std::move(m)}; }
  static Status OutOfRange(std::string m) { return {ErrorKind::kOutOfRange, std::move(m)}; }
  static Status Unavailable(std::string m) { return {ErrorKind::kUnavailable, std::move(m)}; }
  static Status Timeout(std::string m) { return {ErrorKind::kTimeout, std::move(m)}; }
  static Status Aborted(std::string m) { return {ErrorKind::kAborted, std::move(m)}; }
  static Status Internal(std::string m) { return {ErrorKind::kInternal, std::move(m)}; }
  static Status PermissionDenied(std::string m) { return {ErrorKind::kPermissionDenied, std::move(m)}; }

  bool ok() const { return kind_ == ErrorKind::kOk; }
  ErrorKind kind() const { return kind_; }
  const std::string& message() const { return message_; }

  bool IsInvalidArgument() const { return kind_ == ErrorKind::kInvalidArgument; }
  bool IsNotFound() const { return kind_ == ErrorKind::kNotFound; }
  bool IsIoError() const { return kind_ == ErrorKind::kIoError; }
  bool IsCorruption() const { return kind_ == ErrorKind::kCorruption; }
  bool IsMismatch() const { return kind_ == ErrorKind::kMismatch; }
  bool IsOutOfRange() const { return kind_ == ErrorKind::kOutOfRange; }
  bool IsUnavailable() const { return kind_ == ErrorKind::kUnavailable; }
  bool IsTimeout() const { return kind_ == ErrorKind::kTimeout; }
  bool IsAborted() const { return kind_ == ErrorKind::kAborted; }
  bool IsInternal() const { return kind_ == ErrorKind::kInternal; }
  bool IsPermissionDenied() const { return kind_ == ErrorKind::kPermissionDenied; }

  // "Corruption: checkpoint 'x' checksum mismatch" or "OK".
  std::string ToString() const;
  // Returns a copy whose message is "<context>: <message>" (kind unchanged).
  Status WithContext(const std::string& context) const;

 private:
  ErrorKind kind_ = ErrorKind::kOk;
  std::string message_;
};

inline std::ostream& operator<<(std::ostream& os, const Status& s) { return os << s.ToString(); }

// A value or an error. Access value() only when ok().
template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : v_(std::move(value)) {}                      // NOLINT: implicit by design
  Result(Status status) : v_(std::move(status)) { assert(!std::get<Status>(v_).ok()); }  // NOLINT

  bool ok() const { return std::holds_alternative<T>(v_); }
  const Status& status() const {
    static const Status kOk;
    return ok() ? kOk : std::get<Status>(v_);
  }
  T& value() & { return std::get<T>(v_); }
  const T& value() const& { return std::get<T>(v_); }
  T&& value() && { return std::get<T>(std::move(v_)); }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }
  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }

 private:
  std::variant<T, Status> v_;
};

}  // namespace rdar

#define RDAR_CONCAT_INNER_(a, b) a##b
#define RDAR_CONCAT_(a, b) RDAR_CONCAT_INNER_(a, b)

// Returns the Status from the enclosing function when `expr` is not ok.
#define RDAR_RETURN_IF_ERROR(expr)               \
  do {                                           \
    ::rdar::Status rdar_status_ = (expr);        \
    if (!rdar_status_.ok()) return rdar_status_; \
  } while (0)

// `lhs = value of expr` or return its error. lhs may declare: RDAR_ASSIGN_OR_RETURN(auto x, F());
#define RDAR_ASSIGN_OR_RETURN(lhs, expr) RDAR_ASSIGN_OR_RETURN_IMPL_(RDAR_CONCAT_(rdar_res_, __LINE__), lhs, expr)
#define RDAR_ASSIGN_OR_RETURN_IMPL_(tmp, lhs, expr) \
  auto tmp = (expr);                                \
  if (!tmp.ok()) return tmp.status();               \
  lhs = std::move(tmp).value()
