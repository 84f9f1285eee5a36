#include "common/eval/scorer.h"

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <numeric>

#include <fmt/format.h>

#include "common/eval/method_registry.h"

namespace rdar::eval {
namespace {

Status CheckScene(const scene::Scene* s, size_t b, int n_expected, int agent_dim) {
  if (s == nullptr) return Status::InvalidArgument(fmt::format("scene {}: null", b));
  if (static_cast<int>(s->agent_mask.size()) != n_expected ||
      s->agents.size() != static_cast<size_t>(n_expected) * agent_dim)
    return Status::InvalidArgument(fmt::format("scene {}: {} agent slots, expected {}", b, s->agent_mask.size(), n_expected));
  return Status::Ok();
}

int SlotsOf(const scene::Scene& s) { return static_cast<int>(s.agent_mask.size()); }

// Scene b of a batch whose agent features are read: not null, an agents tensor of its slot count.
Status CheckAgentsTensor(const std::vector<const scene::Scene*>& scenes, size_t b) {
  if (!scenes[b]) return Status::InvalidArgument(fmt::format("scene {}: null", b));
  const scene::Scene& s = *scenes[b];
  if (s.agents.size() != static_cast<size_t>(SlotsOf(s)) * scene::kAgentDim)
    return Status::InvalidArgument(fmt::format("scene {}: agents tensor has {} values for {} slots", b, s.agents.size(), SlotsOf(s)));
  return Status::Ok();
}

}  // namespace

std::vector<int> GreedyTopKSlots(const SlotScores& scores, const std::vector<uint8_t>& mask, int k) {
  std::vector<int> idx;
  const size_t n = std::min(scores.size(), mask.size());
  for (size_t i = 0; i < n; ++i)
    if (mask[i] && !std::isnan(scores[i])) idx.push_back(static_cast<int>(i));
  std::stable_sort(idx.begin(), idx.end(), [&](int a, int b) { return scores[a] > scores[b]; });
  if (k >= 0 && static_cast<size_t>(k) < idx.size()) idx.resize(static_cast<size_t>(k));
  return idx;
}

std::vector<int> SelectVisible(const RelevanceScorer& scorer, const SlotScores& scores, const scene::Scene& scene, int k) {
  if (scorer.shows_all()) {
    std::vector<int> all;
    for (int i = 0; i < SlotsOf(scene); ++i)
      if (scene.agent_mask[i]) all.push_back(i);
    return all;
  }
  return GreedyTopKSlots(scores, scene.agent_mask, k);
}

// ---- Closest / random / no filter ---------------------------------------------------------------

Status PathScorer::Score(const std::vector<const scene::Scene*>& scenes, std::vector<SlotScores>* out) {
  out->resize(scenes.size());
  for (size_t b = 0; b < scenes.size(); ++b) {
    RDAR_RETURN_IF_ERROR(CheckAgentsTensor(scenes, b));
    const scene::Scene& s = *scenes[b];
    const int n = SlotsOf(s);
    const scene::RouteFrame frame(s);
    SlotScores& o = (*out)[b];
    o.assign(n, NoScore());
    for (int i = 0; i < n; ++i) {
      if (!s.agent_mask[i]) continue;
      const float* a = s.agent(i, scene::kAgentDim);
      double r[scene::kAgentRouteDim];
      scene::RouteProj pr;
      frame.AgentOnRoute(s, i, corridor_, r, &pr);
      const double dist = std::hypot(static_cast<double>(a[scene::kAgX]), static_cast<double>(a[scene::kAgY]));
      // Tier scores are 1000 apart; within a tier the rank key stays below 1000 (≤ 60 m scenes).
      const double along = r[scene::kArS] >= 0 ? r[scene::kArS] : -2 * r[scene::kArS];
      double score = 1000.0 - std::min(999.0, along + std::abs(r[scene::kArLat]));
      if (a[scene::kAgConflict] > 0.5f) {
        score = 4000.0 - std::min(999.0, dist);
      } else if (r[scene::kArInCorridor] > 0.5) {
        score = 3000.0 - std::min(999.0, std::max(0.0, r[scene::kArS] + 3.0));
      } else if (r[scene::kArS] > 0) {
        // Lateral speed towards the route centreline (left +) and the time to reach the corridor.
        const double dx = a[scene::kAgVx], dy = a[scene::kAgVy];
        const double v_lat = -dx * pr.dy + dy * pr.dx;
        const double toward = r[scene::kArLat] > 0 ? -v_lat : v_lat;
        const double gap = std::abs(r[scene::kArLat]) - corridor_.HalfWidth(a);
        if (toward > 0.2 && gap / toward <= horizon_s_) score = 2000.0 - std::min(999.0, 100.0 * gap / toward);
      }
      o[i] = score;
    }
  }
  return Status::Ok();
}

Status ClosestScorer::Score(const std::vector<const scene::Scene*>& scenes, std::vector<SlotScores>* out) {
  out->resize(scenes.size());
  for (size_t b = 0; b < scenes.size(); ++b) {
    RDAR_RETURN_IF_ERROR(CheckAgentsTensor(scenes, b));
    const scene::Scene& s = *scenes[b];
    const int n = SlotsOf(s);
    SlotScores& o = (*out)[b];
    o.assign(n, NoScore());
    for (int i = 0; i < n; ++i) {
      if (!s.agent_mask[i]) continue;
      const float* a = s.agent(i, scene::kAgentDim);
      o[i] = -std::hypot(static_cast<double>(a[scene::kAgX]), static_cast<double>(a[scene::kAgY]));
    }
  }
  return Status::Ok();
}

void RandomScorer::BeginEpisode(uint64_t episode_seed) {
  std::seed_seq seq{static_cast<uint32_t>(seed_), static_cast<uint32_t>(seed_ >> 32), static_cast<uint32_t>(episode_seed),
                    static_cast<uint32_t>(episode_seed >> 32), 0x52414e44u};
  rng_.seed(seq);
}

Status RandomScorer::Score(const std::vector<const scene::Scene*>& scenes, std::vector<SlotScores>* out) {
  out->resize(scenes.size());
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (size_t b = 0; b < scenes.size(); ++b) {
    if (!scenes[b]) return Status::InvalidArgument(fmt::format("scene {}: null", b));
    const scene::Scene& s = *scenes[b];
    SlotScores& o = (*out)[b];
    o.assign(SlotsOf(s), NoScore());
    for (int i = 0; i < SlotsOf(s); ++i)
      if (s.agent_mask[i]) o[i] = u(rng_);
  }
  return Status::Ok();
}

Status NoFilterScorer::Score(const std::vector<const scene::Scene*>& scenes, std::vector<SlotScores>* out) {
  out->resize(scenes.size());
  for (size_t b = 0; b < scenes.size(); ++b) {
    if (!scenes[b]) return Status::InvalidArgument(fmt::format("scene {}: null", b));
    const scene::Scene& s = *scenes[b];
    (*out)[b].assign(SlotsOf(s), NoScore());
    for (int i = 0; i < SlotsOf(s); ++i)
      if (s.agent_mask[i]) (*out)[b][i] = 0.0;
  }
  return Status::Ok();
}

// ---- Attribution --------------------------------------------------------------------------------

AttributionScorer::AttributionScorer(std::shared_ptr<const driving::DrivingPolicy> policy, int max_batch,
                                     double driving_flops_per_scene)
    : policy_(std::move(policy)), max_batch_(std::max(1, max_batch)), flops_(driving_flops_per_scene) {}

Status AttributionScorer::Score(const std::vector<const scene::Scene*>& scenes, std::vector<SlotScores>* out) {
  if (!policy_) return Status::InvalidArgument("attribution: no driving policy");
  const int n = policy_->spec().max_agents;
  out->assign(scenes.size(), SlotScores());
  last_passes_ = 0;
  // Every (scene, left-out slot or -1 = full) pass, evaluated in chunks of max_batch_ scenes.
  struct Pass {
    size_t scene;
    int left_out;
  };
  std::vector<Pass> passes;
  for (size_t b = 0; b < scenes.size(); ++b) {
    RDAR_RETURN_IF_ERROR(CheckScene(scenes[b], b, n, scene::kAgentDim));
    (*out)[b].assign(n, NoScore());
    passes.push_back({b, -1});
    for (int i = 0; i < n; ++i)
      if (scenes[b]->agent_mask[i]) passes.push_back({b, i});
  }
  std::vector<driving::ActionProbs> full(scenes.size());
  std::vector<scene::Scene> storage;
  std::vector<const scene::Scene*> batch;
  std::vector<driving::ActionProbs> dist;
  std::vector<int> visible;
  for (size_t p0 = 0; p0 < passes.size(); p0 += static_cast<size_t>(max_batch_)) {
    const size_t p1 = std::min(passes.size(), p0 + static_cast<size_t>(max_batch_));
    storage.clear();
    storage.reserve(p1 - p0);
    batch.clear();
    for (size_t p = p0; p < p1; ++p) {
      const scene::Scene& s = *scenes[passes[p].scene];
      if (passes[p].left_out < 0) {
        batch.push_back(&s);
        continue;
      }
      visible.clear();
      for (int i = 0; i < n; ++i)
        if (s.agent_mask[i] && i != passes[p].left_out) visible.push_back(i);
      storage.push_back(driving::ApplyVisibility(s, visible));
      batch.push_back(&storage.back());
    }
    RDAR_RETURN_IF_ERROR(policy_->Distribution(batch, &dist));
    if (dist.size() != batch.size())
      return Status::Internal(fmt::format("attribution: policy returned {} distributions for {} scenes", dist.size(), batch.size()));
    last_passes_ += static_cast<int>(batch.size());
    // A full pass always precedes its scene's left-out passes in `passes`, so it is known here.
    for (size_t p = p0; p < p1; ++p) {
      const Pass& ps = passes[p];
      if (ps.left_out < 0) full[ps.scene] = dist[p - p0];
      else (*out)[ps.scene][ps.left_out] = driving::JensenShannon(full[ps.scene], dist[p - p0]);
    }
  }
  return Status::Ok();
}

// ---- RDAR ---------------------------------------------------------------------------------------

RdarScorer::RdarScorer(std::shared_ptr<const rl::RdarModel> model, std::string label)
    : model_(std::move(model)), label_(std::move(label)), params_(model_->InitParams()) {
  if (label_.empty()) label_ = std::string("rdar_") + rl::ScorerArchName(model_->arch());
}

Status RdarScorer::Score(const std::vector<const scene::Scene*>& scenes, std::vector<SlotScores>* out) {
  const scene::SceneSpec& spec = model_->spec();
  for (size_t b = 0; b < scenes.size(); ++b) RDAR_RETURN_IF_ERROR(CheckScene(scenes[b], b, spec.max_agents, spec.agent_dim()));
  out->assign(scenes.size(), SlotScores());
  if (scenes.empty()) return Status::Ok();
  const rl::SceneBatch<float> in = rl::PackScenes<float>(spec, scenes);
  model_->Score<float>(params_, in, &logits_);
  for (size_t b = 0; b < scenes.size(); ++b) {
    SlotScores& o = (*out)[b];
    o.assign(spec.max_agents, NoScore());
    for (int i = 0; i < spec.max_agents; ++i)
      if (scenes[b]->agent_mask[i]) o[i] = logits_(static_cast<Eigen::Index>(b), i);
  }
  return Status::Ok();
}

Status RdarScorer::SetWeights(const WeightSnapshotData& snapshot, std::optional<uint64_t> at_least) {
  RDAR_RETURN_IF_ERROR(nn::ImportSnapshot(snapshot, &params_, at_least));
  version_ = snapshot.version;
  return Status::Ok();
}

Status RdarScorer::LoadWeightsFile(const std::string& path) {
  auto snap = ReadSnapshotFile(path);
  if (!snap.ok()) return snap.status();  // names the file
  Status s = SetWeights(snap.value());
  return s.ok() ? s : s.WithContext(path);
}

// ---- Options / factory --------------------------------------------------------------------------

Result<std::string> ResolveWeightsFile(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_directory(path, ec)) return path;
  // A parameter server's checkpoint folder: its newest snapshot.
  const auto files = ListSnapshotFiles(path);
  if (files.empty()) return Status::NotFound(fmt::format("weights folder '{}' has no .rdarw snapshot", path));
  return files.front().path;
}

