#include <cmath>
#include <map>
#include <unistd.h>
#include <fstream>
#include <regex>
#include <sstream>

#include <gtest/gtest.h>

#include "common/core/json.h"
#include "services/monitor/budget_table.h"
#include "services/monitor/monitor_state.h"

namespace rdar::monitor {
namespace {

ProcessReport Learner(double loss, double version) {
  ProcessReport r{"learner", "0", "h", 10, 5, {}};
  r.metrics = {{"updates_per_s", 2.5}, {"samples_per_s", 800}, {"version", version}, {"loss_total", loss},
               {"loss_policy", 0.1}, {"loss_critic", 0.2}, {"loss_entropy", -1}, {"loss_smooth", 0.01}};
  return r;
}

TEST(MonitorState, TableShowsProcessesAndMarksStale) {
  MonitorOptions o;
  o.stale_after_s = 3;
  MonitorState m(o);
  m.Ingest(Learner(0.5, 7), 1.0);
  ProcessReport a{"actor", "1", "h", 11, 5, {{"env_steps_per_s", 321.5}, {"trajectories_per_s", 9.5}, {"policy_lag", 1.5}}};
  m.Ingest(a, 1.0);
  m.Ingest(HealthReport{"sim_worker", "3", "h", "", "actor/1", 12, 1}, 1.0);
  const std::string t = m.Render(2.0);
  EXPECT_NE(t.find("learner/0"), std::string::npos) << t;
  EXPECT_NE(t.find("321.5"), std::string::npos) << t;
  EXPECT_NE(t.find("owner actor/1"), std::string::npos) << t;
  EXPECT_EQ(t.find("STALE"), std::string::npos) << t;
  EXPECT_EQ(m.ProcessCount(), 3);
  EXPECT_EQ(m.ProcessCount("actor"), 1);
  m.Ingest(Learner(0.4, 8), 6.0);
  const std::string t2 = m.Render(6.5);
  EXPECT_NE(t2.find("STALE"), std::string::npos) << t2;
  auto stale = m.StaleProcesses(6.5);
  EXPECT_EQ(stale.size(), 2u);
  EXPECT_DOUBLE_EQ(m.Metric("learner", "0", "version"), 8);
  EXPECT_TRUE(std::isnan(m.Metric("learner", "9", "version")));
}

TEST(MonitorState, JsonLinesCsvAndCurves) {
  MonitorOptions o;
  const std::string dir = ::testing::TempDir();
  o.jsonl_path = dir + "/mon.jsonl";
  o.csv_path = dir + "/mon.csv";
  std::remove(o.jsonl_path.c_str());
  std::remove(o.csv_path.c_str());
  {
    MonitorState m(o);
    ASSERT_TRUE(m.OpenSinks().ok());
    EXPECT_TRUE(m.WriteCurves(dir + "/none.png").IsUnavailable());
    for (int i = 0; i < 5; ++i) m.Ingest(Learner(1.0 / (i + 1), i), i);
    EvalSummary e{"e0", "rdar", 4, 10, 20, {{"collision_rate", {0.1, 0.02, 0.3, 20}}}};
    m.Ingest(e, 5);
    ASSERT_TRUE(m.WriteCurves(dir + "/curves.png").ok());
    EXPECT_NE(m.Render(5).find("collision_rate 0.1"), std::string::npos);
  }
  std::ifstream j(o.jsonl_path);
  std::string line;
  int lines = 0;
  std::vector<Json> parsed;
  while (std::getline(j, line)) {
    ++lines;
    parsed.push_back(ParseJson(line));
    ASSERT_FALSE(parsed.back().is_discarded()) << line;
  }
  EXPECT_EQ(lines, 6);
  // The keys (and their order) consumers read: type, time_s, role, id, ... metrics.
  EXPECT_EQ(parsed[0]["type"], "throughput");
  EXPECT_EQ(parsed[0].begin().key(), "type");
  EXPECT_EQ(parsed[4]["time_s"].get<double>(), 4.0);
  EXPECT_TRUE(parsed[0]["metrics"].is_object());
  EXPECT_EQ(parsed[5]["type"], "eval");
  EXPECT_EQ(parsed[5]["method"], "rdar");
  EXPECT_DOUBLE_EQ(parsed[5]["metrics"]["collision_rate"]["value"].get<double>(), 0.1);
  EXPECT_EQ(parsed[5]["metrics"]["collision_rate"]["count"].get<int>(), 20);
  std::ifstream c(o.csv_path);
  std::getline(c, line);
  EXPECT_EQ(line, "time_s,role,id,metric,value");
  std::ifstream png(dir + "/curves.png", std::ios::binary);
  char sig[8];
  png.read(sig, 8);
  EXPECT_EQ(std::string(sig + 1, 3), "PNG");
}

// A long run does not grow the monitor: reports of many metrics for "hours" keep the curves
// at a bounded number of points (only plotted metrics, each series decimated when full), while
// the table still shows every metric.
TEST(MonitorState, CurvesStayBoundedOnLongRuns) {
  MonitorState m(MonitorOptions{});
  ProcessReport worker{"sim_worker", "a0w0", "h", 11, 5, {}};
  for (int i = 0; i < 60; ++i) worker.metrics["budget_phase_" + std::to_string(i) + "_ms"] = i;  // not plotted
  worker.metrics["env_steps_per_s"] = 100;
  const int kReports = 6 * 3600;  // 6 h at one report per second
  for (int i = 0; i < kReports; ++i) {
    m.Ingest(Learner(1.0, i), i);
    worker.metrics["env_steps_per_s"] = 100 + i % 7;
    m.Ingest(worker, i);
    if (i % 10 == 0) m.Ingest(EvalSummary{"e0", "rdar", static_cast<unsigned long long>(i), 4, 20, {{"collision_rate", {0.1, 0.02, 0.3, 20}}}}, i);
  }
  // Plotted series: learner version + 5 loss terms, the worker's env_steps_per_s, one eval metric.
  const size_t series = 8;
  EXPECT_LE(m.CurvePoints(), series * MonitorState::kMaxCurvePoints);
  EXPECT_GE(m.CurvePoints(), series * MonitorState::kMaxCurvePoints / 2);
  EXPECT_DOUBLE_EQ(m.Metric("sim_worker", "a0w0", "budget_phase_3_ms"), 3) << "the table still shows every metric";
  const std::string png = ::testing::TempDir() + "/long_curves.png";
  EXPECT_TRUE(m.WriteCurves(png).ok());
}

TEST(MonitorOptions, Validate) {
  MonitorOptions o;
  EXPECT_TRUE(o.Validate().ok());
  o.refresh_s = 0;
  EXPECT_TRUE(o.Validate().IsOutOfRange());
}

TEST(MonitorState, PrometheusTextHasCountersGaugesAndLabels) {
  MonitorOptions o;
  o.stale_after_s = 3;
  MonitorState m(o);
  m.Ingest(Learner(0.5, 7), 1.0);
  ProcessReport w{"sim_worker", "a0w1", "host\"x", 12, 4.5, {{"env_steps_per_s", 50}, {"env_steps_total", 1234}, {"workers", 2}}};
  m.Ingest(w, 1.0);
  m.Ingest(HealthReport{"sim_worker", "a0w1", "host\"x", "", "actor/0", 12, 1}, 1.5);
  EvalSummary e{"0", "rdar", 7, 3, 2, {{"collision_rate", EvalMetric{0.25, 0.1, 0.4, 2}}}};
  m.Ingest(e, 1.5);
  const std::string t = m.RenderPrometheus(2.0);
  const std::string labels = "{role=\"sim_worker\",id=\"a0w1\",host=\"host\\\"x\"}";
  EXPECT_NE(t.find("# TYPE env_steps_total counter\nenv_steps_total" + labels + " 1234\n"), std::string::npos) << t;
  EXPECT_NE(t.find("# TYPE workers gauge\n"), std::string::npos) << t;
  EXPECT_NE(t.find("health_state" + labels + " 1\n"), std::string::npos) << t;
  EXPECT_NE(t.find("process_uptime_seconds" + labels + " 4.5\n"), std::string::npos) << t;
  EXPECT_NE(t.find("report_age_seconds" + labels + " 0.5\n"), std::string::npos) << t;
  // Rates are left to Prometheus; the learner's loss_total gauge is not mistaken for a counter.
  EXPECT_EQ(t.find("_per_s"), std::string::npos) << t;
  EXPECT_EQ(t.find("\nloss_total"), std::string::npos) << t;
  EXPECT_EQ(t.find("# TYPE loss_total"), std::string::npos) << t;
  EXPECT_NE(t.find("# TYPE loss gauge\nloss{role=\"learner\",id=\"0\",host=\"h\"} 0.5\n"), std::string::npos) << t;
  EXPECT_NE(t.find("eval_collision_rate{evaluator=\"0\",method=\"rdar\",k=\"3\"} 0.25\n"), std::string::npos) << t;
  // Each family has exactly one TYPE line, and every sample line is "name{labels} value".
  EXPECT_EQ(t.find("# TYPE version gauge"), t.rfind("# TYPE version gauge"));
  std::istringstream in(t);
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("# ", 0) == 0) continue;
    EXPECT_TRUE(std::regex_match(line, std::regex(R"([a-zA-Z_:][a-zA-Z0-9_:]*\{.*\} [-+0-9.eEInfNa]+)"))) << line;
  }
  // Stale after 3 s of silence.
  EXPECT_NE(m.RenderPrometheus(9.0).find("process_stale" + labels + " 1\n"), std::string::npos);
}

