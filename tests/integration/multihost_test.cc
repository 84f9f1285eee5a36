// Multi-host: the same experiment with actors on two "machines" — network namespaces
// made by the test, joined by a bridge inside a third namespace that runs the parameter server,
// learner, monitor and a Fast DDS discovery server. Every address lives only inside namespaces
// the test created; they are deleted at the end. Skipped with a message where namespaces cannot
// be created (no CAP_NET_ADMIN).
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstdlib>
#include <fstream>
#include <map>
#include <thread>

#include <gtest/gtest.h>

#include "common/testing/testing.h"

namespace rdar {
namespace {

using testing::BinaryPath;
using testing::ChildProcess;

int Sh(const std::string& cmd) { return std::system((cmd + " >/dev/null 2>&1").c_str()); }

class Namespaces {
 public:
  Namespaces() {
    const int tag = static_cast<int>(getpid() % 200) + 20;
    base_ = "rdar" + std::to_string(getpid());
    subnet_ = "10.231." + std::to_string(tag);
    for (const char* s : {"s", "a", "b"}) {
      if (Sh("ip netns add " + base_ + s) != 0) return;
      made_.push_back(base_ + s);
      Sh("ip netns exec " + base_ + s + " ip link set lo up");
    }
    const std::string S = ns("s");
    ok_ = Sh("ip netns exec " + S + " ip link add br0 type bridge") == 0 &&
          Sh("ip netns exec " + S + " ip addr add " + subnet_ + ".1/24 dev br0") == 0 &&
          Sh("ip netns exec " + S + " ip link set br0 up") == 0;
    int host = 2;
    for (const char* h : {"a", "b"}) {
      const std::string v = base_.substr(4) + h, peer = v + "p";
      ok_ = ok_ && Sh("ip link add " + v + " type veth peer name " + peer) == 0 &&
            Sh("ip link set " + v + " netns " + ns(h)) == 0 && Sh("ip link set " + peer + " netns " + S) == 0 &&
            Sh("ip netns exec " + S + " ip link set " + peer + " master br0 up") == 0 &&
            Sh("ip netns exec " + ns(h) + " ip addr add " + subnet_ + "." + std::to_string(host++) + "/24 dev " + v) == 0 &&
            Sh("ip netns exec " + ns(h) + " ip link set " + v + " up") == 0;
    }
  }
  ~Namespaces() {
    for (const auto& n : made_) Sh("ip netns del " + n);
  }
  bool ok() const { return ok_; }
  std::string ns(const std::string& h) const { return base_ + h; }
  std::string server_ip() const { return subnet_ + ".1"; }
  // `argv` run inside namespace `h` (ip netns exec).
  std::vector<std::string> In(const std::string& h, const std::vector<std::string>& argv) const {
    std::vector<std::string> a = {"/usr/sbin/ip", "netns", "exec", ns(h)};
    a.insert(a.end(), argv.begin(), argv.end());
    return a;
  }