Status MethodOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("name", &name));
  RDAR_RETURN_IF_ERROR(s.Read("kind", &kind));
  RDAR_RETURN_IF_ERROR(s.Read("weights", &weights));
  RDAR_RETURN_IF_ERROR(s.Read("seed", &seed));
  RDAR_RETURN_IF_ERROR(s.Read("attribution_batch", &attribution_batch));
  RDAR_RETURN_IF_ERROR(s.Read("curves", &curves));
  if (s.Has("model")) {
    RDAR_ASSIGN_OR_RETURN(ConfigSection m, s.Section("model"));
    RDAR_RETURN_IF_ERROR(model.LoadFrom(m));
    RDAR_RETURN_IF_ERROR(m.Finish());
  }
  return Status::Ok();
}

Status MethodOptions::Validate() const {
  const MethodInfo* info = FindMethod(kind);
  if (!info) return Status::InvalidArgument(fmt::format("key 'kind' = '{}': expected {}", kind, MethodKindList()));
  if (info->learned) {
    Status m = model.Validate();
    if (!m.ok()) return m.WithContext("model");
  }
  RDAR_RETURN_IF_ERROR(CheckRange("attribution_batch", attribution_batch, 1, 1 << 16));
  if (name.find_first_of(" \t\n\",") != std::string::npos)
    return Status::InvalidArgument(fmt::format("key 'name' = '{}': no spaces, commas or quotes", name));
  return Status::Ok();
}

