// V-trace off-policy targets (IMPALA, Espeholt et al. 2018, §4.1) for one unroll: clipped
// importance weights ρ_t = min(ρ̄, π/μ) and c_t = min(c̄, π/μ), bootstrap from V(s_T). An episode
// end inside the unroll cuts the trace; how it bootstraps depends on its kind:
//   terminated (collision, off-road, route end): no future, r_t + 0;
//   truncated (time limit, lost simulator): the future was cut, not ended — r_t + γ·V(final_t),
//   the value of the episode's last state (partial-episode bootstrapping, Pardo et al. 2018).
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
  std::vector<uint8_t> truncated;      // T or empty (none): 1 if that end was a truncation (done is 1 too)
  std::vector<double> final_values;    // T or empty: V of the truncated episode's last state (read where truncated)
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
  std::vector<double> pg_advantages;   // T: min(pg_ρ̄, π/μ)·(r_t + γ v_{t+1} − V(s_t)), v_T = V(s_T); at an end b_t as above
  std::vector<double> rho;             // T: min(ρ̄, π/μ)
};

// Backward recursion v_t − V(s_t) = δ_t + γ'_t c_t (v_{t+1} − V(s_{t+1})) with γ'_t = γ·(1 − done_t),
// δ_t = ρ_t (r_t + b_t − V(s_t)), b_t = γ V(s_{t+1}) (no end), 0 (terminated), γ V(final_t)
// (truncated). Sizes must agree (asserted by the caller's validator).
VTraceOutput ComputeVTrace(const VTraceInput& in, const VTraceParams& p);

}  // namespace rdar::rl
