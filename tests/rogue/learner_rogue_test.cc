// The learner core fed the same genuine stream of unrolls with and without a hostile
// participant's malformed samples interleaved (every kind rdar_rogue sends, replays included)
// ends with bit-identical parameters, refusing each bad sample under its named reason; and the
// learner's refusal of replays (same actor and sequence number).
#include <cstring>
#include <map>

#include <gtest/gtest.h>

#include "common/rl/learner.h"
#include "common/rl/unroll_testing.h"
#include "tests/rogue/rogue_samples.h"

namespace rdar {
namespace {

TEST(LearnerUnderAttack, SameGenuineStreamSameParameters) {
  const scene::SceneSpec spec = rl::testing::SmallSpec(8);
  const rl::ModelOptions mo = rl::testing::SmallModelOptions("agent_encoder");
  rl::LearnerOptions lo;
  lo.batch_size = 3;
  lo.learning_rate = 1e-3;
  lo.unroll_length = 6;
  auto clean = rl::Learner::Create(lo, mo, spec);
  auto attacked = rl::Learner::Create(lo, mo, spec);
  ASSERT_TRUE(clean.ok() && attacked.ok());
  rl::Learner& A = **clean;
  rl::Learner& B = **attacked;

  rl::testing::RandomUnrollOptions ro;
  ro.T = lo.unroll_length;
  ro.k_max = 4;
  ro.arch_hash = A.model().arch_hash();
  std::map<std::string, uint64_t> sent;  // reason → bad samples sent
  const int kGenuine = 24;
  for (int i = 0; i < kGenuine; ++i) {
    ro.policy_version = A.version();
    rl::Unroll u = rl::testing::MakeRandomUnroll(spec, ro, 1000 + i);
    u.actor_id = "actor/" + std::to_string(i % 2);
    u.trajectory_seq = 5000 + i;
    ASSERT_TRUE(A.Submit(u).ok());
    // B sees a bad sample before and after every genuine one (the replay only after).
    auto bad = rogue::MalformedUnrolls(u, spec, 1'000'000'000'000ull);
    for (auto& b : bad) {
      if (b.kind == "duplicate") continue;
      ++sent[b.reason];
      auto v = B.Submit(b.unroll);
      EXPECT_FALSE(v.ok()) << b.kind;
      EXPECT_STREQ(rl::UnrollDefectName(v.defect), b.reason.c_str()) << b.kind << ": " << v.status;
    }
    ASSERT_TRUE(B.Submit(u).ok());
    for (auto& b : rogue::MalformedUnrolls(u, spec, 2'000'000'000'000ull)) {
      ++sent[b.reason];
      auto v = B.Submit(b.unroll);
      EXPECT_FALSE(v.ok()) << b.kind;
      EXPECT_STREQ(rl::UnrollDefectName(v.defect), b.reason.c_str()) << b.kind << ": " << v.status;
    }
    while (A.queued() >= static_cast<size_t>(lo.batch_size)) {
      ASSERT_TRUE(A.Update().ok());
      ASSERT_TRUE(B.Update().ok());
    }
  }
  EXPECT_EQ(A.version(), static_cast<uint64_t>(kGenuine / lo.batch_size));
  EXPECT_EQ(B.version(), A.version());
  const auto& pa = A.params();
  const auto& pb = B.params();
  ASSERT_EQ(pa.size(), pb.size());
  // Bit-identical (nn::Params buffers are aligned: the heap traffic of the refusals cannot change
  // the order in which Eigen adds).
  EXPECT_EQ(std::memcmp(pa.data(), pb.data(), pa.size() * sizeof(float)), 0) << "parameters differ";
  const auto sa = A.stats(), sb = B.stats();
  EXPECT_EQ(sa.rejected, 0u);
  EXPECT_EQ(sa.accepted, static_cast<uint64_t>(kGenuine));
  EXPECT_EQ(sb.accepted, static_cast<uint64_t>(kGenuine));
  uint64_t total = 0;
  for (const auto& [reason, n] : sent) {
    total += n;
    uint64_t counted = 0;
    for (size_t d = 0; d < sb.rejected_by.size(); ++d) {
      if (reason == rl::UnrollDefectName(static_cast<rl::UnrollDefect>(d))) counted = sb.rejected_by[d];
    }
    EXPECT_EQ(counted, n) << reason;
  }
  EXPECT_EQ(sb.rejected, total);
  EXPECT_EQ(sent.size(), 7u);  // every kind of malformed unroll was exercised
}

}  // namespace
}  // namespace rdar
