#include "common/rl/vtrace.h"

#include <algorithm>
#include <cassert>
#include <cmath>

namespace rdar::rl {

VTraceOutput ComputeVTrace(const VTraceInput& in, const VTraceParams& p) {
  const int T = static_cast<int>(in.reward.size());
  assert(static_cast<int>(in.values.size()) == T + 1);
  VTraceOutput out;
  out.vs.resize(T);
  out.pg_advantages.resize(T);
  out.rho.resize(T);
  assert(in.truncated.empty() || (static_cast<int>(in.truncated.size()) == T && static_cast<int>(in.final_values.size()) == T));
  auto truncated = [&](int t) { return !in.truncated.empty() && in.truncated[t] != 0; };
  std::vector<double> c(T), gamma(T), pg_rho(T), boot(T);  // boot: b_t, the discounted bootstrap
  for (int t = 0; t < T; ++t) {
    // Ratios are clipped in log space so a huge log-ratio cannot overflow to inf.
    const double log_ratio = in.target_logp[t] - in.behaviour_logp[t];
    out.rho[t] = std::exp(std::min(log_ratio, std::log(p.rho_bar)));
    c[t] = std::exp(std::min(log_ratio, std::log(p.c_bar)));
    pg_rho[t] = std::exp(std::min(log_ratio, std::log(p.pg_rho_bar)));
    gamma[t] = in.done[t] ? 0.0 : p.discount;  // the trace goes on only inside an episode
    boot[t] = truncated(t) ? p.discount * in.final_values[t] : in.done[t] ? 0.0 : p.discount * in.values[t + 1];
  }
  double acc = 0;  // v_{t+1} − V(s_{t+1}); zero at t+1 = T (bootstrap)
  for (int t = T - 1; t >= 0; --t) {
    const double delta = out.rho[t] * (in.reward[t] + boot[t] - in.values[t]);
    acc = delta + gamma[t] * c[t] * acc;
    out.vs[t] = in.values[t] + acc;
  }
  for (int t = 0; t < T; ++t) {
    const double v_next = t + 1 < T ? out.vs[t + 1] : in.values[T];
    const double b = in.done[t] ? boot[t] : p.discount * v_next;
    out.pg_advantages[t] = pg_rho[t] * (in.reward[t] + b - in.values[t]);
  }
  return out;
}

}  // namespace rdar::rl
