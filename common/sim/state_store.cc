#include "common/sim/state_store.h"

#include <cerrno>
#include <filesystem>

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <fmt/format.h>

namespace rdar::sim {
namespace fs = std::filesystem;

namespace {
// An exclusive flock on a file for the lifetime of the object; closing the descriptor (also by
// process death) releases it.
class FileLock final : public StateStore::Claim {
 public:
  explicit FileLock(int fd) : fd_(fd) {}
  ~FileLock() override { ::close(fd_); }
  FileLock(const FileLock&) = delete;
  FileLock& operator=(const FileLock&) = delete;

 private:
  int fd_;
};
}  // namespace

std::string DirectoryStateStore::PathOf(const std::string& name) const { return (fs::path(dir_) / name).string(); }

bool DirectoryStateStore::Exists(const std::string& name) const { return fs::exists(PathOf(name)); }

Result<std::unique_ptr<StateStore::Claim>> DirectoryStateStore::Acquire(const std::string& name) {
  const std::string path = PathOf(name) + ".lock";
  std::error_code ec;
  fs::create_directories(fs::path(path).parent_path(), ec);
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) return Status::IoError(fmt::format("state cache: cannot open lock file '{}'", path));
  auto lock = std::make_unique<FileLock>(fd);
  while (::flock(fd, LOCK_EX) != 0)
    if (errno != EINTR) return Status::IoError(fmt::format("state cache: cannot lock '{}'", path));
  return std::unique_ptr<Claim>(std::move(lock));
}

Status DirectoryStateStore::Publish(const std::string& name, const std::function<void(const std::string& tmp_path)>& write) {
  const std::string file = PathOf(name);
  std::error_code ec;
  fs::create_directories(fs::path(file).parent_path(), ec);
  const std::string tmp = fmt::format("{}.tmp-{}", file, static_cast<long>(::getpid()));
  try {
    write(tmp);
  } catch (...) {
    fs::remove(tmp, ec);
    throw;
  }
  fs::rename(tmp, file, ec);
  if (ec) {
    const std::string msg = ec.message();
    fs::remove(tmp, ec);
    return Status::IoError(fmt::format("state cache: rename '{}' → '{}': {}", tmp, file, msg));
  }
  return Status::Ok();
}

void DirectoryStateStore::Remove(const std::string& name) {
  std::error_code ec;
  fs::remove(PathOf(name), ec);
}

}  // namespace rdar::sim
