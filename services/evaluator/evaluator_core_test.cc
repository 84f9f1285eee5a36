// EvaluatorCore through fakes of its seams: a weights source the test (or the simulator, mid-
// episode) feeds, a sink that records reports and counters, a fake clock, and a fake simulator
// wrapped to act during an episode's steps.
#include "services/evaluator/evaluator_core.h"

#include <filesystem>
#include <fstream>
#include <functional>
#include <set>

#include <gtest/gtest.h>
#include <unistd.h>

#include "common/core/json.h"
#include "common/eval/scripted_policy.h"
#include "common/rl/unroll_testing.h"
#include "common/sim/fake_simulator.h"

namespace rdar::evaluator {
namespace {

namespace fs = std::filesystem;

class FakeWeights final : public WeightsSource {
 public:
  bool Take(WeightSnapshotData* s) override {
    if (queue_.empty()) return false;
    *s = queue_.front();
    queue_.erase(queue_.begin());
    return true;
  }
  void Push(const WeightSnapshotData& s) { queue_.push_back(s); }

 private:
  std::vector<WeightSnapshotData> queue_;
};

class RecordingSink final : public EvaluatorSink {
 public:
  void Publish(const VersionReport& r) override { reports.push_back(r); }
  void Count(const std::string& c, double n) override { counts[c] += n; }
  void Set(const std::string& g, double v) override { gauges[g] = v; }
  std::vector<VersionReport> reports;
  std::map<std::string, double> counts, gauges;
};

// A fake simulator whose steps advance the clock by 1 s and call on_step (step number from 1).
class HookedSim final : public sim::Simulator {
 public:
  HookedSim(std::unique_ptr<sim::Simulator> inner, FakeClock* clock) : inner_(std::move(inner)), clock_(clock) {}
  Result<sim::StepResult> Reset(const sim::EpisodeRequest& r) override {
    step_ = 0;
    clock_->Advance(1);
    return inner_->Reset(r);
  }
  Result<sim::StepResult> Step(const sim::Action& a) override {
    clock_->Advance(1);
    if (on_step) on_step(++step_);
    return inner_->Step(a);
  }
  Result<sim::Action> ExpertAction() const override { return inner_->ExpertAction(); }
  sim::EpisodeSummary Summary() const override { return inner_->Summary(); }
  const scene::SceneSpec& spec() const override { return inner_->spec(); }
  bool episode_running() const override { return inner_->episode_running(); }
  std::function<void(int)> on_step;

 private:
  std::unique_ptr<sim::Simulator> inner_;
  FakeClock* clock_;
  int step_ = 0;
};

struct Line {
  uint64_t version;
  std::string method;
  int k;
  uint64_t seed;
  int64_t start, end;
};

struct Fixture {
  scene::SceneSpec spec;
  std::shared_ptr<const rl::RdarModel> model;
  FakeClock clock;
  FakeWeights weights;
  RecordingSink sink;
  std::unique_ptr<HookedSim> sim;
  EvaluatorOptions opt;
  std::string dir;

  explicit Fixture(const std::string& name) {
    const rl::ModelOptions mo = rl::testing::SmallModelOptions("agent_features");
    model = rl::RdarModel::Create(mo, spec).value();
    sim::SimOptions so;
    so.scene = spec;
    so.episode_steps = 6;
    so.events.terminate_on_collision = false;
    so.events.terminate_on_offroad = false;
    sim = std::make_unique<HookedSim>(sim::FakeSimulator::Create(so).value(), &clock);
    dir = fs::temp_directory_path().string() + "/rdar_evaluator_core_test_" + std::to_string(::getpid()) + "_" + name;
    fs::remove_all(dir);
    fs::create_directories(dir);
    opt.k = {2, 3};
    opt.results_file = dir + "/results.jsonl";
    opt.reports_file = dir + "/reports.jsonl";
  }
  ~Fixture() { fs::remove_all(dir); }

