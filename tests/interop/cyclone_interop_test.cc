// Cyclone DDS reads our topics: while an experiment with fake simulators runs (Fast DDS),
// rdar_cyclone_reader — Eclipse Cyclone DDS with types from its own idlc and the same
// idl/rdar.idl — must decode Throughput and Health from every process and an EvalReport, with
// field values that only a correct decoding gives (each sample's pid is the real pid of the
// process with that role/id, the host is this machine's name, counters are there and grow).
// Skips when Cyclone DDS was not found at configure time.
#include <unistd.h>

#include <map>
#include <regex>
#include <sstream>

#include <gtest/gtest.h>

#include "tests/integration/fake_experiment.h"

namespace rdar {
namespace {

TEST(CycloneInterop, DecodesThroughputHealthAndEvalReports) {
  if (!RDAR_HAVE_CYCLONE) GTEST_SKIP() << "Cyclone DDS (cyclonedds-dev, cyclonedds-tools) was not found when configuring";
  testing::FakeExperiment e("cyclone", 1, "");
  e.StartTraining();
  e.Start("evaluator", "0");
  const int n_procs = static_cast<int>(e.procs.size());  // param_server, learner, 2 sim_workers, actor, evaluator
  testing::ChildProcess reader({testing::BinaryPath("rdar_cyclone_reader"), "--domain", std::to_string(e.ex.domain_id),
                                "--prefix", e.ex.topic_prefix, "--processes", std::to_string(n_procs), "--eval-reports", "1", "--positive", "env_steps_total",
                                "--timeout-s", "150"},
                               e.dir + "/cyclone_reader.log");
  ASSERT_EQ(reader.Wait(200), 0) << reader.ReadLog().substr(0, 4000) << e.Logs();
  const std::string out = reader.ReadLog();
  EXPECT_NE(out.find("type rdar::msg::Throughput"), std::string::npos);

  char host[256] = {0};
  gethostname(host, sizeof(host) - 1);
  std::map<std::string, int> tput_lines, health_lines;
  std::map<std::string, double> max_steps;
  std::regex tput(R"(^throughput role=(\S+) id=(\S+) host=(\S+) pid=(\d+) seq=(\d+) uptime_s=([0-9.]+) metrics=(\d+)(.*)$)");
  std::regex health(R"(^health role=(\S+) id=(\S+) host=(\S+) pid=(\d+) state=(\d+) .*$)");
  std::regex eval(R"(^eval evaluator=evaluator/0 version=(\d+) method=(\S+) k=3 episodes=(\d+) metrics=(\d+) (.*)$)");
  std::regex steps(R"( env_steps_total=([0-9.e+]+))");
  int evals = 0;
  std::istringstream in(out);
  std::string line;
  std::smatch m;
  while (std::getline(in, line)) {
    if (std::regex_match(line, m, tput)) {
      const std::string who = std::string(m[1]) + "/" + std::string(m[2]);
      ASSERT_TRUE(e.procs.count(who)) << "unknown process in a decoded sample: " << line;
      EXPECT_EQ(std::stoi(m[4]), e.procs.at(who).pid()) << line;
      EXPECT_EQ(m[3], host) << line;
      EXPECT_GT(std::stoull(m[5]), 0u) << line;
      EXPECT_EQ(std::count(line.begin(), line.end(), '=') - 7, std::stoi(m[7])) << "metric count vs metrics decoded: " << line;
      std::smatch s;
      const std::string rest = m[8];
      if (std::regex_search(rest, s, steps)) max_steps[who] = std::max(max_steps[who], std::stod(s[1]));
      ++tput_lines[who];
    } else if (std::regex_match(line, m, health)) {
      const std::string who = std::string(m[1]) + "/" + std::string(m[2]);
      ASSERT_TRUE(e.procs.count(who)) << line;
      EXPECT_EQ(std::stoi(m[4]), e.procs.at(who).pid()) << line;
      EXPECT_LE(std::stoi(m[5]), 3) << line;
      ++health_lines[who];
    } else if (std::regex_match(line, m, eval)) {
      EXPECT_GE(std::stoi(m[3]), 1) << line;
      EXPECT_GE(std::stoi(m[4]), 1) << line;
      EXPECT_NE(line.find("collision_rate="), std::string::npos) << line;
      ++evals;
    }
  }
  for (const auto& [who, p] : e.procs) {
    EXPECT_GE(tput_lines[who], 1) << who << " has no decoded Throughput\n" << out.substr(0, 3000);
    EXPECT_GE(health_lines[who], 1) << who << " has no decoded Health";
  }
  EXPECT_GE(evals, 1) << out.substr(0, 3000);
  for (const auto& w : e.workers) EXPECT_GT(max_steps["sim_worker/" + w], 0) << w;
  const auto bad = e.Stop();
  EXPECT_TRUE(bad.empty()) << e.Logs();
}

}  // namespace
}  // namespace rdar
