// Relevance scoring methods behind one interface (paper §5 "Baselines"): RDAR (each
// scorer architecture, from a weight snapshot or checkpoint file), closest-k, random-k (seeded),
// input attribution with π^D (N+1 passes, Jensen–Shannon), and no filter. A scorer maps a batch of
// scenes to one score per agent slot (higher = more relevant; absent slots get NaN, i.e. no score);
// SelectVisible() turns scores into the greedy top-k slots shown to π^D. Used by the closed-loop
// runner (runner.h), the evaluator service and the actor. No DDS, no processes.
// Thread-safety: a scorer instance is NOT thread-safe (random-k keeps an engine, RDAR a cache);
// use one per thread. RDAR scorers may share one immutable model; SetWeights must not run
// concurrently with Score on the same instance.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"
#include "common/core/weights.h"
#include "common/driving/driving_policy.h"
#include "common/nn/params.h"
#include "common/rl/model.h"
#include "common/scene/features.h"
#include "common/scene/scene_spec.h"

namespace rdar::eval {

// Scores of one scene: size max_agents, NaN exactly on absent slots.
using SlotScores = std::vector<double>;

inline double NoScore() { return std::numeric_limits<double>::quiet_NaN(); }

class RelevanceScorer {
 public:
  virtual ~RelevanceScorer() = default;
  // Method name used in result files and reports: "rdar_full_scene", "closest", "random",
  // "attribution", "no_filter" (an RDAR scorer may carry a user label instead).
  virtual std::string name() const = 0;
  // Batched scoring: (*out)[b] are the slot scores of scenes[b]. Scenes must have the spec's sizes
  // (InvalidArgument naming the scene otherwise).
  virtual Status Score(const std::vector<const scene::Scene*>& scenes, std::vector<SlotScores>* out) = 0;
  // Called at the start of every episode (random-k reseeds from it so that runs are reproducible
  // and resumable episode by episode). Default: nothing.
  virtual void BeginEpisode(uint64_t episode_seed) {}
  // True for the no-filter baseline: every present agent is shown, whatever k.
  virtual bool shows_all() const { return false; }
  // Model FLOPs to score one scene with `present` agents (multiply-adds × 2), or -1 if not known.
  // Closest/random count their few arithmetic operations per agent. (The complexity class of a
  // method is the method registry's, method_registry.h.)
  virtual double FlopsPerScene(int present) const = 0;
};

// Greedy top-k of `scores` among present slots (mask != 0), highest first, ties by lower slot;
// all present slots when k < 0 or k ≥ present. NaN scores are never selected.
std::vector<int> GreedyTopKSlots(const SlotScores& scores, const std::vector<uint8_t>& mask, int k);

// The slots shown to π^D: every present slot for a shows_all() scorer, else GreedyTopKSlots.
std::vector<int> SelectVisible(const RelevanceScorer& scorer, const SlotScores& scores, const scene::Scene& scene, int k);

// ---- Baselines --------------------------------------------------------------------------------

// Closest-k: score = −distance from the ego centre to the agent centre (m), ego frame.
class ClosestScorer final : public RelevanceScorer {
 public:
  std::string name() const override { return "closest"; }
  Status Score(const std::vector<const scene::Scene*>& scenes, std::vector<SlotScores>* out) override;
  double FlopsPerScene(int present) const override { return 4.0 * present; }
};

// Random-k: i.i.d. uniform scores per present agent and step, from an engine seeded by
// (seed, episode seed) at BeginEpisode.
class RandomScorer final : public RelevanceScorer {
 public:
  explicit RandomScorer(uint64_t seed) : seed_(seed), rng_(seed) {}
  std::string name() const override { return "random"; }
  Status Score(const std::vector<const scene::Scene*>& scenes, std::vector<SlotScores>* out) override;
  void BeginEpisode(uint64_t episode_seed) override;
  double FlopsPerScene(int present) const override { return 1.0 * present; }

 private:
  uint64_t seed_;
  std::mt19937_64 rng_;
};

// Path scorer: a rule-based, route-aware ranking, the ceiling of what "who is on my path" can
// reach (not a learned method). Tiers, each above the next: (1) agents flagged in right-of-way
// conflict with the ego's next junction passage (kAgConflict), by distance; (2) agents in the
// ego's path corridor ahead (scene::CorridorRule), the leader (smallest route distance) first;
// (3) agents moving towards the corridor that reach it within crossing_horizon_s, soonest first;
// (4) everyone else by distance along the route ahead (agents behind the front bumper count
// double their distance) plus lateral offset.
class PathScorer final : public RelevanceScorer {
 public:
  explicit PathScorer(scene::CorridorRule corridor = {}, double crossing_horizon_s = 4.0)
      : corridor_(corridor), horizon_s_(crossing_horizon_s) {}
  std::string name() const override { return "path"; }
  Status Score(const std::vector<const scene::Scene*>& scenes, std::vector<SlotScores>* out) override;
  // Projection onto the densified route (~80 segments) per agent.
  double FlopsPerScene(int present) const override { return 80.0 * 20 * present; }

