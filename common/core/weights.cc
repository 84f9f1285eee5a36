#include "common/core/weights.h"

#include <algorithm>
#include <charconv>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>

#include <fmt/format.h>

#include "common/core/bytes.h"
#include "common/core/checksum.h"
#include "common/core/files.h"

namespace rdar {

namespace {
constexpr char kMagic[8] = {'R', 'D', 'A', 'R', 'W', 'T', 'S', '1'};
constexpr char kLegacyParamMagic[8] = {'R', 'D', 'A', 'R', 'P', 'R', 'M', '1'};
constexpr uint32_t kFormat = 1;

using Cursor = bytes::Reader<std::string>;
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

Status WriteSnapshotFile(const std::string& path, const WeightSnapshotData& s, Durability durability) {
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
  return WriteFileAtomic(path, b, durability);
}

namespace {
// The older parameter file (see ReadSnapshotFile), as a version-0 snapshot.
template <typename Bad>
Result<WeightSnapshotData> ReadLegacyParams(const std::string& b, const Bad& bad) {
  if (b.size() < 8 + 4 * sizeof(uint64_t)) return bad("truncated parameter file");
  uint64_t file_sum = 0;
  std::memcpy(&file_sum, b.data() + b.size() - 8, 8);
  if (Checksum64(b.data(), b.size() - 8) != file_sum) return bad("file checksum mismatch (truncated or modified)");
  const std::string body = b.substr(0, b.size() - 8);  // the cursor must not read the file checksum
  Cursor c{body, 8};
  uint64_t name_len = 0, n = 0;
  WeightSnapshotData s;
  if (!c.Get(&name_len) || name_len > body.size() - c.pos) return bad("truncated header");
  s.model_name.resize(name_len);
  if (!c.Get(s.model_name.data(), name_len) || !c.Get(&s.arch_hash) || !c.Get(&n)) return bad("truncated header");
  if (n != (body.size() - c.pos) / sizeof(float) || (body.size() - c.pos) % sizeof(float) != 0)
    return bad(fmt::format("{} params do not fit the file size", n));
  s.params.resize(n);
  c.Get(s.params.data(), n * sizeof(float));
  s.Seal();
  return s;
}
}  // namespace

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
  if (b.size() >= 8 && std::memcmp(b.data(), kLegacyParamMagic, 8) == 0) return ReadLegacyParams(b, bad);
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

Status CheckSnapshot(const WeightSnapshotData& s, const SnapshotExpectation& e) {
  const auto who = [&] { return fmt::format("snapshot '{}' v{}", s.model_name, s.version); };
  if (!e.model_name.empty() && s.model_name != e.model_name)
    return Status::Mismatch(fmt::format("{} refused: model '{}' expected", who(), e.model_name));
  if (e.arch_hash != 0 && s.arch_hash != e.arch_hash)
    return Status::Mismatch(fmt::format("{} refused: architecture {:016x}, expected {:016x}", who(), s.arch_hash, e.arch_hash));
  if (e.num_params != 0 && s.params.size() != e.num_params)
    return Status::Mismatch(fmt::format("{} refused: {} parameters, expected {} (truncated?)", who(), s.params.size(), e.num_params));
  RDAR_RETURN_IF_ERROR(s.Verify());
  if (e.newer_than && s.version <= *e.newer_than)
    return Status::OutOfRange(fmt::format("{} refused: not newer than v{}", who(), *e.newer_than));
  if (e.at_least && s.version < *e.at_least)
    return Status::OutOfRange(fmt::format("{} refused: older than v{} in use", who(), *e.at_least));
  return Status::Ok();
}

std::string SnapshotFileName(const std::string& model, uint64_t version) { return fmt::format("{}-v{:012d}.rdarw", model, version); }

std::vector<SnapshotFile> ListSnapshotFiles(const std::string& dir, const std::string& model) {
  std::vector<SnapshotFile> out;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    const auto v = name.rfind("-v");
    if (e.path().extension() != ".rdarw" || v == std::string::npos || v == 0) continue;
    const std::string digits = name.substr(v + 2, name.size() - v - 2 - 6);  // between "-v" and ".rdarw"
    // Every uint64 version (up to 20 digits; fuzz_snapshot found a 20-digit one written and then
    // never listed, so lost on restart); a number past uint64 is not a snapshot file of ours.
    uint64_t version = 0;
    const char* end = digits.data() + digits.size();
    const auto [at, err] = std::from_chars(digits.data(), end, version);
    if (digits.empty() || err != std::errc() || at != end) continue;
    SnapshotFile f{name.substr(0, v), version, e.path().string()};
    if (model.empty() || f.model == model) out.push_back(std::move(f));
  }
  std::sort(out.begin(), out.end(), [](const SnapshotFile& a, const SnapshotFile& b) {
    return a.version != b.version ? a.version > b.version : a.path < b.path;
  });
  return out;
}

const char* SnapshotRefusalReason(const Status& refusal, size_t got_params, size_t expected_params) {
  if (expected_params > 0 && got_params != expected_params) return "size";
  if (refusal.IsCorruption()) return "checksum";
  if (refusal.IsOutOfRange()) return "version";
  if (refusal.IsMismatch()) return "arch";
  return "other";
}

}  // namespace rdar
