#include <cmath>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "services/monitor/monitor_state.h"

namespace rdar::monitor {
namespace {

ProcessReport Learner(double loss, double version) {
  ProcessReport r{"learner", "0", "h", 10, 5, {}};
  r.metrics = {{"updates_per_s", 2.5}, {"samples_per_s", 800}, {"version", version}, {"loss_total", loss},
               {"loss_policy", 0.1}, {"loss_critic", 0.2}, {"loss_entropy", -1}, {"loss_smooth", 0.01}};
  return r;
}

TEST(MonitorState, TableShowsProcessesAndMarksStale) {
  MonitorOptions o;
  o.stale_after_s = 3;
  MonitorState m(o);
  m.Ingest(Learner(0.5, 7), 1.0);
  ProcessReport a{"actor", "1", "h", 11, 5, {{"env_steps_per_s", 321.5}, {"trajectories_per_s", 9.5}, {"policy_lag", 1.5}}};
  m.Ingest(a, 1.0);
  m.Ingest(HealthReport{"sim_worker", "3", "h", "", "actor/1", 12, 1}, 1.0);
  const std::string t = m.Render(2.0);
  EXPECT_NE(t.find("learner/0"), std::string::npos) << t;
  EXPECT_NE(t.find("321.5"), std::string::npos) << t;
  EXPECT_NE(t.find("owner actor/1"), std::string::npos) << t;
  EXPECT_EQ(t.find("STALE"), std::string::npos) << t;
  EXPECT_EQ(m.ProcessCount(), 3);
  EXPECT_EQ(m.ProcessCount("actor"), 1);
  m.Ingest(Learner(0.4, 8), 6.0);
  const std::string t2 = m.Render(6.5);
  EXPECT_NE(t2.find("STALE"), std::string::npos) << t2;
  auto stale = m.StaleProcesses(6.5);
  EXPECT_EQ(stale.size(), 2u);
  EXPECT_DOUBLE_EQ(m.Metric("learner", "0", "version"), 8);
  EXPECT_TRUE(std::isnan(m.Metric("learner", "9", "version")));
}

TEST(MonitorState, JsonLinesCsvAndCurves) {
  MonitorOptions o;
  const std::string dir = ::testing::TempDir();
  o.jsonl_path = dir + "/mon.jsonl";
  o.csv_path = dir + "/mon.csv";
  std::remove(o.jsonl_path.c_str());
  std::remove(o.csv_path.c_str());
  {
    MonitorState m(o);
    ASSERT_TRUE(m.OpenSinks().ok());
    EXPECT_TRUE(m.WriteCurves(dir + "/none.png").IsUnavailable());
    for (int i = 0; i < 5; ++i) m.Ingest(Learner(1.0 / (i + 1), i), i);
    EvalSummary e{"e0", "rdar", 4, 10, 20, {{"collision_rate", {0.1, 0.02, 0.3, 20}}}};
    m.Ingest(e, 5);
    ASSERT_TRUE(m.WriteCurves(dir + "/curves.png").ok());
    EXPECT_NE(m.Render(5).find("collision_rate 0.1"), std::string::npos);
  }
  std::ifstream j(o.jsonl_path);
  std::string line;
  int lines = 0;
  while (std::getline(j, line)) {
    ++lines;
    EXPECT_EQ(line.front(), '{');
    EXPECT_EQ(line.back(), '}');
  }
  EXPECT_EQ(lines, 6);
  std::ifstream c(o.csv_path);
  std::getline(c, line);
  EXPECT_EQ(line, "time_s,role,id,metric,value");
  std::ifstream png(dir + "/curves.png", std::ios::binary);
  char sig[8];
  png.read(sig, 8);
  EXPECT_EQ(std::string(sig + 1, 3), "PNG");
}

TEST(MonitorOptions, Validate) {
  MonitorOptions o;
  EXPECT_TRUE(o.Validate().ok());
  o.refresh_s = 0;
  EXPECT_TRUE(o.Validate().IsOutOfRange());
}

}  // namespace
}  // namespace rdar::monitor