  std::unique_ptr<EvaluatorCore> Core() {
    auto core = EvaluatorCore::Create(opt, std::make_unique<eval::RdarScorer>(model, "rdar"),
                                      std::make_shared<eval::ScriptedDrivingPolicy>(spec), sim.get(), {{"fake", 0}, {"fake", 1}},
                                      &weights, &sink, clock);
    EXPECT_TRUE(core.ok()) << core.status();
    return std::move(core.value());
  }
  WeightSnapshotData Snap(uint64_t version) const {
    WeightSnapshotData s = nn::ExportSnapshot(model->InitParams(), version);
    s.created_unix_ns = clock.UnixNanos();
    return s;
  }
  std::vector<Line> Results() const {
    std::vector<Line> out;
    std::ifstream f(opt.results_file);
    std::string l;
    while (std::getline(f, l)) {
      const Json j = ParseJson(l);
      out.push_back({j.at("version").get<uint64_t>(), j.at("method").get<std::string>(), j.at("k").get<int>(),
                     j.at("seed").get<uint64_t>(), j.at("start_unix_ns").get<int64_t>(), j.at("end_unix_ns").get<int64_t>()});
    }
    return out;
  }
  std::vector<Json> ReportLines() const {
    std::vector<Json> out;
    std::ifstream f(opt.reports_file);
    std::string l;
    while (std::getline(f, l)) out.push_back(ParseJson(l));
    return out;
  }
};

// Runs until the core waits (at most `limit` calls); returns the calls made.
int RunToWaiting(EvaluatorCore* core, int limit = 50) {
  for (int i = 1; i <= limit; ++i)
    if (core->RunOnce() == EvaluatorCore::Step::kWaiting) return i;
  return limit;
}

TEST(EvaluatorCore, WaitsForWeightsThenRunsTheListAndPublishesOneReportPerK) {
  Fixture f("list");
  auto core = f.Core();
  EXPECT_EQ(core->RunOnce(), EvaluatorCore::Step::kWaiting);
  EXPECT_FALSE(core->has_weights());
  f.weights.Push(f.Snap(1));
  EXPECT_EQ(core->RunOnce(), EvaluatorCore::Step::kLogEpisode);  // pair 0's log run first
  EXPECT_EQ(core->RunOnce(), EvaluatorCore::Step::kEpisode);
  EXPECT_TRUE(f.sink.reports.empty());
  RunToWaiting(core.get());
  EXPECT_EQ(core->next_job(), core->jobs());
  // Two log runs (version 0), then every (k, pair) once with v1.
  const auto lines = f.Results();
  ASSERT_EQ(lines.size(), 2u + 4u);
  std::multiset<std::pair<int, uint64_t>> jobs;
  int logs = 0;
  for (const Line& l : lines) {
    if (l.method == "log") {
      ++logs;
      EXPECT_EQ(l.version, 0u);
      continue;
    }
    EXPECT_EQ(l.version, 1u);
    EXPECT_EQ(l.method, "rdar");
    EXPECT_LT(l.start, l.end);
    jobs.insert({l.k, l.seed});
  }
  EXPECT_EQ(logs, 2);
  EXPECT_EQ(jobs, (std::multiset<std::pair<int, uint64_t>>{{2, 0}, {2, 1}, {3, 0}, {3, 1}}));
  // One report per k, complete, in the sink and the reports file alike.
  ASSERT_EQ(f.sink.reports.size(), 2u);
  std::set<int> ks;
  for (const VersionReport& r : f.sink.reports) {
    EXPECT_EQ(r.version, 1u);
    EXPECT_TRUE(r.complete);
    EXPECT_EQ(r.episodes, 2);
    EXPECT_EQ(r.method, "rdar");
    ASSERT_EQ(r.metrics.size(), 6u);
    EXPECT_EQ(r.metrics[0].name, "collision_rate");
    EXPECT_EQ(r.metrics[5].name, "progress_ratio");
    ks.insert(r.k);
  }
  EXPECT_EQ(ks, (std::set<int>{2, 3}));
  const auto rl = f.ReportLines();
  ASSERT_EQ(rl.size(), 2u);
  for (size_t i = 0; i < rl.size(); ++i) {
    EXPECT_EQ(rl[i].at("version").get<uint64_t>(), 1u);
    EXPECT_TRUE(rl[i].at("complete").get<bool>());
    EXPECT_EQ(rl[i].at("k").get<int>(), f.sink.reports[i].k);
    EXPECT_EQ(rl[i].at("collision_rate").at("value").get<double>(), f.sink.reports[i].metrics[0].value.value);
  }
  EXPECT_EQ(f.sink.counts["episodes"], 4);
  // Finished: nothing more runs until a newer version arrives, which restarts the list (the log
  // runs are not repeated).
  EXPECT_EQ(core->RunOnce(), EvaluatorCore::Step::kWaiting);
  f.weights.Push(f.Snap(2));
  RunToWaiting(core.get());
  const auto after = f.Results();
  ASSERT_EQ(after.size(), lines.size() + 4u);
  for (size_t i = lines.size(); i < after.size(); ++i) EXPECT_EQ(after[i].version, 2u);
  ASSERT_EQ(f.sink.reports.size(), 4u);
  EXPECT_EQ(f.sink.reports[2].version, 2u);
  EXPECT_EQ(f.sink.reports[3].version, 2u);
  EXPECT_TRUE(f.sink.reports[3].complete);
}

TEST(EvaluatorCore, AVersionArrivingMidEpisodeIsUsedFromTheNextEpisodeAndRestartsTheList) {
  Fixture f("mid");
  auto core = f.Core();
  f.weights.Push(f.Snap(1));
  EXPECT_EQ(core->RunOnce(), EvaluatorCore::Step::kLogEpisode);
  // v2 is published at step 3 of the first policy episode.
  f.sim->on_step = [&](int step) {
    if (step == 3) f.weights.Push(f.Snap(2));
  };
  EXPECT_EQ(core->RunOnce(), EvaluatorCore::Step::kEpisode);
  f.sim->on_step = nullptr;
  EXPECT_EQ(core->version(), 1u);  // not taken mid-episode
  EXPECT_EQ(core->RunOnce(), EvaluatorCore::Step::kEpisode);
  EXPECT_EQ(core->version(), 2u);
  // v1's partial set was reported (one k ran), marked incomplete.
  ASSERT_EQ(f.sink.reports.size(), 1u);
  EXPECT_EQ(f.sink.reports[0].version, 1u);
  EXPECT_FALSE(f.sink.reports[0].complete);
  EXPECT_EQ(f.sink.reports[0].k, 2);
  EXPECT_EQ(f.sink.reports[0].episodes, 1);
  const auto lines = f.Results();
  ASSERT_EQ(lines.size(), 3u);
  EXPECT_EQ(lines[1].version, 1u);
  EXPECT_EQ(lines[2].version, 2u);
  // The same first job again (the list restarted), after v1's episode ended.
  EXPECT_EQ(lines[2].k, lines[1].k);
  EXPECT_EQ(lines[2].seed, lines[1].seed);
  EXPECT_LE(lines[1].end, lines[2].start);
  EXPECT_EQ(f.sink.gauges.count("weights_delay_ms"), 1u);
  RunToWaiting(core.get());
  size_t v2 = 0;
  for (const Line& l : f.Results()) v2 += l.version == 2;
  EXPECT_EQ(v2, 4u);  // v2 ran the whole list
  EXPECT_TRUE(f.sink.reports.back().complete);
  EXPECT_EQ(f.sink.reports.back().version, 2u);
}

TEST(EvaluatorCore, WithFinishSetTheVersionInUseCompletesTheListFirst) {
  Fixture f("finish");
  f.opt.finish_set = true;
  auto core = f.Core();
  f.weights.Push(f.Snap(1));
  core->RunOnce();  // log run
  core->RunOnce();  // first v1 episode
  f.weights.Push(f.Snap(2));
  RunToWaiting(core.get());
  // v1 finished its list (complete reports), then v2 ran its own.
  std::map<uint64_t, int> per_version;
  for (const Line& l : f.Results())
    if (l.method != "log") ++per_version[l.version];
  EXPECT_EQ(per_version, (std::map<uint64_t, int>{{1, 4}, {2, 4}}));
  ASSERT_EQ(f.sink.reports.size(), 4u);
  for (const VersionReport& r : f.sink.reports) EXPECT_TRUE(r.complete);
}

TEST(EvaluatorCore, RefusedSnapshotsAreCountedAndTheWeightsInUseStay) {
  Fixture f("refuse");
  auto core = f.Core();
  f.weights.Push(f.Snap(5));
  EXPECT_EQ(core->RunOnce(), EvaluatorCore::Step::kLogEpisode);
  WeightSnapshotData corrupt = f.Snap(6);
  corrupt.params[0] += 1.0f;  // the checksum no longer matches
  f.weights.Push(corrupt);
  f.weights.Push(f.Snap(4));  // older than the one in use
  f.weights.Push(f.Snap(5));  // a re-delivery: ignored, not refused
  EXPECT_EQ(core->RunOnce(), EvaluatorCore::Step::kEpisode);
  EXPECT_EQ(core->version(), 5u);
  EXPECT_EQ(f.sink.counts["snapshots_refused"], 2);
  EXPECT_EQ(f.sink.counts["refused"], 2);
  EXPECT_TRUE(f.sink.reports.empty());
  for (const Line& l : f.Results())
    if (l.method != "log") { EXPECT_EQ(l.version, 5u); }
}

TEST(EvaluatorCore, CreateRefusesAnEmptyListAndAnUnwritableResultsFile) {
  Fixture f("create");
  auto empty = EvaluatorCore::Create(f.opt, std::make_unique<eval::RdarScorer>(f.model), std::make_shared<eval::ScriptedDrivingPolicy>(f.spec),
                                     f.sim.get(), {}, &f.weights, &f.sink, f.clock);
  EXPECT_EQ(empty.status().kind(), ErrorKind::kInvalidArgument);
  f.opt.results_file = f.dir + "/no/such/dir/results.jsonl";
  auto bad = EvaluatorCore::Create(f.opt, std::make_unique<eval::RdarScorer>(f.model), std::make_shared<eval::ScriptedDrivingPolicy>(f.spec),
                                   f.sim.get(), {{"fake", 0}}, &f.weights, &f.sink, f.clock);
  EXPECT_EQ(bad.status().kind(), ErrorKind::kIoError);
}

}  // namespace
}  // namespace rdar::evaluator
