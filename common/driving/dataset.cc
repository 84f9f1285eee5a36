#include "common/driving/dataset.h"

#include <cerrno>
#include <cstring>
#include <filesystem>

#include <fmt/format.h>

#include "common/core/checksum.h"
#include "common/core/files.h"
#include "common/nn/params.h"

namespace rdar::driving {

namespace {
constexpr char kMagic[8] = {'R', 'D', 'A', 'R', 'D', 'R', 'V', '1'};
constexpr char kEnd[8] = {'R', 'D', 'A', 'R', 'D', 'E', 'N', 'D'};
constexpr uint32_t kFormat = 1;

template <typename T>
void Put(std::vector<uint8_t>* b, T v) {
  const auto* p = reinterpret_cast<const uint8_t*>(&v);
  b->insert(b->end(), p, p + sizeof(T));
}
void PutFloats(std::vector<uint8_t>* b, const float* f, size_t n) {
  const auto* p = reinterpret_cast<const uint8_t*>(f);
  b->insert(b->end(), p, p + n * sizeof(float));
}

struct Cur {
  const uint8_t* p;
  size_t n, pos = 0;
  bool Get(void* out, size_t k) {
    if (pos + k > n) return false;
    std::memcpy(out, p + pos, k);
    pos += k;
    return true;
  }
  template <typename T>
  bool Get(T* v) { return Get(v, sizeof(T)); }
};

std::vector<uint8_t> Header(const scene::SceneSpec& s) {
  std::vector<uint8_t> b(kMagic, kMagic + 8);
  Put<uint32_t>(&b, kFormat);
  Put<uint64_t>(&b, s.Hash());
  for (int v : {s.max_agents, s.max_road, s.road_points, s.route_points, s.ego_dim(), s.agent_dim(), s.road_dim()})
    Put<uint32_t>(&b, static_cast<uint32_t>(v));
  return b;
}
}  // namespace

const char* SampleSourceName(SampleSource s) {
  switch (s) {
    case SampleSource::kLog: return "log";
    case SampleSource::kPerturbed: return "perturbed";
    case SampleSource::kPolicy: return "policy";
  }
  return "?";
}

Result<std::unique_ptr<DatasetWriter>> DatasetWriter::Create(const std::string& path, const scene::SceneSpec& spec) {
  RDAR_RETURN_IF_ERROR(spec.Validate());
  const std::string tmp = path + ".tmp";
  std::error_code ec;
  const auto parent = std::filesystem::path(path).parent_path();
  if (!parent.empty()) std::filesystem::create_directories(parent, ec);
  FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) return Status::IoError(fmt::format("cannot create '{}': {}", tmp, std::strerror(errno)));
  std::unique_ptr<DatasetWriter> w(new DatasetWriter(path, spec, f));
  const auto h = Header(spec);
  if (std::fwrite(h.data(), 1, h.size(), f) != h.size()) return Status::IoError(fmt::format("writing '{}' failed", tmp));
  return w;
}

DatasetWriter::~DatasetWriter() {
  if (f_) {
    std::fclose(f_);
    std::remove((path_ + ".tmp").c_str());
  }
}

