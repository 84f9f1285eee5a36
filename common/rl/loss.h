// The RDAR loss (paper eq. 5–9) over a batch of unrolls, given the model's scores φ
// and values V for every scene: L = L_policy + λ_c L_critic + λ_e L_entropy + λ_s L_smooth, each
// term reported separately, with gradients w.r.t. φ and V (the model backpropagates them).
//   L_policy  = −mean_t[log π(a_t|s_t) · Â_t], Â_t = min(pg_ρ̄, π/μ)(r_t + γ_t v_{t+1} − V(s_t)),
//               the IMPALA form of the paper's ρ_t·Â_t (ρ appears once; ρ, Â are constants);
//   L_critic  = mean_t[(V(s_t) − v_t)²], v_t the V-trace target (a constant);
//   L_entropy = mean_t[Σ_i p_i log p_i] = −H(p), p = softmax over present agents (single draw);
//               minimising it pushes p towards uniform;
//   L_smooth  = mean over consecutive step pairs (t−1, t) of one episode of
//               Σ_i (p_i(s_t) − p_j(s_{t−1}))² over agents present at both steps with the same
//               agent id (slot i at t, slot j at t−1).
// mean_t runs over all T steps of all unrolls of the batch. Pure function; thread-safe.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "common/rl/rl_options.h"
#include "common/rl/unroll.h"

namespace rdar::rl {

// The model's outputs on one unroll's scenes.
struct UnrollForward {
  Eigen::MatrixXd logits;  // max_agents × T: column t = φ(s_t); entries of absent agents ignored
  Eigen::VectorXd values;  // T + 1: V(s_0..s_T)
  Eigen::VectorXd final_values;  // one per Unroll::final_scenes entry: V of a truncated episode's last state
};

struct LossTerms {
  double total = 0;
  double policy = 0;
  double critic = 0;
  double entropy = 0;        // the minimised term, mean of −H(p)
  double smooth = 0;
  // Diagnostics.
  double mean_entropy = 0;   // mean H(p), nats
  double mean_rho = 0;       // mean clipped importance weight
  double mean_advantage = 0; // mean Â_t (critic units: ÷ ValueNorm::scale under return normalisation)
  double mean_vs = 0;        // mean v-target (critic units)
  double mean_log_ratio = 0; // mean log π/μ of the taken k-samples
  long steps = 0;            // Σ T over the batch
  long smooth_pairs = 0;     // step pairs that entered L_smooth
};

struct LossGradients {
  std::vector<Eigen::MatrixXd> logits;  // per unroll, max_agents × T; zero on absent agents
  std::vector<Eigen::VectorXd> values;  // per unroll, T + 1; the bootstrap entry is 0 (a target only)
};

// V-trace quantities of one unroll; constants of the loss (no gradient flows through them).
struct UnrollTargets {
  std::vector<double> target_logp;    // T: log π(a_t | s_t) at the current parameters
  std::vector<double> vs;             // T: v-targets
  std::vector<double> pg_advantages;  // T: Â_t (includes the clipped ρ_t)
  std::vector<double> rho;            // T: min(ρ̄, π/μ)
};

// The critic's units (return normalisation, an extension: LearnerOptions::return_norm). The model's
// value output v is the normalised value: V = mean + scale · v in reward units. The identity
// (mean 0, scale 1, the default) is the paper's critic, bit for bit.
struct ValueNorm {
  double mean = 0;   // reward units
  double scale = 1;  // reward units per critic unit, > 0
};

// Runs V-trace on each unroll with the current scores and values. With `vn`, the values are
// de-normalised for V-trace (which runs in reward units) and the targets returned in the critic's
// units: vs = (v_t − mean) / scale, pg_advantages = Â_t / scale (so the policy gradient's size
// does not depend on the reward's scale).
std::vector<UnrollTargets> ComputeTargets(const std::vector<const Unroll*>& batch, const std::vector<UnrollForward>& fwd,
                                          const LossOptions& opt, const ValueNorm& vn = {});

// The denominators of the batch means: Σ T over the batch and the number of step pairs that can
// enter L_smooth. Computed from the unrolls alone (no model output), so a batch can be processed
// in parts: each part's loss and gradients with the WHOLE batch's normalisers are additive.
struct LossNormalisers {
  long steps = 0;
  long smooth_pairs = 0;
};
LossNormalisers BatchNormalisers(const std::vector<const Unroll*>& batch);

// The loss as a smooth function of (φ, V) with the targets held fixed — the stop-gradient
// semantics of the paper; finite differences of it check the gradients. With `norm` the means
// divide by its counts instead of the batch's own (batch is then a part of a larger batch; the
// reported steps and smooth_pairs stay this part's, so parts' LossTerms add up field by field).
LossTerms ComputeRdarLossWithTargets(const std::vector<const Unroll*>& batch, const std::vector<UnrollForward>& fwd,
                                     const std::vector<UnrollTargets>& targets, const LossOptions& opt,
                                     LossGradients* grads, const LossNormalisers* norm = nullptr);
// Field-by-field sum (LossTerms of parts of one batch computed with its normalisers).
void AddLossTerms(const LossTerms& part, LossTerms* sum);

// ComputeTargets then ComputeRdarLossWithTargets. `batch[b]` must have passed ValidateUnroll and
// `fwd[b]` hold its model outputs. `grads` may be null.
LossTerms ComputeRdarLoss(const std::vector<const Unroll*>& batch, const std::vector<UnrollForward>& fwd,
                          const LossOptions& opt, LossGradients* grads);

}  // namespace rdar::rl