 private:
  scene::CorridorRule corridor_;
  double horizon_s_;
};

// No filter (k = N): every present agent scores 0 and is shown.
class NoFilterScorer final : public RelevanceScorer {
 public:
  std::string name() const override { return "no_filter"; }
  Status Score(const std::vector<const scene::Scene*>& scenes, std::vector<SlotScores>* out) override;
  bool shows_all() const override { return true; }
  double FlopsPerScene(int present) const override { return 0; }
};

// Attribution (Cusumano-Towner et al. 2025): π^D is evaluated on the full scene and on the scene
// with each present agent left out in turn, in one batched Distribution call per chunk of
// `max_batch` scenes; score_i = JS(π^D(full), π^D(without i)). The policy must outlive the scorer.
class AttributionScorer final : public RelevanceScorer {
 public:
  // driving_flops_per_scene: π^D's cost of one scene if configured (> 0); else the policy's own
  // FlopsPerScene(N) is asked (Pack pads the N + 1 scenes of a step to N agents).
  AttributionScorer(std::shared_ptr<const driving::DrivingPolicy> policy, int max_batch = 256,
                    double driving_flops_per_scene = -1);
  std::string name() const override { return "attribution"; }
  Status Score(const std::vector<const scene::Scene*>& scenes, std::vector<SlotScores>* out) override;
  double FlopsPerScene(int present) const override {
    const double pass = flops_ > 0 ? flops_ : policy_ ? policy_->FlopsPerScene(present) : -1;
    return pass < 0 ? -1 : pass * (present + 1);
  }
  // π^D passes made by the last Score call (N+1 per scene), for tests and benchmarks.
  int last_passes() const { return last_passes_; }

 private:
  std::shared_ptr<const driving::DrivingPolicy> policy_;
  int max_batch_;
  double flops_;
  int last_passes_ = 0;
};

// RDAR: the relevance model's logits φ (greedy top-k at deployment).
class RdarScorer final : public RelevanceScorer {
 public:
  // A scorer with the model's fresh initial parameters (tests, untrained baselines).
  RdarScorer(std::shared_ptr<const rl::RdarModel> model, std::string label = "");
  std::string name() const override { return label_; }
  Status Score(const std::vector<const scene::Scene*>& scenes, std::vector<SlotScores>* out) override;
  double FlopsPerScene(int present) const override { return model_->ForwardFlopsPerScene(true); }
  // Hot swap (evaluator) through the one accept path (nn::ImportSnapshot): Mismatch when the
  // snapshot's model, arch hash or size is not this model's, Corruption on a bad checksum,
  // OutOfRange when it is older than `at_least` (the version in use), if given.
  Status SetWeights(const WeightSnapshotData& snapshot, std::optional<uint64_t> at_least = std::nullopt);
  // Loads a weight file (ReadSnapshotFile: a parameter server checkpoint, nn::SaveParams output
  // or an older RDARPRM1 file). NotFound / Corruption / Mismatch name the file.
  Status LoadWeightsFile(const std::string& path);
  uint64_t weights_version() const { return version_; }
  const rl::RdarModel& model() const { return *model_; }

 private:
  std::shared_ptr<const rl::RdarModel> model_;
  std::string label_;
  nn::Params<float> params_;
  uint64_t version_ = 0;
  nn::Mat<float> logits_;
};

// ---- Construction from configuration ------------------------------------------------------------

// One evaluation method of a config file's `methods:` list.
struct MethodOptions {
  std::string name;          // label in results and reports (unique); default: from kind/arch
  std::string kind;          // a kind of the method registry (method_registry.h): rdar, closest, …
  std::string weights;       // rdar: weight file (snapshot or params file), or a folder of snapshots
                             // (a run's <run_dir>/weights: the newest); "" = untrained init
  rl::ModelOptions model;    // rdar: architecture (model.arch, d_model, …) matching the weights
  uint64_t seed = 7;         // random: base seed
  int attribution_batch = 256;  // attribution: scenes per π^D call
  // false: run at the plan's table_k only (its Table 1 row, no curve against k): a method the
  // table needs on every episode but whose curves would cost more than they tell.
  bool curves = true;
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
  // The label: name, or "rdar_<arch>" (a learned kind) / kind.
  std::string Label() const;
};

// `path` itself, or for a folder its newest .rdarw snapshot (NotFound when it has none).
Result<std::string> ResolveWeightsFile(const std::string& path);
// Builds a scorer through the method registry's factory of m.kind. `policy` is needed by
// attribution (may be null otherwise).
Result<std::unique_ptr<RelevanceScorer>> MakeScorer(const MethodOptions& m, const scene::SceneSpec& spec,
                                                    std::shared_ptr<const driving::DrivingPolicy> policy,
                                                    double driving_flops_per_scene = -1);
// The RDAR scorer of a learned method: its architecture, and its weights when `weights` is set
// (the registry's factory of "rdar").
Result<std::unique_ptr<RelevanceScorer>> MakeRdarScorer(const MethodOptions& m, const scene::SceneSpec& spec);

}  // namespace rdar::eval
