// deploy/rdar: start a whole experiment from one config (fake simulators), see every
// process up in `status`, a SIGKILLed sim_worker, learner and param server restarted by the supervisor, and `stop` end
// everything cleanly with no stray process left.
#include <sched.h>
#include <signal.h>

#include <chrono>
#include <fstream>
#include <regex>
#include <thread>

#include <gtest/gtest.h>

#include "common/testing/testing.h"

namespace rdar {
namespace {

std::string RunTool(const std::vector<std::string>& argv, const std::string& log, int* code) {
  testing::ChildProcess p(argv, log, {std::string("BUILD_DIR=") + RDAR_BINARY_DIR});
  *code = p.Wait(120);
  return p.ReadLog();
}

TEST(Deploy, StartStatusRestartStop) {
  auto ex = testing::LoopbackExperiment("deploy");
  const std::string dir = ex.run_dir, cfg = dir + "/exp.yaml", tool = std::string(RDAR_SOURCE_DIR) + "/deploy/rdar";
  testing::WriteFile(cfg, "experiment:\n  domain_id: " + std::to_string(ex.domain_id) + "\n  topic_prefix: " + ex.topic_prefix +
                              "\n  run_dir: " + dir +
                              "\nrdar:\n  unroll_length: 8\n  model: {arch: agent_features, d_model: 16, heads: 2, mlp_hidden: 16, head_hidden: 16}\n"
                              "learner: {batch_size: 2}\nsim: {backend: fake}\nevaluator: {episodes: 2}\n"
                              "deploy: {actors: 2, workers_per_actor: 2, evaluators: 1, restart_delay_s: 0.2, grace_s: 15}\n");
  int code = -1;
  std::string out = RunTool({tool, "start", cfg}, dir + "/start.log", &code);
  ASSERT_EQ(code, 0) << out;
  EXPECT_NE(out.find("4 sim_worker"), std::string::npos) << out;
  // The supervisor starts the roles one after the other: poll `status` until every process is up
  // and has not been restarted (a process that crashed on start would show a restart).
  const std::vector<std::string> expected = {"param_server/0", "learner/0", "actor/0", "actor/1", "evaluator/0",
                                             "sim_worker/a0w0", "sim_worker/a1w1"};
  auto all_up = [&] {
    out = RunTool({tool, "status", "--run-dir", dir}, dir + "/status1.log", &code);
    if (code != 0) return false;
    for (const auto& p : expected) {
      if (!std::regex_search(out, std::regex(p + "\\s+\\d+\\s+up\\s+0\\s"))) return false;
    }
    return true;
  };
  ASSERT_TRUE(testing::WaitFor(all_up, 60, 0.2)) << out;
  // deploy.pin_workers (default): the host's 4th worker's simulator thread (its main thread) runs
  // on the host's 4th CPU, modulo their number.
  {
    std::smatch pm;
    ASSERT_TRUE(std::regex_search(out, pm, std::regex("sim_worker/a1w1\\s+(\\d+)"))) << out;
    const std::string pid = pm[1];
    cpu_set_t allowed;
    CPU_ZERO(&allowed);
    ASSERT_EQ(sched_getaffinity(0, sizeof(allowed), &allowed), 0);
    std::vector<int> cpus;
    for (int c = 0; c < CPU_SETSIZE; ++c)
      if (CPU_ISSET(c, &allowed)) cpus.push_back(c);
    const std::string want = std::to_string(cpus[3 % cpus.size()]);
    std::string got;
    EXPECT_TRUE(testing::WaitFor([&] {
      std::ifstream f("/proc/" + pid + "/task/" + pid + "/status");
      for (std::string line; std::getline(f, line);)
        if (line.rfind("Cpus_allowed_list:", 0) == 0) got = line.substr(line.find_first_not_of(" \t", 18));
      return got == want;
    }, 10, 0.2)) << "sim_worker a1w1's main thread allowed on '" << got << "', expected CPU " << want;
  }
  // SIGKILL a worker: the supervisor restarts it.
  std::smatch m;
  ASSERT_TRUE(std::regex_search(out, m, std::regex("sim_worker/a0w1\\s+(\\d+)")));
  const int pid = std::stoi(m[1]);
  ASSERT_EQ(kill(pid, SIGKILL), 0);
  const bool restarted = testing::WaitFor([&] {
    out = RunTool({tool, "status", "--run-dir", dir}, dir + "/status2.log", &code);
    return std::regex_search(out, std::regex("sim_worker/a0w1\\s+\\d+\\s+up\\s+1\\s"));
  }, 30, 0.2);
  EXPECT_TRUE(restarted) << out;
  // SIGKILL the learner and the parameter server: both are restarted too (every role is).
  for (const std::string role : {"learner/0", "param_server/0"}) {
    ASSERT_TRUE(std::regex_search(out, m, std::regex(role + "\\s+(\\d+)"))) << out;
    ASSERT_EQ(kill(std::stoi(m[1]), SIGKILL), 0) << role;
    const bool back = testing::WaitFor([&] {
      out = RunTool({tool, "status", "--run-dir", dir}, dir + "/status2.log", &code);
      return std::regex_search(out, std::regex(role + "\\s+\\d+\\s+up\\s+1\\s"));
    }, 30, 0.2);
    EXPECT_TRUE(back) << role << "\n" << out;
  }
  // Stop: every process ends; none is left running.
  out = RunTool({tool, "stop", "--run-dir", dir}, dir + "/stop.log", &code);
  EXPECT_EQ(code, 0) << out;
  EXPECT_NE(out.find("rdar: stopped"), std::string::npos) << out;
  out = RunTool({tool, "status", "--run-dir", dir}, dir + "/status3.log", &code);
  EXPECT_EQ(out.find(" up "), std::string::npos) << out;
  EXPECT_NE(out.find("not running"), std::string::npos) << out;
  // Logs per process in the run directory.
  std::ifstream learner_log(dir + "/logs/learner-0.log");
  EXPECT_TRUE(learner_log.good());
  // A bad config is refused with a message naming the key.
  testing::WriteFile(dir + "/bad.yaml", "deploy: {actorz: 2}\n");
  out = RunTool({tool, "start", dir + "/bad.yaml"}, dir + "/bad.log", &code);
  EXPECT_NE(code, 0);
  EXPECT_NE(out.find("deploy.actorz"), std::string::npos) << out;
}

}  // namespace
}  // namespace rdar
