#include "common/rl/learner.h"

#include <charconv>

#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>

#include <fmt/format.h>

#include "common/core/checksum.h"

#include <algorithm>
#include <cmath>

#include "common/core/files.h"
#include "common/core/log.h"

namespace rdar::rl {

namespace {
nn::AdamOptions AdamFrom(const LearnerOptions& o) {
  nn::AdamOptions a;
  a.lr = o.learning_rate;
  a.beta1 = o.adam_beta1;
  a.beta2 = o.adam_beta2;
  a.eps = o.adam_eps;
  a.clip_grad_norm = o.max_grad_norm;
  return a;
}
}  // namespace

Learner::Learner(const LearnerOptions& o, std::shared_ptr<const RdarModel> model)
    : options_(o),
      model_(std::move(model)),
      params_(model_->InitParams()),
      adam_(AdamFrom(o), model_->layout()),
      pool_(std::make_unique<nn::ThreadPool>(o.threads)) {}

Result<std::unique_ptr<Learner>> Learner::Create(const LearnerOptions& options, const ModelOptions& model_options,
                                                 const scene::SceneSpec& spec) {
  RDAR_RETURN_IF_ERROR(options.Validate());
  RDAR_ASSIGN_OR_RETURN(std::shared_ptr<const RdarModel> model, RdarModel::Create(model_options, spec));
  // A process that trains keeps its large per-update temporaries in the heap (no page faults on
  // every update's activations; see nn::TuneAllocatorForLargeTensors).
  nn::TuneAllocatorForLargeTensors();
  return std::unique_ptr<Learner>(new Learner(options, std::move(model)));
}

UnrollVerdict Learner::Submit(Unroll u) {
  UnrollExpectations e;
  e.spec = model_->spec();
  e.arch_hash = model_->arch_hash();
  e.learner_version = version_;
  e.max_policy_lag = options_.max_policy_lag;
  e.expected_length = options_.unroll_length;
  UnrollVerdict v = ValidateUnroll(u, e);
  if (v.ok()) {
    auto& seen = accepted_seqs_[u.actor_id];
    if (seen.count(u.trajectory_seq)) {
      v = UnrollVerdict{UnrollDefect::kDuplicate,
                        Status::Aborted(fmt::format("unroll {}#{}: sequence number already accepted (a replay)",
                                                          u.actor_id, u.trajectory_seq))};
    } else {
      seen.insert(u.trajectory_seq);
      if (seen.size() > kSeqWindow) seen.erase(seen.begin());
      if (accepted_seqs_.size() > kMaxActors) {
        // Forget the actor id that is not this one with the fewest remembered numbers.
        auto victim = accepted_seqs_.end();
        for (auto it = accepted_seqs_.begin(); it != accepted_seqs_.end(); ++it) {
          if (it->first != u.actor_id && (victim == accepted_seqs_.end() || it->second.size() < victim->second.size())) victim = it;
        }
        if (victim != accepted_seqs_.end()) accepted_seqs_.erase(victim);
      }
    }
  }
  if (!v.ok()) {
    ++stats_.rejected;
    ++stats_.rejected_by[static_cast<size_t>(v.defect)];
    log::Debug("learner: refused {}", v.status.ToString());
    return v;
  }
  ++stats_.accepted;
  queue_.push_back(std::move(u));
  return v;
}

void Learner::CountRefusal(UnrollDefect d) {
  ++stats_.rejected;
  ++stats_.rejected_by[static_cast<size_t>(d)];
}

Result<UpdateStats> Learner::Update() {
  std::vector<Unroll> batch;
  while (static_cast<int>(batch.size()) < options_.batch_size && !queue_.empty()) {
    Unroll u = std::move(queue_.front());
    queue_.pop_front();
    // The version may have moved on while it waited: re-check the lag limit.
    if (options_.max_policy_lag > 0 && version_ - u.policy_version > static_cast<uint64_t>(options_.max_policy_lag)) {
      ++stats_.rejected;
      ++stats_.rejected_by[static_cast<size_t>(UnrollDefect::kVersion)];
      continue;
    }
    batch.push_back(std::move(u));
  }
  if (static_cast<int>(batch.size()) < options_.batch_size) {
    for (auto it = batch.rbegin(); it != batch.rend(); ++it) queue_.push_front(std::move(*it));
    return Status::Unavailable("learner: fewer queued unrolls than one batch");
  }
  std::vector<const Unroll*> ptrs;
  for (const auto& u : batch) ptrs.push_back(&u);
  UpdateStats st = TrainOn(ptrs);
  ++fresh_updates_;
  if (options_.replay_ratio > 0) {
    for (Unroll& u : batch) replay_.push_back(std::move(u));
    while (replay_.size() > static_cast<size_t>(options_.replay_buffer_unrolls)) replay_.pop_front();
  }
  return st;
}

bool Learner::ReplayDue() const {
  return options_.replay_ratio > 0 && replay_.size() >= static_cast<size_t>(options_.batch_size) &&
         static_cast<double>(stats_.replay_updates) < options_.replay_ratio * static_cast<double>(fresh_updates_);
}

Result<UpdateStats> Learner::ReplayUpdate() {
  if (options_.max_policy_lag > 0)
    replay_.erase(std::remove_if(replay_.begin(), replay_.end(),
                                 [&](const Unroll& u) { return version_ - u.policy_version > static_cast<uint64_t>(options_.max_policy_lag); }),
                  replay_.end());
  const size_t n = replay_.size(), b = static_cast<size_t>(options_.batch_size);
  if (options_.replay_ratio <= 0 || n < b) return Status::Unavailable(fmt::format("learner: {} unrolls kept for replay, a batch is {}", n, b));
  // batch_size distinct indices, uniformly (a partial Fisher–Yates shuffle).
  std::mt19937_64 rng(0x5eed0000ull + replay_draws_++);
  std::vector<size_t> idx(n);
  for (size_t i = 0; i < n; ++i) idx[i] = i;
  std::vector<const Unroll*> ptrs;
  for (size_t i = 0; i < b; ++i) {
    std::uniform_int_distribution<size_t> pick(i, n - 1);
    std::swap(idx[i], idx[pick(rng)]);
    ptrs.push_back(&replay_[idx[i]]);
  }
  UpdateStats st = TrainOn(ptrs);
  ++stats_.replay_updates;
  st.replay = true;
  stats_.last = st;
  return st;
}

template <typename T>
LossTerms Learner::LossAndGradient(const nn::Params<T>& params, const std::vector<const Unroll*>& batch,
                                   nn::Params<T>* grads, const std::vector<UnrollTargets>* fixed_targets,
                                   std::vector<UnrollTargets>* targets_used) const {
  const RdarModel& m = *model_;
  const int B = static_cast<int>(batch.size());
  const int N = m.spec().max_agents;
  // Rows of an unroll: its T + 1 scenes, then its final scenes (truncated episodes' last states:
  // only their values are used, as bootstrap targets, so no gradient reaches them).
  auto rows_of = [&](int u) { return batch[u]->T() + 1 + static_cast<int>(batch[u]->final_scenes.size()); };
  // Chunks of whole unrolls with at most max_scenes_per_chunk scenes (at least one unroll each).
  std::vector<std::pair<int, int>> chunks;
  int begin = 0, scenes = 0;
  for (int i = 0; i < B; ++i) {
    const int s = rows_of(i);
    if (i > begin && scenes + s > options_.max_scenes_per_chunk) {
      chunks.emplace_back(begin, i);
      begin = i;
      scenes = 0;
    }
    scenes += s;
  }
  chunks.emplace_back(begin, B);
  const int num_chunks = static_cast<int>(chunks.size());
  // V-trace targets and the loss are per unroll (the batch means' denominators are known up
  // front), so each chunk runs forward with its cache, its loss part and its backward pass in one
  // go: nothing is recomputed and only one chunk's activations per worker are alive at a time.
  const LossNormalisers norm = BatchNormalisers(batch);
  std::vector<LossTerms> part_loss(num_chunks);
  std::vector<UnrollTargets> targets(B);
  std::vector<nn::Params<T>> worker_grads;
  if (grads)
    for (int w = 0; w < pool_->size(); ++w) worker_grads.emplace_back(params.layout_ptr());

  pool_->ParallelFor(num_chunks, [&](int w, int cb, int ce) {
    typename RdarModel::template Cache<T> cache;
    for (int c = cb; c < ce; ++c) {
      const int u0 = chunks[c].first, u1 = chunks[c].second;
      std::vector<const scene::Scene*> sc;
      for (int u = u0; u < u1; ++u) {
        for (const auto& s : batch[u]->scenes) sc.push_back(&s);
        for (const auto& s : batch[u]->final_scenes) sc.push_back(&s);
      }
      const SceneBatch<T> in = PackScenes<T>(m.spec(), sc);
      nn::Mat<T> logits, values;
      m.Forward(params, in, &logits, &values, grads ? &cache : nullptr, true);
      const std::vector<const Unroll*> part(batch.begin() + u0, batch.begin() + u1);
      std::vector<UnrollForward> fwd(u1 - u0);
      int row = 0;
      for (int u = u0; u < u1; ++u) {
        const int T1 = batch[u]->T() + 1;
        UnrollForward& f = fwd[u - u0];
        f.logits.resize(N, T1 - 1);
        f.values.resize(T1);
        for (int t = 0; t < T1; ++t, ++row) {
          if (t + 1 < T1)
            for (int i = 0; i < N; ++i) f.logits(i, t) = static_cast<double>(logits(row, i));
          f.values[t] = static_cast<double>(values(row, 0));
        }
        const int F = static_cast<int>(batch[u]->final_scenes.size());
        f.final_values.resize(F);
        for (int j = 0; j < F; ++j, ++row) f.final_values[j] = static_cast<double>(values(row, 0));
      }
      std::vector<UnrollTargets> tg;
      if (fixed_targets) tg.assign(fixed_targets->begin() + u0, fixed_targets->begin() + u1);
      else tg = ComputeTargets(part, fwd, options_.loss, value_norm_);
      LossGradients lg;
      part_loss[c] = ComputeRdarLossWithTargets(part, fwd, tg, options_.loss, grads ? &lg : nullptr, &norm);
      for (int u = u0; u < u1; ++u) targets[u] = std::move(tg[u - u0]);
      if (!grads) continue;
      nn::Mat<T> dlogits = nn::Mat<T>::Zero(row, N), dvalues = nn::Mat<T>::Zero(row, 1);
      row = 0;
      for (int u = u0; u < u1; ++u) {
        const int T1 = batch[u]->T() + 1;
        const bool has = lg.logits[u - u0].size() > 0;  // empty when the loss had no steps
        for (int t = 0; t < T1; ++t, ++row) {
          if (!has) continue;
          if (t + 1 < T1)
            for (int i = 0; i < N; ++i) dlogits(row, i) = static_cast<T>(lg.logits[u - u0](i, t));
          dvalues(row, 0) = static_cast<T>(lg.values[u - u0][t]);
        }
        row += static_cast<int>(batch[u]->final_scenes.size());  // targets only: zero gradient
      }
      m.Backward(params, cache, dlogits, dvalues, &worker_grads[w]);
    }
  });
  LossTerms L;
  for (const LossTerms& p : part_loss) AddLossTerms(p, &L);
  if (targets_used) *targets_used = std::move(targets);
  if (!grads) return L;
  grads->SetZero();
  for (const auto& g : worker_grads) grads->AddFrom(g);
  return L;
}

UpdateStats Learner::TrainOn(const std::vector<const Unroll*>& batch) {
  const auto t0 = std::chrono::steady_clock::now();
  UpdateStats st;
  for (const Unroll* u : batch) {
    st.samples += u->T();
    const uint64_t lag = version_ >= u->policy_version ? version_ - u->policy_version : 0;
    st.mean_policy_lag += static_cast<double>(lag) / static_cast<double>(batch.size());
    st.max_policy_lag = std::max(st.max_policy_lag, lag);
  }
  nn::Params<float> grads(params_.layout_ptr());
  std::vector<UnrollTargets> targets;
  st.loss = LossAndGradient<float>(params_, batch, &grads, nullptr, options_.return_norm ? &targets : nullptr);
  if (!std::isfinite(st.loss.total) || !grads.AllFinite()) {
    // Never apply a non-finite step; the version does not advance.
    log::Warn("learner: non-finite loss {} or gradient at version {}; update skipped", st.loss.total, version_);
  } else {
    st.learning_rate = adam_.Step(grads, &params_);
    st.grad_norm = adam_.last_grad_norm();
    ++version_;
    if (options_.return_norm) UpdateValueNorm(targets);
  }
  st.version = version_;
  st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  st.samples_per_s = st.seconds > 0 ? st.samples / st.seconds : 0;
  ++stats_.updates;
  stats_.samples_trained += st.samples;
  stats_.update_seconds += st.seconds;
  stats_.last = st;
  return st;
}

ValueNorm Learner::UnitsFromMoments() const {
  if (norm_weight_ <= 0) return ValueNorm{};
  const double mean = norm_m1_ / norm_weight_;
  const double var = norm_m2_ / norm_weight_ - mean * mean;
  return ValueNorm{mean, std::max(options_.return_norm_min_scale, std::sqrt(std::max(var, 0.0)))};
}

void Learner::UpdateValueNorm(const std::vector<UnrollTargets>& targets) {
  double s1 = 0, s2 = 0;
  long n = 0;
  for (const UnrollTargets& tg : targets)
    for (double v : tg.vs) {
      const double r = value_norm_.mean + value_norm_.scale * v;  // reward units
      s1 += r;
      s2 += r * r;
      ++n;
    }
  if (n == 0) return;
  const double b = options_.return_norm_decay;
  norm_m1_ = (1 - b) * norm_m1_ + b * (s1 / n);
  norm_m2_ = (1 - b) * norm_m2_ + b * (s2 / n);
  norm_weight_ = (1 - b) * norm_weight_ + b;
  const ValueNorm next = UnitsFromMoments();
  // Preserve the outputs (PopArt's ART step): mean + scale·(w·h + b) is unchanged for every h.
  const nn::Linear& out = model_->value_output_layer();
  const double ratio = value_norm_.scale / next.scale;
  params_[out.weight()] *= static_cast<float>(ratio);
  auto bias = params_[out.bias()];
  bias.array() = ((value_norm_.scale * bias.array().cast<double>() + value_norm_.mean - next.mean) / next.scale).cast<float>();
  value_norm_ = next;
}

Status Learner::CheckNotBehind(const std::string& dir, const std::string& served_dir) const {
  const auto served = ListSnapshotFiles(served_dir, model_->layout()->model_type());
  if (served.empty() || served.front().version <= version_) return Status::Ok();
  return Status::Aborted(fmt::format(
      "the learner's checkpoint folder '{}' resumes '{}' at v{}, but the parameter server's folder '{}' already serves v{} ({}): "
      "restore the learner's checkpoint of that run, or move '{}' away to train anew",
      dir, model_->layout()->model_type(), version_, served_dir, served.front().version, served.front().path, served_dir));
}

Status Learner::ImportWeights(const WeightSnapshotData& snapshot, uint64_t version) {
  RDAR_RETURN_IF_ERROR(nn::ImportSnapshot(snapshot, &params_));
  version_ = version;
  return Status::Ok();
}

Status Learner::SaveCheckpoint(const std::string& dir) const {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return Status::IoError(fmt::format("cannot create checkpoint folder '{}': {}", dir, ec.message()));
  const std::string params_file = fmt::format("params-v{:012d}.rdarp", version_);
  const std::string adam_file = fmt::format("adam-v{:012d}.state", version_);
  RDAR_RETURN_IF_ERROR(nn::SaveParams(params_, dir + "/" + params_file, Durability::kRenameOnly));
  RDAR_RETURN_IF_ERROR(adam_.SaveToFile(dir + "/" + adam_file));
  std::string body = fmt::format(
      "rdar_learner_checkpoint 1\nversion {}\nupdates {}\naccepted {}\nrejected {}\nsamples_trained {}\n"
      "arch_hash {}\nparams {}\nadam {}\n",
      version_, stats_.updates, stats_.accepted, stats_.rejected, stats_.samples_trained, model_->arch_hash(),
      params_file, adam_file);
  // Return normalisation's moments (the value head's outputs are in the units they give); absent = none.
  if (options_.return_norm)
    body += fmt::format("norm_m1 {:.17g}\nnorm_m2 {:.17g}\nnorm_weight {:.17g}\n", norm_m1_, norm_m2_, norm_weight_);
  body += fmt::format("checksum {}\n", Checksum64(body.data(), body.size()));
  RDAR_RETURN_IF_ERROR(WriteFileAtomic(CheckpointMarker(dir), body, Durability::kRenameOnly));
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string n = e.path().filename().string();
    if ((n.rfind("params-v", 0) == 0 || n.rfind("adam-v", 0) == 0) && n != params_file && n != adam_file) {
      fs::remove(e.path(), ec);
    }
  }
  return Status::Ok();
}

