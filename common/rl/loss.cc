#include "common/rl/loss.h"

#include <cassert>
#include <cmath>
#include <unordered_map>

#include "common/rl/sampling.h"
#include "common/rl/vtrace.h"

namespace rdar::rl {

std::vector<UnrollTargets> ComputeTargets(const std::vector<const Unroll*>& batch, const std::vector<UnrollForward>& fwd,
                                          const LossOptions& opt, const ValueNorm& vn) {
  assert(batch.size() == fwd.size() && vn.scale > 0);
  const VTraceParams vp{opt.discount, opt.rho_bar, opt.c_bar, opt.pg_rho_bar};
  std::vector<UnrollTargets> out(batch.size());
  for (size_t b = 0; b < batch.size(); ++b) {
    const Unroll& u = *batch[b];
    const UnrollForward& f = fwd[b];
    const int T = u.T();
    VTraceInput vin;
    vin.target_logp.resize(T);
    for (int t = 0; t < T; ++t)
      vin.target_logp[t] = KSampleLogProb(f.logits.col(t), u.scenes[t].agent_mask.data(), u.sample(t), u.k[t]);
    vin.behaviour_logp.assign(u.behaviour_logp.begin(), u.behaviour_logp.end());
    vin.reward.assign(u.reward.begin(), u.reward.end());
    vin.done = u.done;
    vin.values.resize(T + 1);
    for (int t = 0; t <= T; ++t) vin.values[t] = vn.mean + vn.scale * f.values[t];
    if (!u.final_scenes.empty()) {
      assert(static_cast<size_t>(f.final_values.size()) == u.final_scenes.size());
      vin.truncated = u.truncated;
      vin.final_values.assign(T, 0.0);
      for (int t = 0, i = 0; t < T; ++t)
        if (u.truncated[t]) vin.final_values[t] = vn.mean + vn.scale * f.final_values[i++];
    }
    VTraceOutput vt = ComputeVTrace(vin, vp);
    // Back to the critic's units (exact for the identity: (v − 0) / 1 = v).
    for (double& v : vt.vs) v = (v - vn.mean) / vn.scale;
    for (double& a : vt.pg_advantages) a /= vn.scale;
    out[b].target_logp = std::move(vin.target_logp);
    out[b].vs = std::move(vt.vs);
    out[b].pg_advantages = std::move(vt.pg_advantages);
    out[b].rho = std::move(vt.rho);
  }
  return out;
}

LossNormalisers BatchNormalisers(const std::vector<const Unroll*>& batch) {
  LossNormalisers n;
  for (const Unroll* u : batch) n.steps += u->T();
  // Smoothing pairs: consecutive steps of one episode (no done between them).
  for (const Unroll* u : batch)
    for (int t = 1; t < u->T(); ++t) n.smooth_pairs += u->done[t - 1] ? 0 : 1;
  return n;
}

void AddLossTerms(const LossTerms& p, LossTerms* s) {
  s->total += p.total;
  s->policy += p.policy;
  s->critic += p.critic;
  s->entropy += p.entropy;
  s->smooth += p.smooth;
  s->mean_entropy += p.mean_entropy;
  s->mean_rho += p.mean_rho;
  s->mean_advantage += p.mean_advantage;
  s->mean_vs += p.mean_vs;
  s->mean_log_ratio += p.mean_log_ratio;
  s->steps += p.steps;
  s->smooth_pairs += p.smooth_pairs;
}

LossTerms ComputeRdarLossWithTargets(const std::vector<const Unroll*>& batch, const std::vector<UnrollForward>& fwd,
                                     const std::vector<UnrollTargets>& targets, const LossOptions& opt,
                                     LossGradients* grads, const LossNormalisers* norm) {
  assert(batch.size() == fwd.size() && batch.size() == targets.size());
  LossTerms L;
  const LossNormalisers own = BatchNormalisers(batch);
  L.steps = own.steps;
  L.smooth_pairs = own.smooth_pairs;
  const LossNormalisers& n = norm ? *norm : own;
  if (grads) {
    grads->logits.resize(batch.size());
    grads->values.resize(batch.size());
  }
  if (L.steps == 0 || n.steps == 0) return L;
  const double inv_steps = 1.0 / static_cast<double>(n.steps);
  const double inv_pairs = n.smooth_pairs > 0 ? 1.0 / static_cast<double>(n.smooth_pairs) : 0.0;

  Eigen::VectorXd dlogp;
  for (size_t b = 0; b < batch.size(); ++b) {
    const Unroll& u = *batch[b];
    const UnrollForward& f = fwd[b];
    const UnrollTargets& tg = targets[b];
    const int T = u.T();
    const int n = static_cast<int>(f.logits.rows());
    Eigen::MatrixXd P(n, T);                                 // p(s_t)
    Eigen::MatrixXd G_direct = Eigen::MatrixXd::Zero(n, T);  // ∂L/∂φ from L_policy
    Eigen::MatrixXd G_p = Eigen::MatrixXd::Zero(n, T);       // ∂L/∂p from L_entropy, L_smooth
    Eigen::VectorXd gV = Eigen::VectorXd::Zero(T + 1);

    for (int t = 0; t < T; ++t) {
      const uint8_t* mask = u.scenes[t].agent_mask.data();
      P.col(t) = MaskedSoftmax(f.logits.col(t), mask);
      // Policy: −log π(a_t|s_t)·Â_t with Â_t fixed.
      const double logp = KSampleLogProb(f.logits.col(t), mask, u.sample(t), u.k[t], grads ? &dlogp : nullptr);
      L.policy -= logp * tg.pg_advantages[t] * inv_steps;
      if (grads) G_direct.col(t) = -tg.pg_advantages[t] * inv_steps * dlogp;
      // Critic: (V(s_t) − v_t)² with v_t fixed.
      const double err = f.values[t] - tg.vs[t];
      L.critic += err * err * inv_steps;
      gV[t] = opt.critic_weight * 2.0 * err * inv_steps;
      // Entropy term Σ p log p over present agents (p log p → 0 as p → 0).
      double plogp = 0;
      for (int i = 0; i < n; ++i) {
        if (!mask[i] || P(i, t) <= 0) continue;
        const double lp = std::log(P(i, t));
        plogp += P(i, t) * lp;
        G_p(i, t) += opt.entropy_weight * inv_steps * (lp + 1.0);
      }
      L.entropy += plogp * inv_steps;
      L.mean_entropy -= plogp * inv_steps;
      L.mean_log_ratio += (logp - u.behaviour_logp[t]) * inv_steps;
      L.mean_rho += tg.rho[t] * inv_steps;
      L.mean_advantage += tg.pg_advantages[t] * inv_steps;
      L.mean_vs += tg.vs[t] * inv_steps;
    }
    // Smoothing: slot i at t against the slot of the same agent id at t−1 (slots are normally
    // stable, so j = i is tried first).
    std::unordered_map<int32_t, int> prev_slot;
    for (int t = 1; t < T; ++t) {
      if (u.done[t - 1]) continue;
      const auto& prev = u.scenes[t - 1];
      const auto& cur = u.scenes[t];
      prev_slot.clear();
      for (int i = 0; i < n; ++i) if (prev.agent_mask[i]) prev_slot.emplace(prev.agent_ids[i], i);
      for (int i = 0; i < n; ++i) {
        if (!cur.agent_mask[i]) continue;
        int j = -1;
        if (prev.agent_mask[i] && prev.agent_ids[i] == cur.agent_ids[i]) {
          j = i;
        } else {
          auto it = prev_slot.find(cur.agent_ids[i]);
          if (it != prev_slot.end()) j = it->second;
        }
        if (j < 0) continue;
        const double d = P(i, t) - P(j, t - 1);
        L.smooth += d * d * inv_pairs;
        G_p(i, t) += opt.smooth_weight * 2.0 * d * inv_pairs;
        G_p(j, t - 1) -= opt.smooth_weight * 2.0 * d * inv_pairs;
      }
    }
    if (grads) {
      // Softmax backward per column: ∂L/∂φ = p ⊙ (g − ⟨g, p⟩); zero on absent agents (p = 0).
      Eigen::MatrixXd& G = grads->logits[b];
      G = G_direct;
      for (int t = 0; t < T; ++t) {
        const double gp = G_p.col(t).dot(P.col(t));
        G.col(t).array() += P.col(t).array() * (G_p.col(t).array() - gp);
      }
      grads->values[b] = gV;
    }
  }
  L.total = L.policy + opt.critic_weight * L.critic + opt.entropy_weight * L.entropy + opt.smooth_weight * L.smooth;
  return L;
}

LossTerms ComputeRdarLoss(const std::vector<const Unroll*>& batch, const std::vector<UnrollForward>& fwd,
                          const LossOptions& opt, LossGradients* grads) {
  return ComputeRdarLossWithTargets(batch, fwd, ComputeTargets(batch, fwd, opt), opt, grads);
}

}  // namespace rdar::rl
