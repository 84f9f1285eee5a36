// V-trace off-policy targets (IMPALA, Espeholt et al. 2018, §4.1) for one unroll: clipped
// importance weights ρ_t = min(ρ̄, π/μ) and c_t = min(c̄, π/μ), per-step discount γ_t = γ·(1 − done_t)
// (an episode end inside the unroll cuts both the bootstrap and the trace), bootstrap from V(s_T).
// Pure functions; thread-safe.
#pragma once

#include <cstdint>
#include <vector>

namespace rdar::rl {

struct VTraceInput {
  std::vector<double> target_logp;     // T: log π(a_t | s_t) under the current parameters
  std::vector<double> behaviour_logp;  // T: log μ(a_t | s_t) of the actor that acted
  std::vector<double> reward;          // T
  std::vector<uint8_t> done;           // T: 1 if the transition t → t+1 ended the episode
  std::vector<double> values;          // T + 1: V(s_0..s_T); values[T] is the bootstrap
};

struct VTraceParams {
  double discount = 0.99;
  double rho_bar = 1.0;
  double c_bar = 1.0;
  double pg_rho_bar = 1.0;
};

struct VTraceOutput {
  std::vector<double> vs;              // T: v-targets v_t
  std::vector<double> pg_advantages;   // T: min(pg_ρ̄, π/μ)·(r_t + γ_t v_{t+1} − V(s_t)), v_T = V(s_T)
  std::vector<double> rho;             // T: min(ρ̄, π/μ)
};

// Backward recursion v_t − V(s_t) = δ_t + γ_t c_t (v_{t+1} − V(s_{t+1})),
// δ_t = ρ_t (r_t + γ_t V(s_{t+1}) − V(s_t)). Sizes must agree (asserted by the caller's validator).
VTraceOutput ComputeVTrace(const VTraceInput& in, const VTraceParams& p);

}  // namespace rdar::rl