Status Learner::LoadCheckpoint(const std::string& dir) {
  const std::string marker = CheckpointMarker(dir);
  std::ifstream f(marker);
  if (!f) return Status::NotFound(fmt::format("no learner checkpoint at '{}'", marker));
  std::stringstream ss;
  ss << f.rdbuf();
  const std::string text = ss.str();
  const auto pos = text.rfind("checksum ");
  if (pos == std::string::npos || std::to_string(Checksum64(text.data(), pos)) + "\n" != text.substr(pos + 9)) {
    return Status::Corruption(fmt::format("learner checkpoint '{}': checksum mismatch (damaged file)", marker));
  }
  std::map<std::string, std::string> kv;
  std::istringstream lines(text.substr(0, pos));
  std::string key, value;
  while (lines >> key >> value) kv[key] = value;
  if (kv["rdar_learner_checkpoint"] != "1") return Status::Corruption(fmt::format("'{}': unknown checkpoint format", marker));
  if (kv["arch_hash"] != std::to_string(model_->arch_hash())) {
    return Status::Mismatch(fmt::format("learner checkpoint '{}' is of architecture {}, this learner is {}", marker,
                                        kv["arch_hash"], model_->arch_hash()));
  }
  // Every counter present and a plain decimal number; file names inside `dir` only.
  std::map<std::string, uint64_t> num;
  for (const char* k : {"version", "updates", "accepted", "rejected", "samples_trained"}) {
    const std::string& v = kv[k];
    uint64_t x = 0;
    const auto [end, ec] = std::from_chars(v.data(), v.data() + v.size(), x);
    if (v.empty() || ec != std::errc() || end != v.data() + v.size())
      return Status::Corruption(fmt::format("learner checkpoint '{}': key '{}' = '{}' is not a count", marker, k, v));
    num[k] = x;
  }
  for (const char* k : {"params", "adam"}) {
    if (kv[k].empty() || kv[k].find('/') != std::string::npos || kv[k] == "." || kv[k] == "..")
      return Status::Corruption(fmt::format("learner checkpoint '{}': key '{}' = '{}' is not a file of the folder", marker, k, kv[k]));
  }
  // Return normalisation's moments: finite numbers, a weight ≥ 0 (the same parse as the counters).
  double norm[3] = {0, 0, 0};
  const char* norm_keys[3] = {"norm_m1", "norm_m2", "norm_weight"};
  const bool has_norm = kv.count("norm_weight") > 0;
  for (int i = 0; i < 3 && has_norm; ++i) {
    const std::string& v = kv[norm_keys[i]];
    const auto [end, ec] = std::from_chars(v.data(), v.data() + v.size(), norm[i]);
    if (v.empty() || ec != std::errc() || end != v.data() + v.size() || !std::isfinite(norm[i]) || (i == 2 && norm[i] < 0))
      return Status::Corruption(fmt::format("learner checkpoint '{}': key '{}' = '{}' is not a {}", marker, norm_keys[i], v,
                                            i == 2 ? "weight ≥ 0" : "finite number"));
  }
  if (has_norm != options_.return_norm)
    return Status::Mismatch(fmt::format(
        "learner checkpoint '{}' was trained {} return normalisation (learner.return_norm), this learner is {}: its value head's "
        "units would be misread; train in another run folder",
        marker, has_norm ? "with" : "without", options_.return_norm ? "with it" : "without it"));
  nn::Params<float> p = model_->InitParams();
  RDAR_RETURN_IF_ERROR(nn::LoadParams(dir + "/" + kv["params"], &p));
  RDAR_RETURN_IF_ERROR(adam_.LoadFromFile(dir + "/" + kv["adam"]));
  params_ = std::move(p);
  version_ = num["version"];
  stats_.updates = num["updates"];
  stats_.accepted = num["accepted"];
  stats_.rejected = num["rejected"];
  stats_.samples_trained = num["samples_trained"];
  norm_m1_ = norm[0];
  norm_m2_ = norm[1];
  norm_weight_ = norm[2];
  value_norm_ = UnitsFromMoments();
  return Status::Ok();
}

LearnerStats Learner::stats() const {
  LearnerStats s = stats_;
  s.version = version_;
  s.queued = queue_.size();
  s.replay_buffered = replay_.size();
  s.samples_per_s = s.update_seconds > 0 ? s.samples_trained / s.update_seconds : 0;
  s.updates_per_s = s.update_seconds > 0 ? s.updates / s.update_seconds : 0;
  return s;
}

template LossTerms Learner::LossAndGradient<float>(const nn::Params<float>&, const std::vector<const Unroll*>&,
                                                   nn::Params<float>*, const std::vector<UnrollTargets>*,
                                                   std::vector<UnrollTargets>*) const;
template LossTerms Learner::LossAndGradient<double>(const nn::Params<double>&, const std::vector<const Unroll*>&,
                                                    nn::Params<double>*, const std::vector<UnrollTargets>*,
                                                    std::vector<UnrollTargets>*) const;

}  // namespace rdar::rl
