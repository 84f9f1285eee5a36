// deploy/rdar start --slurm on a real, throwaway Slurm cluster: slurm_cluster.sh brings
// up munged, slurmctld and three slurmd, each in its own network namespace ("host") with its own
// address; the experiment (fake simulators) is submitted as one heterogeneous job from one command.
// The test sees the learner's updates advance and every actor and sim_worker step, SIGKILLs a
// sim_worker and sees the task wrapper restart it, stops the job through Slurm in order, checks
// that no process and no SHM segment is left, and tears the cluster down. It measures the time
// from sbatch to the learner's first update, env steps/s against the local supervisor with the
// same config on this machine (ratio, same run) and the stop time. Skips with the reason when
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
  std::ifstream f(jsonl);
  std::string line;
  while (std::getline(f, line)) {
    const Json j = ParseJson(line);  // a line being written is not JSON yet: skipped
    if (j.is_discarded() || !j.is_object() || j.value("type", "") != "throughput") continue;
    const std::string who = j.value("role", "") + "/" + j.value("id", "");
    if (j.contains("pid") && j["pid"].is_number_integer()) l.pid[who] = j["pid"].get<long>();
    auto m = j.find("metrics");
    if (m == j.end() || !m->is_object()) continue;
    auto& dst = l.metrics[who];
    for (auto it = m->begin(); it != m->end(); ++it)
      if (it->is_number()) dst[it.key()] = it->get<double>();
  }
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

