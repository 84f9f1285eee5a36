// Options of the RDAR learning core (paper §3–4): k-sample range, V-trace clipping
// and discount, loss weights, optimiser. Every field documents its unit and default; defaults are
// the paper's where it gives one. Plain values; load at start-up from one thread.
#pragma once

#include <cstdint>

#include "common/core/config.h"
#include "common/core/status.h"

namespace rdar::rl {

// How many agents an action selects. k is drawn once per scenario (episode), uniform on
// [k_min, k_max]; a scene with fewer present agents than k selects all of them.
struct SamplingOptions {
  int k_min = 1;   // agents, ≥ 1
  int k_max = 16;  // agents, ≥ k_min; also the width of one sample_idx row in a Trajectory

  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// V-trace (IMPALA, Espeholt et al. 2018) and the four-term loss
// L = L_policy + critic_weight·L_critic + entropy_weight·L_entropy + smooth_weight·L_smooth.
struct LossOptions {
  double discount = 0.99;        // γ per step, in [0, 1]
  double rho_bar = 1.0;          // ρ̄: clip of the importance weight in the v-target (> 0)
  double c_bar = 1.0;            // c̄: clip of the trace-cutting coefficient (> 0, usually ≤ ρ̄)
  double pg_rho_bar = 1.0;       // clip of ρ in the policy-gradient advantage (> 0)
  double critic_weight = 0.1;    // λ_c (paper)
  double entropy_weight = 0.2;   // λ_e (paper); the minimised term is −H(p): favours uniform p
  double smooth_weight = 0.05;   // λ_s (paper)

  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// Learner: batching, optimiser and admission of unrolls.
struct LearnerOptions {
  int batch_size = 16;             // unrolls per update, ≥ 1
  double learning_rate = 2e-5;     // Adam step size (paper)
  double adam_beta1 = 0.9;         // Adam first-moment decay
  double adam_beta2 = 0.999;       // Adam second-moment decay
  double adam_eps = 1e-8;          // Adam denominator epsilon
  double max_grad_norm = 40.0;     // global-norm gradient clip; 0 disables
  int64_t max_policy_lag = 0;      // reject unrolls older than this many versions; 0 = any age
  int unroll_length = 0;           // required T of every unroll; 0 = any
  int threads = 1;                 // batch-parallel forward/backward workers (1 = caller only)
  int max_scenes_per_chunk = 64;   // scenes per forward/backward pass (whole unrolls, at least
                                   // one): bounds activation memory; each chunk runs forward,
                                   // loss and backward in turn, nothing is recomputed
  LossOptions loss;                // section "loss"
  // Sample reuse (an extension of the paper's single pass, as LASER's replay): every unroll a
  // fresh update trained on is kept among the last replay_buffer_unrolls; while fewer than a
  // batch of fresh unrolls wait, the learner may run replay updates on batches drawn uniformly
  // from that buffer (V-trace corrects for their older behaviour policy with its ρ̄/c̄
  // clipping), at most replay_ratio of them per fresh update. Replay uses only the learner's idle
  // time, so fresh samples are never delayed. 0 = the faithful single pass.
  double replay_ratio = 0;         // replay updates per fresh update, 0..16
  int replay_buffer_unrolls = 256; // unrolls kept for replay (≥ batch_size when replay_ratio > 0)
  // Return normalisation (an extension, PopArt, van Hasselt et al. 2016): the critic predicts
  // values in units of a running estimate of the v-targets' mean and standard deviation
  // (exponential moving moments over updates, debiased, decay return_norm_decay per update);
  // V-trace runs on the de-normalised values, the critic is fitted to normalised targets, the
  // policy gradient's advantages are divided by the scale; when the estimate moves, the value
  // head's last layer is rescaled so that its outputs in reward units are preserved. The
  // estimate is checkpointed. false = the paper's critic.
  bool return_norm = false;
  double return_norm_decay = 0.01; // weight of each update's batch moments, (0, 1]
  double return_norm_min_scale = 1e-2;  // floor of the scale, reward units (> 0)

  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

}  // namespace rdar::rl
