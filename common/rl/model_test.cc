// RDAR model and learner: shapes and masking, the full loss gradient through each scorer
// architecture against finite differences (double precision), chunked/threaded gradients equal to
// the single-pass ones, and the learner's admission, versioning and weight export.
#include "common/rl/learner.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "common/rl/unroll_testing.h"

namespace rdar::rl {
namespace {

ModelOptions TinyModel(const std::string& arch) {
  ModelOptions m;
  m.arch = arch;
  m.d_model = 8;
  m.heads = 2;
  m.mlp_hidden = 12;
  m.latent_tokens = 3;
  m.head_hidden = 8;
  m.init_seed = 3;
  return m;
}

std::vector<Unroll> RandomBatch(const scene::SceneSpec& spec, uint64_t arch_hash, int B, int T, uint64_t seed) {
  std::vector<Unroll> out;
  for (int b = 0; b < B; ++b) {
    testing::RandomUnrollOptions o;
    o.T = T;
    o.k_max = 3;
    o.arch_hash = arch_hash;
    out.push_back(testing::MakeRandomUnroll(spec, o, seed + b));
  }
  return out;
}

std::vector<const Unroll*> Ptrs(const std::vector<Unroll>& v) {
  std::vector<const Unroll*> p;
  for (const auto& u : v) p.push_back(&u);
  return p;
}

class PerArch : public ::testing::TestWithParam<std::string> {};

TEST_P(PerArch, AbsentAgentsGetNoScoreAndScoresOnlyPathAgrees) {
  auto spec = testing::SmallSpec(6);
  auto model = RdarModel::Create(TinyModel(GetParam()), spec);
  ASSERT_TRUE(model.ok()) << model.status();
  auto params = (*model)->InitParams();
  auto batch = RandomBatch(spec, (*model)->arch_hash(), 2, 3, 5);
  std::vector<const scene::Scene*> scenes;
  for (const auto& u : batch) for (const auto& s : u.scenes) scenes.push_back(&s);
  auto in = PackScenes<float>(spec, scenes);
  nn::MatF logits, values, logits2, values2;
  (*model)->Forward<float>(params, in, &logits, &values, nullptr, true);
  ASSERT_EQ(logits.rows(), static_cast<int>(scenes.size()));
  ASSERT_EQ(logits.cols(), 6);
  ASSERT_EQ(values.rows(), static_cast<int>(scenes.size()));
  for (size_t b = 0; b < scenes.size(); ++b)
    for (int i = 0; i < 6; ++i) {
      ASSERT_TRUE(std::isfinite(logits(b, i)));
      if (!scenes[b]->agent_mask[i]) { EXPECT_EQ(logits(b, i), 0.f); }
    }
  (*model)->Score(params, in, &logits2);
  EXPECT_EQ((logits - logits2).cwiseAbs().maxCoeff(), 0.f);
  EXPECT_GT((*model)->ForwardFlopsPerScene(false), (*model)->ForwardFlopsPerScene(true));
}

TEST_P(PerArch, FullLossGradientMatchesFiniteDifferencesInDouble) {
  auto spec = testing::SmallSpec(6);
  LearnerOptions lo;
  lo.loss.rho_bar = 0.9;  // some clipping active
  auto learner = Learner::Create(lo, TinyModel(GetParam()), spec);
  ASSERT_TRUE(learner.ok()) << learner.status();
  Learner& L = **learner;
  auto batch = RandomBatch(spec, L.model().arch_hash(), 2, 4, 21);
  auto ptrs = Ptrs(batch);
  // Perturb the initial parameters a little so no layer sits at a special point (zero biases).
  nn::Params<double> p = L.params().Cast<double>();
  std::mt19937_64 rng(9);
  std::normal_distribution<double> nd(0, 0.05);
  for (auto& x : p.values()) x += nd(rng);
  nn::Params<double> g(p.layout_ptr());
  std::vector<UnrollTargets> targets;
  LossTerms L0 = L.LossAndGradient<double>(p, ptrs, &g, nullptr, &targets);
  ASSERT_TRUE(std::isfinite(L0.total));
  const double h = 1e-6;
  int checked = 0, bad = 0;
  for (const auto& ti : p.layout().tensors()) {
    const size_t stride = std::max<size_t>(1, ti.size() / 12);
    double tensor_grad = 0;
    for (size_t j = 0; j < ti.size(); ++j) tensor_grad += std::abs(g.values()[ti.offset + j]);
    EXPECT_GT(tensor_grad, 0.0) << "no gradient reaches " << ti.name;
    for (size_t j = 0; j < ti.size(); j += stride) {
      const size_t idx = ti.offset + j;
      const double x = p.values()[idx];
      p.values()[idx] = x + h;
      const double up = L.LossAndGradient<double>(p, ptrs, nullptr, &targets).total;
      p.values()[idx] = x - h;
      const double dn = L.LossAndGradient<double>(p, ptrs, nullptr, &targets).total;
      p.values()[idx] = x;
      const double fd = (up - dn) / (2 * h);
      const double an = g.values()[idx];
      const double tol = 1e-7 + 1e-4 * std::max(std::abs(fd), std::abs(an));
      if (std::abs(fd - an) > tol) {
        ++bad;
        ADD_FAILURE() << ti.name << "[" << j << "]: analytic " << an << " vs finite difference " << fd;
      }
      ++checked;
    }
  }
  EXPECT_EQ(bad, 0);
  EXPECT_GT(checked, 150);
}

TEST_P(PerArch, ChunkedAndThreadedGradientEqualsSinglePass) {
  auto spec = testing::SmallSpec(6);
  LearnerOptions one, chunked;
  chunked.max_scenes_per_chunk = 4;  // every unroll (5 scenes) its own chunk, loss in parts
  chunked.threads = 2;
  auto a = Learner::Create(one, TinyModel(GetParam()), spec);
  auto b = Learner::Create(chunked, TinyModel(GetParam()), spec);
  ASSERT_TRUE(a.ok() && b.ok());
  auto batch = RandomBatch(spec, (*a)->model().arch_hash(), 5, 4, 40);
  auto ptrs = Ptrs(batch);
  nn::Params<double> p = (*a)->params().Cast<double>();
  nn::Params<double> ga(p.layout_ptr()), gb(p.layout_ptr());
  LossTerms la = (*a)->LossAndGradient<double>(p, ptrs, &ga);
  LossTerms lb = (*b)->LossAndGradient<double>(p, ptrs, &gb);
  EXPECT_NEAR(la.total, lb.total, 1e-12);
  double diff = 0;
  for (size_t i = 0; i < ga.size(); ++i) diff = std::max(diff, std::abs(ga.values()[i] - gb.values()[i]));
  EXPECT_LT(diff, 1e-12);
}

// The learner's per-chunk forward → loss part → backward against the straightforward scheme:
// one forward pass over every scene of the batch, the loss of the whole batch, one backward pass.
TEST_P(PerArch, ChunkedLossAndGradientEqualWholeBatchReference) {
  auto spec = testing::SmallSpec(6);
  LearnerOptions lo;
  lo.max_scenes_per_chunk = 6;  // one unroll (5 scenes, + a final scene at times) per chunk
  auto learner = Learner::Create(lo, TinyModel(GetParam()), spec);
  ASSERT_TRUE(learner.ok());
  const Learner& L = **learner;
  const RdarModel& m = L.model();
  auto batch = RandomBatch(spec, m.arch_hash(), 4, 4, 70);
  auto ptrs = Ptrs(batch);
  const nn::Params<double> p = L.params().Cast<double>();
  nn::Params<double> g(p.layout_ptr()), gr(p.layout_ptr());
  const LossTerms lc = L.LossAndGradient<double>(p, ptrs, &g);

  std::vector<const scene::Scene*> sc;
  for (const auto& u : batch) {
    for (const auto& s : u.scenes) sc.push_back(&s);
    for (const auto& s : u.final_scenes) sc.push_back(&s);
  }
  const auto in = PackScenes<double>(spec, sc);
  nn::MatD logits, values;
  RdarModel::Cache<double> cache;
  m.Forward<double>(p, in, &logits, &values, &cache, true);
  std::vector<UnrollForward> fwd(batch.size());
  int row = 0;
  for (size_t u = 0; u < batch.size(); ++u) {
    const int T = batch[u].T();
    fwd[u].logits.resize(6, T);
    fwd[u].values.resize(T + 1);
    for (int t = 0; t <= T; ++t, ++row) {
      if (t < T) fwd[u].logits.col(t) = logits.row(row).transpose();
      fwd[u].values[t] = values(row, 0);
    }
    fwd[u].final_values.resize(static_cast<Eigen::Index>(batch[u].final_scenes.size()));
    for (auto& v : fwd[u].final_values) v = values(row++, 0);
  }
  LossGradients lg;
  const LossTerms lr = ComputeRdarLoss(ptrs, fwd, lo.loss, &lg);
  nn::MatD dlogits = nn::MatD::Zero(logits.rows(), 6), dvalues = nn::MatD::Zero(values.rows(), 1);
  row = 0;
  for (size_t u = 0; u < batch.size(); ++u) {
    const int T = batch[u].T();
    for (int t = 0; t <= T; ++t, ++row) {
      if (t < T) dlogits.row(row) = lg.logits[u].col(t).transpose();
      dvalues(row, 0) = lg.values[u][t];
    }
    row += static_cast<int>(batch[u].final_scenes.size());
  }
  m.Backward<double>(p, cache, dlogits, dvalues, &gr);

  for (auto [a, b] : {std::pair{lc.total, lr.total}, {lc.policy, lr.policy}, {lc.critic, lr.critic},
                      {lc.entropy, lr.entropy}, {lc.smooth, lr.smooth}, {lc.mean_vs, lr.mean_vs}})
    EXPECT_NEAR(a, b, 1e-12 * std::max(1.0, std::abs(b)));
  EXPECT_EQ(lc.steps, lr.steps);
  EXPECT_EQ(lc.smooth_pairs, lr.smooth_pairs);
  double diff = 0, scale = 0;
  for (size_t i = 0; i < g.size(); ++i) {
    diff = std::max(diff, std::abs(g.values()[i] - gr.values()[i]));
    scale = std::max(scale, std::abs(gr.values()[i]));
  }
  EXPECT_GT(scale, 0.0);
  EXPECT_LT(diff, 1e-12 * std::max(1.0, scale));
}

INSTANTIATE_TEST_SUITE_P(Archs, PerArch, ::testing::Values("agent_features", "agent_encoder", "full_scene"));

TEST(RdarModel, ArchitecturesHaveDistinctHashesAndBadOptionsFail) {
  auto spec = testing::SmallSpec(6);
  auto a = RdarModel::Create(TinyModel("a"), spec);
  auto b = RdarModel::Create(TinyModel("b"), spec);
  auto c = RdarModel::Create(TinyModel("c"), spec);
  ASSERT_TRUE(a.ok() && b.ok() && c.ok());
  EXPECT_NE((*a)->arch_hash(), (*b)->arch_hash());
  EXPECT_NE((*b)->arch_hash(), (*c)->arch_hash());
  EXPECT_FALSE(RdarModel::Create(TinyModel("d"), spec).ok());
  ModelOptions bad = TinyModel("c");
  bad.heads = 3;
  EXPECT_FALSE(RdarModel::Create(bad, spec).ok());
}

TEST(Learner, RejectsAndCountsMalformedAndTrainsOnGoodOnes) {
  auto spec = testing::SmallSpec(6);
  LearnerOptions lo;
  lo.batch_size = 2;
  lo.learning_rate = 1e-3;
  auto lr = Learner::Create(lo, TinyModel("c"), spec);
  ASSERT_TRUE(lr.ok());
  Learner& L = **lr;
  auto batch = RandomBatch(spec, L.model().arch_hash(), 4, 4, 60);
  Unroll nan = batch[0];
  nan.reward[1] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(L.Submit(nan).defect, UnrollDefect::kNonFinite);
  Unroll future = batch[0];
  future.policy_version = 3;
  EXPECT_EQ(L.Submit(future).defect, UnrollDefect::kVersion);
  Unroll other = batch[0];
  other.arch_hash ^= 1;
  EXPECT_EQ(L.Submit(other).defect, UnrollDefect::kArchHash);
  EXPECT_FALSE(L.Update().ok());  // nothing queued
  EXPECT_TRUE(L.Submit(batch[0]).ok());
  EXPECT_TRUE(L.Update().status().IsUnavailable());
  EXPECT_EQ(L.queued(), 1u);
  EXPECT_TRUE(L.Submit(batch[1]).ok());
  const auto before = L.params().values();
  auto st = L.Update();
  ASSERT_TRUE(st.ok()) << st.status();
  EXPECT_EQ(st->version, 1u);
  EXPECT_EQ(st->samples, 8);
  EXPECT_EQ(st->mean_policy_lag, 0.0);
  EXPECT_TRUE(std::isfinite(st->loss.total));
  EXPECT_NE(before, L.params().values());
  // A version-0 unroll is now one version behind.
  EXPECT_TRUE(L.Submit(batch[2]).ok());
  EXPECT_TRUE(L.Submit(batch[3]).ok());
  st = L.Update();
  ASSERT_TRUE(st.ok());
  EXPECT_EQ(st->mean_policy_lag, 1.0);
  EXPECT_EQ(st->max_policy_lag, 1u);
  auto s = L.stats();
  EXPECT_EQ(s.version, 2u);
  EXPECT_EQ(s.accepted, 4u);
  EXPECT_EQ(s.rejected, 3u);
  EXPECT_EQ(s.rejected_by[static_cast<size_t>(UnrollDefect::kNonFinite)], 1u);
  EXPECT_EQ(s.rejected_by[static_cast<size_t>(UnrollDefect::kVersion)], 1u);
  EXPECT_EQ(s.rejected_by[static_cast<size_t>(UnrollDefect::kArchHash)], 1u);
  EXPECT_GT(s.samples_per_s, 0);
  // Export → import into a fresh learner reproduces the weights.
  WeightSnapshotData flat = L.ExportWeights();
  EXPECT_EQ(flat.arch_hash, L.model().arch_hash());
  auto fresh = Learner::Create(lo, TinyModel("c"), spec);
  ASSERT_TRUE(fresh.ok());
  ASSERT_TRUE((*fresh)->ImportWeights(flat, L.version()).ok());
  EXPECT_EQ((*fresh)->params().values(), L.params().values());
  EXPECT_EQ((*fresh)->version(), 2u);
  auto wrong = Learner::Create(lo, TinyModel("a"), spec);
  EXPECT_TRUE((*wrong)->ImportWeights(flat, 2).IsMismatch());
}

}  // namespace
}  // namespace rdar::rl
