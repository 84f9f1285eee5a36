#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "common/core/checksum.h"
#include "common/rl/learner.h"
#include "common/rl/unroll_testing.h"

namespace rdar::rl {
namespace {

TEST(LearnerCheckpoint, RestartResumesWeightsOptimizerAndVersion) {
  scene::SceneSpec spec = testing::SmallSpec(12);
  const ModelOptions mo = testing::SmallModelOptions("agent_encoder");
  LearnerOptions lo;
  lo.batch_size = 2;
  lo.learning_rate = 1e-3;
  auto a = Learner::Create(lo, mo, spec).value();
  auto b = Learner::Create(lo, mo, spec).value();
  const std::string dir = ::testing::TempDir() + "/learner_ckpt_" + std::to_string(::getpid());
  std::filesystem::remove_all(dir);
  EXPECT_TRUE(b->LoadCheckpoint(dir).IsNotFound());
  uint64_t seed = 5;
  auto make = [&](uint64_t version) { return testing::MakeRandomUnrollFor(spec, a->model().arch_hash(), version, seed++, 4, 3); };
  for (int i = 0; i < 6; ++i) ASSERT_TRUE(a->Submit(make(a->version())).ok()) << a->Submit(make(a->version())).status;
  ASSERT_TRUE(a->Update().ok());
  ASSERT_TRUE(a->Update().ok());
  ASSERT_TRUE(a->SaveCheckpoint(dir).ok());
  ASSERT_TRUE(b->LoadCheckpoint(dir).ok());
  EXPECT_EQ(b->version(), 2u);
  EXPECT_EQ(b->ExportWeights().params, a->ExportWeights().params);
  // Same next update on both: the optimizer state was restored too.
  auto u1 = make(2), u2 = make(2);
  auto ua = a->TrainOn({&u1, &u2});
  auto ub = b->TrainOn({&u1, &u2});
  EXPECT_EQ(a->ExportWeights().params, b->ExportWeights().params);
  EXPECT_EQ(ua.version, ub.version);
  // A damaged marker is refused.
  { std::ofstream(Learner::CheckpointMarker(dir), std::ios::app) << "x"; }
  EXPECT_TRUE(b->LoadCheckpoint(dir).IsCorruption());
}

// Return normalisation's estimate is part of the checkpoint (the value head's outputs are in its
// units): restored exactly, and a checkpoint made with it is refused by a learner without it and
// the other way round (Mismatch, naming learner.return_norm), so units are never misread.
TEST(LearnerCheckpoint, KeepsTheReturnNormalisationAndRefusesOtherUnits) {
  scene::SceneSpec spec = testing::SmallSpec(12);
  const ModelOptions mo = testing::SmallModelOptions("agent_encoder");
  LearnerOptions lo;
  lo.batch_size = 2;
  lo.learning_rate = 1e-3;
  lo.return_norm = true;
  lo.return_norm_decay = 0.3;
  auto a = Learner::Create(lo, mo, spec).value();
  const std::string dir = ::testing::TempDir() + "/learner_norm_" + std::to_string(::getpid());
  std::filesystem::remove_all(dir);
  uint64_t seed = 21;
  auto make = [&](uint64_t version) {
    Unroll u = testing::MakeRandomUnrollFor(spec, a->model().arch_hash(), version, seed++, 4);
    for (float& r : u.reward) r = 3.0f + 2.0f * r;
    return u;
  };
  for (int i = 0; i < 3; ++i) {
    auto u1 = make(a->version()), u2 = make(a->version());
    a->TrainOn({&u1, &u2});
  }
  ASSERT_NE(a->value_norm().scale, 1.0);
  ASSERT_TRUE(a->SaveCheckpoint(dir).ok());
  auto b = Learner::Create(lo, mo, spec).value();
  ASSERT_TRUE(b->LoadCheckpoint(dir).ok());
  EXPECT_EQ(b->value_norm().mean, a->value_norm().mean);
  EXPECT_EQ(b->value_norm().scale, a->value_norm().scale);
  auto u1 = make(3), u2 = make(3);
  a->TrainOn({&u1, &u2});
  b->TrainOn({&u1, &u2});
  EXPECT_EQ(a->ExportWeights().params, b->ExportWeights().params) << "same moments, same next update";
  EXPECT_EQ(a->value_norm().scale, b->value_norm().scale);
  LearnerOptions plain = lo;
  plain.return_norm = false;
  auto c = Learner::Create(plain, mo, spec).value();
  const Status st = c->LoadCheckpoint(dir);
  EXPECT_TRUE(st.IsMismatch()) << st;
  EXPECT_NE(st.ToString().find("return_norm"), std::string::npos) << st;
  const std::string plain_dir = dir + "_plain";
  std::filesystem::remove_all(plain_dir);
  ASSERT_TRUE(c->SaveCheckpoint(plain_dir).ok());
  EXPECT_TRUE(b->LoadCheckpoint(plain_dir).IsMismatch());
  std::filesystem::remove_all(dir);
  std::filesystem::remove_all(plain_dir);
}

// A marker whose checksum is right but whose counters are missing or not numbers, or whose file
// names leave the folder, is Corruption (found by the fuzz_learner_checkpoint harness: an
// uncaught std::invalid_argument aborted the learner at start).
// A learner that lost its checkpoint while the parameter server kept newer snapshots refuses to
// start behind them; at or ahead of them, or with another model's snapshots there, it starts.
TEST(LearnerCheckpoint, RefusesToResumeBehindTheServedWeights) {
  scene::SceneSpec spec = testing::SmallSpec(12);
  const ModelOptions mo = testing::SmallModelOptions("agent_encoder");
  auto l = Learner::Create(LearnerOptions{}, mo, spec).value();
  const std::string dir = ::testing::TempDir() + "/learner_behind_" + std::to_string(::getpid());
  const std::string served = dir + "/weights";
  std::filesystem::remove_all(dir);
  EXPECT_TRUE(l->CheckNotBehind(dir + "/learner", served).ok()) << "no folder: nothing served";
  WeightSnapshotData s = l->ExportWeights();
  s.version = 57;
  ASSERT_TRUE(WriteSnapshotFile(served + "/" + SnapshotFileName("other_model", 99), s).ok());
  EXPECT_TRUE(l->CheckNotBehind(dir + "/learner", served).ok()) << "another model's snapshots do not count";
  ASSERT_TRUE(WriteSnapshotFile(served + "/" + SnapshotFileName(s.model_name, 57), s).ok());
  const Status st = l->CheckNotBehind(dir + "/learner", served);
  EXPECT_TRUE(st.IsAborted()) << st;
  EXPECT_NE(st.message().find(dir + "/learner"), std::string::npos) << st;
  EXPECT_NE(st.message().find(served), std::string::npos) << st;
  EXPECT_NE(st.message().find("v57"), std::string::npos) << st;
  ASSERT_TRUE(l->ImportWeights(s, 57).ok());
  EXPECT_TRUE(l->CheckNotBehind(dir + "/learner", served).ok()) << "at the served version";
  std::filesystem::remove_all(dir);
}

TEST(LearnerCheckpoint, MalformedMarkerWithValidChecksumIsCorruption) {
  scene::SceneSpec spec = testing::SmallSpec(6);
  ModelOptions mo;
  mo.arch = "agent_features";
  mo.d_model = 8;
  mo.heads = 2;
  mo.mlp_hidden = 8;
  mo.head_hidden = 8;
  LearnerOptions lo;
  lo.batch_size = 1;
  auto a = Learner::Create(lo, mo, spec).value();
  const std::string dir = ::testing::TempDir() + "/learner_marker_" + std::to_string(::getpid());
  std::filesystem::remove_all(dir);
  ASSERT_TRUE(a->SaveCheckpoint(dir).ok());
  std::string text;
  {
    std::ifstream f(Learner::CheckpointMarker(dir));
    text.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
  }
  auto rewrite = [&](const std::string& from, const std::string& to) {
    std::string t = text.substr(0, text.rfind("checksum "));
    const auto p = t.find(from);
    EXPECT_NE(p, std::string::npos) << from;
    t.replace(p, from.size(), to);
    t += "checksum " + std::to_string(Checksum64(t.data(), t.size())) + "\n";
    std::ofstream(Learner::CheckpointMarker(dir), std::ios::trunc) << t;
  };
  for (const auto& [from, to] : std::vector<std::pair<std::string, std::string>>{
           {"updates 0\n", ""}, {"version 0", "version x1"}, {"accepted 0", "accepted -3"},
           {"params params-v", "params ../params-v"}}) {
    rewrite(from, to);
    auto b = Learner::Create(lo, mo, spec).value();
    const Status st = b->LoadCheckpoint(dir);
    EXPECT_TRUE(st.IsCorruption()) << from << " -> " << to << ": " << st.ToString();
    EXPECT_EQ(b->version(), 0u);
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace rdar::rl