 private:
  std::string base_, subnet_;
  std::vector<std::string> made_;
  bool ok_ = false;
};

// The `experiment:` section both tests share: its own domain and topics, UDP on every interface
// and the discovery server at `ds` (ip:port).
std::string NetworkExperiment(int domain, const std::string& prefix, const std::string& dir, const std::string& ds) {
  return "experiment:\n  domain_id: " + std::to_string(domain) + "\n  topic_prefix: " + prefix + "\n  run_dir: " + dir +
         "\n  network: any\n  discovery_server: \"" + ds + "\"\n";
}

double LastMetric(const std::string& jsonl, const std::string& role, const std::string& id, const std::string& m) {
  return testing::LastMonitorMetric(jsonl, role, id, m);
}

TEST(MultiHost, ActorsInTwoNamespacesWithDiscoveryServer) {
  if (geteuid() != 0) GTEST_SKIP() << "network namespaces need root (CAP_NET_ADMIN); skipped";
  Namespaces net;
  if (!net.ok()) GTEST_SKIP() << "cannot create network namespaces with veth/bridge here (ip netns add failed); skipped";
  const std::string dir = testing::MakeTempDir("multihost");
  const std::string config = dir + "/mh.yaml", jsonl = dir + "/monitor.jsonl";
  const std::string ds = net.server_ip() + ":11811";
  testing::WriteFile(config, NetworkExperiment(7, "mh", dir, ds) + R"(rdar:
  unroll_length: 8
  sampling: {k_min: 1, k_max: 4}
  model: {arch: agent_features, d_model: 16, heads: 2, mlp_hidden: 16, head_hidden: 16}
learner: {batch_size: 2, learning_rate: 1.0e-3, publish_every: 1, report_period_s: 0.3}
actor: {max_workers: 1, report_period_s: 0.3}
sim_worker: {report_period_s: 0.3}
sim: {backend: fake, episode_steps: 20}
)");
  auto in = [&](const std::string& h, const std::vector<std::string>& argv) { return net.In(h, argv); };
  auto svc = [&](const std::string& h, const std::string& role, const std::string& id) {
    return ChildProcess(in(h, {BinaryPath(role), "--config=" + config, "--id=" + id, "--log-level=info"}),
                        dir + "/" + role + "-" + id + ".log");
  };
  std::map<std::string, ChildProcess> p;
  p.emplace("ds", ChildProcess(in("s", {"/usr/bin/fast-discovery-server", "-i", "0", "-l", net.server_ip(), "-p", "11811"}),
                               dir + "/ds.log"));
  // Clients that start before the server listens retry slowly: wait until its UDP port is bound
  // (in the server namespace: `ip netns exec` execs the server in the same process).
  ASSERT_TRUE(testing::WaitFor([&] { return testing::UdpPortBound(p.at("ds").pid(), 11811); }, 20, 0.02))
      << p.at("ds").ReadLog();
  p.emplace("mon", ChildProcess(in("s", {BinaryPath("monitor"), "--config=" + config, "--jsonl=" + jsonl}), dir + "/mon.log"));
  p.emplace("ps", svc("s", "param_server", "0"));
  p.emplace("learner", svc("s", "learner", "0"));
  p.emplace("wa", svc("a", "sim_worker", "a0w0"));
  p.emplace("wb", svc("b", "sim_worker", "a1w0"));
  p.emplace("aa", svc("a", "actor", "0"));
  p.emplace("ab", svc("b", "actor", "1"));
  bool ok = false;
  for (int i = 0; i < 600 && !ok; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    ok = LastMetric(jsonl, "learner", "0", "version") >= 4 && LastMetric(jsonl, "actor", "0", "version") >= 2 &&
         LastMetric(jsonl, "actor", "1", "version") >= 2 && LastMetric(jsonl, "actor", "0", "env_steps_total") > 0 &&
         LastMetric(jsonl, "actor", "1", "env_steps_total") > 0;
  }
  std::string logs;
  for (auto& [n, c] : p) logs += "==== " + n + "\n" + c.ReadLog().substr(0, 3000) + "\n";
  EXPECT_TRUE(ok) << logs;
  for (const char* n : {"aa", "ab", "wa", "wb", "learner", "ps", "mon"}) EXPECT_EQ(p.at(n).Stop(SIGTERM, 30), 0) << n << "\n" << logs;
}

// The same through the deploy tool: `deploy/rdar start --hosts` run inside the server namespace
// starts the discovery server, the parameter server and the learner there, and one actor with one
// sim_worker on each "host" through its exec prefix; `stop` ends everything on every host.
TEST(MultiHost, DeployToolStartsActorsOnOtherHosts) {
  if (geteuid() != 0) GTEST_SKIP() << "network namespaces need root (CAP_NET_ADMIN); skipped";
  Namespaces net;
  if (!net.ok()) GTEST_SKIP() << "cannot create network namespaces with veth/bridge here (ip netns add failed); skipped";
  const std::string dir = testing::MakeTempDir("multihost_deploy");
  const std::string config = dir + "/mh.yaml", hosts = dir + "/hosts.yaml", jsonl = dir + "/monitor.jsonl";
  const std::string ds = net.server_ip() + ":11811";
  testing::WriteFile(config, NetworkExperiment(8, "mhd", dir, ds) + R"(rdar:
  unroll_length: 8
  model: {arch: agent_features, d_model: 16, heads: 2, mlp_hidden: 16, head_hidden: 16}
learner: {batch_size: 2, publish_every: 1, report_period_s: 0.3}
actor: {max_workers: 1, report_period_s: 0.3}
sim_worker: {report_period_s: 0.3}
sim: {backend: fake}
deploy: {actors: 0, evaluators: 0, discovery_server: ")" + ds + R"(", grace_s: 15}
)");
  testing::WriteFile(hosts, "hosts:\n  - {name: a, exec: [/usr/sbin/ip, netns, exec, " + net.ns("a") +
                                "], actors: 1, workers_per_actor: 1}\n  - {name: b, exec: [/usr/sbin/ip, netns, exec, " +
                                net.ns("b") + "], actors: 1, workers_per_actor: 1}\n");
  const std::string tool = std::string(RDAR_SOURCE_DIR) + "/deploy/rdar";
  const std::vector<std::string> env = {std::string("BUILD_DIR=") + RDAR_BINARY_DIR};
  auto in_s = [&](const std::vector<std::string>& argv) { return net.In("s", argv); };
  ChildProcess start(in_s({tool, "start", config, "--hosts", hosts}), dir + "/start.log", env);
  ASSERT_EQ(start.Wait(60), 0) << start.ReadLog();
  EXPECT_NE(start.ReadLog().find("1 discovery_server"), std::string::npos) << start.ReadLog();
  ChildProcess mon(in_s({BinaryPath("monitor"), "--config=" + config, "--jsonl=" + jsonl}), dir + "/mon.log");
  bool ok = false;
  for (int i = 0; i < 600 && !ok; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    ok = LastMetric(jsonl, "learner", "0", "version") >= 4 && LastMetric(jsonl, "actor", "0", "env_steps_total") > 0 &&
         LastMetric(jsonl, "actor", "1", "env_steps_total") > 0;
  }
  ChildProcess stop(in_s({tool, "stop", "--run-dir", dir}), dir + "/stop.log", env);
  EXPECT_EQ(stop.Wait(90), 0) << stop.ReadLog();
  EXPECT_NE(stop.ReadLog().find("rdar: stopped"), std::string::npos) << stop.ReadLog();
  EXPECT_EQ(mon.Stop(SIGTERM, 20), 0);
  EXPECT_TRUE(ok) << testing::ReadFile(dir + "/logs/actor-0.log") << testing::ReadFile(dir + "/logs/learner-0.log")
                  << testing::ReadFile(dir + "/supervisor.log");
}

}  // namespace
}  // namespace rdar
