// A small experiment (param server, learner, one actor with two fake-simulator sim_workers, the
// monitor) on a free loopback domain, attacked by rdar_rogue.
// Without security: every process stays up, refuses and counts each bad sample under its reason
// (Throughput counters refused_<reason>, seen by the monitor), and the learner accepts exactly
// the trajectories the genuine actor sent, by sequence number.
// With security (keystore by deploy/rdar keystore): a rogue without a certificate, one with a
// genuine certificate of another role and one with a certificate of its own CA read nothing, and
// nothing they write is received (no process counts a single refusal).
#include <signal.h>

#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include <gtest/gtest.h>
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "tests/integration/fake_experiment.h"

namespace rdar {
namespace {

using nlohmann::json;
using testing::FakeExperiment;

std::string Config(const FakeExperiment& e, bool security) {
  return "experiment:\n  domain_id: " + std::to_string(e.ex.domain_id) + "\n  topic_prefix: " + e.ex.topic_prefix +
         "\n  run_dir: " + e.dir + "\n  security: {enabled: " + (security ? "true" : "false") + "}\n" +
         "rdar:\n  unroll_length: 8\n  model: {arch: agent_features, d_model: 16, heads: 2, mlp_hidden: 16, head_hidden: 16}\n"
         "learner: {batch_size: 2, publish_every: 4, report_period_s: 0.3, accepted_log: " + e.dir + "/accepted.txt}\n"
         "actor: {max_workers: 2, report_period_s: 0.3, sent_log: " + e.dir + "/sent.txt}\n"
         "sim_worker: {backend: fake, report_period_s: 0.3}\nsim: {episode_steps: 20}\n"
         "param_server: {report_period_s: 0.3}\nmonitor: {refresh_s: 0.5}\n"
         "deploy: {actors: 1, workers_per_actor: 2, evaluators: 0}\n";
}

std::multiset<std::string> Lines(const std::string& path) {
  std::multiset<std::string> out;
  std::ifstream f(path);
  for (std::string l; std::getline(f, l);) if (!l.empty()) out.insert(l);
  return out;
}

json ReadJson(const std::string& path) {
  std::ifstream f(path);
  json j;
  f >> j;
  return j;
}

struct Attacked {
  FakeExperiment exp;
  std::string jsonl;
  explicit Attacked(const std::string& stem, bool security) : exp(stem, 1, "") {
    jsonl = exp.dir + "/monitor.jsonl";
    testing::WriteFile(exp.config, Config(exp, security));
  }
  double M(const std::string& role, const std::string& id, const std::string& metric) {
    return testing::LastMonitorMetric(jsonl, role, id, metric);
  }
  void StartAll() {
    exp.StartTraining();
    exp.Start("monitor", "0", {"--jsonl=" + jsonl});
  }
  // Waits until the learner trained a few versions and both workers report an owner.
  bool WaitTraining(double timeout_s) {
    return testing::WaitUntil([&] { return M("learner", "0", "version") >= 3 && M("actor", "0", "workers") >= 2; },
                              timeout_s);
  }
  int RunRogue(const std::string& name, std::vector<std::string> args, json* report) {
    const std::string rep = exp.dir + "/" + name + ".json";
    std::vector<std::string> argv = {testing::BinaryPath("rdar_rogue"), "--config=" + exp.config, "--report=" + rep};
    argv.insert(argv.end(), args.begin(), args.end());
    testing::ChildProcess p(argv, exp.dir + "/" + name + ".log");
    const int code = p.Wait(150);
    if (code == 0) *report = ReadJson(rep);
    return code;
  }
  void ExpectAllRunning() {
    for (auto& [name, p] : exp.procs) EXPECT_TRUE(p.Running()) << name << " died\n" << exp.Logs();
  }
  // Stops the actor first so that the learner can take every trajectory it sent, then the rest.
  void StopInOrder() {
    EXPECT_EQ(exp.procs["actor/0"].Stop(SIGTERM, 30), 0) << exp.Logs();
    // The actor's list is final: wait until the learner's accepted list is as long (or 30 s).
    testing::WaitUntil([&] { return Lines(exp.dir + "/accepted.txt").size() >= Lines(exp.dir + "/sent.txt").size(); }, 30);
    const auto bad = exp.Stop();
    EXPECT_TRUE(bad.empty()) << "did not exit with 0: " << ::testing::PrintToString(bad) << "\n" << exp.Logs();
  }
  // The learner accepted exactly what the genuine actor sent, each once.
  void ExpectAcceptedEqualsSent() {
    const auto accepted = Lines(exp.dir + "/accepted.txt");
    const auto sent = Lines(exp.dir + "/sent.txt");
    EXPECT_GT(sent.size(), 4u);
    EXPECT_EQ(accepted, sent) << "accepted " << accepted.size() << " trajectories, the actor sent " << sent.size();
    EXPECT_EQ(std::set<std::string>(accepted.begin(), accepted.end()).size(), accepted.size()) << "one accepted twice";
  }
};

// Consumer process of a topic the rogue wrote ("rdar/<prefix>/trajectory" → learner/0, ...).
std::string Consumer(const std::string& topic, const std::string& prefix) {
  const std::string t = topic.substr(("rdar/" + prefix + "/").size());
  if (t == "trajectory") return "learner/0";
  if (t == "weights") return "actor/0";
  if (t == "weights_submit") return "param_server/0";
  return "sim_worker";  // sim/<id>/cmd: summed over the workers
}

TEST(Rogue, WithoutSecurityEveryBadSampleRefusedAndCountedNoneTrained) {
  Attacked a("rogue_plain", false);
  a.StartAll();
  ASSERT_TRUE(a.WaitTraining(90)) << a.exp.Logs();
  json rep;
  ASSERT_EQ(a.RunRogue("rogue", {"--flood-s=3", "--wait-s=30", "--workers=a0w0,a0w1"}, &rep), 0) << a.exp.Logs();
  EXPECT_EQ(rep["base_trajectory"], "genuine");  // the replay is a true replay
  EXPECT_EQ(rep["base_snapshot"], "genuine");
  EXPECT_EQ(rep["workers"].size(), 2u);
  EXPECT_TRUE(rep["refused_endpoints"].empty()) << rep.dump(1);
  // Expected refusals per (consumer, reason).
  std::map<std::pair<std::string, std::string>, double> want;
  for (auto& [kind, k] : rep["sent"].items()) {
    want[{Consumer(k["topic"], a.exp.ex.topic_prefix), k["reason"]}] += k["count"].get<double>();
  }
  ASSERT_GE(want.size(), 14u) << rep.dump(1);
  // Every refusal has reached the monitor (reports every 0.3 s).
  auto counted = [&](const std::pair<std::string, std::string>& key) {
    const std::string metric = "refused_" + key.second + "_total";
    if (key.first == "sim_worker") {
      double s = 0;
      for (const auto& w : a.exp.workers) s += std::max(0.0, a.M("sim_worker", w, metric));
      return s;
    }
    const auto slash = key.first.find('/');
    return a.M(key.first.substr(0, slash), key.first.substr(slash + 1), metric);
  };
  auto all_counted = [&] {
    for (const auto& [key, n] : want) {
      const double c = counted(key);
      // The learner (KEEP_ALL reader) and the param server see every sample; an actor's weights
      // reader keeps only the latest and a worker's command reader the last 8, so there samples
      // overwritten by newer ones before the process took them never reach it: at most what was
      // sent (the workers refused at least 8 of theirs, checked below).
      const bool all_arrive = key.first == "learner/0" || key.first == "param_server/0";
      if (all_arrive ? c != n : c > n) return false;
    }
    return true;
  };
  const bool ok = testing::WaitUntil(all_counted, 30);
  // The actor's weights reader keeps only the latest sample: on a fresh clone's run all four rogue
  // snapshots were replaced by genuine ones before the actor took them (refused_total absent), so
  // only "counted ≤ sent" (all_counted) holds for it; what it refuses is in the table.
  EXPECT_GE(std::max(0.0, a.M("sim_worker", "a0w0", "refused_owned_total")) +
                std::max(0.0, a.M("sim_worker", "a0w1", "refused_owned_total")), 8);
  std::string table = "consumer        reason        sent  counted\n";
  for (const auto& [key, n] : want) table += fmt::format("{:<15} {:<12} {:>6} {:>8}\n", key.first, key.second, n, counted(key));
  std::printf("%s", table.c_str());
  EXPECT_TRUE(ok) << table << rep.dump(1);
  a.ExpectAllRunning();
  // Training goes on after the attack.
  const double v = a.M("learner", "0", "version");
  EXPECT_TRUE(testing::WaitUntil([&] { return a.M("learner", "0", "version") >= v + 2; }, 30)) << a.exp.Logs();
  a.StopInOrder();
  a.ExpectAcceptedEqualsSent();
}

TEST(Rogue, WithSecurityTheRogueReadsNothingAndNothingItWritesIsReceived) {
  Attacked a("rogue_secure", true);
  const std::string tool = std::string(RDAR_SOURCE_DIR) + "/deploy/rdar";
  {
    testing::ChildProcess ks({tool, "keystore", a.exp.config}, a.exp.dir + "/keystore.log");
    ASSERT_EQ(ks.Wait(240), 0) << ks.ReadLog();
    // The rogue's own CA: same domain and prefix, another keystore (its "param_server" may publish weights there).
    testing::WriteFile(a.exp.dir + "/rogue_ca.yaml",
                       "experiment: {domain_id: " + std::to_string(a.exp.ex.domain_id) + ", topic_prefix: " +
                           a.exp.ex.topic_prefix + ", run_dir: " + a.exp.dir + ", security: {enabled: true, keystore: " +
                           a.exp.dir + "/rogue_keystore}}\ndeploy: {actors: 0, workers_per_actor: 0, evaluators: 0, learner: false}\n");
    testing::ChildProcess ks2({tool, "keystore", a.exp.dir + "/rogue_ca.yaml"}, a.exp.dir + "/keystore2.log");
    ASSERT_EQ(ks2.Wait(240), 0) << ks2.ReadLog();
  }
  a.StartAll();
  ASSERT_TRUE(a.WaitTraining(120)) << a.exp.Logs();
  const std::string p = a.exp.ex.topic_prefix;
  const std::vector<std::pair<std::string, std::vector<std::string>>> rogues = {
      {"no_certificate", {"--security=none"}},
      {"other_role", {"--enclave=" + p + "/local/sim_worker/a0w1"}},
      {"own_ca", {"--keystore=" + a.exp.dir + "/rogue_keystore", "--enclave=" + p + "/local/param_server/0"}},
  };
  for (const auto& [name, args] : rogues) {
    std::vector<std::string> argv = args;
    for (const char* x : {"--flood-s=1", "--wait-s=4", "--workers=a0w0,a0w1", "--linger-s=2"}) argv.push_back(x);
    json rep;
    ASSERT_EQ(a.RunRogue(name, argv, &rep), 0) << name;
    std::printf("%s: %s\n", name.c_str(), rep.dump().c_str());
    EXPECT_TRUE(rep["received"].empty()) << name << " read: " << rep["received"].dump();
    for (auto& [w, n] : rep["matched"].items()) EXPECT_LE(n.get<int>(), 0) << name << ": writer " << w << " matched " << n;
    EXPECT_EQ(rep["base_trajectory"], "fabricated") << name;
    if (name == "other_role") {
      // Its own permissions forbid these writers and readers: DDS Security refuses to create them.
      EXPECT_GE(rep["refused_endpoints"].size(), 6u) << rep["refused_endpoints"].dump(1);
    }
  }
  // After the rogue: training goes on (one more learner version reported), then every check.
  const double v_after_rogue = a.M("learner", "0", "version");
  EXPECT_TRUE(testing::WaitUntil([&] { return a.M("learner", "0", "version") > v_after_rogue; }, 60));
  a.ExpectAllRunning();
  // No process received a single rogue sample: nothing refused anywhere.
  for (const auto& [role, id] : std::vector<std::pair<std::string, std::string>>{
           {"learner", "0"}, {"actor", "0"}, {"param_server", "0"}, {"sim_worker", "a0w0"}, {"sim_worker", "a0w1"}}) {
    EXPECT_LE(a.M(role, id, "refused_total"), 0) << role << "/" << id;
  }
  EXPECT_GE(a.M("learner", "0", "version"), 3);
  a.StopInOrder();
  a.ExpectAcceptedEqualsSent();
}

}  // namespace
}  // namespace rdar
