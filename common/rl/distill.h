// Warm start of an RDAR scorer by distillation (an extension of the paper's label-free method,
// issue "RDAR learns what matters" (b)): the model's logits are trained to rank each recorded
// scene's agents in a teacher's order (the rule-based path scorer, attribution, …), by the
// Plackett–Luce likelihood of the teacher's ordered top-n list — the probability that Gumbel
// top-k sampling from the logits, the actor's own sampler, draws exactly that list. The result is
// a weight file the learner can start RL from (learner.init_weights). No DDS, no simulator.
// Thread-safety: Distill runs on the calling thread plus its own pool; the model is shared
// read-only, the parameters are the caller's and must not be touched meanwhile.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"
#include "common/nn/params.h"
#include "common/rl/model.h"
#include "common/scene/scene_spec.h"

namespace rdar::rl {

// Section "distill" of rdar_distill's config.
struct DistillOptions {
  int list_length = 16;         // agents of the teacher's order imitated per scene (its top-n), ≥ 1
  int epochs = 4;               // passes over the training scenes
  int batch_size = 64;          // scenes per Adam step
  double learning_rate = 3e-4;  // Adam step size
  double max_grad_norm = 10.0;  // global-norm clip (0 = off)
  double val_fraction = 0.1;    // share of scenes held out (the last ones, by recording order)
  int eval_k = 10;              // agreement on the held-out scenes: |model top-k ∩ teacher top-k| / k
  int threads = 2;              // forward/backward workers per batch
  uint64_t seed = 1;            // shuffling of the training scenes

  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

struct DistillEpoch {
  int epoch = 0;                // 1-based
  double train_nll = 0;         // mean Plackett–Luce negative log-likelihood per scene (nats)
  double val_nll = 0;
  double val_overlap = 0;       // mean top-eval_k agreement on held-out scenes, in [0, 1]
  double seconds = 0;
};

// −log P(order | logits) under Plackett–Luce over the present slots (mask != 0) of one scene, and,
// if dlogits is non-null, its gradient added into dlogits[0..n). `order` lists distinct present
// slots, most relevant first; only its first `length` entries are drawn (default: all).
double PlackettLuceNll(const float* logits, const uint8_t* mask, int n, const std::vector<int>& order, float* dlogits,
                       size_t length = SIZE_MAX);

// Mean |top-k of logits ∩ top-k of the order| / min(k, present) (greedy top-k, present slots only).
double TopKOverlap(const float* logits, const uint8_t* mask, int n, const std::vector<int>& order, int k);

// Trains *params (a layout of `model`) so that the model ranks scenes[i] in teacher order
// orders[i] (each truncated to options.list_length). Scenes must match the model's spec.
// `progress` (may be empty) is called after every epoch. InvalidArgument on mismatched inputs or
// fewer than two scenes.
Result<std::vector<DistillEpoch>> Distill(const RdarModel& model, nn::Params<float>* params,
                                          const std::vector<const scene::Scene*>& scenes,
                                          const std::vector<std::vector<int>>& orders, const DistillOptions& options,
                                          const std::function<void(const DistillEpoch&)>& progress = {});

}  // namespace rdar::rl
