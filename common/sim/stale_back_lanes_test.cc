// BackLaneStartsPassed: when SUMO's frozen record of the lanes behind the ego turns unsafe
// (stale_back_lanes.h), with the numbers of the Bologna abort (joined_buslanes seed 5003).
#include "common/sim/stale_back_lanes.h"

#include <gtest/gtest.h>

namespace rdar::sim {
namespace {

// The ego (4.5 m) entered internal lane :a39_0_0 at 0.46 m: SUMO recorded a53cd_1 (1.42 m) and
// :a39a_2_0 (7.26 m) behind it, the back 4.04 m behind the lane start.
const std::vector<double> kBologna = {1.42, 7.26};

TEST(BackLaneStartsPassed, NothingPassedAtEntryOrStandingStill) {
  EXPECT_EQ(BackLaneStartsPassed(kBologna, 4.04, 4.04), 0);
  EXPECT_EQ(BackLaneStartsPassed({}, 0, 0), 0);
}

TEST(BackLaneStartsPassed, BackOnTheShortLaneIsSafe) {
  // 2.50 m (the step before the abort): the back, 2.0 m behind, is still on :a39a_2_0.
  EXPECT_EQ(BackLaneStartsPassed(kBologna, 4.04, 2.0), 0);
  // 3.5 m: the back is on a53cd_1; it left :a39a_2_0, SUMO's last recorded lane (answered from the
  // stored back position): one start passed, safe.
  EXPECT_EQ(BackLaneStartsPassed(kBologna, 4.04, 1.0), 1);
}

TEST(BackLaneStartsPassed, BackOnTheInternalLaneAfterAShortLaneIsUnsafe) {
  // 4.54 m (the abort): the back is 0.04 m onto the internal lane; a53cd_1, not the last entry,
  // is no longer reached: SUMO's assertion for anyone looking through a53cd_1.
  EXPECT_EQ(BackLaneStartsPassed(kBologna, 4.04, -0.04), 2);
  // Exactly at the lane start counts as passed (SUMO's walk needs a positive remainder).
  EXPECT_EQ(BackLaneStartsPassed(kBologna, 4.04, 0.0), 2);
}

TEST(BackLaneStartsPassed, OneRecordedLaneIsAlwaysSafe) {
  // Entered with the back on one lane behind: only that lane is recorded, answered from the
  // stored back position however far the ego moves on.
  EXPECT_EQ(BackLaneStartsPassed({12.0}, 3.0, -5.0), 1);
}

TEST(BackLaneStartsPassed, BackwardsIsSafe) {
  EXPECT_EQ(BackLaneStartsPassed(kBologna, 2.0, 4.04), 0);
}

TEST(BackLaneStartsPassed, EnteredWithTheBackOnTheLaneRecordsNothing) {
  // A recorded list is only there when the back reached behind the lane start.
  EXPECT_EQ(BackLaneStartsPassed({}, -1.0, -3.0), 0);
  EXPECT_EQ(BackLaneStartsPassed(kBologna, -1.0, -3.0), 0);
}

TEST(BackLaneStartsPassed, ThreeShortLanes) {
  // Internal lane after two short ones (1 m, 1.5 m) and a long one: the back 3.0 m behind at entry.
  const std::vector<double> behind = {1.0, 1.5, 20.0};
  EXPECT_EQ(BackLaneStartsPassed(behind, 3.0, 2.6), 0);
  EXPECT_EQ(BackLaneStartsPassed(behind, 3.0, 2.5), 1);  // left the long one (last): safe
  EXPECT_EQ(BackLaneStartsPassed(behind, 3.0, 1.0), 2);  // left the 1.5 m one (not last): unsafe
  EXPECT_EQ(BackLaneStartsPassed(behind, 3.0, -0.1), 3);
}

}  // namespace
}  // namespace rdar::sim
