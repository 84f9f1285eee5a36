#include "common/core/weights.h"

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>

#include <fcntl.h>
#include <fmt/format.h>
#include <unistd.h>

#include "common/core/bytes.h"
#include "common/core/checksum.h"

namespace rdar {

namespace {
constexpr char kMagic[8] = {'R', 'D', 'A', 'R', 'W', 'T', 'S', '1'};
constexpr uint32_t kFormat = 1;

using Cursor = bytes::Reader<std::string>;

Status FsyncPath(const std::string& path, int flags) {
  int fd = ::open(path.c_str(), flags);
  if (fd < 0) return Status::IoError(fmt::format("cannot open '{}' for fsync: {}", path, std::strerror(errno)));
  int r = ::fsync(fd);
  ::close(fd);
  if (r != 0) return Status::IoError(fmt::format("fsync '{}': {}", path, std::strerror(errno)));
  return Status::Ok();
}
}  // namespace

void WeightSnapshotData::Seal() { checksum = ChecksumFloats(params); }

Status WeightSnapshotData::Verify() const {
  const uint64_t sum = ChecksumFloats(params);
  if (sum != checksum) {
    return Status::Corruption(fmt::format("snapshot '{}' v{}: params checksum {:016x} != recorded {:016x}", model_name,
                                          version, sum, checksum));
  }
  return Status::Ok();
}

Status WriteSnapshotFile(const std::string& path, const WeightSnapshotData& s) {
  std::string b;
  b.reserve(s.params.size() * 4 + 256);
  b.append(kMagic, 8);
  bytes::Put<uint32_t>(&b, kFormat);
  bytes::PutStr(&b, s.model_name);
  bytes::Put<uint64_t>(&b, s.arch_hash);
  bytes::Put<uint64_t>(&b, s.version);
  bytes::Put<int64_t>(&b, s.created_unix_ns);
  bytes::PutStr(&b, s.producer);
  bytes::Put<uint64_t>(&b, s.params.size());
  bytes::Put<uint64_t>(&b, s.checksum);
  b.append(reinterpret_cast<const char*>(s.params.data()), s.params.size() * sizeof(float));
  bytes::Put<uint64_t>(&b, Checksum64(b.data(), b.size()));

  const std::filesystem::path p(path);
  std::error_code ec;
  std::filesystem::create_directories(p.parent_path(), ec);
  const std::string tmp = path + ".tmp";
  {
    std::FILE* f = std::fopen(tmp.c_str(), "wb");
    if (!f) return Status::IoError(fmt::format("cannot create '{}': {}", tmp, std::strerror(errno)));
    const size_t n = std::fwrite(b.data(), 1, b.size(), f);
    const bool ok = n == b.size() && std::fflush(f) == 0 && ::fsync(fileno(f)) == 0;
    std::fclose(f);
    if (!ok) {
      std::remove(tmp.c_str());
      return Status::IoError(fmt::format("cannot write '{}' (disk full?)", tmp));
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    return Status::IoError(fmt::format("cannot rename '{}' to '{}': {}", tmp, path, std::strerror(errno)));
  }
  return FsyncPath(p.parent_path().empty() ? "." : p.parent_path().string(), O_RDONLY | O_DIRECTORY);
}

Result<WeightSnapshotData> ReadSnapshotFile(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return Status::NotFound(fmt::format("checkpoint '{}' cannot be opened", path));
  std::string b;
  try {  // reading a directory throws std::ios_failure from the stream buffer
    b.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
  } catch (const std::exception& e) {
    return Status::IoError(fmt::format("checkpoint '{}' cannot be read: {}", path, e.what()));
  }
  auto bad = [&path](const std::string& why) { return Status::Corruption(fmt::format("checkpoint '{}': {}", path, why)); };
  if (b.size() < 8 + 4 + 8 || std::memcmp(b.data(), kMagic, 8) != 0) return bad("not an RDAR weight file (bad magic)");
  uint64_t file_sum = 0;
  std::memcpy(&file_sum, b.data() + b.size() - 8, 8);
  if (Checksum64(b.data(), b.size() - 8) != file_sum) return bad("file checksum mismatch (truncated or modified)");
  Cursor c{b, 8};
  uint32_t format = 0;
  WeightSnapshotData s;
  uint64_t n = 0;
  if (!c.Get(&format) || format != kFormat) return bad(fmt::format("unsupported format {}", format));
  if (!c.GetStr(&s.model_name) || !c.Get(&s.arch_hash) || !c.Get(&s.version) || !c.Get(&s.created_unix_ns) ||
      !c.GetStr(&s.producer) || !c.Get(&n) || !c.Get(&s.checksum)) {
    return bad("truncated header");
  }
  // Compared as a count (n * 4 can wrap around for a crafted n and "fit").
  if (b.size() < c.pos + 8 || n != (b.size() - c.pos - 8) / sizeof(float) || (b.size() - c.pos - 8) % sizeof(float) != 0)
    return bad(fmt::format("{} params do not fit the file size", n));
  s.params.resize(n);
  c.Get(s.params.data(), n * sizeof(float));
  Status v = s.Verify();
  if (!v.ok()) return v.WithContext(path);
  return s;
}

const char* SnapshotRefusalReason(const Status& refusal, size_t got_params, size_t expected_params) {
  if (expected_params > 0 && got_params != expected_params) return "size";
  if (refusal.IsCorruption()) return "checksum";
  if (refusal.IsOutOfRange()) return "version";
  if (refusal.IsMismatch()) return "arch";
  return "other";
}

}  // namespace rdar
