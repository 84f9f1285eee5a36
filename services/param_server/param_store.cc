#include "services/param_server/param_store.h"

#include <algorithm>
#include <filesystem>

#include <fmt/format.h>

#include "common/core/log.h"

namespace rdar::param_server {

namespace fs = std::filesystem;

Status ParamStoreOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("checkpoint_dir", &checkpoint_dir));
  RDAR_RETURN_IF_ERROR(s.Read("keep_checkpoints", &keep_checkpoints));
  RDAR_RETURN_IF_ERROR(s.Read("model_name", &model_name));
  RDAR_RETURN_IF_ERROR(s.Read("report_period_s", &report_period_s));
  return Status::Ok();
}

Status ParamStoreOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckNonEmpty("param_server.checkpoint_dir", checkpoint_dir));
  RDAR_RETURN_IF_ERROR(CheckRange("param_server.keep_checkpoints", keep_checkpoints, 1, 10000));
  RDAR_RETURN_IF_ERROR(CheckRange("param_server.report_period_s", report_period_s, 0.05, 60));
  return Status::Ok();
}

ParamStore::ParamStore(ParamStoreOptions options) : options_(std::move(options)), model_(options_.model_name) {}

std::string ParamStore::CheckpointPath(const std::string& model, uint64_t version) const {
  return (fs::path(options_.checkpoint_dir) / SnapshotFileName(model, version)).string();
}

Status ParamStore::Restore(std::vector<std::string>* refusals) {
  std::lock_guard<std::mutex> l(mu_);
  for (const SnapshotFile& file : ListSnapshotFiles(options_.checkpoint_dir)) {
    const std::string& path = file.path;
    auto r = ReadSnapshotFile(path);
    if (!r.ok()) {
      ++counters_.refused_files;
      const std::string why = fmt::format("refused checkpoint '{}': {}", path, r.status().ToString());
      log::Error("{}", why);
      if (refusals) refusals->push_back(why);
      continue;
    }
    SnapshotExpectation expect;
    expect.model_name = model_;
    if (Status c = CheckSnapshot(*r, expect); !c.ok()) {
      ++counters_.refused_files;
      const std::string why = fmt::format("refused checkpoint '{}': {}", path, c.ToString());
      log::Error("{}", why);
      if (refusals) refusals->push_back(why);
      continue;
    }
    model_ = r->model_name;
    arch_ = r->arch_hash;
    counters_.restored_version = r->version;
    log::Info("restored '{}' v{} ({} params) from {}", r->model_name, r->version, r->params.size(), path);
    latest_ = std::move(r).value();
    return Status::Ok();
  }
  return Status::Ok();
}

namespace {
// The model name becomes part of the checkpoint file name: letters, digits, '_', '-', '.', not
// starting with '.', at most 128 (a NUL or '/' in a submitted name made the checkpoint land
// elsewhere, lost on restart; found by fuzz_snapshot).
bool FileSafeModelName(const std::string& n) {
  if (n.empty() || n.size() > 128 || n[0] == '.') return false;
  return std::all_of(n.begin(), n.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '-' || c == '.';
  });
}
}  // namespace

Status ParamStore::Submit(const WeightSnapshotData& s) {
  std::lock_guard<std::mutex> l(mu_);
  if (!FileSafeModelName(s.model_name)) {
    ++counters_.rejected_arch;
    return Status::Mismatch(fmt::format("snapshot refused: model name of {} bytes is not [A-Za-z0-9_.-]{{1,128}}", s.model_name.size()));
  }
  // The first snapshot pins the model, architecture and size; each later one must be newer.
  SnapshotExpectation expect;
  expect.model_name = model_;
  if (latest_) {
    expect.arch_hash = arch_;
    expect.num_params = latest_->params.size();
    // The latest version again is its producer's repeat (the learner resends a version nobody
    // may have received): accepted only with the very same weights, and not stored twice.
    if (s.version == latest_->version) expect.at_least = latest_->version;
    else expect.newer_than = latest_->version;
  }
  Status v = CheckSnapshot(s, expect);
  if (v.ok() && latest_ && s.version == latest_->version) {
    if (s.checksum == latest_->checksum && s.producer == latest_->producer) {
      ++counters_.repeats;
      return Status::Ok();
    }
    v = Status::OutOfRange(fmt::format("snapshot '{}' v{} from '{}' refused: v{} is held already, with other weights or from '{}'",
                                       s.model_name, s.version, s.producer, latest_->version, latest_->producer));
  }
  if (!v.ok()) {
    const std::string reason = SnapshotRefusalReason(v, s.params.size(), expect.num_params);
    ++(reason == "size" ? counters_.rejected_size : reason == "checksum" ? counters_.rejected_checksum
                                                  : reason == "version"  ? counters_.rejected_stale
                                                                         : counters_.rejected_arch);
    return v;
  }
  Status w = WriteSnapshotFile(CheckpointPath(s.model_name, s.version), s);
  if (!w.ok()) {
    ++counters_.checkpoint_errors;
    return w;
  }
  model_ = s.model_name;
  arch_ = s.arch_hash;
  latest_ = s;
  ++counters_.accepted;
  Status p = Prune();
  if (!p.ok()) log::Warn("{}", p.ToString());
  return Status::Ok();
}

Status ParamStore::Prune() {
  const auto files = ListSnapshotFiles(options_.checkpoint_dir);
  for (size_t i = options_.keep_checkpoints; i < files.size(); ++i) {
    std::error_code ec;
    fs::remove(files[i].path, ec);
    if (ec) return Status::IoError(fmt::format("cannot remove old checkpoint '{}': {}", files[i].path, ec.message()));
  }
  return Status::Ok();
}

std::optional<WeightSnapshotData> ParamStore::Latest() const {
  std::lock_guard<std::mutex> l(mu_);
  return latest_;
}

ParamStoreCounters ParamStore::counters() const {
  std::lock_guard<std::mutex> l(mu_);
  return counters_;
}

}  // namespace rdar::param_server
