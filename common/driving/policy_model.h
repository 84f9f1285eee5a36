// The learned frozen driving policy π^D (issue 5): a token transformer over ego, agent, road and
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

#include "common/core/config.h"
#include "common/core/status.h"
#include "common/driving/driving_policy.h"
#include "common/nn/nn.h"
#include "common/scene/features.h"
#include "common/scene/scene_spec.h"
#include "common/sim/driving_rules.h"

namespace rdar::driving {

// The discrete action set and the label encoding. Units: m/s², 1/m.
struct ActionSpaceOptions {
  std::vector<double> accel_bins = {-7.0, -4.5, -3.0, -2.0, -1.2, -0.6, 0.0, 0.4, 0.8, 1.3, 1.9, 2.6};  // m/s², increasing
  std::vector<double> curvature_offsets = {-0.1, -0.04, -0.015, 0.0, 0.015, 0.04, 0.1};  // 1/m added to κ_ref, increasing
  // The reference curvature's lateral law (common/sim/ego_model.h): the same as the expert's, so
  // "follow the lane" is the zero offset. Keys lookahead_min_m, lookahead_time_s in this section.
  sim::PurePursuit pursuit;
  double max_abs_curvature = 0.45;   // |κ| of an action is clipped to this (1/m; ego limit is 0.5)
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// Pure-pursuit curvature (1/m, sim::PurePursuit) from the box centre to the point one lookahead
// ahead of the centre on the scene's route (ego frame; route point 0 is at the front bumper, the
// route is Catmull-Rom densified), clipped to max_abs_curvature; 0 without route.
double ReferenceCurvature(const scene::Scene& scene, const ActionSpaceOptions& a);

// Architecture and behaviour options of the network.
struct DrivingModelOptions {
  int d_model = 48;        // token width
  int heads = 4;           // attention heads; must divide d_model
  int mlp_hidden = 96;     // hidden width of the transformer MLPs
  int self_blocks = 1;     // self-attention blocks over [ego | agents | road | route]
  int head_hidden = 96;    // hidden width of the action head
  uint64_t init_seed = 1;  // parameter initialisation seed
  std::string choice = "mode";  // "mode" | "sample": how a driver turns the distribution into an action
  // How the chosen bin becomes an action: "bin" = its accel and curvature offset; "local_mean" =
  // the probability-weighted mean of the accel bins and of the curvature offsets in the 3×3
  // neighbourhood of the chosen bin. Labels are two-hot encoded between neighbouring bins, so a
  // sharp distribution recovers the continuous label instead of snapping to a bin (the curvature
  // offsets are 0.015–0.06 1/m apart: one bin of steering error held through a turn drifts the
  // ego ~0.5 m towards the inside). The distribution itself is the same either way.
  std::string decode = "local_mean";
  // The driving rules of the interaction features, stored in the model file with every other
  // option: which agents are on the ego's path (m) and the IDM law (map `idm`). rdar_drive_train
  // copies both from sim.expert, so the features follow the rule the expert's labels follow.
  scene::CorridorRule corridor;
  sim::IdmParams idm;
  ActionSpaceOptions actions;
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
  // YAML text of every field (stored in the model file; LoadFrom of it gives the same options).
  std::string ToYaml() const;
};

// Largest |curvature| (1/m) of the scene's route between s0 and s1 m ahead of the front bumper
// (turning angle between consecutive route segments / their spacing).
double RouteCurvatureAhead(const scene::Scene& scene, double s0, double s1);

// Extra per-agent features appended to the scene's: the route-relative features of the scene's
// feature table (scene::AgentRouteFeature), scaled as the table says.
constexpr int kAgentExtra = scene::kAgentRouteDim;

// Extra ego features describing the interaction with the VISIBLE agents only (absent slots are
// never read, so masking semantics stay exact), mirroring the expert's leader search:
//  leader = nearest visible agent in the route corridor ahead (arc length > −1 m, |lateral| <
//  1.6 m + half its width): has-leader flag, gap along the route /20 (capped at 80 m), its speed
//  along the route /10, closing speed /10, inverse time-to-collision (1/s, ≤ 2), the IDM
//  acceleration towards it /3 (speed limit as desired speed; free-road value without leader),
//  the deceleration needed to match its speed before the gap closes /5 (≤ 2);
//  crossing = nearest visible agent 0–40 m ahead outside the corridor whose lateral motion
//  brings it into the corridor within 3 s: flag, arc length /20, time to enter /3;
//  stop line = the next line the expert would hold at (red, yellow, or a stop sign the ego has
//  not yet stopped for; from the ego features, not agents): flag, deceleration needed to stop
//  0.5 m before it /5 (≤ 2), the IDM acceleration towards it as a standing obstacle /3;
//  right of way = a visible agent flagged kAgConflict while the next junction's entry is within
//  sim::kYieldRangeM (40 m) ahead: flag, deceleration needed to stop at the entry /5 (≤ 2), IDM towards the entry /3.
constexpr int kEgoInteraction = 16;
struct InteractionFeatures {
  float v[kEgoInteraction] = {};
  // Diagnostics (not model inputs): slots of the leader / crossing agent (-1: none) and the
  // leader's signed lateral offset from the route, m.
  int leader_slot = -1, cross_slot = -1;
  float leader_lat = 0;
};
InteractionFeatures ComputeInteractionFeatures(const scene::Scene& scene, const scene::CorridorRule& corridor = {},
                                               const sim::IdmParams& idm = {});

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

// Frozen model file (little-endian): "RDARPID1", u32 format 1, u32 len + options YAML
// (DrivingModelOptions::ToYaml), u64 scene-spec hash, then a WeightSnapshotData body as in
// common/core/weights.h (model name "driving_policy", arch hash, params, params checksum), and a
// final u64 Checksum64 of every preceding byte. Written atomically (tmp + rename).
Status SaveDrivingPolicy(const DrivingModel& model, const nn::Params<float>& params, const std::string& path);
// NotFound / IoError / Corruption (bad magic, truncated, checksum) / Mismatch (scene spec or
// architecture differs from the options stored in the file). `spec` is the spec the caller
// will feed (default spec when omitted).
Result<std::shared_ptr<const NeuralDrivingPolicy>> LoadNeuralDrivingPolicy(const std::string& path,
                                                                          const scene::SceneSpec& spec = {});
// The seam-level loader the actor, evaluator and tools use.
Result<std::shared_ptr<const DrivingPolicy>> LoadDrivingPolicy(const std::string& path, const scene::SceneSpec& spec = {});

}  // namespace rdar::driving
