// deploy/rdar start --slurm on a real, throwaway Slurm cluster: slurm_cluster.sh brings
// up munged, slurmctld and three slurmd, each in its own network namespace ("host") with its own
// address; the experiment (fake simulators) is submitted as one heterogeneous job from one command.
// The test sees the learner's updates advance and every actor and sim_worker step, SIGKILLs a
// sim_worker and sees the task wrapper restart it, stops the job through Slurm in order, checks
// that no process and no SHM segment is left, and tears the cluster down. It measures the time
// from sbatch to the learner's first update, env steps/s against the local supervisor with the
// same config on this machine (ratio, same run) and the stop time. A second job runs with DDS
// Security (keystore written by `start --slurm` before sbatch, one enclave per task, unicast
// discovery instead of the discovery server): it trains, every task runs with its enclave, a rogue
// without a certificate reads nothing while one with the monitor's certificate reads the job's
// throughput (so the first could have read), and it stops cleanly. Skips with the reason when
// Slurm, munge or network namespaces are not available.
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>

#include <gtest/gtest.h>

#include "common/core/json.h"
#include "tests/integration/fake_experiment.h"

namespace rdar {
namespace {

const std::string kCluster = std::string(RDAR_SOURCE_DIR) + "/tests/slurm/slurm_cluster.sh";
const std::string kTool = std::string(RDAR_SOURCE_DIR) + "/deploy/rdar";

struct ExecResult {
  int code = -1;
  std::string out;
};

ExecResult Exec(const std::vector<std::string>& argv, const std::string& log, std::vector<std::string> env = {}, double timeout_s = 120) {
  testing::ChildProcess p(argv, log, std::move(env));
  ExecResult r;
  r.code = p.Wait(timeout_s);
  r.out = p.ReadLog();
  return r;
}

double Now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

// Latest Throughput metrics per "role/id" in a monitor's JSON lines, with the pid of the sender.
struct Latest {
  std::map<std::string, std::map<std::string, double>> metrics;
  std::map<std::string, long> pid;
};
Latest ReadMonitor(const std::string& jsonl) {
  Latest l;
  testing::ForEachJsonLine(jsonl, [&](const Json& j) {
    if (j.value("type", "") != "throughput") return;
    const std::string who = j.value("role", "") + "/" + j.value("id", "");
    if (j.contains("pid") && j["pid"].is_number_integer()) l.pid[who] = j["pid"].get<long>();
    auto m = j.find("metrics");
    if (m == j.end() || !m->is_object()) return;
    auto& dst = l.metrics[who];
    for (auto it = m->begin(); it != m->end(); ++it)
      if (it->is_number()) dst[it.key()] = it->get<double>();
  });
  return l;
}
double Get(const Latest& l, const std::string& who, const std::string& m) {
  auto a = l.metrics.find(who);
  if (a == l.metrics.end()) return -1;
  auto b = a->second.find(m);
  return b == a->second.end() ? -1 : b->second;
}
double SumSteps(const Latest& l, const std::vector<std::string>& workers) {
  double s = 0;
  for (const auto& w : workers) s += std::max(0.0, Get(l, "sim_worker/" + w, "env_steps_total"));
  return s;
}
// env steps/s of all sim_workers over `window_s`, from the monitor's counters (a restarted worker
// would reset its total: none is restarted inside the window).
double StepsPerSecond(const std::string& jsonl, const std::vector<std::string>& workers, double window_s) {
  const double t0 = Now(), s0 = SumSteps(ReadMonitor(jsonl), workers);
  testing::WaitUntil([&] { return Now() - t0 >= window_s; }, window_s + 1);
  return (SumSteps(ReadMonitor(jsonl), workers) - s0) / (Now() - t0);
}

std::string Config(const transport::ExperimentOptions& ex, const std::string& run_dir, bool secure = false) {
  return "experiment:\n  domain_id: " + std::to_string(ex.domain_id) + "\n  topic_prefix: " + ex.topic_prefix +
         "\n  run_dir: " + run_dir + (secure ? "\n  security: {enabled: true}" : "") +
         "\nrdar:\n  unroll_length: 8\n  model: {arch: agent_features, d_model: 16, heads: 2, mlp_hidden: 16, head_hidden: 16}\n"
         "learner: {batch_size: 2, publish_every: 1, report_period_s: 0.3}\n"
         "actor: {max_workers: 2, report_period_s: 0.3}\n"
         "sim_worker: {backend: fake, report_period_s: 0.3}\nsim: {episode_steps: 20}\n"
         "evaluator: {backend: fake, episodes: 2, k: [3], report_period_s: 0.3}\n"
         "param_server: {report_period_s: 0.3}\nmonitor: {refresh_s: 5}\n"
         "deploy:\n  actors: 2\n  workers_per_actor: 2\n  evaluators: 1\n  restart_delay_s: 0.2\n  grace_s: 15\n"
         "  slurm: {actor_nodes: 2, actors_per_node: 1, learner_cpus: 2, learner_mem_mb: 1000, actor_mem_mb: 1000, "
         "stop_grace_s: 20}\n";
}

// Processes whose command line mentions `needle` (the run directory).
std::vector<std::string> ProcessesMentioning(const std::string& needle) {
  std::vector<std::string> out;
  std::error_code ec;
  for (auto& p : std::filesystem::directory_iterator("/proc", ec)) {
    std::ifstream f(p.path() / "cmdline");
    std::string cmd((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    for (auto& c : cmd) c = c ? c : ' ';
    if (cmd.find(needle) != std::string::npos && p.path().filename() != std::to_string(getpid())) {
      out.push_back(p.path().filename().string() + ": " + cmd);
    }
  }
  return out;
}

// The throwaway cluster of one test: slurm_cluster.sh up in Up(), down in Down() (checked) or,
// whatever part came up, in the destructor.
struct Cluster {
  std::string dir, tag, hub;
  bool up = false;
  double up_s = 0;
  ExecResult Up(const std::string& base, const std::string& name) {
    dir = base + "/cluster";
    tag = name + std::to_string(getpid() % 100000);
    hub = "/run/netns/" + tag + "-hub";
    const double t = Now();
    ExecResult r = Exec({"/bin/bash", kCluster, "up", dir, tag, "3"}, base + "/up.log", {}, 120);
    up = true;
    up_s = Now() - t;
    return r;
  }
  std::vector<std::string> Env() const {
    return {"SLURM_CONF=" + dir + "/slurm.conf", std::string("BUILD_DIR=") + RDAR_BINARY_DIR};
  }
  // argv run in the hub namespace (where the controller is; clients must run there).
  std::vector<std::string> InHub(std::vector<std::string> argv) const {
    argv.insert(argv.begin(), {"/usr/bin/nsenter", "--net=" + hub, "--"});
    return argv;
  }
  // Daemons stopped, namespaces gone, no process of the cluster left.
  void Down(const std::string& base) {
    ExecResult down = Exec({"/bin/bash", kCluster, "down", dir}, base + "/down.log", {}, 120);
    up = false;
    EXPECT_EQ(down.code, 0) << down.out;
    ExecResult ns = Exec({"/usr/sbin/ip", "netns", "list"}, base + "/netns.log");
    EXPECT_EQ(ns.out.find(tag + "-"), std::string::npos) << ns.out;
    EXPECT_TRUE(ProcessesMentioning(dir).empty()) << ProcessesMentioning(dir).front();
  }
  ~Cluster() {
    if (up) Exec({"/bin/bash", kCluster, "down", dir}, dir + "/down.log", {}, 120);
  }
};

// One submitted experiment job: its run directory, Slurm job id and the monitor's JSON lines.
struct Job {
  std::string run_dir, id, jsonl, submit_out;
  double submitted = 0;
  // The batch script's output and the tail of every process log (failure messages).
  std::string Log() const {
    std::string s = testing::ReadFile(run_dir + "/slurm/job-" + id + ".out");
    std::error_code ec;
    for (auto& f : std::filesystem::directory_iterator(run_dir + "/logs", ec)) {
      std::string l = testing::ReadFile(f.path().string());
      s += "\n==== " + f.path().filename().string() + "\n" + (l.size() > 1500 ? l.substr(l.size() - 1500) : l);
    }
    return s;
  }
  // Task state files (run_dir/slurm/tasks) by "role/id".
  std::map<std::string, Json> Tasks() const {
    std::map<std::string, Json> out;
    std::error_code ec;
    for (auto& f : std::filesystem::directory_iterator(run_dir + "/slurm/tasks", ec)) {
      const Json t = ParseJson(testing::ReadFile(f.path().string()));
      if (t.is_object() && t.contains("role") && t.contains("id")) out[t.value("role", "") + "/" + t.value("id", "")] = t;
    }
    return out;
  }
};

// `deploy/rdar start CFG --slurm` from the hub: the job id from its output.
::testing::AssertionResult Submit(const Cluster& c, const std::string& cfg, const std::string& run_dir, Job* job) {
  job->run_dir = run_dir;
  job->submitted = Now();
  ExecResult sub = Exec(c.InHub({kTool, "start", cfg, "--slurm"}), run_dir + "/submit.log", c.Env());
  job->submit_out = sub.out;
  std::smatch m;
  if (sub.code != 0 || !std::regex_search(sub.out, m, std::regex("submitted Slurm job (\\d+)")))
    return ::testing::AssertionFailure() << "start --slurm: exit " << sub.code << "\n" << sub.out;
  job->id = m[1];
  job->jsonl = run_dir + "/slurm/monitor-" + job->id + ".jsonl";
  return ::testing::AssertionSuccess();
}

// The job trains: the learner's first update within 120 s of the submission (its time in
// *first_update_s), then within 90 s learner version >= 4 and every actor and sim_worker stepping.
::testing::AssertionResult Trains(const Job& job, const std::vector<std::string>& actors,
                                  const std::vector<std::string>& workers, double* first_update_s) {
  if (!testing::WaitUntil([&] {
        if (Get(ReadMonitor(job.jsonl), "learner/0", "updates_total") < 1) return false;
        *first_update_s = Now() - job.submitted;
        return true;
      }, 120))
    return ::testing::AssertionFailure() << "no learner update in 120 s\n" << job.Log();
  if (!testing::WaitUntil([&] {
        auto l = ReadMonitor(job.jsonl);
        bool all = Get(l, "learner/0", "version") >= 4;
        for (const auto& a : actors) all = all && Get(l, "actor/" + a, "env_steps_total") > 0;
        for (const auto& w : workers) all = all && Get(l, "sim_worker/" + w, "env_steps_total") > 0;
        return all;
      }, 90))
    return ::testing::AssertionFailure() << "learner version < 4 or an actor / sim_worker not stepping\n" << job.Log();
  return ::testing::AssertionSuccess();
}

// Stop through Slurm (scancel -s TERM --batch; the script stops the steps in order): every task
// stopped cleanly, in the local supervisor's order, the job gone, no process of the run and no SHM
// segment left. Returns the stop time, s.
double StopCleanly(const Cluster& c, const Job& job, const std::vector<std::string>& shm_before, bool discovery_server) {
  const double t_stop = Now();
  ExecResult stop = Exec(c.InHub({kTool, "stop", "--run-dir", job.run_dir}), job.run_dir + "/stop.log", c.Env(), 300);
  const double stop_s = Now() - t_stop;
  EXPECT_EQ(stop.code, 0) << stop.out << job.Log();
  EXPECT_NE(stop.out.find("rdar: stopped cleanly"), std::string::npos) << stop.out << job.Log();
  const std::string out = testing::ReadFile(job.run_dir + "/slurm/job-" + job.id + ".out");
  const auto pos = [&](const std::string& role) { return out.find("rdar-slurm: " + role + " stopped"); };
  EXPECT_LT(pos("evaluator"), pos("actor")) << out;
  EXPECT_LT(pos("actor"), pos("sim_worker")) << out;
  EXPECT_LT(pos("sim_worker"), pos("learner")) << out;
  EXPECT_LT(pos("learner"), pos("param_server")) << out;
  EXPECT_EQ(pos("discovery_server") != std::string::npos, discovery_server) << out;
  ExecResult q = Exec(c.InHub({"/usr/bin/squeue", "-h", "-j", job.id}), job.run_dir + "/squeue.log", c.Env());
  EXPECT_EQ(q.out.find("rdar"), std::string::npos) << q.out;
  EXPECT_TRUE(ProcessesMentioning(job.run_dir).empty()) << ProcessesMentioning(job.run_dir).front();
  EXPECT_TRUE(testing::LeakedShmFiles(shm_before).empty()) << testing::LeakedShmFiles(shm_before).front();
  return stop_s;
}

// The job script from the config (no cluster needed): resources, groups and steps as configured,
// and bad deploy.slurm keys refused with a message naming them.
TEST(Slurm, ScriptFollowsTheConfigAndBadKeysAreRefused) {
  const auto ex = testing::LoopbackExperiment("slurm_script");
  const std::string cfg = ex.run_dir + "/gpu.yaml";
  testing::WriteFile(cfg, "experiment: {domain_id: 17, topic_prefix: town, run_dir: " + ex.run_dir +
                              "}\ndeploy:\n  workers_per_actor: 3\n  evaluators: 2\n"
                              "  slurm: {actor_nodes: 4, actors_per_node: 2, learner_cpus: 16, learner_mem_mb: 32000, "
                              "learner_gpus: 1, cpus_per_task: 2, actor_mem_mb: 8000, partition: gpu, time_limit_min: 90}\n");
  ExecResult r = Exec({kTool, "start", cfg, "--slurm", "--dry-run"}, ex.run_dir + "/dry.log");
  ASSERT_EQ(r.code, 0) << r.out;
  const std::string script = testing::ReadFile(ex.run_dir + "/slurm/job.sbatch");
  for (const char* want : {"#SBATCH --cpus-per-task=16\n#SBATCH --mem=32000M\n#SBATCH --gres=gpu:1\n#SBATCH hetjob\n",
                           "#SBATCH --nodes=4\n#SBATCH --ntasks-per-node=8\n#SBATCH --cpus-per-task=2\n#SBATCH --mem=8000M\n",
                           "#SBATCH --partition=gpu\n#SBATCH --time=90\n", "#SBATCH --signal=B:TERM@120\n",
                           "step learner 0 -N1 -n1 -c16 --gres=gpu:1\n", "step sim_worker 1 -N4 -n24 --ntasks-per-node=6 -c2\n",
                           "step actor 1 -N4 -n8 --ntasks-per-node=2 -c2\n", "step evaluator 0 -N1 -n2\n",
                           "step discovery_server 0 -N1 -n1\n", "export RDAR_EXPERIMENT_DISCOVERY_SERVER=$ADDR:11811\n",
                           "RDAR_EXPERIMENT_DOMAIN_ID=$(( (17 + SLURM_JOB_ID) % 233 ))", "RDAR_EXPERIMENT_TOPIC_PREFIX=town-j$SLURM_JOB_ID",
                           "for role in evaluator actor sim_worker learner param_server monitor discovery_server"}) {
    EXPECT_NE(script.find(want), std::string::npos) << want << "\n" << script;
  }
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"slurm: {actor_nodes: 0}", "deploy.slurm.actor_nodes"},
      {"slurm: {learner_mem_mb: 1.5}", "deploy.slurm.learner_mem_mb"},
      {"slurm: {actor_hosts: 2}", "deploy.slurm.actor_hosts"},
      {"slurm: {monitor: 1}", "deploy.slurm.monitor"}};
  for (const auto& [yaml, key] : bad) {
    testing::WriteFile(cfg, "experiment: {run_dir: " + ex.run_dir + "}\ndeploy:\n  " + yaml + "\n");
    r = Exec({kTool, "start", cfg, "--slurm", "--dry-run"}, ex.run_dir + "/bad.log");
    EXPECT_EQ(r.code, 2) << yaml;
    EXPECT_NE(r.out.find(key), std::string::npos) << r.out;
  }

  // With security: the keystore is written before the script (one enclave per task, host component
  // "slurm"; documents covering every job's domain id and topic prefix; the CA key in no enclave),
  // and the script discovers by unicast instead of starting a discovery server.
  testing::WriteFile(cfg, "experiment: {domain_id: 17, topic_prefix: town, run_dir: " + ex.run_dir +
                              ", security: {enabled: true}}\ndeploy:\n  workers_per_actor: 2\n  evaluators: 1\n"
                              "  slurm: {actor_nodes: 2, actors_per_node: 1}\n");
  r = Exec({kTool, "start", cfg, "--slurm", "--dry-run"}, ex.run_dir + "/dry_secure.log");
  ASSERT_EQ(r.code, 0) << r.out;
  const std::string secure = testing::ReadFile(ex.run_dir + "/slurm/job.sbatch");
  for (const char* want : {"export RDAR_SLURM_ENCLAVES=town/slurm\n", "export RDAR_EXPERIMENT_INITIAL_PEERS=$ADDR,127.0.0.1\n",
                           "export RDAR_EXPERIMENT_INITIAL_PEERS_IDS=12\n", "step actor 1 -N2 -n2 --ntasks-per-node=1 -c1\n"}) {
    EXPECT_NE(secure.find(want), std::string::npos) << want << "\n" << secure;
  }
  EXPECT_EQ(secure.find("step discovery_server"), std::string::npos) << secure;
  EXPECT_EQ(secure.find("RDAR_EXPERIMENT_DISCOVERY_SERVER="), std::string::npos) << secure;
  const std::string ks = ex.run_dir + "/keystore";
  const std::string enclaves = ks + "/enclaves/town/slurm/";
  for (const char* who : {"param_server/0", "learner/0", "actor/0", "actor/1", "sim_worker/a0w0", "sim_worker/a0w1",
                          "sim_worker/a1w0", "sim_worker/a1w1", "evaluator/0", "monitor/0"}) {
    for (const char* f : {"cert.pem", "key.pem", "governance.p7s", "permissions.p7s"})
      EXPECT_TRUE(std::filesystem::exists(enclaves + who + "/" + f)) << who << "/" << f;
  }
  EXPECT_FALSE(std::filesystem::exists(enclaves + "discovery_server")) << "an enclave for the unused discovery server";
  // What one element of a permissions document lists (its <publish> or <subscribe> block).
  const auto block = [](const std::string& xml, const std::string& tag) {
    const auto a = xml.find("<" + tag + ">"), b = xml.find("</" + tag + ">");
    return a == std::string::npos || b == std::string::npos ? std::string() : xml.substr(a, b - a);
  };
  const std::string actor1 = testing::ReadFile(enclaves + "actor/1/permissions.xml");
  EXPECT_NE(block(actor1, "publish").find("<topic>rdar/town-j[0-9]*/sim/a1w*/cmd</topic>"), std::string::npos) << actor1;
  EXPECT_EQ(actor1.find("a0w"), std::string::npos) << "actor 1 may touch actor 0's workers:\n" << actor1;
  EXPECT_NE(actor1.find("<id_range><min>0</min><max>232</max></id_range>"), std::string::npos) << actor1;
  const std::string learner = testing::ReadFile(enclaves + "learner/0/permissions.xml");
  EXPECT_NE(block(learner, "publish").find("<topic>rdar/town-j[0-9]*/weights_submit</topic>"), std::string::npos) << learner;
  EXPECT_EQ(block(learner, "publish").find("/weights</topic>"), std::string::npos) << learner;
  EXPECT_EQ(block(learner, "publish").find("trajectory"), std::string::npos) << learner;
  const std::string ps = testing::ReadFile(enclaves + "param_server/0/permissions.xml");
  EXPECT_NE(block(ps, "publish").find("<topic>rdar/town-j[0-9]*/weights</topic>"), std::string::npos) << ps;
  EXPECT_EQ(block(testing::ReadFile(enclaves + "sim_worker/a1w0/permissions.xml"), "publish").find("trajectory"),
            std::string::npos);
  const std::string gov = testing::ReadFile(ks + "/enclaves/governance.xml");
  EXPECT_NE(gov.find("<id_range><min>0</min><max>232</max></id_range>"), std::string::npos) << gov;
  EXPECT_NE(gov.find("<allow_unauthenticated_participants>false</allow_unauthenticated_participants>"), std::string::npos) << gov;
  // The CA's private key is in private/ only.
  std::string ca_key = testing::ReadFile(ks + "/private/ca.key.pem");
  ASSERT_GT(ca_key.size(), 100u);
  ca_key = ca_key.substr(ca_key.find('\n') + 1, 64);  // a piece of the key material
  for (auto& f : std::filesystem::recursive_directory_iterator(ks + "/enclaves")) {
    if (f.is_regular_file()) {
      EXPECT_EQ(testing::ReadFile(f.path().string()).find(ca_key), std::string::npos) << f.path();
    }
  }
}

TEST(Slurm, HeterogeneousJobOnThreeNamespaceHosts) {
  const std::string base = testing::MakeTempDir("slurm");
  ExecResult check = Exec({"/bin/bash", kCluster, "check"}, base + "/check.log", {}, 30);
  if (check.code != 0) GTEST_SKIP() << "no throwaway Slurm cluster here: " << check.out;

  // Baseline: the local supervisor with the same config, on this machine, in this run.
  const auto local_ex = testing::LoopbackExperiment("slurm_local");
  const std::string local_cfg = local_ex.run_dir + "/local.yaml";
  testing::WriteFile(local_cfg, Config(local_ex, local_ex.run_dir));
  const std::vector<std::string> workers = {"a0w0", "a0w1", "a1w0", "a1w1"};
  double local_rate = 0;
  {
    const std::string jsonl = local_ex.run_dir + "/monitor.jsonl";
    ExecResult st = Exec({kTool, "start", local_cfg}, local_ex.run_dir + "/start.log", {std::string("BUILD_DIR=") + RDAR_BINARY_DIR});
    ASSERT_EQ(st.code, 0) << st.out;
    testing::ChildProcess mon({testing::BinaryPath("monitor"), "--config=" + local_cfg, "--jsonl=" + jsonl},
                              local_ex.run_dir + "/monitor.log");
    const bool learning = testing::WaitUntil([&] {
      auto l = ReadMonitor(jsonl);
      return Get(l, "learner/0", "updates_total") >= 2 && Get(l, "actor/1", "env_steps_total") > 0;
    }, 90);
    if (learning) local_rate = StepsPerSecond(jsonl, workers, 12);
    ExecResult stop = Exec({kTool, "stop", "--run-dir", local_ex.run_dir}, local_ex.run_dir + "/stop.log");
    EXPECT_EQ(stop.code, 0) << stop.out;
    mon.Stop(SIGTERM, 10);
    ASSERT_TRUE(learning) << "the local supervisor's experiment did not learn";
  }

  Cluster c;
  ExecResult up = c.Up(base, "rs");
  ASSERT_EQ(up.code, 0) << up.out;

  const auto ex = testing::LoopbackExperiment("slurm_job");
  const std::string run_dir = ex.run_dir, cfg = run_dir + "/slurm.yaml";
  testing::WriteFile(cfg, Config(ex, run_dir));
  const auto shm_before = testing::ShmFiles();

  // One command submits the whole experiment; the learner's version advances and every actor and
  // sim_worker steps.
  Job job;
  ASSERT_TRUE(Submit(c, cfg, run_dir, &job));
  double first_update_s = -1;
  ASSERT_TRUE(Trains(job, {"0", "1"}, workers, &first_update_s));
  // The job has its own domain id and topic prefix (the job's monitor, which hears everyone, uses
  // them too), and roles ran where the groups say.
  const int job_domain = (ex.domain_id + std::stoi(job.id)) % 233;
  EXPECT_NE(testing::ReadFile(run_dir + "/slurm/job-" + job.id + ".out")
                .find("domain " + std::to_string(job_domain) + " prefix " + ex.topic_prefix + "-j" + job.id + " discovery 10.199.0.1:"),
            std::string::npos)
      << testing::ReadFile(run_dir + "/slurm/job-" + job.id + ".out");
  std::map<std::string, std::string> node;
  for (const auto& [who, t] : job.Tasks()) node[who] = t.value("node", "");
  EXPECT_EQ(node["learner/0"], "n1");
  EXPECT_EQ(node["param_server/0"], "n1");
  EXPECT_EQ(node["discovery_server/0"], "n1");
  EXPECT_EQ(node["actor/0"], "n2");
  EXPECT_EQ(node["actor/1"], "n3");
  EXPECT_EQ(node["sim_worker/a0w1"], "n2");
  EXPECT_EQ(node["sim_worker/a1w0"], "n3");
  const double slurm_rate = StepsPerSecond(job.jsonl, workers, 12);

  // status through Slurm.
  ExecResult status = Exec(c.InHub({kTool, "status", "--run-dir", run_dir}), run_dir + "/status.log", c.Env());
  EXPECT_EQ(status.code, 0) << status.out;
  EXPECT_NE(status.out.find("Slurm job " + job.id + ": RUNNING"), std::string::npos) << status.out;
  EXPECT_TRUE(std::regex_search(status.out, std::regex(R"(sim_worker/a1w0\s+n3\s+\d+\s+up)"))) << status.out;

  // SIGKILL a sim_worker on actor host n3: its task wrapper restarts it and it steps again.
  const std::string task = run_dir + "/slurm/tasks/sim_worker-a1w0.json";
  const std::string task_json = testing::ReadFile(task);
  const Json task_state = ParseJson(task_json);
  ASSERT_TRUE(task_state.is_object() && task_state.contains("pid") && task_state["pid"].is_number_integer()) << task_json;
  const long old_pid = task_state["pid"].get<long>();
  ASSERT_EQ(kill(static_cast<pid_t>(old_pid), SIGKILL), 0);
  EXPECT_TRUE(testing::WaitUntil([&] {
    auto l = ReadMonitor(job.jsonl);
    return l.pid.count("sim_worker/a1w0") && l.pid["sim_worker/a1w0"] != old_pid && Get(l, "sim_worker/a1w0", "env_steps_total") > 0;
  }, 60)) << testing::ReadFile(task) << job.Log();
  const Json restarted = ParseJson(testing::ReadFile(task));
  EXPECT_TRUE(restarted.is_object() && restarted.value("restarts", -1) == 1) << testing::ReadFile(task);

  const double stop_s = StopCleanly(c, job, shm_before, true);
  std::printf("slurm: cluster up (munged, slurmctld, 3 slurmd in namespaces) %.1f s\n", c.up_s);
  std::printf("slurm: sbatch -> learner's first update %.1f s\n", first_update_s);
  std::printf("slurm: env steps/s %.0f (Slurm, 3 namespace hosts) vs %.0f (local supervisor): ratio %.2f\n", slurm_rate,
              local_rate, local_rate > 0 ? slurm_rate / local_rate : 0.0);
  std::printf("slurm: ordered stop through scancel %.1f s\n", stop_s);
  EXPECT_GT(slurm_rate, 0);
  c.Down(base);
}

// The environment a participant of job `job` needs in the hub namespace (rdar_rogue reads it like
// the services): the job's domain id and topic prefix, UDP off loopback, unicast discovery to n1.
std::vector<std::string> JobParticipantEnv(const Cluster& c, const transport::ExperimentOptions& ex, const Job& job) {
  auto env = c.Env();
  for (std::string v : {"RDAR_EXPERIMENT_DOMAIN_ID=" + std::to_string((ex.domain_id + std::stoi(job.id)) % 233),
                        "RDAR_EXPERIMENT_TOPIC_PREFIX=" + ex.topic_prefix + "-j" + job.id, std::string("RDAR_EXPERIMENT_NETWORK=any"),
                        std::string("RDAR_EXPERIMENT_INITIAL_PEERS=10.199.0.1")})
    env.push_back(v);
  return env;
}

// The same experiment with experiment.security.enabled: start --slurm writes the keystore (one
// enclave per task, host component "slurm") before sbatch; the job uses unicast discovery (Fast DDS
// 2.9's discovery server does not work with secure participants), trains, every process runs with
// its own enclave, a participant without a certificate reads nothing of it (one with the monitor's
// certificate, on the same path, does), and it stops cleanly with nothing left.
TEST(Slurm, SecureHeterogeneousJobOnThreeNamespaceHosts) {
  const std::string base = testing::MakeTempDir("slurm_secure");
  ExecResult check = Exec({"/bin/bash", kCluster, "check"}, base + "/check.log", {}, 30);
  if (check.code != 0) GTEST_SKIP() << "no throwaway Slurm cluster here: " << check.out;
  Cluster c;
  ExecResult up = c.Up(base, "rz");
  ASSERT_EQ(up.code, 0) << up.out;
  const auto ex = testing::LoopbackExperiment("slurm_sec");
  const std::string run_dir = ex.run_dir, cfg = run_dir + "/secure.yaml";
  testing::WriteFile(cfg, Config(ex, run_dir, true));
  const auto shm_before = testing::ShmFiles();
  const std::vector<std::string> workers = {"a0w0", "a0w1", "a1w0", "a1w1"};

  Job job;
  ASSERT_TRUE(Submit(c, cfg, run_dir, &job));
  EXPECT_NE(job.submit_out.find("security on: keystore " + run_dir + "/keystore with 10 enclaves"), std::string::npos)
      << job.submit_out;
  double first_update_s = -1;
  ASSERT_TRUE(Trains(job, {"0", "1"}, workers, &first_update_s));
  EXPECT_NE(testing::ReadFile(run_dir + "/slurm/job-" + job.id + ".out").find("discovery peers 10.199.0.1,127.0.0.1"),
            std::string::npos)
      << testing::ReadFile(run_dir + "/slurm/job-" + job.id + ".out");
  // Every process runs with its own enclave (its environment), no discovery server task.
  const auto tasks = job.Tasks();
  EXPECT_EQ(tasks.count("discovery_server/0"), 0u);
  for (const std::string who : {"param_server/0", "learner/0", "actor/0", "actor/1", "sim_worker/a0w0", "sim_worker/a0w1",
                                "sim_worker/a1w0", "sim_worker/a1w1", "evaluator/0", "monitor/0"}) {
    auto t = tasks.find(who);
    ASSERT_TRUE(t != tasks.end() && t->second.contains("pid") && t->second["pid"].is_number_integer()) << who;
    std::string environ = "\n" + testing::ReadFile("/proc/" + std::to_string(t->second["pid"].get<long>()) + "/environ");
    for (auto& ch : environ) ch = ch ? ch : '\n';
    EXPECT_NE(environ.find("\nRDAR_EXPERIMENT_SECURITY_ENCLAVE=" + ex.topic_prefix + "/slurm/" + who + "\n"), std::string::npos)
        << who;
  }

  // A rogue in the hub namespace without a certificate reads nothing and nothing it writes
  // matches; the same rogue with the monitor's genuine certificate reads the job's throughput.
  const auto penv = JobParticipantEnv(c, ex, job);
  auto rogue = [&](const std::string& name, std::vector<std::string> args) {
    const std::string rep = run_dir + "/" + name + ".json";
    std::vector<std::string> argv = {testing::BinaryPath("rdar_rogue"), "--config=" + cfg, "--report=" + rep, "--wait-s=5",
                                     "--flood-s=1", "--linger-s=2", "--huge-mb=0", "--workers=a0w0,a1w0"};
    argv.insert(argv.end(), args.begin(), args.end());
    ExecResult r = Exec(c.InHub(argv), run_dir + "/" + name + ".log", penv, 150);
    EXPECT_EQ(r.code, 0) << name << ": " << r.out;
    const Json j = ParseJson(testing::ReadFile(rep));
    std::printf("%s: %s\n", name.c_str(), j.dump().c_str());
    return j;
  };
  const Json none = rogue("no_certificate", {"--security=none"});
  ASSERT_TRUE(none.is_object() && none.contains("received")) << none.dump();
  EXPECT_TRUE(none["received"].empty()) << "read without a certificate: " << none["received"].dump();
  for (auto& [w, n] : none["matched"].items()) EXPECT_LE(n.get<int>(), 0) << "writer " << w << " matched " << n;
  const Json monitor = rogue("monitor_certificate", {"--enclave=" + ex.topic_prefix + "/slurm/monitor/0"});
  const std::string throughput = "rdar/" + ex.topic_prefix + "-j" + job.id + "/throughput";
  ASSERT_TRUE(monitor.is_object() && monitor.contains("received")) << monitor.dump();
  EXPECT_GT(monitor["received"].value(throughput, 0), 0) << "the monitor's certificate read no " << throughput << ": "
                                                         << monitor.dump();
  // Nothing the certificate-less rogue wrote reached a process: nothing refused anywhere.
  auto l = ReadMonitor(job.jsonl);
  for (const std::string who : {"learner/0", "param_server/0", "actor/0", "sim_worker/a0w0", "sim_worker/a1w0"})
    EXPECT_LE(Get(l, who, "refused_total"), 0) << who;

  const double stop_s = StopCleanly(c, job, shm_before, false);
  std::printf("slurm secure: sbatch -> learner's first update %.1f s; ordered stop %.1f s\n", first_update_s, stop_s);
  c.Down(base);
}

}  // namespace
}  // namespace rdar
