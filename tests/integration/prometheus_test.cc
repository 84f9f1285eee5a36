// Prometheus: a real Prometheus server (Debian's `prometheus`) on loopback scrapes the
// monitor's /metrics endpoint while an experiment with fake simulators runs; its HTTP API must
// return env_steps_total > 0 for every sim_worker and process_uptime_seconds / health_state for
// every process, labelled role/id/host. Skips when /usr/bin/prometheus is absent.
#include <httplib.h>
#include <unistd.h>

#include <set>

#include <gtest/gtest.h>

#include "common/core/json.h"
#include "tests/integration/fake_experiment.h"

namespace rdar {
namespace {

constexpr const char* kPrometheus = "/usr/bin/prometheus";

// role/id pairs with a value > 0 in the answer of one instant query (JSON of /api/v1/query:
// {"data":{"result":[{"metric":{"role":...,"id":...},"value":[ts,"123"]},...]}}).
std::set<std::string> PositiveSeries(const std::string& json) {
  std::set<std::string> out;
  const Json j = ParseJson(json);
  if (!j.is_object() || !j.contains("data") || !j["data"].is_object()) return out;
  const Json& result = j["data"].value("result", Json::array());
  if (!result.is_array()) return out;
  for (const Json& r : result) {
    if (!r.is_object() || !r.contains("metric") || !r.contains("value")) continue;
    const Json& labels = r["metric"];
    const Json& value = r["value"];
    if (!labels.is_object() || !value.is_array() || value.size() != 2 || !value[1].is_string()) continue;
    if (!labels.contains("role") || !labels.contains("id")) continue;
    if (std::stod(value[1].get<std::string>()) > 0) out.insert(labels.value("role", "") + "/" + labels.value("id", ""));
  }
  return out;
}

TEST(Prometheus, ScrapesEveryProcessCounters) {
  if (access(kPrometheus, X_OK) != 0) GTEST_SKIP() << kPrometheus << " is not installed (deploy/setup.sh installs Debian's prometheus)";
  const int metrics_port = testing::FreeTcpPort(), prom_port = testing::FreeTcpPort();
  ASSERT_GT(metrics_port, 0);
  ASSERT_GT(prom_port, 0);
  testing::FakeExperiment e("prom", 2, "monitor: {metrics_port: " + std::to_string(metrics_port) + ", metrics_period_s: 0.2}\n");
  e.Start("monitor", "0");
  e.StartTraining();
  e.Start("evaluator", "0");
  // The exporter itself answers on loopback.
  httplib::Client exporter("127.0.0.1", metrics_port);
  ASSERT_TRUE(testing::WaitUntil([&] {
    auto r = exporter.Get("/metrics");
    return r && r->status == 200 && r->body.find("env_steps_total{role=\"sim_worker\"") != std::string::npos;
  }, 90)) << e.Logs();

  testing::WriteFile(e.dir + "/prometheus.yml",
                     "global: {scrape_interval: 1s, evaluation_interval: 1s}\n"
                     "scrape_configs:\n  - job_name: rdar\n    static_configs:\n      - targets: ['127.0.0.1:" +
                         std::to_string(metrics_port) + "']\n");
  testing::ChildProcess prom({kPrometheus, "--config.file=" + e.dir + "/prometheus.yml", "--storage.tsdb.path=" + e.dir + "/tsdb",
                              "--web.listen-address=127.0.0.1:" + std::to_string(prom_port), "--log.level=warn"},
                             e.dir + "/prometheus.log");
  httplib::Client api("127.0.0.1", prom_port);
  auto query = [&](const std::string& q) -> std::string {
    auto r = api.Get("/api/v1/query", httplib::Params{{"query", q}}, httplib::Headers{});
    return r && r->status == 200 ? r->body : "";
  };
  std::set<std::string> want_workers;
  for (const auto& w : e.workers) want_workers.insert("sim_worker/" + w);
  std::set<std::string> got;
  EXPECT_TRUE(testing::WaitUntil([&] {
    got.clear();
    for (const auto& s : PositiveSeries(query("env_steps_total{role=\"sim_worker\"}"))) got.insert(s);
    return got == want_workers;
  }, 90)) << "env_steps_total for " << got.size() << " of " << want_workers.size() << " sim_workers\n"
          << query("env_steps_total") << "\n" << prom.ReadLog() << e.Logs();
  // Every reporting process (all but the monitor itself) is there with its uptime and health;
  // labels carry the host.
  std::set<std::string> want_all = want_workers;
  want_all.insert({"param_server/0", "learner/0", "actor/0", "actor/1", "evaluator/0"});
  EXPECT_TRUE(testing::WaitUntil([&] { return PositiveSeries(query("process_uptime_seconds")) == want_all; }, 30))
      << query("process_uptime_seconds");
  EXPECT_TRUE(testing::WaitUntil([&] { return PositiveSeries(query("health_state == 1")) == want_all; }, 30))
      << query("health_state");
  EXPECT_TRUE(testing::WaitUntil([&] { return PositiveSeries(query("updates_total")).count("learner/0") == 1; }, 60))
      << query("updates_total");
  char host[256] = {0};
  gethostname(host, sizeof(host) - 1);
  EXPECT_NE(query("env_steps_total").find(std::string("\"host\":\"") + host + "\""), std::string::npos);
  // Prometheus computes rates from our counters.
  EXPECT_TRUE(testing::WaitUntil([&] { return PositiveSeries(query("rate(env_steps_total[5s])")).size() >= want_workers.size(); }, 30))
      << query("rate(env_steps_total[5s])");
  EXPECT_EQ(prom.Stop(SIGTERM, 30), 0) << prom.ReadLog();
  const auto bad = e.Stop();
  EXPECT_TRUE(bad.empty()) << bad.size() << " process(es) did not stop cleanly\n" << e.Logs();
}

}  // namespace
}  // namespace rdar
