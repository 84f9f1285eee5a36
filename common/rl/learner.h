// The learner core: admits unrolls (validating them and counting the
// refused ones by reason), forms batches, recomputes π^R and V on them with the current weights,
// computes the V-trace loss and its gradients through the RDAR model, clips the global gradient
// norm and applies Adam; counts versions (one per update), reports throughput, policy lag and every
// loss term, and exports the weights as a flat buffer with the architecture hash for a
// WeightSnapshot. No DDS: the learner service feeds it unrolls converted from Trajectories.
// Thread-safety: none inside; one thread drives a Learner (its internal pool parallelises a batch).
#pragma once

#include <array>
#include <chrono>
#include <deque>
#include <map>
#include <set>
#include <string>
#include <memory>
#include <vector>

#include "common/core/status.h"
#include "common/nn/nn.h"
#include "common/rl/loss.h"
#include "common/rl/model.h"
#include "common/rl/rl_options.h"
#include "common/rl/unroll.h"

namespace rdar::rl {

struct UpdateStats {
  uint64_t version = 0;          // learner version after the update
  LossTerms loss;                // every loss term, before the update
  double grad_norm = 0;          // global gradient norm before clipping
  double learning_rate = 0;
  long samples = 0;              // unroll steps trained on
  double seconds = 0;            // wall time of the update
  double samples_per_s = 0;      // samples / seconds
  double mean_policy_lag = 0;    // learner version − behaviour version, over the batch
  uint64_t max_policy_lag = 0;
  bool replay = false;           // a replay update (ReplayUpdate), not one on fresh unrolls
};

struct LearnerStats {
  uint64_t version = 0;
  uint64_t updates = 0;
  uint64_t accepted = 0;
  uint64_t rejected = 0;
  std::array<uint64_t, static_cast<size_t>(UnrollDefect::kNumDefects)> rejected_by{};  // by UnrollDefect
  uint64_t samples_trained = 0;
  uint64_t replay_updates = 0;   // of `updates`, those on replayed unrolls (ReplayUpdate)
  size_t replay_buffered = 0;    // unrolls kept for replay
  double update_seconds = 0;     // time spent inside updates
  double samples_per_s = 0;      // samples_trained / update_seconds
  double updates_per_s = 0;      // updates / update_seconds
  size_t queued = 0;
  UpdateStats last;
};

class Learner {
 public:
  // Builds the model, initialises its parameters from model_options.init_seed and the optimiser.
  // Also tunes the process's allocator for large tensors (nn::TuneAllocatorForLargeTensors).
  static Result<std::unique_ptr<Learner>> Create(const LearnerOptions& options, const ModelOptions& model_options,
                                                 const scene::SceneSpec& spec);

  // Validates `u` against the spec, the model's arch hash and the current version, and refuses a
  // (actor_id, trajectory_seq) pair it accepted before (kDuplicate: the last kSeqWindow sequence
  // numbers of the last kMaxActors actor ids are remembered; not checkpointed); queues it if
  // well-formed, otherwise counts it under its defect. Never trains on a refused unroll.
  UnrollVerdict Submit(Unroll u);
  // Drops the oldest queued unrolls until at most `max_queued` remain; returns how many.
  size_t DropOldest(size_t max_queued) {
    size_t n = 0;
    for (; queue_.size() > max_queued; ++n) queue_.pop_front();
    return n;
  }
  // Counts a refusal decided outside the learner (e.g. kTooLarge by the service).
  void CountRefusal(UnrollDefect d);
  static constexpr size_t kSeqWindow = 4096;
  static constexpr size_t kMaxActors = 1024;
  size_t queued() const { return queue_.size(); }
  // One update on the oldest batch_size queued unrolls; Unavailable if fewer are queued. With
  // replay on (LearnerOptions::replay_ratio), the batch's unrolls then go to the replay buffer.
  Result<UpdateStats> Update();
  // Whether a replay update is allowed now: replay on, a batch in the buffer, and fewer replay
  // updates so far than replay_ratio × fresh updates. The caller runs them only while fewer than
  // a batch of fresh unrolls are queued (the learner service does).
  bool ReplayDue() const;
  // One update on batch_size distinct unrolls drawn uniformly from the replay buffer (the draw is
  // seeded: the same calls give the same batches); those older than max_policy_lag (when set)
  // leave the buffer first. Unavailable if it holds fewer than a batch.
  Result<UpdateStats> ReplayUpdate();
  // One update on exactly these unrolls (each must have passed ValidateUnroll for this learner).
  UpdateStats TrainOn(const std::vector<const Unroll*>& batch);

