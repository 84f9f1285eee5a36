#include "common/rl/sampling.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

namespace rdar::rl {
namespace {
constexpr double kNegInf = -std::numeric_limits<double>::infinity();
}

int CountPresent(const uint8_t* mask, int n) {
  int c = 0;
  for (int i = 0; i < n; ++i) c += mask[i] != 0;
  return c;
}

double MaskedLogSumExp(const Eigen::Ref<const Eigen::VectorXd>& logits, const uint8_t* mask) {
  const int n = static_cast<int>(logits.size());
  double m = kNegInf;
  for (int i = 0; i < n; ++i) if (mask[i]) m = std::max(m, logits[i]);
  if (m == kNegInf) return kNegInf;
  double s = 0;
  for (int i = 0; i < n; ++i) if (mask[i]) s += std::exp(logits[i] - m);
  return m + std::log(s);
}

Eigen::VectorXd MaskedLogSoftmax(const Eigen::Ref<const Eigen::VectorXd>& logits, const uint8_t* mask) {
  const int n = static_cast<int>(logits.size());
  const double lse = MaskedLogSumExp(logits, mask);
  Eigen::VectorXd out(n);
  for (int i = 0; i < n; ++i) out[i] = (mask[i] && lse != kNegInf) ? logits[i] - lse : kNegInf;
  return out;
}

Eigen::VectorXd MaskedSoftmax(const Eigen::Ref<const Eigen::VectorXd>& logits, const uint8_t* mask) {
  const int n = static_cast<int>(logits.size());
  const double lse = MaskedLogSumExp(logits, mask);
  Eigen::VectorXd out = Eigen::VectorXd::Zero(n);
  if (lse == kNegInf) return out;
  for (int i = 0; i < n; ++i) if (mask[i]) out[i] = std::exp(logits[i] - lse);
  return out;
}

double SampleGumbel(Rng& rng) {
  // 53 random bits, offset by half a step: U in (0, 1) strictly, so both logs are finite.
  const double u = (static_cast<double>(rng() >> 11) + 0.5) * (1.0 / 9007199254740992.0);
  return -std::log(-std::log(u));
}

namespace {
std::vector<int> TopKOf(const std::vector<double>& key, const uint8_t* mask, int k) {
  const int n = static_cast<int>(key.size());
  std::vector<int> idx;
  idx.reserve(n);
  for (int i = 0; i < n; ++i) if (mask[i]) idx.push_back(i);
  const int kk = std::max(0, std::min<int>(k, static_cast<int>(idx.size())));
  auto better = [&key](int a, int b) { return key[a] > key[b] || (key[a] == key[b] && a < b); };
  std::partial_sort(idx.begin(), idx.begin() + kk, idx.end(), better);
  idx.resize(kk);
  return idx;
}
}  // namespace

std::vector<int> GumbelTopK(const Eigen::Ref<const Eigen::VectorXd>& logits, const uint8_t* mask, int k, Rng& rng) {
  const int n = static_cast<int>(logits.size());
  std::vector<double> key(n, kNegInf);
  // Draw for every slot (present or not) so the stream of draws does not depend on the mask.
  for (int i = 0; i < n; ++i) {
    const double g = SampleGumbel(rng);
    if (mask[i]) key[i] = logits[i] + g;
  }
  return TopKOf(key, mask, k);
}

std::vector<int> GreedyTopK(const Eigen::Ref<const Eigen::VectorXd>& logits, const uint8_t* mask, int k) {
  std::vector<double> key(logits.data(), logits.data() + logits.size());
  return TopKOf(key, mask, k);
}

int SampleK(int k_min, int k_max, Rng& rng) {
  std::uniform_int_distribution<int> d(k_min, k_max);
  return d(rng);
}

double KSampleLogProb(const Eigen::Ref<const Eigen::VectorXd>& logits, const uint8_t* mask,
                      const int* sample, int k, Eigen::VectorXd* grad) {
  const int n = static_cast<int>(logits.size());
  if (grad) grad->setZero(n);
  if (k <= 0) return 0.0;
  // pos[i] = position (0-based) of agent i in the sample, or k if not selected.
  std::vector<int> pos(n, k);
  for (int i = 0; i < k; ++i) pos[sample[i]] = i;

  // L[i] = LSE of φ over R_i = present agents not among a_0..a_{i-1}. Maintained as
  // ref + log(S) with S = Σ_{R_i} exp(φ − ref); when S drops below 1e-3 (the subtraction would
  // lose digits), re-base: ref = max over R_i, S recomputed exactly.
  std::vector<double> L(k);
  std::vector<uint8_t> removed(n, 0);
  double ref = kNegInf;
  double S = 0;
  auto rebase = [&]() {
    ref = kNegInf;
    for (int j = 0; j < n; ++j) if (mask[j] && !removed[j]) ref = std::max(ref, logits[j]);
    S = 0;
    for (int j = 0; j < n; ++j) if (mask[j] && !removed[j]) S += std::exp(logits[j] - ref);
  };
  rebase();
  double logp = 0;
  for (int i = 0; i < k; ++i) {
    if (S < 1e-3) rebase();
    L[i] = ref + std::log(S);
    const int a = sample[i];
    logp += logits[a] - L[i];
    removed[a] = 1;
    S -= std::exp(logits[a] - ref);
  }
  if (!grad) return logp;

  // ∂/∂φ_m = [m selected] − Σ_{i ≤ min(pos_m, k−1)} exp(φ_m − L_i). With
  // Q_i = Σ_{i' ≤ i} exp(L_i − L_{i'}) (every term ≤ 1 since L decreases), the sum is
  // exp(φ_m − L_j)·Q_j, j = min(pos_m, k−1), and φ_m ≤ L_j because m ∈ R_j.
  std::vector<double> Q(k);
  Q[0] = 1.0;
  for (int i = 1; i < k; ++i) Q[i] = Q[i - 1] * std::exp(L[i] - L[i - 1]) + 1.0;
  for (int m = 0; m < n; ++m) {
    if (!mask[m]) continue;
    const int j = std::min(pos[m], k - 1);
    (*grad)[m] = (pos[m] < k ? 1.0 : 0.0) - std::exp(logits[m] - L[j]) * Q[j];
  }
  return logp;
}

KSample SampleAction(const Eigen::Ref<const Eigen::VectorXd>& logits, const uint8_t* mask, int k, Rng& rng) {
  KSample a;
  a.agents = GumbelTopK(logits, mask, k, rng);
  a.logp = KSampleLogProb(logits, mask, a.agents.data(), static_cast<int>(a.agents.size()));
  return a;
}

}  // namespace rdar::rl
