// Behaviour-cloning trainer of π^D: soft cross-entropy between the model's action distribution
// and the two-hot encoding of the recorded label, with random agent masking (so that scenes in
// which a relevance filter hid agents stay in-distribution), a train/validation split by episode,
// Adam with warm-up + cosine schedule, batch-parallel gradients on a thread pool, and loss curves
// (CSV + PNG). Train() is a blocking call driven by one thread (it owns its pool).
#pragma once

#include <functional>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"
#include "common/driving/dataset.h"
#include "common/driving/policy_model.h"
#include "common/nn/adam.h"

namespace rdar::driving {

struct TrainOptions {
  int epochs = 8;                 // passes over the training split
  int batch_size = 64;            // samples per Adam step
  double val_fraction = 0.1;      // share of episodes held out for validation, in [0, 0.9]
  // Random agent masking: with probability mask_prob a training sample is shown with a random
  // subset of its agents: half of those draws keep a uniform k in [0, mask_max_keep] agents, the
  // other half keep each agent with a probability drawn uniformly from [0, 1].
  double mask_prob = 0.5;
  int mask_max_keep = 16;
  double label_smoothing = 0.01;  // mass spread uniformly over all actions
  // Which recorded action is the target: "auto" = DrivingSample::label() (log samples: SUMO's
  // applied action; others: expert), "expert" = the expert controller's action everywhere (log
  // states relabelled, DAgger-style: a function of the observation, so easier to clone),
  // "applied" = the action that was actually taken, "hybrid" = log samples: SUMO's acceleration
  // with the expert's (pure-pursuit) curvature, other samples: the expert's action.
  std::string label = "auto";
  // Training samples whose label acceleration is below brake_below_mps2 get loss weight
  // brake_weight (the rare braking decisions dominate the closed-loop collision rate).
  double brake_weight = 1.0;
  double brake_below_mps2 = -1.0;
  // Labels of randomly masked samples: "none" = the full-scene label; "idm" = counterfactual: the
  // label's acceleration shifted by how much the IDM term towards the leader changes when only
  // the visible agents exist (IDM(visible) − IDM(all), ComputeInteractionFeatures), capped at
  // max(label, 2 m/s²) — so π^D drives as if hidden agents were not there (masking matters).
  std::string mask_relabel = "none";
  double warmup_fraction = 0.05;  // of all steps, linear lr warm-up; then cosine to min_lr_ratio
  double min_lr_ratio = 0.05;
  int threads = 2;                // gradient worker threads
  uint64_t seed = 1;              // shuffling and masking
  int max_val_samples = 4000;     // validation subsample cap (evaluated each epoch)
  nn::AdamOptions adam;           // section 'adam': lr 1e-3, clip 1.0, weight decay 1e-4 by default
  TrainOptions() { adam.lr = 1e-3; adam.clip_grad_norm = 1.0; adam.weight_decay = 1e-4; }
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// One row of the loss curve (per epoch; epoch 0 = before training).
struct CurvePoint {
  int epoch = 0;
  int64_t step = 0;
  double train_loss = 0;        // mean over the epoch's batches (with masking); NaN at epoch 0
  double val_loss = 0;          // all agents visible
  double val_loss_masked = 0;   // random 10 agents visible
  double val_accuracy = 0;      // mode == argmax of the target
  double lr = 0;
  double seconds = 0;           // wall time since the start
};

struct TrainResult {
  nn::Params<float> params;
  std::vector<CurvePoint> curve;
  int train_samples = 0, val_samples = 0;
};

// Progress callback: (epoch, batch in epoch, batches per epoch, running train loss).
using TrainProgress = std::function<void(int, int, int, double)>;

// Trains from `init` on `samples`. InvalidArgument when there are no training samples.
// `init` = null → fresh parameters from the model's init seed.
Result<TrainResult> TrainDrivingPolicy(const DrivingModel& model, const std::vector<DrivingSample>& samples,
                                       const TrainOptions& options, const nn::Params<float>* init = nullptr,
                                       const TrainProgress& progress = {}, const std::function<void(const CurvePoint&)>& on_epoch = {});

// Mean soft cross-entropy (and mode accuracy) of `params` on samples, each with only `keep`
// random agents visible when keep ≥ 0 (seeded), all visible when keep < 0.
struct EvalLoss {
  double loss = 0, accuracy = 0;
};
EvalLoss EvaluateLoss(const DrivingModel& model, const nn::Params<float>& params, const std::vector<const DrivingSample*>& samples,
                      int keep, uint64_t seed, double label_smoothing, const std::string& label = "auto");

// CSV (epoch,step,train_loss,val_loss,val_loss_masked,val_accuracy,lr,seconds) and a PNG plot.
Status WriteCurveCsv(const std::vector<CurvePoint>& curve, const std::string& path);
Status WriteCurvePng(const std::vector<CurvePoint>& curve, const std::string& path);

// Random visible subset as the trainer draws it (exposed for tests and tools).
std::vector<int> RandomVisibleSlots(const scene::Scene& s, int keep, std::mt19937_64* rng);

}  // namespace rdar::driving
