#include "common/rl/sampling.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <set>

#include <gtest/gtest.h>

namespace rdar::rl {
namespace {

// Probability of an ordered sample by the explicit sequential product of the paper's eq. 2,
// written independently of KSampleLogProb.
double SequentialProb(const Eigen::VectorXd& phi, const std::vector<uint8_t>& mask, const std::vector<int>& a) {
  double z = 0;
  for (int i = 0; i < phi.size(); ++i) if (mask[i]) z += std::exp(phi[i]);
  double prob = 1, used = 0;
  for (int x : a) {
    const double p = std::exp(phi[x]) / z;
    prob *= p / (1.0 - used);
    used += p;
  }
  return prob;
}

// All ordered k-samples of the present indices.
void Enumerate(const std::vector<int>& present, int k, std::vector<int>& cur, std::vector<std::vector<int>>& out) {
  if (static_cast<int>(cur.size()) == k) { out.push_back(cur); return; }
  for (int x : present) {
    if (std::find(cur.begin(), cur.end(), x) != cur.end()) continue;
    cur.push_back(x);
    Enumerate(present, k, cur, out);
    cur.pop_back();
  }
}

TEST(MaskedSoftmax, AbsentGetNoMassAndPresentSumToOne) {
  Eigen::VectorXd phi(5);
  phi << 1.0, 100.0, -2.0, 0.5, 3.0;
  std::vector<uint8_t> mask = {1, 0, 1, 1, 0};
  Eigen::VectorXd p = MaskedSoftmax(phi, mask.data());
  EXPECT_EQ(p[1], 0.0);
  EXPECT_EQ(p[4], 0.0);
  EXPECT_NEAR(p.sum(), 1.0, 1e-12);
  EXPECT_NEAR(p[0] / p[3], std::exp(0.5), 1e-12);
  std::vector<uint8_t> none(5, 0);
  EXPECT_EQ(MaskedSoftmax(phi, none.data()).sum(), 0.0);
  EXPECT_EQ(CountPresent(mask.data(), 5), 3);
}

// Chi-square of Gumbel top-k frequencies against the sequential without-replacement probabilities.
double GumbelChiSquare(const Eigen::VectorXd& phi, const std::vector<uint8_t>& mask, int k, int draws, uint64_t seed,
                       int* cells) {
  std::vector<int> present;
  for (int i = 0; i < phi.size(); ++i) if (mask[i]) present.push_back(i);
  std::vector<std::vector<int>> all;
  std::vector<int> cur;
  Enumerate(present, k, cur, all);
  std::map<std::vector<int>, int> count;
  Rng rng(seed);
  for (int d = 0; d < draws; ++d) {
    auto s = GumbelTopK(phi, mask.data(), k, rng);
    EXPECT_EQ(static_cast<int>(s.size()), k);
    ++count[s];
  }
  double chi2 = 0, total_p = 0;
  for (const auto& a : all) {
    const double e = draws * SequentialProb(phi, mask, a);
    total_p += SequentialProb(phi, mask, a);
    const double o = count.count(a) ? count[a] : 0;
    chi2 += (o - e) * (o - e) / e;
    count.erase(a);
  }
  EXPECT_TRUE(count.empty()) << "a sample outside the ordered k-samples of present agents";
  EXPECT_NEAR(total_p, 1.0, 1e-12);
  *cells = static_cast<int>(all.size());
  return chi2;
}

TEST(GumbelTopK, FrequenciesMatchSequentialSamplerK2) {
  Eigen::VectorXd phi(5);
  phi << 0.3, 1.2, 9.0, -0.7, 0.0;  // slot 2 is absent despite its large score
  std::vector<uint8_t> mask = {1, 1, 0, 1, 1};
  int cells = 0;
  const double chi2 = GumbelChiSquare(phi, mask, 2, 200000, 17, &cells);
  EXPECT_EQ(cells, 12);
  // df = 11: P(χ² > 40) ≈ 3e-5.
  EXPECT_LT(chi2, 40.0) << "cells " << cells;
}

TEST(GumbelTopK, FrequenciesMatchSequentialSamplerK3) {
  Eigen::VectorXd phi(4);
  phi << 2.0, 0.0, -1.0, 0.5;
  std::vector<uint8_t> mask = {1, 1, 1, 1};
  int cells = 0;
  const double chi2 = GumbelChiSquare(phi, mask, 3, 200000, 99, &cells);
  EXPECT_EQ(cells, 24);
  // df = 23: P(χ² > 60) ≈ 4e-5.
  EXPECT_LT(chi2, 60.0);
}

TEST(GumbelTopK, PerturbingProbabilitiesInsteadOfLogitsIsDetected) {
  // The paper's eq. 3 writes p + G; the right trick is φ + G. The frequency test tells them apart
  // on the same scores and draws: the sampler perturbing φ passes it, perturbing p (fed as
  // "logits") yields a clearly different distribution.
  Eigen::VectorXd phi(5);
  phi << 0.3, 1.2, 9.0, -0.7, 0.0;
  std::vector<uint8_t> mask = {1, 1, 0, 1, 1};
  const Eigen::VectorXd p = MaskedSoftmax(phi, mask.data());
  std::vector<int> present = {0, 1, 3, 4};
  std::vector<std::vector<int>> all;
  std::vector<int> cur;
  Enumerate(present, 2, cur, all);
  const int draws = 200000;
  auto chi2_of = [&](const Eigen::VectorXd& fed) {
    std::map<std::vector<int>, int> count;
    Rng rng(5);
    for (int d = 0; d < draws; ++d) ++count[GumbelTopK(fed, mask.data(), 2, rng)];
    double chi2 = 0;
    for (const auto& a : all) {
      const double e = draws * SequentialProb(phi, mask, a);
      chi2 += (count[a] - e) * (count[a] - e) / e;
    }
    return chi2;
  };
  EXPECT_LT(chi2_of(phi), 40.0) << "φ + G must match the sequential sampler (df = 11)";
  EXPECT_GT(chi2_of(p), 1000.0) << "p + G must not";
}

TEST(GumbelTopK, AbsentNeverSelectedAndAllPresentWhenKLarge) {
  // Absent slots carry the largest scores: a sampler that ranks them at all would pick them.
  Eigen::VectorXd phi(6);
  phi << 50, -3, 50, 0, 1, 50;
  std::vector<uint8_t> mask = {0, 1, 0, 1, 1, 0};
  Rng rng(1);
  std::set<int> first;  // every present agent comes first sometimes (p = 0.013, 0.26, 0.72)
  for (int rep = 0; rep < 1000; ++rep) {
    auto s = GumbelTopK(phi, mask.data(), 2, rng);
    ASSERT_EQ(s.size(), 2u);
    for (int x : s) EXPECT_TRUE(mask[x]);
    EXPECT_NE(s[0], s[1]);
    first.insert(s[0]);
    auto all = GumbelTopK(phi, mask.data(), 10, rng);
    EXPECT_EQ(std::set<int>(all.begin(), all.end()), (std::set<int>{1, 3, 4}));
  }
  EXPECT_EQ(first, (std::set<int>{1, 3, 4})) << "the present agents are sampled, not ranked";
  std::vector<uint8_t> none(6, 0);
  EXPECT_TRUE(GumbelTopK(phi, none.data(), 3, rng).empty());
}

TEST(GumbelTopK, SeededIsReproducible) {
  // Distinct scores with an almost uniform softmax: a sample is random, not the ranking of the
  // scores (nor their index order, as all-zero scores would make it).
  Eigen::VectorXd phi(20);
  for (int i = 0; i < 20; ++i) phi[i] = 0.01 * ((7 * i) % 20);
  std::vector<uint8_t> mask(20, 1);
  Rng a(42), b(42), c(43);
  std::set<std::vector<int>> seen;
  int differs_from_other_seed = 0;
  for (int i = 0; i < 10; ++i) {
    const auto sa = GumbelTopK(phi, mask.data(), 5, a);
    EXPECT_EQ(sa, GumbelTopK(phi, mask.data(), 5, b)) << "draw " << i;
    differs_from_other_seed += sa != GumbelTopK(phi, mask.data(), 5, c);
    seen.insert(sa);
  }
  EXPECT_EQ(seen.size(), 10u) << "successive draws of one generator differ";
  EXPECT_GE(differs_from_other_seed, 9) << "another seed gives other samples";
}

TEST(GreedyTopK, OrderedPresentOnly) {
  Eigen::VectorXd phi(6);
  phi << 5, 1, 9, 3, 7, 2;
  std::vector<uint8_t> mask = {1, 1, 0, 1, 1, 1};
  EXPECT_EQ(GreedyTopK(phi, mask.data(), 3), (std::vector<int>{4, 0, 3}));
  EXPECT_EQ(GreedyTopK(phi, mask.data(), 99), (std::vector<int>{4, 0, 3, 5, 1}));
  EXPECT_TRUE(GreedyTopK(phi, mask.data(), 0).empty());
}

TEST(SampleK, UniformOnRange) {
  Rng rng(3);
  std::map<int, int> c;
  for (int i = 0; i < 60000; ++i) ++c[SampleK(2, 7, rng)];
  EXPECT_EQ(c.size(), 6u);
  EXPECT_EQ(c.begin()->first, 2);
  EXPECT_EQ(c.rbegin()->first, 7);
  for (auto& [k, n] : c) EXPECT_NEAR(n, 10000, 500) << k;
}

TEST(KSampleLogProb, EqualsEnumerationAndSumsToOne) {
  Eigen::VectorXd phi(6);
  phi << 0.4, -1.3, 2.2, 0.0, 7.0, -0.5;
  std::vector<uint8_t> mask = {1, 1, 1, 1, 0, 1};
  std::vector<int> present = {0, 1, 2, 3, 5};
  for (int k = 1; k <= 5; ++k) {
    std::vector<std::vector<int>> all;
    std::vector<int> cur;
    Enumerate(present, k, cur, all);
    double total = 0;
    for (const auto& a : all) {
      const double lp = KSampleLogProb(phi, mask.data(), a.data(), k);
      EXPECT_NEAR(lp, std::log(SequentialProb(phi, mask, a)), 1e-12);
      total += std::exp(lp);
    }
    EXPECT_NEAR(total, 1.0, 1e-12) << "k = " << k;
  }
  EXPECT_EQ(KSampleLogProb(phi, mask.data(), nullptr, 0), 0.0);
}

void ExpectGradientMatchesFiniteDifferences(const Eigen::VectorXd& phi, const std::vector<uint8_t>& mask,
                                            const std::vector<int>& a, double tol) {
  Eigen::VectorXd g;
  KSampleLogProb(phi, mask.data(), a.data(), static_cast<int>(a.size()), &g);
  const double h = 1e-5;
  for (int i = 0; i < phi.size(); ++i) {
    Eigen::VectorXd up = phi, dn = phi;
    up[i] += h;
    dn[i] -= h;
    const double fd = (KSampleLogProb(up, mask.data(), a.data(), static_cast<int>(a.size())) -
                       KSampleLogProb(dn, mask.data(), a.data(), static_cast<int>(a.size()))) / (2 * h);
    EXPECT_NEAR(g[i], fd, tol) << "index " << i;
    if (!mask[i]) { EXPECT_EQ(g[i], 0.0); }
  }
}

TEST(KSampleLogProb, GradientMatchesFiniteDifferences) {
  // Samples are random orders of random subsets of the present agents, drawn here (not by the
  // sampler under test), so unlikely orders are checked as well as likely ones.
  Rng rng(11);
  std::normal_distribution<double> nd(0, 2);
  for (int rep = 0; rep < 20; ++rep) {
    const int n = 9;
    Eigen::VectorXd phi(n);
    std::vector<uint8_t> mask(n);
    std::vector<int> a;
    for (int i = 0; i < n; ++i) {
      phi[i] = nd(rng);
      mask[i] = (i % 4 != 1);
      if (mask[i]) a.push_back(i);
    }
    std::shuffle(a.begin(), a.end(), rng);
    a.resize(1 + rep % 6);
    ExpectGradientMatchesFiniteDifferences(phi, mask, a, 1e-8);
  }
}

TEST(KSampleLogProb, SafeWhenRemainingMassIsTiny) {
  // After taking the two big agents the remaining mass is ~e^-49: 1 − p0 − p1 by subtraction is
  // pure rounding noise (or 0) in double; the log-sum-exp of the remaining logits is exact.
  Eigen::VectorXd phi(5);
  phi << 50, 49, 0, -1, -2;
  std::vector<uint8_t> mask(5, 1);
  std::vector<int> a = {0, 1, 2, 3};
  auto lse = [&](std::vector<int> idx) {
    std::vector<uint8_t> m(5, 0);
    for (int i : idx) m[i] = 1;
    return MaskedLogSumExp(phi, m.data());
  };
  const double want = (phi[0] - lse({0, 1, 2, 3, 4})) + (phi[1] - lse({1, 2, 3, 4})) + (phi[2] - lse({2, 3, 4})) +
                      (phi[3] - lse({3, 4}));
  const double got = KSampleLogProb(phi, mask.data(), a.data(), 4);
  EXPECT_TRUE(std::isfinite(got));
  EXPECT_NEAR(got, want, 1e-12);
  // Naive subtraction really is broken here (documents why the LSE form is needed).
  Eigen::VectorXd p = MaskedSoftmax(phi, mask.data());
  const double naive = 1 - p[0] - p[1];
  EXPECT_TRUE(!(naive > 0) || std::abs(std::log(naive) - (lse({2, 3, 4}) - lse({0, 1, 2, 3, 4}))) > 1e-3);
  ExpectGradientMatchesFiniteDifferences(phi, mask, a, 1e-7);

  // Every step drops the mass by e^-10 (a re-base each step), full permutation: log P is exact.
  Eigen::VectorXd q(6);
  q << 30, 20, 10, 0, -10, -20;
  std::vector<uint8_t> m6(6, 1);
  std::vector<int> perm = {0, 1, 2, 3, 4, 5};
  double want2 = 0;
  for (int i = 0; i < 6; ++i) {
    std::vector<uint8_t> r(6, 0);
    for (int j = i; j < 6; ++j) r[j] = 1;
    want2 += q[i] - MaskedLogSumExp(q, r.data());
  }
  EXPECT_NEAR(KSampleLogProb(q, m6.data(), perm.data(), 6), want2, 1e-12);
  ExpectGradientMatchesFiniteDifferences(q, m6, perm, 1e-7);
  // The least likely order is also finite.
  std::vector<int> rev = {5, 4, 3, 2, 1, 0};
  EXPECT_TRUE(std::isfinite(KSampleLogProb(q, m6.data(), rev.data(), 6)));
}

}  // namespace
}  // namespace rdar::rl