std::string MethodOptions::Label() const {
  if (!name.empty()) return name;
  const MethodInfo* info = FindMethod(kind);
  if (info && info->learned) {
    auto a = rl::ParseScorerArch(model.arch);
    return std::string("rdar_") + (a.ok() ? rl::ScorerArchName(a.value()) : model.arch);
  }
  return kind;
}

Result<std::unique_ptr<RelevanceScorer>> MakeScorer(const MethodOptions& m, const scene::SceneSpec& spec,
                                                    std::shared_ptr<const driving::DrivingPolicy> policy,
                                                    double driving_flops_per_scene) {
  RDAR_RETURN_IF_ERROR(m.Validate());
  return FindMethod(m.kind)->make(m, spec, std::move(policy), driving_flops_per_scene);
}

Result<std::unique_ptr<RelevanceScorer>> MakeRdarScorer(const MethodOptions& m, const scene::SceneSpec& spec) {
  RDAR_ASSIGN_OR_RETURN(std::shared_ptr<const rl::RdarModel> model, rl::RdarModel::Create(m.model, spec));
  auto r = std::make_unique<RdarScorer>(model, m.Label());
  if (!m.weights.empty()) {
    auto file = ResolveWeightsFile(m.weights);
    if (!file.ok()) return file.status().WithContext(fmt::format("method '{}'", m.Label()));
    Status s = r->LoadWeightsFile(file.value());
    if (!s.ok()) return s.WithContext(fmt::format("method '{}'", m.Label()));
  }
  return std::unique_ptr<RelevanceScorer>(std::move(r));
}

}  // namespace rdar::eval