  // Loss terms and, if grads is non-null, their gradient w.r.t. the flat parameters at `params`
  // (no update). V-trace targets are computed at `params` unless fixed_targets is given (the
  // stop-gradient check holds them fixed); targets_used receives the ones used. Templated for the
  // gradient check: T = double evaluates the model in double precision.
  template <typename T>
  LossTerms LossAndGradient(const nn::Params<T>& params, const std::vector<const Unroll*>& batch,
                            nn::Params<T>* grads, const std::vector<UnrollTargets>* fixed_targets = nullptr,
                            std::vector<UnrollTargets>* targets_used = nullptr) const;

  uint64_t version() const { return version_; }
  // The weights as a sealed snapshot of version() (model name, arch hash, params, checksum).
  WeightSnapshotData ExportWeights() const { return nn::ExportSnapshot(params_, version_); }
  // Restores weights (e.g. from the param server after a restart) and sets the version.
  Status ImportWeights(const WeightSnapshotData& snapshot, uint64_t version);

  // Checkpoint of model + optimizer + counters in `dir`: versioned parameter and Adam files, then
  // a marker file naming them, renamed into place last (a crash mid-write leaves the previous
  // checkpoint intact). Older versioned files are removed.
  Status SaveCheckpoint(const std::string& dir) const;
  // Restores what SaveCheckpoint wrote: Mismatch for another architecture, Corruption for a
  // damaged file, NotFound when there is no checkpoint.
  Status LoadCheckpoint(const std::string& dir);
  static std::string CheckpointMarker(const std::string& dir) { return dir + "/learner.ckpt"; }
  // Refuses to train from a resume point behind the weights already served: Aborted when the
  // snapshot folder `served_dir` (the parameter server's checkpoints) holds this model at a
  // version newer than the learner's (its own checkpoint in `dir` was lost or replaced while the
  // parameter server kept its own). Every actor would refuse its snapshots as regressions and it
  // every trajectory as "from the future"; the message names both folders and the two ways out.
  Status CheckNotBehind(const std::string& dir, const std::string& served_dir) const;

  const RdarModel& model() const { return *model_; }
  std::shared_ptr<const RdarModel> model_ptr() const { return model_; }
  const nn::Params<float>& params() const { return params_; }
  const LearnerOptions& options() const { return options_; }
  LearnerStats stats() const;
  // The critic's units (LearnerOptions::return_norm; the identity when it is off or before the
  // first update).
  const ValueNorm& value_norm() const { return value_norm_; }

 private:
  Learner(const LearnerOptions& o, std::shared_ptr<const RdarModel> model);

  LearnerOptions options_;
  std::shared_ptr<const RdarModel> model_;
  nn::Params<float> params_;
  nn::Adam adam_;
  std::unique_ptr<nn::ThreadPool> pool_;
  std::deque<Unroll> queue_;
  std::deque<Unroll> replay_;        // the last replay_buffer_unrolls unrolls trained on, oldest first
  uint64_t fresh_updates_ = 0;       // Update calls since this learner was made (not checkpointed), for ReplayDue
  uint64_t replay_draws_ = 0;        // seeds the replay batch draws
  std::map<std::string, std::set<uint64_t>> accepted_seqs_;  // actor_id → recent accepted seqs
  uint64_t version_ = 0;
  LearnerStats stats_;
  // Return normalisation: exponential moving first and second moments of the v-targets (reward
  // units) and the sum of their weights (debiasing; 0 before the first update). value_norm_ is
  // derived from them (UnitsFromMoments), kept because every chunk of every update reads it.
  double norm_m1_ = 0, norm_m2_ = 0, norm_weight_ = 0;
  ValueNorm value_norm_;
  ValueNorm UnitsFromMoments() const;
  // After an update: folds the batch's v-targets (critic units at the old value_norm_) into the
  // moments, sets value_norm_ from them and rescales the value head's last layer so that V in
  // reward units is unchanged.
  void UpdateValueNorm(const std::vector<UnrollTargets>& targets);
};

}  // namespace rdar::rl
