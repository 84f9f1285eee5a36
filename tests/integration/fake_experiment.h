// A small experiment on loopback for the interoperability tests (Prometheus, Cyclone DDS): a
// parameter server, a learner, `actors` actors with 2 fake-simulator sim_workers each and the
// monitor, on a free DDS domain; every process is SIGKILLed by the destructor if still running
// (Stop() ends them cleanly with SIGTERM first). Not thread-safe: use from the test's thread.
#pragma once

#include <chrono>
#include <csignal>
#include <functional>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "common/testing/testing.h"

namespace rdar::testing {

struct FakeExperiment {
  transport::ExperimentOptions ex;
  std::string dir, config;
  std::map<std::string, ChildProcess> procs;  // "role/id"

  // `extra_yaml` is appended to the config (e.g. a monitor: section).
  FakeExperiment(const std::string& stem, int actors, const std::string& extra_yaml) : ex(LoopbackExperiment(stem)) {
    dir = ex.run_dir;
    config = dir + "/exp.yaml";
    WriteFile(config, "experiment:\n  domain_id: " + std::to_string(ex.domain_id) + "\n  topic_prefix: " + ex.topic_prefix +
                          "\n  run_dir: " + dir +
                          "\nrdar:\n  unroll_length: 8\n  model: {arch: agent_features, d_model: 16, heads: 2, mlp_hidden: 16, head_hidden: 16}\n"
                          "learner: {batch_size: 2, publish_every: 1, report_period_s: 0.3}\n"
                          "actor: {max_workers: 2, report_period_s: 0.3}\n"
                          "sim_worker: {backend: fake, report_period_s: 0.3}\nsim: {episode_steps: 20}\n"
                          "evaluator: {backend: fake, episodes: 2, k: [3], report_period_s: 0.3}\n"
                          "param_server: {report_period_s: 0.3}\n" + extra_yaml);
    for (int a = 0; a < actors; ++a) {
      for (int w = 0; w < 2; ++w) workers.push_back("a" + std::to_string(a) + "w" + std::to_string(w));
    }
    this->actors = actors;
  }
  void Start(const std::string& role, const std::string& id, std::vector<std::string> extra = {}) {
    std::vector<std::string> argv = {BinaryPath(role), "--config=" + config, "--id=" + id};
    argv.insert(argv.end(), extra.begin(), extra.end());
    procs.erase(role + "/" + id);
    procs.emplace(role + "/" + id, ChildProcess(argv, dir + "/" + role + "-" + id + ".log"));
  }
  // param_server, learner, the sim_workers and actors (the monitor and evaluators are the caller's).
  void StartTraining() {
    Start("param_server", "0");
    Start("learner", "0");
    for (const auto& w : workers) Start("sim_worker", w);
    for (int a = 0; a < actors; ++a) Start("actor", std::to_string(a));
  }
  // SIGTERM to every running process; returns the names of those that did not exit with 0.
  std::vector<std::string> Stop() {
    std::vector<std::string> bad;
    for (auto& [name, p] : procs) {
      if (p.Running() && p.Stop(SIGTERM, 30) != 0) bad.push_back(name);
    }
    return bad;
  }
  std::string Logs() {
    std::string s;
    for (auto& [n, p] : procs) {
      std::string log = p.ReadLog();
      if (log.size() > 2000) log = log.substr(log.size() - 2000);
      s += "==== " + n + "\n" + log + "\n";
    }
    return s;
  }

  std::vector<std::string> workers;
  int actors = 0;
};

// Polls `pred` every 200 ms until it holds or `timeout_s` passes.
inline bool WaitUntil(const std::function<bool()>& pred, double timeout_s) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  return pred();
}

}  // namespace rdar::testing
