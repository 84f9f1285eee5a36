// deploy/rdar chaos and soak, short: a supervised experiment (fake simulators) where every role is
// SIGKILLed in turn every few seconds and restarted by the supervisor; chaos's own checks must all
// pass (learner version only forward, whole trajectories, param server serving its newest
// checkpoint after each restart, training advancing, nothing left after stop). Then a short soak
// writes its CSV and figure, and a soak whose growth limit cannot be met fails.
#include <fstream>
#include <regex>

#include <gtest/gtest.h>

#include "common/testing/testing.h"

namespace rdar {
namespace {

std::string RunTool(const std::vector<std::string>& argv, const std::string& log, int* code, double timeout_s) {
  // Info level: chaos reads the processes' own log lines (ctest sets RDAR_LOG_LEVEL=warn).
  testing::ChildProcess p(argv, log, {std::string("BUILD_DIR=") + RDAR_BINARY_DIR, "RDAR_LOG_LEVEL=info"});
  *code = p.Wait(timeout_s);
  return p.ReadLog();
}

std::string FakeConfig(const transport::ExperimentOptions& ex, const std::string& dir) {
  return "experiment:\n  domain_id: " + std::to_string(ex.domain_id) + "\n  topic_prefix: " + ex.topic_prefix +
         "\n  run_dir: " + dir +
         "\nrdar:\n  unroll_length: 8\n  model: {arch: agent_features, d_model: 16, heads: 2, mlp_hidden: 16, head_hidden: 16}\n"
         "learner: {batch_size: 2, publish_every: 2, checkpoint_every: 10}\nsim: {backend: fake}\nevaluator: {episodes: 2}\n"
         "deploy: {actors: 1, workers_per_actor: 2, evaluators: 1, restart_delay_s: 0.5, restart_max_delay_s: 2, grace_s: 15}\n";
}

TEST(Chaos, EveryRoleKilledAndRestartedChecksPass) {
  auto ex = testing::LoopbackExperiment("chaos");
  const std::string dir = ex.run_dir, cfg = dir + "/exp.yaml", tool = std::string(RDAR_SOURCE_DIR) + "/deploy/rdar";
  testing::WriteFile(cfg, FakeConfig(ex, dir));
  int code = -1;
  // 18 kills: each of the 6 roles three times (one per round, random order).
  const std::string out = RunTool({tool, "chaos", cfg, "--every", "3", "--duration", "55", "--warmup-timeout", "90",
                                   "--seed", "7"}, dir + "/chaos.log", &code, 280);
  EXPECT_EQ(code, 0) << out;
  for (const char* check : {"learner version only moved forward", "every trajectory trained on was whole",
                            "param server served the newest checkpoint after each restart",
                            "training still advancing at the end", "no process left after stop",
                            "no SHM segment left after stop"}) {
    EXPECT_NE(out.find(std::string("[PASS] ") + check), std::string::npos) << check << "\n" << out;
  }
  for (const char* role : {"param_server", "learner", "sim_worker", "actor", "evaluator", "monitor"}) {
    std::smatch m;
    ASSERT_TRUE(std::regex_search(out, m, std::regex(std::string("\n") + role + "\\s+(\\d+)\\s+(\\d+)"))) << role << "\n" << out;
    EXPECT_GE(std::stoi(m[1]), 2) << role << " killed";
    EXPECT_GE(std::stoi(m[2]), 2) << role << " restarted";
  }
  EXPECT_TRUE(std::ifstream(dir + "/chaos_report.json").good());
}

TEST(Soak, SamplesEveryProcessAndFailsOnGrowth) {
  auto ex = testing::LoopbackExperiment("soak");
  const std::string dir = ex.run_dir, cfg = dir + "/exp.yaml", tool = std::string(RDAR_SOURCE_DIR) + "/deploy/rdar";
  testing::WriteFile(cfg, FakeConfig(ex, dir));
  int code = -1;
  // A growth limit of -100 % cannot be met by any process: the soak must fail on it (and only on it).
  std::string out = RunTool({tool, "soak", cfg, "--duration", "24", "--sample-every", "3", "--warmup", "6",
                             "--stall-s", "20", "--max-growth", "-1"}, dir + "/soak.log", &code, 200);
  EXPECT_EQ(code, 1) << out;
  EXPECT_NE(out.find("[FAIL] no process grew more than"), std::string::npos) << out;
  EXPECT_NE(out.find("[PASS] throughput never stalled"), std::string::npos) << out;
  EXPECT_NE(out.find("[PASS] no process died"), std::string::npos) << out;
  EXPECT_NE(out.find("[PASS] figure written"), std::string::npos) << out;
  const std::string csv = testing::ReadFile(dir + "/soak.csv");
  EXPECT_EQ(csv.rfind("time_s,time_min,process,pid,restarts,rss_mb,fds,threads,shm_files,shm_mb,weights_version", 0), 0u) << csv;
  for (const char* p : {"param_server/0", "learner/0", "actor/0", "sim_worker/a0w1", "evaluator/0", "monitor/0"}) {
    EXPECT_NE(csv.find(std::string(",") + p + ","), std::string::npos) << p;
  }
  std::ifstream png(dir + "/soak.png", std::ios::binary);
  char magic[4] = {0};
  png.read(magic, 4);
  EXPECT_EQ(std::string(magic + 1, 3), "PNG");
}

}  // namespace
}  // namespace rdar
