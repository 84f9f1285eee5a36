// The abort record: an abort() (what a SUMO assertion calls) writes the recorded episode context
// to stderr, then the process still dies of SIGABRT; an earlier SIGABRT handler still runs.
#include "common/sim/abort_context.h"

#include <unistd.h>

#include <csignal>
#include <cmath>
#include <cstdlib>
#include <string>

#include <gtest/gtest.h>

namespace rdar::sim {
namespace {

TEST(AbortContext, LineNamesEpisodeStepAndPoses) {
  RecordEpisodeStart("/runs/q/scenarios/train/town_000001", 1048576007, true);
  EXPECT_EQ(AbortContextLine(), "sim: SIGABRT during load of scenario '/runs/q/scenarios/train/town_000001' seed 1048576007 (policy ego)");
  RecordPhase(SimPhase::kInsertEgo);
  EXPECT_EQ(AbortContextLine(), "sim: SIGABRT during ego insertion of scenario '/runs/q/scenarios/train/town_000001' seed 1048576007 (policy ego)");
  RecordStep({12, 95.2, -101.256, 3.5, -1.5708, 8.024, true, -103.5, 0.004, 359.99});
  EXPECT_EQ(AbortContextLine(),
            "sim: SIGABRT during step of scenario '/runs/q/scenarios/train/town_000001' seed 1048576007 (policy ego): step 12, SUMO time "
            "95.2 s, ego centre (-101.26, 3.50) yaw -1.571 rad speed 8.02 m/s, last moveToXY front (-103.50, 0.00) angle 359.99 deg");
  RecordEpisodeStart("town", 3, false);
  RecordStep({4, 1.0, 0, 0, 0, std::nan("")});
  EXPECT_EQ(AbortContextLine(), "sim: SIGABRT during step of scenario 'town' seed 3 (log ego): step 4, SUMO time 1.0 s, ego centre (0.00, 0.00) "
                                "yaw 0.000 rad speed nan m/s");
  // A scenario path longer than the record is cut, not overflowed.
  RecordEpisodeStart(std::string(5000, 'a'), 1, true);
  const std::string line = AbortContextLine();
  EXPECT_LT(line.size(), 1024u);
  EXPECT_NE(line.find(std::string(400, 'a')), std::string::npos);
}

TEST(AbortContextDeathTest, AbortWritesTheRecordThenDiesOfSigabrt) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_EXIT(
      {
        InstallAbortContextReport();
        RecordEpisodeStart("/tmp/town_7", 42, true);
        RecordStep({12, 95.2, 101.25, -3.5, 1.5708, 8.02, true, 103.5, -3.5, 90.0});
        std::abort();
      },
      ::testing::KilledBySignal(SIGABRT),
      "SIGABRT during step of scenario '/tmp/town_7' seed 42 \\(policy ego\\): step 12, SUMO time 95.2 s, ego centre \\(101.25, -3.50\\) "
      "yaw 1.571 rad speed 8.02 m/s, last moveToXY front \\(103.50, -3.50\\) angle 90.00 deg");
}

void EarlierHandler(int) {
  const char msg[] = "earlier handler ran\n";
  (void)!::write(STDERR_FILENO, msg, sizeof(msg) - 1);
}

TEST(AbortContextDeathTest, AnEarlierHandlerStillRuns) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_EXIT(
      {
        std::signal(SIGABRT, &EarlierHandler);
        InstallAbortContextReport();
        RecordEpisodeStart("town_9", 5, true);
        std::abort();
      },
      ::testing::KilledBySignal(SIGABRT), "during load of scenario 'town_9' seed 5 \\(policy ego\\)\nearlier handler ran");
}

}  // namespace
}  // namespace rdar::sim
