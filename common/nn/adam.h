// Adam optimiser with optional decoupled weight decay (AdamW), a learning-rate schedule hook and
// state save/restore (flat byte buffer or file), over the float parameters of one layout.
// Thread-safety: none inside; one Adam is driven by one thread (the learner's update loop).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"
#include "common/nn/params.h"

namespace rdar::nn {

struct AdamOptions {
  double lr = 2e-5;            // base learning rate (paper: 2e-5); the schedule may scale it
  double beta1 = 0.9;          // first-moment decay, in [0, 1)
  double beta2 = 0.999;        // second-moment decay, in [0, 1)
  double eps = 1e-8;           // denominator guard, > 0
  double weight_decay = 0.0;   // decoupled (AdamW): p -= lr * weight_decay * p, on tensors with decay=true
  double clip_grad_norm = 0.0; // global-norm clip applied by Step before the update; 0 = off

  // Keys: lr, beta1, beta2, eps, weight_decay, clip_grad_norm.
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// Learning rate at a (0-based) step given the base rate.
using LrSchedule = std::function<double(int64_t step, double base_lr)>;
LrSchedule ConstantLr();
// Linear warm-up over `warmup` steps, then cosine decay to min_ratio * base at `total` steps
// (constant afterwards).
LrSchedule WarmupCosineLr(int64_t warmup, int64_t total, double min_ratio = 0.0);

class Adam {
 public:
  // Sizes its moments to the layout and remembers its arch hash (checked on restore).
  Adam(const AdamOptions& options, std::shared_ptr<const ParamLayout> layout);

  void SetSchedule(LrSchedule schedule) { schedule_ = std::move(schedule); }
  // One update of *params from grads (same layout). If clip_grad_norm > 0 the gradient is
  // clipped first (grads is not modified). Returns the learning rate used.
  double Step(const Params<float>& grads, Params<float>* params);

  int64_t step() const { return step_; }
  double last_grad_norm() const { return last_grad_norm_; }  // before clipping, of the last Step
  const AdamOptions& options() const { return options_; }

  // State = magic, arch hash, size, step, m, v, XXH3 checksum. Restore: Mismatch for another
  // architecture, Corruption for a damaged buffer.
  std::vector<uint8_t> SaveState() const;
  Status RestoreState(const std::vector<uint8_t>& state);
  // Atomic write (tmp + rename) / read of SaveState's buffer.
  Status SaveToFile(const std::string& path) const;
  Status LoadFromFile(const std::string& path);

 private:
  AdamOptions options_;
  std::shared_ptr<const ParamLayout> layout_;
  LrSchedule schedule_;
  std::vector<float> m_, v_;
  std::vector<uint8_t> decay_;  // per scalar
  int64_t step_ = 0;
  double last_grad_norm_ = 0.0;
};

}  // namespace rdar::nn
