// Agent selection of the relevance policy (paper §3): masked softmax over the scores
// φ of the present agents, Gumbel top-k sampling without replacement (training), greedy top-k
// (deployment), the per-scenario random k, and the log-likelihood of an ordered k-sample with its
// gradient w.r.t. φ. Absent agents never get probability mass and are never selected.
// Free functions on caller-owned data; thread-safe as long as each thread uses its own Rng.
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include <Eigen/Core>

namespace rdar::rl {

// The one random engine of the learning core: seeded, reproducible per platform.
using Rng = std::mt19937_64;

// Number of present agents (mask[i] != 0).
int CountPresent(const uint8_t* mask, int n);

// p_i = exp(φ_i) / Σ_present exp(φ_j) for present i, 0 for absent i. All zeros if none present.
Eigen::VectorXd MaskedSoftmax(const Eigen::Ref<const Eigen::VectorXd>& logits, const uint8_t* mask);
// log p_i for present i, -inf for absent i (and all -inf if none present).
Eigen::VectorXd MaskedLogSoftmax(const Eigen::Ref<const Eigen::VectorXd>& logits, const uint8_t* mask);
// log Σ_{i: mask[i]} exp(φ_i); -inf if none present.
double MaskedLogSumExp(const Eigen::Ref<const Eigen::VectorXd>& logits, const uint8_t* mask);

// One standard Gumbel draw −log(−log U) with U uniform on the open interval (0, 1).
double SampleGumbel(Rng& rng);

// Ordered k-sample without replacement: the indices of the top-min(k, present) values of
// φ_i + G_i over present i, in decreasing order (Kool et al. 2019). Equivalent in distribution to
// drawing from softmax(φ) sequentially with renormalisation.
std::vector<int> GumbelTopK(const Eigen::Ref<const Eigen::VectorXd>& logits, const uint8_t* mask, int k, Rng& rng);

// Deployment: the min(k, present) present agents of highest φ, in decreasing order (ties by index).
std::vector<int> GreedyTopK(const Eigen::Ref<const Eigen::VectorXd>& logits, const uint8_t* mask, int k);

// The per-scenario k, uniform on the integers [k_min, k_max].
int SampleK(int k_min, int k_max, Rng& rng);

// log P(a_1..a_k) = Σ_i log p_{a_i} − Σ_i log(1 − Σ_{j<i} p_{a_j}), p = MaskedSoftmax(φ).
// Computed as Σ_i [φ_{a_i} − LSE(φ over present agents not among a_1..a_{i−1})], with the
// remaining mass re-based whenever it falls below 1e-3 of the current reference, so it stays exact
// when the remaining mass is tiny. If `grad` is non-null it receives ∂ log P / ∂φ (size n, zero on
// absent agents). The sample must be distinct present indices (checked by the Unroll validator);
// an empty sample has log P = 0.
double KSampleLogProb(const Eigen::Ref<const Eigen::VectorXd>& logits, const uint8_t* mask,
                      const int* sample, int k, Eigen::VectorXd* grad = nullptr);

// An actor's training-time action: the Gumbel top-k sample and its log-likelihood log μ(a | s),
// ready for an Unroll's sample_idx row and behaviour_logp.
struct KSample {
  std::vector<int> agents;  // ordered slots, size min(k, present)
  double logp = 0;
};
KSample SampleAction(const Eigen::Ref<const Eigen::VectorXd>& logits, const uint8_t* mask, int k, Rng& rng);

}  // namespace rdar::rl