TEST(MonitorOptions, MetricsKeysAreValidated) {
  MonitorOptions o;
  o.metrics_port = 70000;
  EXPECT_NE(o.Validate().ToString().find("monitor.metrics_port"), std::string::npos);
  o.metrics_port = 9100;
  o.metrics_bind = "localhost:9";
  EXPECT_NE(o.Validate().ToString().find("monitor.metrics_bind"), std::string::npos);
  o.metrics_bind = "127.0.0.1";
  EXPECT_TRUE(o.Validate().ok());
}


TEST(Budget, PhasesPerEnvStepFromTheMonitorsLines) {
  const std::string path = ::testing::TempDir() + "/budget_" + std::to_string(::getpid()) + ".jsonl";
  {
    std::ofstream f(path);
    auto line = [&f](double t, const std::string& role, const std::string& id, long pid, double up, const Json& metrics) {
      f << Json{{"type", "throughput"}, {"time_s", t}, {"role", role}, {"id", id}, {"pid", pid}, {"uptime_s", up}, {"metrics", metrics}}.dump()
        << "\n";
    };
    // Two workers and an actor reporting at t = 10 and t = 20: 100 env steps in between.
    for (int w = 0; w < 2; ++w) {
      const std::string id = "w" + std::to_string(w);
      line(10, "sim_worker", id, 100 + w, 10, {{"t_sim_step_s_total", 1.0}, {"t_sumo_step_s_total", 0.5}, {"t_sim_reset_s_total", 0.2}, {"cpu_s_total", 3.0}});
      line(20, "sim_worker", id, 100 + w, 20, {{"t_sim_step_s_total", 3.0}, {"t_sumo_step_s_total", 2.0}, {"t_sim_reset_s_total", 4.2}, {"cpu_s_total", 9.0}});
    }
    line(10, "actor", "0", 200, 10, {{"env_steps_total", 50.0}, {"t_pi_r_s_total", 0.1}, {"cpu_s_total", 1.0}});
    f << "{\"type\": \"health\", \"time_s\": 15}\nnot json\n";
    line(20, "actor", "0", 200, 20, {{"env_steps_total", 150.0}, {"t_pi_r_s_total", 0.3}, {"cpu_s_total", 2.0}});
    line(30, "actor", "0", 200, 30, {{"env_steps_total", 1150.0}, {"t_pi_r_s_total", 9.3}, {"cpu_s_total", 9.0}});  // outside [0, 25]
  }
  auto b = ComputeBudget(path, 0, 25);
  ASSERT_TRUE(b.ok()) << b.status();
  EXPECT_DOUBLE_EQ(b->env_steps, 100);
  EXPECT_DOUBLE_EQ(b->window_s, 10);
  EXPECT_EQ(b->processes, 3);
  std::map<std::string, BudgetRow> rows;
  std::vector<std::string> order;
  for (const auto& r : b->rows) {
    rows[r.role + "/" + r.phase] = r;
    order.push_back(r.role + "/" + r.phase);
  }
  // Workers: reset 2 × 4.0 s and step 2 × 2.0 s over 100 steps; sumo_step shown inside sim_step.
  EXPECT_DOUBLE_EQ(rows.at("sim_worker/sim_reset").ms_per_env_step, 80);
  EXPECT_DOUBLE_EQ(rows.at("sim_worker/sim_step").ms_per_env_step, 40);
  EXPECT_DOUBLE_EQ(rows.at("sim_worker/sim_step › sumo_step").ms_per_env_step, 30);
  EXPECT_DOUBLE_EQ(rows.at("sim_worker/sim_reset").share, 0.4);  // 8 s of 2 × 10 s
  EXPECT_DOUBLE_EQ(rows.at("sim_worker/cpu").ms_per_env_step, 120);
  EXPECT_DOUBLE_EQ(rows.at("actor/pi_r").ms_per_env_step, 2);
  const std::vector<std::string> want = {"actor/pi_r", "actor/cpu", "sim_worker/sim_reset", "sim_worker/sim_step",
                                         "sim_worker/sim_step › sumo_step", "sim_worker/cpu"};
  EXPECT_EQ(order, want);
  EXPECT_NE(FormatBudget(*b).find("| sim_worker | sim_step › sumo_step | 30.00 |"), std::string::npos) << FormatBudget(*b);
  // Errors name the file: missing, or a window without env steps.
  EXPECT_TRUE(ComputeBudget(path + ".missing").status().IsNotFound());
  auto none = ComputeBudget(path, 21, 29);
  EXPECT_FALSE(none.ok());
  EXPECT_NE(none.status().ToString().find(path), std::string::npos);
  std::remove(path.c_str());
}

}  // namespace
}  // namespace rdar::monitor
