// End to end on loopback: parameter server, learner, 2 actors × 2 sim_workers (fake
// backend), one evaluator and the monitor as separate processes. Trajectories flow, the learner's
// version advances, actors and the evaluator pick up new versions, the monitor sees every process;
// kill -9 of a sim_worker and of an actor leaves the rest running with no malformed trajectory at
// the learner; the learner resumes from its checkpoint; a restarted param server serves the latest.
#include <chrono>
#include <csignal>
#include <algorithm>
#include <fstream>
#include <map>
#include <regex>
#include <thread>

#include <gtest/gtest.h>

#include "common/testing/testing.h"

namespace rdar {
namespace {

using testing::BinaryPath;
using testing::ChildProcess;

struct Experiment {
  transport::ExperimentOptions ex = testing::LoopbackExperiment("e2e");
  std::string dir = ex.run_dir;
  std::string config = dir + "/e2e.yaml";
  std::string jsonl = dir + "/monitor.jsonl";
  std::map<std::string, ChildProcess> procs;

  Experiment() {
    testing::WriteFile(config, R"(experiment:
  domain_id: )" + std::to_string(ex.domain_id) + R"(
  topic_prefix: )" + ex.topic_prefix + R"(
  run_dir: )" + dir + R"(
rdar:
  unroll_length: 8
  sampling: {k_min: 1, k_max: 6}
  model: {arch: agent_encoder, d_model: 16, heads: 2, mlp_hidden: 16, head_hidden: 16}
learner:
  batch_size: 2
  learning_rate: 1.0e-3
  publish_every: 1
  checkpoint_every: 5
  report_period_s: 0.3
actor:
  max_workers: 2
  stall_timeout_s: 5
  report_period_s: 0.3
sim_worker:
  report_period_s: 0.3
  owner_timeout_s: 4
sim:
  backend: fake
  episode_steps: 20
evaluator:
  episodes: 2
  k: [3]
  report_period_s: 0.3
param_server:
  report_period_s: 0.3
)");
  }
  void Start(const std::string& role, const std::string& id) {
    const std::string name = role + "/" + id;
    procs.erase(name);
    procs.emplace(name, ChildProcess({BinaryPath(role), "--config=" + config, "--id=" + id, "--log-level=info"},
                                     dir + "/" + role + "-" + id + ".log"));
  }
  ChildProcess& P(const std::string& name) { return procs.at(name); }
};

// Latest value of metric `m` of process `proc` ("role/id") in the monitor's JSON lines.
double LastMetric(const std::string& jsonl, const std::string& proc, const std::string& m) {
  const auto slash = proc.find('/');
  return testing::LastMonitorMetric(jsonl, proc.substr(0, slash), proc.substr(slash + 1), m);
}

// Polls every 0.2 s: each poll reads the monitor's whole JSON-lines file.
bool WaitFor(const std::function<bool()>& pred, double timeout_s) { return testing::WaitFor(pred, timeout_s, 0.2); }

std::string Logs(Experiment& e) {
  std::string s;
  for (auto& [n, p] : e.procs) {
    std::string log = p.ReadLog();
    if (log.size() > 3000) log = log.substr(log.size() - 3000);
    s += "==== " + n + "\n" + log + "\n";
  }
  return s;
}

TEST(EndToEnd, TrainsPropagatesVersionsAndSurvivesFailures) {
  Experiment e;
  const auto shm_before = testing::ShmFiles();
  e.procs.emplace("monitor/0", ChildProcess({BinaryPath("monitor"), "--config=" + e.config, "--jsonl=" + e.jsonl},
                                            e.dir + "/monitor.log"));
  e.Start("param_server", "0");
  e.Start("learner", "0");
  for (const char* w : {"a0w0", "a0w1", "a1w0", "a1w1"}) e.Start("sim_worker", w);
  e.Start("actor", "0");
  e.Start("actor", "1");
  e.Start("evaluator", "0");

  // Trajectories flow and the learner's version advances.
  ASSERT_TRUE(WaitFor([&] { return LastMetric(e.jsonl, "learner/0", "version") >= 6; }, 120)) << Logs(e);
  // Actors and the evaluator use versions newer than the first.
  ASSERT_TRUE(WaitFor([&] {
    return LastMetric(e.jsonl, "actor/0", "version") >= 2 && LastMetric(e.jsonl, "actor/1", "version") >= 2 &&
           LastMetric(e.jsonl, "evaluator/0", "version") >= 2;
  }, 60)) << Logs(e);
  ASSERT_TRUE(WaitFor([&] {
    return LastMetric(e.jsonl, "actor/0", "env_steps_total") > 0 && LastMetric(e.jsonl, "actor/1", "trajectories_total") > 0;
  }, 60)) << Logs(e);
  // The monitor saw every process.
  auto seen = [&](const std::string& s) {
    const auto slash = s.find('/');
    return testing::MonitorSaw(e.jsonl, s.substr(0, slash), s.substr(slash + 1));
  };
  for (const char* p : {"param_server/0", "learner/0", "actor/0", "actor/1", "evaluator/0", "sim_worker/a0w0",
                        "sim_worker/a0w1", "sim_worker/a1w0", "sim_worker/a1w1"}) {
    EXPECT_TRUE(WaitFor([&] { return seen(p); }, 20)) << p;
  }

  // kill -9 of a sim_worker and of an actor: the rest goes on, nothing malformed reaches the learner.
  const double v_before = LastMetric(e.jsonl, "learner/0", "version");
  // No shared memory by default (experiment.shared_memory): a SIGKILLed process cannot leave a
  // peer's SHM port locked, and leaves no segment behind.
  EXPECT_TRUE(testing::ShmSegmentsMappedBy(e.P("sim_worker/a0w0").pid()).empty());
  EXPECT_TRUE(testing::ShmSegmentsMappedBy(e.P("actor/1").pid()).empty());
  EXPECT_EQ(e.P("sim_worker/a0w0").Stop(SIGKILL, 5), 128 + SIGKILL);
  EXPECT_EQ(e.P("actor/1").Stop(SIGKILL, 5), 128 + SIGKILL);
  ASSERT_TRUE(WaitFor([&] { return LastMetric(e.jsonl, "learner/0", "version") >= v_before + 4; }, 90)) << Logs(e);
  EXPECT_EQ(LastMetric(e.jsonl, "learner/0", "rejected"), 0) << Logs(e);
  // The restarted worker is claimed again.
  e.Start("sim_worker", "a0w0");
  e.Start("actor", "1");
  ASSERT_TRUE(WaitFor([&] { return LastMetric(e.jsonl, "actor/1", "env_steps_total") > 0; }, 60)) << Logs(e);

  // Learner restart: resumes from its checkpoint with the same version counter.
  ASSERT_EQ(e.P("learner/0").Stop(SIGTERM, 30), 0) << Logs(e);
  std::smatch m;
  const std::string llog = e.P("learner/0").ReadLog();
  e.Start("learner", "0");
  ASSERT_TRUE(WaitFor([&] { return e.P("learner/0").ReadLog().find("resumed from checkpoint") != std::string::npos; }, 30))
      << e.P("learner/0").ReadLog();
  const std::string rlog = e.P("learner/0").ReadLog();
  ASSERT_TRUE(std::regex_search(rlog, m, std::regex("at version (\\d+)")));
  const int resumed = std::stoi(m[1]);
  EXPECT_GE(resumed, static_cast<int>(v_before) + 4);
  ASSERT_TRUE(WaitFor([&] { return LastMetric(e.jsonl, "learner/0", "version") > resumed; }, 60)) << Logs(e);

  // Param server restart: serves the latest snapshot again (actors keep receiving versions).
  ASSERT_EQ(e.P("param_server/0").Stop(SIGTERM, 15), 0);
  const double latest = LastMetric(e.jsonl, "learner/0", "version");
  e.Start("param_server", "0");
  ASSERT_TRUE(WaitFor([&] { return e.P("param_server/0").ReadLog().find("restored") != std::string::npos; }, 20))
      << e.P("param_server/0").ReadLog();
  ASSERT_TRUE(WaitFor([&] { return LastMetric(e.jsonl, "actor/0", "version") >= latest; }, 60)) << Logs(e);

  // Clean stop of everything; no SHM segment left (none made).
  for (auto& [name, p] : e.procs) {
    if (p.Running()) {
      EXPECT_EQ(p.Stop(SIGTERM, 30), 0) << name << "\n" << p.ReadLog();
    }
  }
  for (const auto& f : testing::LeakedShmFiles(shm_before)) ADD_FAILURE() << "SHM segment " << f << " left by the experiment";
}

}  // namespace
}  // namespace rdar