Status DatasetWriter::Append(const DrivingSample& s) {
  if (!f_) return Status::Aborted("DatasetWriter: already finished");
  const scene::SceneSpec& sp = spec_;
  const scene::Scene& sc = s.scene;
  const int N = sp.max_agents, L = sp.max_road, R = sp.route_points, ad = sp.agent_dim(), rd = sp.road_dim();
  if (sc.ego.size() != static_cast<size_t>(sp.ego_dim()) || sc.agents.size() != static_cast<size_t>(N) * ad ||
      sc.agent_mask.size() != static_cast<size_t>(N) || sc.agent_ids.size() != static_cast<size_t>(N) ||
      sc.road.size() != static_cast<size_t>(L) * rd || sc.road_mask.size() != static_cast<size_t>(L) ||
      sc.route.size() != static_cast<size_t>(R) * 2 || sc.route_mask.size() != static_cast<size_t>(R))
    return Status::InvalidArgument(fmt::format("DatasetWriter: sample {} (episode {} step {}) does not match the scene spec", records_,
                                               s.episode, s.step));
  buf_.clear();
  Put<uint8_t>(&buf_, static_cast<uint8_t>(s.source));
  Put<uint32_t>(&buf_, s.episode);
  Put<uint32_t>(&buf_, s.step);
  for (double v : {s.applied.accel, s.applied.curvature, s.expert.accel, s.expert.curvature}) Put<float>(&buf_, static_cast<float>(v));
  PutFloats(&buf_, sc.ego.data(), sc.ego.size());
  uint16_t na = 0, nr = 0;
  for (int i = 0; i < N; ++i) na += sc.agent_mask[i] != 0;
  for (int i = 0; i < L; ++i) nr += sc.road_mask[i] != 0;
  Put<uint16_t>(&buf_, na);
  for (int i = 0; i < N; ++i) {
    if (!sc.agent_mask[i]) continue;
    Put<uint16_t>(&buf_, static_cast<uint16_t>(i));
    Put<int32_t>(&buf_, sc.agent_ids[i]);
    PutFloats(&buf_, sc.agent(i, ad), ad);
  }
  Put<uint16_t>(&buf_, nr);
  for (int i = 0; i < L; ++i) {
    if (!sc.road_mask[i]) continue;
    Put<uint16_t>(&buf_, static_cast<uint16_t>(i));
    PutFloats(&buf_, sc.road.data() + static_cast<size_t>(i) * rd, rd);
  }
  buf_.insert(buf_.end(), sc.route_mask.begin(), sc.route_mask.end());
  PutFloats(&buf_, sc.route.data(), sc.route.size());
  const uint32_t len = static_cast<uint32_t>(buf_.size());
  const uint64_t sum = Checksum64(buf_.data(), buf_.size());
  if (std::fwrite(&len, 4, 1, f_) != 1 || std::fwrite(buf_.data(), 1, buf_.size(), f_) != buf_.size() || std::fwrite(&sum, 8, 1, f_) != 1)
    return Status::IoError(fmt::format("writing '{}.tmp' failed: {}", path_, std::strerror(errno)));
  sums_.push_back(sum);
  ++records_;
  return Status::Ok();
}

Status DatasetWriter::Finish() {
  if (!f_) return Status::Aborted("DatasetWriter: already finished");
  const uint64_t all = Checksum64(sums_.data(), sums_.size() * sizeof(uint64_t));
  bool ok = std::fwrite(kEnd, 1, 8, f_) == 8 && std::fwrite(&records_, 8, 1, f_) == 1 && std::fwrite(&all, 8, 1, f_) == 1;
  ok = std::fflush(f_) == 0 && ok;
  ok = std::fclose(f_) == 0 && ok;
  f_ = nullptr;
  const std::string tmp = path_ + ".tmp";
  if (!ok) {
    std::remove(tmp.c_str());
    return Status::IoError(fmt::format("finishing '{}' failed", tmp));
  }
  if (std::rename(tmp.c_str(), path_.c_str()) != 0)
    return Status::IoError(fmt::format("rename '{}' -> '{}': {}", tmp, path_, std::strerror(errno)));
  return Status::Ok();
}

