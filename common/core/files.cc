#include "common/core/files.h"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>

#include <fcntl.h>
#include <fmt/format.h>
#include <unistd.h>

namespace rdar {

namespace {
Status FsyncPath(const std::string& path, int flags) {
  int fd = ::open(path.c_str(), flags);
  if (fd < 0) return Status::IoError(fmt::format("cannot open '{}' for fsync: {}", path, std::strerror(errno)));
  int r = ::fsync(fd);
  ::close(fd);
  if (r != 0) return Status::IoError(fmt::format("fsync '{}': {}", path, std::strerror(errno)));
  return Status::Ok();
}
}  // namespace

Status WriteFileAtomic(const std::string& path, const void* data, size_t bytes, Durability d) {
  const bool sync = d == Durability::kFsync;
  const std::filesystem::path p(path);
  std::error_code ec;
  if (p.has_parent_path()) std::filesystem::create_directories(p.parent_path(), ec);
  const std::string tmp = path + ".tmp";
  {
    std::FILE* f = std::fopen(tmp.c_str(), "wb");
    if (!f) return Status::IoError(fmt::format("cannot create '{}': {}", tmp, std::strerror(errno)));
    const size_t n = std::fwrite(data, 1, bytes, f);
    const bool ok = n == bytes && std::fflush(f) == 0 && (!sync || ::fsync(fileno(f)) == 0);
    std::fclose(f);
    if (!ok) {
      std::remove(tmp.c_str());
      return Status::IoError(fmt::format("cannot write '{}' (disk full?)", tmp));
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string err = std::strerror(errno);
    std::remove(tmp.c_str());
    return Status::IoError(fmt::format("cannot rename '{}' to '{}': {}", tmp, path, err));
  }
  if (!sync) return Status::Ok();
  return FsyncPath(p.parent_path().empty() ? "." : p.parent_path().string(), O_RDONLY | O_DIRECTORY);
}

Result<std::vector<uint8_t>> ReadFileBytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) {
    if (errno == ENOENT) return Status::NotFound(fmt::format("no file '{}'", path));
    return Status::IoError(fmt::format("cannot open '{}': {}", path, std::strerror(errno)));
  }
  // A folder opens but its read throws std::ios_failure from the stream buffer: an IoError.
  try {
    std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    if (f.bad()) return Status::IoError(fmt::format("read of '{}' failed", path));
    return bytes;
  } catch (const std::exception& e) {
    return Status::IoError(fmt::format("read of '{}' failed: {}", path, e.what()));
  }
}

}  // namespace rdar
