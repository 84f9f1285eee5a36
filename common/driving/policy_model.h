// The learned frozen driving policy π^D: a token transformer over ego, agent, road and
// route tokens that outputs a categorical distribution over (acceleration bin × curvature-offset
// bin) actions. The curvature of an action is relative to a pure-pursuit reference curvature
// computed from the scene's route ahead (ReferenceCurvature), so "follow the lane" is one action.
//
// Masking: absent agent slots (agent_mask == 0) are dropped while packing (PackDrivingBatch keeps
// only present slots, in slot order), so a masked agent has no influence at all on the output —
// the features of an empty slot are never read. Present tokens are padded per batch to the largest
// count; padding is masked as attention keys (the nn core gives masked keys exactly zero weight).
//
// Thread-safety: DrivingModel and NeuralDrivingPolicy are immutable after construction; any number
// of threads may call Forward/Backward/Distribution at once with their own caches and outputs.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "common/core/status.h"
#include "common/driving/driving_policy.h"
#include "common/driving/interaction_features.h"
#include "common/driving/model_options.h"
#include "common/nn/nn.h"
#include "common/scene/features.h"
#include "common/scene/scene_spec.h"

namespace rdar::driving {

// Extra per-agent features appended to the scene's: the route-relative features of the scene's
// feature table (scene::AgentRouteFeature), scaled as the table says.
constexpr int kAgentExtra = scene::kAgentRouteDim;

// A batch of B scenes as network inputs (nn token conventions): present agents / road rows only,
// padded to the batch maximum (≥ 1), features scaled to O(1).
template <typename T>
struct DrivingBatch {
  int batch = 0, agents = 1, roads = 1;
  nn::Mat<T> ego;      // B × ego_in
  nn::Mat<T> agent;    // (B*agents) × agent_in
  nn::Mask agent_mask; // B × agents
  nn::Mat<T> road;     // (B*roads) × road_dim
  nn::Mask road_mask;  // B × roads
  nn::Mat<T> route;    // B × route_in (one token)
};

class DrivingModel {
 public:
  // InvalidArgument on bad options or spec.
  static Result<std::shared_ptr<const DrivingModel>> Create(const DrivingModelOptions& options, const scene::SceneSpec& spec);

  template <typename T>
  struct Cache;

  template <typename T>
  DrivingBatch<T> Pack(const std::vector<const scene::Scene*>& scenes) const;
  // logits: B × num_actions. cache may be null (inference).
  template <typename T>
  void Forward(const nn::Params<T>& p, const DrivingBatch<T>& in, nn::Mat<T>* logits, Cache<T>* cache) const;
  // Adds ∂L/∂θ into *grads given ∂L/∂logits.
  template <typename T>
  void Backward(const nn::Params<T>& p, const Cache<T>& cache, const nn::Mat<T>& dlogits, nn::Params<T>* grads) const;

  nn::Params<float> InitParams() const;
  int num_actions() const { return static_cast<int>(opt_.actions.accel_bins.size() * opt_.actions.curvature_offsets.size()); }
  int num_accel() const { return static_cast<int>(opt_.actions.accel_bins.size()); }
  int num_curv() const { return static_cast<int>(opt_.actions.curvature_offsets.size()); }
  const DrivingModelOptions& options() const { return opt_; }
  const scene::SceneSpec& spec() const { return spec_; }
  std::shared_ptr<const nn::ParamLayout> layout() const { return layout_; }
  uint64_t arch_hash() const { return layout_->ArchHash(); }
  // + κ_ref, route curvature ahead (0–20 m, 20–50 m), v²·κ, interaction features (visible agents)
  int ego_in() const { return spec_.ego_dim() + 4 + kEgoInteraction; }
  int agent_in() const { return spec_.agent_dim() + kAgentExtra; }
  int route_in() const { return spec_.route_points * 3; }
  // FLOPs (multiply-add = 2) of Forward for one scene with `agents` agent and `roads` road tokens
  // (Pack pads a batch to its largest scene, so a batch costs B times its largest scene's count).
  double ForwardFlops(int agents, int roads) const;

  // Soft (two-hot × two-hot) target distribution of a continuous action in `scene`:
  // accel and curvature − κ_ref are split linearly between their neighbouring bins.
  void EncodeTarget(const scene::Scene& scene, const sim::Action& a, float* target) const;
  sim::Action ActionOf(const scene::Scene& scene, int index) const;
  // ActionOf refined by options().decode (see there); `probs` has num_actions() entries.
  sim::Action Decode(const scene::Scene& scene, const ActionProbs& probs, int index) const;

 private:
  DrivingModel(const DrivingModelOptions& o, const scene::SceneSpec& spec);
  DrivingModelOptions opt_;
  scene::SceneSpec spec_;
  std::shared_ptr<nn::ParamLayout> layout_;
  nn::MLP ego_proj_, agent_proj_, road_proj_, route_proj_;
  std::vector<nn::TransformerBlock> blocks_;
  nn::TransformerBlock query_;  // ego token cross-attends to the encoded scene
  nn::MLP head_;
};

template <typename T>
struct DrivingModel::Cache {
  typename nn::MLP::template Cache<T> ego_proj, agent_proj, road_proj, route_proj, head;
  std::vector<typename nn::TransformerBlock::template Cache<T>> blocks;
  typename nn::TransformerBlock::template Cache<T> query;
  nn::Mask ctx_mask;
  int batch = 0, agents = 0, roads = 0;
};

// π^D behind the DrivingPolicy seam: a DrivingModel with frozen parameters.
class NeuralDrivingPolicy final : public DrivingPolicy {
 public:
  // Mismatch when params do not fit the model's layout.
  static Result<std::shared_ptr<const NeuralDrivingPolicy>> Create(std::shared_ptr<const DrivingModel> model,
                                                                  nn::Params<float> params);
  std::string name() const override { return "pi_d"; }
  uint64_t arch_hash() const override { return model_->arch_hash(); }
  const scene::SceneSpec& spec() const override { return model_->spec(); }
  int num_actions() const override { return model_->num_actions(); }
  Status Distribution(const std::vector<const scene::Scene*>& scenes, std::vector<ActionProbs>* out) const override;
  sim::Action ActionOf(const scene::Scene& scene, int index) const override { return model_->ActionOf(scene, index); }
  sim::Action Decode(const scene::Scene& scene, const ActionProbs& probs, int index) const override {
    return model_->Decode(scene, probs, index);
  }
  // ForwardFlops with the spec's full road (roads are not filtered).
  double FlopsPerScene(int agents) const override { return model_->ForwardFlops(std::max(agents, 1), spec().max_road); }
  // The configured choice (options().choice).
  ActionChoice choice() const { return model_->options().choice == "sample" ? ActionChoice::kSample : ActionChoice::kMode; }
  const DrivingModel& model() const { return *model_; }
  const nn::Params<float>& params() const { return params_; }

 private:
  NeuralDrivingPolicy(std::shared_ptr<const DrivingModel> m, nn::Params<float> p) : model_(std::move(m)), params_(std::move(p)) {}
  std::shared_ptr<const DrivingModel> model_;
  nn::Params<float> params_;
};

}  // namespace rdar::driving