Result<std::vector<DrivingSample>> ReadDataset(const std::string& path, const scene::SceneSpec& spec) {
  RDAR_ASSIGN_OR_RETURN(std::vector<uint8_t> bytes, ReadFileBytes(path));
  auto bad = [&](const std::string& what) { return Status::Corruption(fmt::format("driving data file '{}': {}", path, what)); };
  const auto h = Header(spec);
  if (bytes.size() < 8 || std::memcmp(bytes.data(), kMagic, 8) != 0) return bad("not a driving data file (bad magic)");
  if (bytes.size() < h.size()) return bad("truncated header");
  if (std::memcmp(bytes.data(), h.data(), h.size()) != 0)
    return Status::Mismatch(fmt::format("driving data file '{}': recorded with another format version or scene spec", path));
  const int N = spec.max_agents, L = spec.max_road, R = spec.route_points, ed = spec.ego_dim(), ad = spec.agent_dim(), rd = spec.road_dim();
  std::vector<DrivingSample> out;
  std::vector<uint64_t> sums;
  Cur c{bytes.data(), bytes.size(), h.size()};
  while (true) {
    const size_t left = c.n - c.pos;
    if (left >= 24 && std::memcmp(bytes.data() + c.pos, kEnd, 8) == 0) {
      uint64_t count = 0, all = 0;
      c.pos += 8;
      c.Get(&count);
      c.Get(&all);
      if (count != out.size()) return bad(fmt::format("footer says {} records, file holds {}", count, out.size()));
      if (all != Checksum64(sums.data(), sums.size() * sizeof(uint64_t))) return bad("footer checksum mismatch");
      if (c.pos != c.n) return bad(fmt::format("{} trailing bytes after the footer", c.n - c.pos));
      return out;
    }
    const size_t idx = out.size();
    uint32_t len = 0;
    if (!c.Get(&len)) return bad(fmt::format("truncated after {} records (no end marker)", idx));
    if (c.pos + len + 8 > c.n) return bad(fmt::format("truncated in record {} (no end marker)", idx));
    const uint8_t* payload = bytes.data() + c.pos;
    uint64_t sum = 0;
    std::memcpy(&sum, payload + len, 8);
    if (Checksum64(payload, len) != sum) return bad(fmt::format("record {}: checksum mismatch", idx));
    sums.push_back(sum);
    Cur r{payload, len};
    c.pos += len + 8;
    DrivingSample s;
    s.scene = scene::Scene::Empty(spec);
    uint8_t src = 0;
    float act[4];
    auto malformed = [&](const char* what) { return bad(fmt::format("record {}: {}", idx, what)); };
    if (!r.Get(&src) || src > 2 || !r.Get(&s.episode) || !r.Get(&s.step) || !r.Get(act, sizeof(act))) return malformed("bad record head");
    s.source = static_cast<SampleSource>(src);
    s.applied = {act[0], act[1]};
    s.expert = {act[2], act[3]};
    if (!r.Get(s.scene.ego.data(), ed * sizeof(float))) return malformed("short ego block");
    uint16_t na = 0, nr = 0;
    if (!r.Get(&na) || na > N) return malformed("bad agent count");
    for (int k = 0; k < na; ++k) {
      uint16_t slot = 0;
      int32_t id = 0;
      if (!r.Get(&slot) || slot >= N || !r.Get(&id) || id < 0 || s.scene.agent_mask[slot]) return malformed("bad agent slot or id");
      if (!r.Get(s.scene.agent(slot, ad), ad * sizeof(float))) return malformed("short agent block");
      s.scene.agent_mask[slot] = 1;
      s.scene.agent_ids[slot] = id;
    }
    if (!r.Get(&nr) || nr > L) return malformed("bad road count");
    for (int k = 0; k < nr; ++k) {
      uint16_t row = 0;
      if (!r.Get(&row) || row >= L || s.scene.road_mask[row]) return malformed("bad road row");
      if (!r.Get(s.scene.road.data() + static_cast<size_t>(row) * rd, rd * sizeof(float))) return malformed("short road block");
      s.scene.road_mask[row] = 1;
    }
    if (!r.Get(s.scene.route_mask.data(), R) || !r.Get(s.scene.route.data(), 2 * R * sizeof(float))) return malformed("short route block");
    if (r.pos != r.n) return malformed("payload longer than its content");
    if (Status st = s.scene.CheckAgainst(spec); !st.ok()) return malformed(st.message().c_str());
    out.push_back(std::move(s));
  }
}

}  // namespace rdar::driving
