// FarReadSchedule: an agent noted with some slack is skipped exactly until the ticks' joint
// movement has used that slack up; Clear and renewed notes behave as the simulator relies on.
#include "common/sim/far_read_schedule.h"

#include <gtest/gtest.h>

namespace rdar::sim {
namespace {

TEST(FarReadSchedule, SkipsAnAgentUntilItsSlackIsUsedUp) {
  FarReadSchedule s;
  EXPECT_FALSE(s.Skip("car1")) << "an agent never noted is read";
  s.Note("car1", 30);
  s.Note("car2", 5);
  EXPECT_TRUE(s.Skip("car1"));
  EXPECT_TRUE(s.Skip("car2"));
  s.Tick(12);  // 12 m closer at most
  EXPECT_TRUE(s.Skip("car1"));
  EXPECT_FALSE(s.Skip("car2")) << "it may now be within reach: read it";
  s.Tick(12);
  EXPECT_TRUE(s.Skip("car1"));
  s.Tick(6);  // 30 m used up: exactly at the distance again
  EXPECT_FALSE(s.Skip("car1"));
  // Read again and still far: renewed from here.
  s.Note("car1", 10);
  s.Tick(9.5);
  EXPECT_TRUE(s.Skip("car1"));
  s.Tick(0.5);
  EXPECT_FALSE(s.Skip("car1"));
}

TEST(FarReadSchedule, NoSlackOrAClearMeansReadNow) {
  FarReadSchedule s;
  s.Note("p1", 50);
  s.Note("p1", 0);  // read and found within reach
  EXPECT_FALSE(s.Skip("p1"));
  s.Note("p1", -3);
  EXPECT_FALSE(s.Skip("p1"));
  s.Note("p2", 50);
  s.Tick(-4);  // a negative bound counts as no movement, never as slack gained
  EXPECT_TRUE(s.Skip("p2"));
  s.Clear();
  EXPECT_FALSE(s.Skip("p2"));
  EXPECT_EQ(s.size(), 0u);
}

TEST(FarReadSchedule, ForgetsAgentsThatAreGone) {
  FarReadSchedule s;
  for (int i = 0; i < 1000; ++i) s.Note("gone" + std::to_string(i), 1 + i % 7);
  s.Note("far", 1e6);
  for (int t = 0; t < 64; ++t) s.Tick(1);
  EXPECT_EQ(s.size(), 1u) << "only the one whose slack is left";
  EXPECT_TRUE(s.Skip("far"));
}

}  // namespace
}  // namespace rdar::sim