std::string Config(const transport::ExperimentOptions& ex, const std::string& run_dir) {
  return "experiment:\n  domain_id: " + std::to_string(ex.domain_id) + "\n  topic_prefix: " + ex.topic_prefix +
         "\n  run_dir: " + run_dir +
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

struct Cluster {
  std::string dir, tag, hub;
  bool up = false;
  ~Cluster() {
    if (up) Exec({"/bin/bash", kCluster, "down", dir}, dir + "/down.log", {}, 120);
  }
};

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
  c.dir = base + "/cluster";
  c.tag = "rs" + std::to_string(getpid() % 100000);
  c.hub = "/run/netns/" + c.tag + "-hub";
  const double t_up = Now();
  ExecResult up = Exec({"/bin/bash", kCluster, "up", c.dir, c.tag, "3"}, base + "/up.log", {}, 120);
  c.up = true;  // tear down whatever part came up
  ASSERT_EQ(up.code, 0) << up.out;
  const double cluster_up_s = Now() - t_up;
  const std::vector<std::string> env = {"SLURM_CONF=" + c.dir + "/slurm.conf", std::string("BUILD_DIR=") + RDAR_BINARY_DIR};
  auto in_hub = [&](std::vector<std::string> argv) {
    argv.insert(argv.begin(), {"/usr/bin/nsenter", "--net=" + c.hub, "--"});
    return argv;
  };

  const auto ex = testing::LoopbackExperiment("slurm_job");
  const std::string run_dir = ex.run_dir, cfg = run_dir + "/slurm.yaml";
  testing::WriteFile(cfg, Config(ex, run_dir));
  const auto shm_before = testing::ShmFiles();

  // One command submits the whole experiment.
  const double t_submit = Now();
  ExecResult sub = Exec(in_hub({kTool, "start", cfg, "--slurm"}), run_dir + "/submit.log", env);
  ASSERT_EQ(sub.code, 0) << sub.out;
  std::smatch m;
  ASSERT_TRUE(std::regex_search(sub.out, m, std::regex("submitted Slurm job (\\d+)"))) << sub.out;
  const std::string job = m[1];
  const std::string jsonl = run_dir + "/slurm/monitor-" + job + ".jsonl";
  auto job_log = [&] {
    std::string s = testing::ReadFile(run_dir + "/slurm/job-" + job + ".out");
    std::error_code ec;
    for (auto& f : std::filesystem::directory_iterator(run_dir + "/logs", ec)) {
      std::string l = testing::ReadFile(f.path().string());
      s += "\n==== " + f.path().filename().string() + "\n" + (l.size() > 1500 ? l.substr(l.size() - 1500) : l);
    }
    return s;
  };
  double first_update_s = -1;
  ASSERT_TRUE(testing::WaitUntil([&] {
    if (Get(ReadMonitor(jsonl), "learner/0", "updates_total") >= 1) {
      first_update_s = Now() - t_submit;
      return true;
    }
    return false;
  }, 120)) << job_log();
  // The learner's version advances and every actor and sim_worker steps.
  ASSERT_TRUE(testing::WaitUntil([&] {
    auto l = ReadMonitor(jsonl);
    bool all = Get(l, "learner/0", "version") >= 4;
    for (const char* a : {"actor/0", "actor/1"}) all = all && Get(l, a, "env_steps_total") > 0;
    for (const auto& w : workers) all = all && Get(l, "sim_worker/" + w, "env_steps_total") > 0;
    return all;
  }, 90)) << job_log();
  // The job has its own domain id and topic prefix (the job's monitor, which hears everyone, uses
  // them too), and roles ran where the groups say.
  const int job_domain = (ex.domain_id + std::stoi(job)) % 233;
  EXPECT_NE(testing::ReadFile(run_dir + "/slurm/job-" + job + ".out")
                .find("domain " + std::to_string(job_domain) + " prefix " + ex.topic_prefix + "-j" + job + " discovery 10.199.0.1:"),
            std::string::npos)
      << testing::ReadFile(run_dir + "/slurm/job-" + job + ".out");
  std::map<std::string, std::string> node;
  std::error_code ec;
  for (auto& f : std::filesystem::directory_iterator(run_dir + "/slurm/tasks", ec)) {
    const Json t = ParseJson(testing::ReadFile(f.path().string()));
    if (t.is_object() && t.contains("role") && t.contains("id") && t.contains("node"))
      node[t.value("role", "") + "/" + t.value("id", "")] = t.value("node", "");
  }
  EXPECT_EQ(node["learner/0"], "n1");
  EXPECT_EQ(node["param_server/0"], "n1");
  EXPECT_EQ(node["discovery_server/0"], "n1");
  EXPECT_EQ(node["actor/0"], "n2");
  EXPECT_EQ(node["actor/1"], "n3");
  EXPECT_EQ(node["sim_worker/a0w1"], "n2");
  EXPECT_EQ(node["sim_worker/a1w0"], "n3");
  const double slurm_rate = StepsPerSecond(jsonl, workers, 12);

  // status through Slurm.
  ExecResult status = Exec(in_hub({kTool, "status", "--run-dir", run_dir}), run_dir + "/status.log", env);
  EXPECT_EQ(status.code, 0) << status.out;
  EXPECT_NE(status.out.find("Slurm job " + job + ": RUNNING"), std::string::npos) << status.out;
  EXPECT_TRUE(std::regex_search(status.out, std::regex(R"(sim_worker/a1w0\s+n3\s+\d+\s+up)"))) << status.out;

  // SIGKILL a sim_worker on actor host n3: its task wrapper restarts it and it steps again.
  const std::string task = run_dir + "/slurm/tasks/sim_worker-a1w0.json";
  const std::string task_json = testing::ReadFile(task);
  const Json task_state = ParseJson(task_json);
  ASSERT_TRUE(task_state.is_object() && task_state.contains("pid") && task_state["pid"].is_number_integer()) << task_json;
  const long old_pid = task_state["pid"].get<long>();
  ASSERT_EQ(kill(static_cast<pid_t>(old_pid), SIGKILL), 0);
  EXPECT_TRUE(testing::WaitUntil([&] {
    auto l = ReadMonitor(jsonl);
    return l.pid.count("sim_worker/a1w0") && l.pid["sim_worker/a1w0"] != old_pid && Get(l, "sim_worker/a1w0", "env_steps_total") > 0;
  }, 60)) << testing::ReadFile(task) << job_log();
  const Json restarted = ParseJson(testing::ReadFile(task));
  EXPECT_TRUE(restarted.is_object() && restarted.value("restarts", -1) == 1) << testing::ReadFile(task);

  // Stop through Slurm: scancel -s TERM --batch, the script stops the steps in order.
  const double t_stop = Now();
  ExecResult stop = Exec(in_hub({kTool, "stop", "--run-dir", run_dir}), run_dir + "/stop.log", env, 300);
  const double stop_s = Now() - t_stop;
  EXPECT_EQ(stop.code, 0) << stop.out << job_log();
  EXPECT_NE(stop.out.find("rdar: stopped cleanly"), std::string::npos) << stop.out << job_log();
  const std::string out = testing::ReadFile(run_dir + "/slurm/job-" + job + ".out");
  const auto pos = [&](const std::string& role) { return out.find("rdar-slurm: " + role + " stopped"); };
  EXPECT_LT(pos("evaluator"), pos("actor")) << out;
  EXPECT_LT(pos("actor"), pos("sim_worker")) << out;
  EXPECT_LT(pos("sim_worker"), pos("learner")) << out;
  EXPECT_LT(pos("learner"), pos("param_server")) << out;
  EXPECT_NE(pos("discovery_server"), std::string::npos) << out;
  ExecResult q = Exec(in_hub({"/usr/bin/squeue", "-h", "-j", job}), run_dir + "/squeue.log", env);
  EXPECT_EQ(q.out.find("rdar"), std::string::npos) << q.out;
  EXPECT_TRUE(ProcessesMentioning(run_dir).empty()) << ProcessesMentioning(run_dir).front();
  EXPECT_TRUE(testing::LeakedShmFiles(shm_before).empty()) << testing::LeakedShmFiles(shm_before).front();

  std::printf("slurm: cluster up (munged, slurmctld, 3 slurmd in namespaces) %.1f s\n", cluster_up_s);
  std::printf("slurm: sbatch -> learner's first update %.1f s\n", first_update_s);
  std::printf("slurm: env steps/s %.0f (Slurm, 3 namespace hosts) vs %.0f (local supervisor): ratio %.2f\n", slurm_rate,
              local_rate, local_rate > 0 ? slurm_rate / local_rate : 0.0);
  std::printf("slurm: ordered stop through scancel %.1f s\n", stop_s);
  EXPECT_GT(slurm_rate, 0);

  // Tear down: daemons stopped, namespaces gone.
  ExecResult down = Exec({"/bin/bash", kCluster, "down", c.dir}, base + "/down.log", {}, 120);
  c.up = false;
  EXPECT_EQ(down.code, 0) << down.out;
  ExecResult ns = Exec({"/usr/sbin/ip", "netns", "list"}, base + "/netns.log");
  EXPECT_EQ(ns.out.find(c.tag + "-"), std::string::npos) << ns.out;
  EXPECT_TRUE(ProcessesMentioning(c.dir).empty()) << ProcessesMentioning(c.dir).front();
}

}  // namespace
}  // namespace rdar
