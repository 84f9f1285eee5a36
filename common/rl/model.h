// The RDAR relevance model (paper §4, Fig. 6): one shared encoder — ego/agent/road/route
// projections, an agent encoder (agents attend to each other and to the ego), a scene encoder
// (learned latent tokens cross-attending to [ego, agents, road, route], then a self-attention
// block) — a value head on the pooled latents (the full scene, for every architecture), and a
// scoring head whose input depends on the architecture:
//   kAgentFeatures (a): the agent projection layer's outputs;
//   kAgentEncoder  (b): the agent encoder's outputs;
//   kFullScene     (c): agent tokens re-projected from the scene latents by a cross-attention block.
// Scores of absent agents are 0 and must be masked (the loss and samplers do).
// Thread-safety: an RdarModel is immutable after construction (as the nn layers); any number of
// threads may run Forward/Backward at once, each with its own cache, outputs and gradients.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"
#include "common/nn/nn.h"
#include "common/scene/features.h"
#include "common/scene/scene_spec.h"

namespace rdar::rl {

enum class ScorerArch { kAgentFeatures, kAgentEncoder, kFullScene };
// "agent_features" | "agent_encoder" | "full_scene" (also "a" | "b" | "c").
Result<ScorerArch> ParseScorerArch(const std::string& s);
const char* ScorerArchName(ScorerArch a);

struct ModelOptions {
  std::string arch = "full_scene";  // scorer architecture, see ScorerArch
  int d_model = 64;                 // token width
  int heads = 4;                    // attention heads; must divide d_model
  int mlp_hidden = 128;             // hidden width of the transformer MLPs
  int latent_tokens = 8;            // scene-encoder latent tokens
  int head_hidden = 64;             // hidden width of the score and value heads
  uint64_t init_seed = 1;           // parameter initialisation seed

  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// A batch of B scenes as model inputs (nn token conventions, tensor.h).
template <typename T>
struct SceneBatch {
  int batch = 0;
  nn::Mat<T> ego;        // B × ego_dim
  nn::Mat<T> agents;     // (B*N) × kAgentInputs: the scene's agent features, then the route-relative ones
  nn::Mask agent_mask;   // B × N
  nn::Mat<T> road;       // (B*L) × road_dim
  nn::Mask road_mask;    // B × L
  nn::Mat<T> route;      // B × (route_points * 3): x, y, mask per point, as one token
};

// Inputs of one agent token: its scene features and its route-relative features (distance along
// the ego's route, lateral offset, speed along it, in the path corridor), so that every scorer
// architecture sees who is on the ego's path.
constexpr int kAgentInputs = scene::kAgentDim + scene::kAgentRouteDim;

// Packs scenes into model inputs, scaled by the scene's feature table (common/scene/features.h).
template <typename T>
SceneBatch<T> PackScenes(const scene::SceneSpec& spec, const std::vector<const scene::Scene*>& scenes);

class RdarModel {
 public:
  // Builds the layout (model type "rdar_<arch>") and nothing else; parameters live in Params.
  // Fails with InvalidArgument on bad options.
  static Result<std::shared_ptr<const RdarModel>> Create(const ModelOptions& options, const scene::SceneSpec& spec);

  template <typename T>
  struct Cache;

  // logits: B × N (0 on absent agents); values: B × 1. With want_values = false only what the
  // scores need is computed (the actor's inference path; values untouched). cache may be null.
  template <typename T>
  void Forward(const nn::Params<T>& p, const SceneBatch<T>& in, nn::Mat<T>* logits, nn::Mat<T>* values,
               Cache<T>* cache, bool want_values = true) const;
  // The actor's inference path: scores only.
  template <typename T>
  void Score(const nn::Params<T>& p, const SceneBatch<T>& in, nn::Mat<T>* logits) const {
    Forward<T>(p, in, logits, nullptr, nullptr, false);
  }
  // Adds ∂L/∂θ into *grads given ∂L/∂logits (B × N) and ∂L/∂values (B × 1); needs a cache of a
  // Forward with want_values = true.
  template <typename T>
  void Backward(const nn::Params<T>& p, const Cache<T>& cache, const nn::Mat<T>& dlogits, const nn::Mat<T>& dvalues,
                nn::Params<T>* grads) const;

  // Fresh parameters from options.init_seed.
  nn::Params<float> InitParams() const;

  ScorerArch arch() const { return arch_; }
  const ModelOptions& options() const { return options_; }
  const scene::SceneSpec& spec() const { return spec_; }
  std::shared_ptr<const nn::ParamLayout> layout() const { return layout_; }
  uint64_t arch_hash() const { return layout_->ArchHash(); }
  // The value head's last layer (hidden → 1, with bias): return normalisation rescales it.
  const nn::Linear& value_output_layer() const { return value_head_.layers().back(); }
  // Multiply-adds ×2 of one scene's Forward (all slots, present or not: masked tokens are computed
  // too). scores_only counts the want_values = false path. Backward costs about twice this.
  double ForwardFlopsPerScene(bool scores_only = false) const;

 private:
  RdarModel(const ModelOptions& o, const scene::SceneSpec& spec, ScorerArch arch);

  ModelOptions options_;
  scene::SceneSpec spec_;
  ScorerArch arch_;
  std::shared_ptr<nn::ParamLayout> layout_;
  nn::MLP ego_proj_, agent_proj_, road_proj_, route_proj_;
  nn::TransformerBlock agent_enc_;
  nn::LearnedTokens latents_;
  nn::TransformerBlock scene_cross_, scene_self_, reproject_;
  nn::MLP score_head_, value_head_;
};

template <typename T>
struct RdarModel::Cache {
  typename nn::MLP::template Cache<T> ego_proj, agent_proj, road_proj, route_proj, score_head, value_head;
  typename nn::TransformerBlock::template Cache<T> agent_enc, scene_cross, scene_self, reproject;
  nn::Mask agent_mask, enc_mask, ctx_mask;
  int batch = 0;
  bool has_values = false;
};

}  // namespace rdar::rl
