// Tests of the evaluation core: each scorer on hand-built scenes, metrics and their intervals,
// result files, a tiny evaluation (FakeSimulator) producing a well-formed table, figure and
// pictures (contents checked), the rdar_eval command resumed after a kill against an uninterrupted
// run, and one SUMO episode on the real-city scenario when it is present.
#include <cairo.h>
#include <cstdio>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include <fmt/format.h>
#include <gtest/gtest.h>

#include "common/driving/rollout.h"
#include "common/eval/driving_factory.h"
#include "common/eval/method_registry.h"
#include "common/eval/metrics.h"
#include "common/eval/plan.h"
#include "common/eval/report.h"
#include "common/eval/runner.h"
#include "common/eval/scene_picture.h"
#include "common/eval/scorer.h"
#include "common/eval/scripted_policy.h"
#include "common/sim/fake_simulator.h"
#include "common/sim/scenario_files.h"
#include "common/sim/sumo_simulator.h"
#include "common/testing/scenes.h"

namespace fs = std::filesystem;
using namespace rdar;
using namespace rdar::eval;

namespace {

scene::SceneSpec SmallSpec() {
  scene::SceneSpec s;
  s.max_agents = 16;
  s.max_road = 8;
  return s;
}

// A scene with a straight route ahead, two lanes, and agents at the given (x, y) (ego frame),
// cars and pedestrians alternating, heading +x, at rest.
scene::Scene MakeScene(const scene::SceneSpec& spec, const std::vector<std::pair<double, double>>& xy, double speed = 10) {
  scene::Scene s = rdar::testing::StraightRoadScene(spec, speed, {0, 3.2}, -40);
  // Fill slots out of order (slot = 2*i+1) so slot ≠ rank.
  for (size_t i = 0; i < xy.size(); ++i) {
    const int slot = static_cast<int>(2 * i + 1) % spec.max_agents;
    rdar::testing::PlaceAgent(spec, slot, static_cast<int>(i), xy[i].first, xy[i].second, 0, 0,
                        i % 2 ? scene::kTypePedestrian : scene::kTypeCar, &s);
  }
  return s;
}
int SlotOf(size_t i, const scene::SceneSpec& spec) { return static_cast<int>(2 * i + 1) % spec.max_agents; }

// Test double of π^D: brakes when a visible agent is in its path (0 < x < 30 m, |y| < 2 m),
// cruises otherwise.
class BrakeForLeader final : public driving::DrivingPolicy {
 public:
  explicit BrakeForLeader(scene::SceneSpec spec) : spec_(spec) {}
  std::string name() const override { return "brake_for_leader"; }
  uint64_t arch_hash() const override { return 0; }
  const scene::SceneSpec& spec() const override { return spec_; }
  int num_actions() const override { return 2; }
  Status Distribution(const std::vector<const scene::Scene*>& scenes, std::vector<driving::ActionProbs>* out) const override {
    out->clear();
    ++calls;
    for (const scene::Scene* s : scenes) {
      bool leader = false;
      for (int i = 0; i < spec_.max_agents; ++i) {
        if (!s->agent_mask[i]) continue;
        const float* a = s->agent(i, spec_.agent_dim());
        if (a[scene::kAgX] > 0 && a[scene::kAgX] < 30 && std::abs(a[scene::kAgY]) < 2) leader = true;
      }
      out->push_back(leader ? driving::ActionProbs{0.9f, 0.1f} : driving::ActionProbs{0.1f, 0.9f});
    }
    return Status::Ok();
  }
  sim::Action ActionOf(const scene::Scene&, int index) const override { return {index == 0 ? -4.0 : 0.5, 0.0}; }
  mutable int calls = 0;

 private:
  scene::SceneSpec spec_;
};

// ---- PNG helpers -------------------------------------------------------------------------------

struct Png {
  int w = 0, h = 0;
  std::vector<uint32_t> px;  // 0x00RRGGBB
};
Png ReadPng(const std::string& path) {
  Png p;
  cairo_surface_t* s = cairo_image_surface_create_from_png(path.c_str());
  if (cairo_surface_status(s) != CAIRO_STATUS_SUCCESS) {
    cairo_surface_destroy(s);
    return p;
  }
  cairo_surface_flush(s);
  p.w = cairo_image_surface_get_width(s);
  p.h = cairo_image_surface_get_height(s);
  const int stride = cairo_image_surface_get_stride(s);
  const unsigned char* d = cairo_image_surface_get_data(s);
  for (int y = 0; y < p.h; ++y)
    for (int x = 0; x < p.w; ++x) p.px.push_back(*reinterpret_cast<const uint32_t*>(d + y * stride + 4 * x) & 0xffffff);
  cairo_surface_destroy(s);
  return p;
}
int CountPixels(const Png& p, const std::function<bool(int, int, int)>& pred) {
  int n = 0;
  for (uint32_t c : p.px)
    if (pred((c >> 16) & 255, (c >> 8) & 255, c & 255)) ++n;
  return n;
}

std::vector<std::vector<std::string>> ReadCsv(const std::string& path) {
  std::vector<std::vector<std::string>> rows;
  std::ifstream f(path);
  std::string line;
  while (std::getline(f, line)) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) cells.push_back(c);
    rows.push_back(cells);
  }
  return rows;
}

std::string TmpDir(const std::string& name) {
  const std::string d = fs::temp_directory_path().string() + "/rdar_eval_test_" + std::to_string(::getpid()) + "_" + name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

}  // namespace

// ---- Scorers ---------------------------------------------------------------------------------------

TEST(Scorers, ClosestPicksTheNearestAgents) {
  const auto spec = SmallSpec();
  const scene::Scene sc = MakeScene(spec, {{30, 0}, {-4, 3}, {12, -5}, {0, 50}});
  ClosestScorer c;
  std::vector<SlotScores> out;
  ASSERT_TRUE(c.Score({&sc}, &out).ok());
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(GreedyTopKSlots(out[0], sc.agent_mask, 1), std::vector<int>({SlotOf(1, spec)}));
  EXPECT_EQ(GreedyTopKSlots(out[0], sc.agent_mask, 3), std::vector<int>({SlotOf(1, spec), SlotOf(2, spec), SlotOf(0, spec)}));
  EXPECT_NEAR(out[0][SlotOf(1, spec)], -5.0, 1e-6);
  for (int i = 0; i < spec.max_agents; ++i) EXPECT_EQ(std::isnan(out[0][i]), sc.agent_mask[i] == 0) << i;
  // k larger than the present count → every present agent.
  EXPECT_EQ(GreedyTopKSlots(out[0], sc.agent_mask, 10).size(), 4u);
}

// The path scorer on a hand-built scene: the leader in the corridor outranks a nearer pedestrian
// on the sidewalk (closest-k ranks them the other way round), the car behind it in the corridor
// comes next, then a pedestrian walking towards the path, then the rest by route distance; an
// agent in right-of-way conflict with the ego's junction passage goes first of all.
TEST(Scorers, PathScorerRanksConflictLeaderCorridorCrosserThenDistance) {
  const auto spec = SmallSpec();
  // Types alternate car (even i) / pedestrian (odd i).
  scene::Scene sc = MakeScene(spec, {{35, 0.3}, {6, 4.5}, {15, -8}, {20, 5}, {50, 0}, {-5, 2}});
  sc.agent(SlotOf(3, spec), spec.agent_dim())[scene::kAgVy] = -1.5f;  // walking towards the route
  PathScorer path;
  std::vector<SlotScores> out;
  ASSERT_TRUE(path.Score({&sc}, &out).ok());
  auto slots = [&](std::vector<int> idx) {
    for (int& i : idx) i = SlotOf(static_cast<size_t>(i), spec);
    return idx;
  };
  EXPECT_EQ(GreedyTopKSlots(out[0], sc.agent_mask, 6), slots({0, 4, 3, 1, 5, 2}));
  for (int i = 0; i < spec.max_agents; ++i) EXPECT_EQ(std::isnan(out[0][i]), sc.agent_mask[i] == 0) << i;
  ClosestScorer closest;
  ASSERT_TRUE(closest.Score({&sc}, &out).ok());
  EXPECT_EQ(GreedyTopKSlots(out[0], sc.agent_mask, 1), slots({5}));  // the pedestrian behind, 5.4 m
  // A car far off the path but in conflict with the ego's next junction passage goes first.
  sc.agent(SlotOf(2, spec), spec.agent_dim())[scene::kAgConflict] = 1.f;
  ASSERT_TRUE(path.Score({&sc}, &out).ok());
  EXPECT_EQ(GreedyTopKSlots(out[0], sc.agent_mask, 2), slots({2, 0}));
}

TEST(Scorers, NoFilterShowsEveryAgentAndRandomIsSeededPerEpisode) {
  const auto spec = SmallSpec();
  const scene::Scene sc = MakeScene(spec, {{30, 0}, {-4, 3}, {12, -5}, {0, 50}, {5, 5}, {8, 1}});
  NoFilterScorer nf;
  std::vector<SlotScores> s;
  ASSERT_TRUE(nf.Score({&sc}, &s).ok());
  EXPECT_EQ(SelectVisible(nf, s[0], sc, 1).size(), 6u);
  RandomScorer r1(7), r2(7);
  std::vector<SlotScores> a, b, c;
  r1.BeginEpisode(11);
  r2.BeginEpisode(11);
  ASSERT_TRUE(r1.Score({&sc}, &a).ok());
  ASSERT_TRUE(r2.Score({&sc}, &b).ok());
  for (int i = 0; i < spec.max_agents; ++i) {
    EXPECT_EQ(std::isnan(a[0][i]), sc.agent_mask[i] == 0);
    if (sc.agent_mask[i]) { EXPECT_EQ(a[0][i], b[0][i]); }
  }
  r2.BeginEpisode(12);
  ASSERT_TRUE(r2.Score({&sc}, &c).ok());
  EXPECT_NE(GreedyTopKSlots(a[0], sc.agent_mask, 6), GreedyTopKSlots(c[0], sc.agent_mask, 6));
  // Over many draws each agent is picked as top-1 about equally often.
  std::map<int, int> count;
  for (int t = 0; t < 6000; ++t) {
    ASSERT_TRUE(r1.Score({&sc}, &a).ok());
    ++count[GreedyTopKSlots(a[0], sc.agent_mask, 1)[0]];
  }
  EXPECT_EQ(count.size(), 6u);
  for (auto& [slot, n] : count) EXPECT_NEAR(n, 1000, 150) << slot;
}

TEST(Scorers, AttributionIsZeroForIgnoredAgentsAndHighForTheLeader) {
  const auto spec = SmallSpec();
  auto policy = std::make_shared<BrakeForLeader>(spec);
  // Agent 0: leader in the path; 1: behind; 2: far to the side; 3: ahead but in another lane.
  const scene::Scene sc = MakeScene(spec, {{15, 0.3}, {-10, 0}, {5, 20}, {20, 6}});
  AttributionScorer attr(policy, 3);
  std::vector<SlotScores> out;
  ASSERT_TRUE(attr.Score({&sc, &sc}, &out).ok());
  EXPECT_EQ(attr.last_passes(), 2 * (4 + 1));  // N+1 per scene
  const double js_max = driving::JensenShannon({0.9f, 0.1f}, {0.1f, 0.9f});
  for (int b = 0; b < 2; ++b) {
    EXPECT_NEAR(out[b][SlotOf(0, spec)], js_max, 1e-9);
    EXPECT_GT(out[b][SlotOf(0, spec)], 0.3);
    for (size_t i = 1; i < 4; ++i) EXPECT_EQ(out[b][SlotOf(i, spec)], 0.0) << i;
    for (int i = 0; i < spec.max_agents; ++i) EXPECT_EQ(std::isnan(out[b][i]), sc.agent_mask[i] == 0);
  }
  EXPECT_EQ(GreedyTopKSlots(out[0], sc.agent_mask, 1), std::vector<int>({SlotOf(0, spec)}));
  // Batching does not change the scores.
  AttributionScorer one(policy, 1);
  std::vector<SlotScores> out1;
  ASSERT_TRUE(one.Score({&sc}, &out1).ok());
  for (int i = 0; i < spec.max_agents; ++i)
    if (sc.agent_mask[i]) { EXPECT_EQ(out1[0][i], out[0][i]); }
  // Two leaders: leaving either out changes nothing (the other still brakes): both score 0.
  const scene::Scene two = MakeScene(spec, {{15, 0.3}, {25, -0.5}});
  ASSERT_TRUE(attr.Score({&two}, &out).ok());
  EXPECT_EQ(out[0][SlotOf(0, spec)], 0.0);
  EXPECT_EQ(out[0][SlotOf(1, spec)], 0.0);
}

TEST(Scorers, AttributionWithTheScriptedPolicy) {
  const auto spec = SmallSpec();
  auto policy = std::make_shared<ScriptedDrivingPolicy>(spec);
  const scene::Scene sc = MakeScene(spec, {{14, 0.2}, {-8, 0}, {10, 15}});
  EXPECT_LT(policy->TargetAccel(sc), -1.0);  // slow leader 14 m ahead at 10 m/s: brake
  AttributionScorer attr(policy);
  std::vector<SlotScores> out;
  ASSERT_TRUE(attr.Score({&sc}, &out).ok());
  EXPECT_GT(out[0][SlotOf(0, spec)], 0.2);
  EXPECT_EQ(out[0][SlotOf(1, spec)], 0.0);
  EXPECT_EQ(out[0][SlotOf(2, spec)], 0.0);
  // The scripted policy ignores hidden agents entirely.
  const scene::Scene hidden = driving::ApplyVisibility(sc, {SlotOf(1, spec), SlotOf(2, spec)});
  EXPECT_GT(policy->TargetAccel(hidden), 0.0);
}

TEST(Scorers, RdarScoresPresentSlotsAndLoadsWeightFiles) {
  const auto spec = SmallSpec();
  rl::ModelOptions mo;
  mo.arch = "full_scene";
  mo.d_model = 16;
  mo.heads = 2;
  mo.mlp_hidden = 32;
  mo.head_hidden = 16;
  mo.latent_tokens = 4;
  auto model = rl::RdarModel::Create(mo, spec);
  ASSERT_TRUE(model.ok()) << model.status();
  RdarScorer r(model.value());
  EXPECT_EQ(r.name(), "rdar_full_scene");
  const scene::Scene sc = MakeScene(spec, {{15, 0.3}, {-10, 0}, {5, 20}});
  std::vector<SlotScores> a;
  ASSERT_TRUE(r.Score({&sc}, &a).ok());
  for (int i = 0; i < spec.max_agents; ++i) {
    EXPECT_EQ(std::isnan(a[0][i]), sc.agent_mask[i] == 0);
    if (sc.agent_mask[i]) { EXPECT_TRUE(std::isfinite(a[0][i])); }
  }
  EXPECT_GT(r.FlopsPerScene(3), 0);
  // A snapshot file with other weights changes the scores; the same weights in a second scorer agree.
  nn::Params<float> p = model.value()->InitParams();
  p.InitFromSeed(99);
  WeightSnapshotData snap = nn::ExportSnapshot(p, 5);
  const std::string dir = TmpDir("weights");
  ASSERT_TRUE(WriteSnapshotFile(dir + "/ckpt.bin", snap).ok());
  ASSERT_TRUE(r.LoadWeightsFile(dir + "/ckpt.bin").ok());
  EXPECT_EQ(r.weights_version(), 5u);
  std::vector<SlotScores> b;
  ASSERT_TRUE(r.Score({&sc}, &b).ok());
  EXPECT_NE(a[0][SlotOf(0, spec)], b[0][SlotOf(0, spec)]);
  ASSERT_TRUE(nn::SaveParams(p, dir + "/params.bin").ok());
  MethodOptions m;
  m.kind = "rdar";
  m.model = mo;
  // A scorer made from the method options scores like the snapshot-loaded one (`b`).
  auto expect_scores_like_b = [&](const MethodOptions& mo2) {
    auto r2 = MakeScorer(mo2, spec, nullptr);
    ASSERT_TRUE(r2.ok()) << r2.status();
    std::vector<SlotScores> c;
    ASSERT_TRUE(r2.value()->Score({&sc}, &c).ok());
    for (int i = 0; i < spec.max_agents; ++i)
      if (sc.agent_mask[i]) { EXPECT_FLOAT_EQ(static_cast<float>(b[0][i]), static_cast<float>(c[0][i])) << mo2.weights; }
  };
  m.weights = dir + "/params.bin";
  expect_scores_like_b(m);
  // Weights of another architecture are refused with a message naming the file.
  m.model.arch = "agent_features";
  auto bad = MakeScorer(m, spec, nullptr);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().ToString().find("params.bin"), std::string::npos) << bad.status();
  m.weights = dir + "/missing.bin";
  EXPECT_FALSE(MakeScorer(m, spec, nullptr).ok());
  // A run's weights folder: the newest snapshot (highest zero-padded version) is taken.
  m.model.arch = "full_scene";
  fs::create_directories(dir + "/run_weights");
  snap.version = 12;
  snap.Seal();
  ASSERT_TRUE(WriteSnapshotFile(dir + "/run_weights/rdar_full_scene-v000000000012.rdarw", snap).ok());
  nn::Params<float> q = model.value()->InitParams();
  q.InitFromSeed(5);
  const WeightSnapshotData older = nn::ExportSnapshot(q, 9);
  ASSERT_TRUE(WriteSnapshotFile(dir + "/run_weights/rdar_full_scene-v000000000009.rdarw", older).ok());
  EXPECT_EQ(ResolveWeightsFile(dir + "/run_weights").value(), dir + "/run_weights/rdar_full_scene-v000000000012.rdarw");
  m.weights = dir + "/run_weights";
  expect_scores_like_b(m);
  fs::create_directories(dir + "/empty");
  auto none = ResolveWeightsFile(dir + "/empty");
  ASSERT_FALSE(none.ok());
  EXPECT_NE(none.status().ToString().find("no .rdarw"), std::string::npos) << none.status();
  fs::remove_all(dir);
}

// ---- Method registry ---------------------------------------------------------------------------

TEST(MethodRegistry, EveryKindBuildsItsScorerAndUnknownKindsAreNamed) {
  const auto spec = SmallSpec();
  auto policy = std::make_shared<ScriptedDrivingPolicy>(spec);
  std::set<std::string> kinds;
  for (const MethodInfo& info : Methods()) {
    EXPECT_TRUE(kinds.insert(info.kind).second) << "duplicate kind " << info.kind;
    EXPECT_TRUE(info.complexity == "O(1)" || info.complexity == "O(N)" || info.complexity == "-") << info.kind;
    EXPECT_EQ(FindMethod(info.kind), &info);
    MethodOptions m;
    m.kind = info.kind;
    auto s = MakeScorer(m, spec, policy);
    ASSERT_TRUE(s.ok()) << info.kind << ": " << s.status();
    EXPECT_EQ(s.value()->shows_all(), !info.sweeps_k) << info.kind;
    if (!info.learned) { EXPECT_EQ(s.value()->name(), info.kind); }
  }
  EXPECT_EQ(FindMethod("nope"), nullptr);
  MethodOptions bad;
  bad.kind = "nope";
  const Status st = bad.Validate();
  EXPECT_EQ(st.kind(), ErrorKind::kInvalidArgument);
  EXPECT_NE(st.message().find("'nope': expected " + MethodKindList()), std::string::npos) << st.message();
  EXPECT_NE(MethodKindList().find("attribution"), std::string::npos);
  // Attribution needs π^D; the registry's factory says which method lacks it.
  MethodOptions attr;
  attr.kind = "attribution";
  attr.name = "attr_b64";
  auto a = MakeScorer(attr, spec, nullptr);
  ASSERT_FALSE(a.ok());
  EXPECT_NE(a.status().message().find("attr_b64"), std::string::npos);
}

// A renamed attribution method and no timing: the CSV and the Markdown both give O(N), the
// registry's class of its kind (the CSV used to say O(1) and the Markdown nothing).
TEST(MethodRegistry, ReportComplexityClassComesFromTheKind) {
  const std::string dir = TmpDir("registry");
  ReportInputs in;
  in.table_k = 4;
  for (const char* label : {"attr_b64", "near", "no_filter"}) {
    MethodStats m;
    m.method = label;
    m.k = std::string(label) == "no_filter" ? kAllAgents : 4;
    m.episodes = 1;
    in.stats.push_back(m);
  }
  in.method_kinds = {{"attr_b64", "attribution"}, {"near", "closest"}};  // no_filter: its label is its kind
  ASSERT_TRUE(WriteTable1Csv(in, dir + "/t.csv").ok());
  ASSERT_TRUE(WriteTable1Markdown(in, dir + "/t.md").ok());
  const auto rows = ReadCsv(dir + "/t.csv");
  ASSERT_EQ(rows.size(), 4u);
  std::map<std::string, std::string> csv;
  for (size_t i = 1; i < rows.size(); ++i) csv[rows[i][0]] = rows[i].back();
  EXPECT_EQ(csv, (std::map<std::string, std::string>{{"attr_b64", "O(N)"}, {"near", "O(1)"}, {"no_filter", "-"}}));
  std::ifstream md(dir + "/t.md");
  const std::string text((std::istreambuf_iterator<char>(md)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("| attr_b64 | 4 |"), std::string::npos) << text;
  EXPECT_NE(text.find("| O(N) |\n"), std::string::npos) << text;
  EXPECT_NE(text.find("| O(1) |\n"), std::string::npos) << text;
  EXPECT_NE(text.find("| - |\n"), std::string::npos) << text;
  fs::remove_all(dir);
}

// The plan asks the registry: a config without `methods:` gets its default kinds, a method that
// does not sweep k runs once per scenario seed at k = all.
TEST(MethodRegistry, PlanDefaultsAndKSweepFollowTheTable) {
  const std::string dir = TmpDir("regplan");
  {
    std::ofstream f(dir + "/a.yaml");
    f << "eval: {scenarios: [x], seeds_per_scenario: 2, ks: [1, 3], complexity_ns: [8]}\nsim: {backend: fake}\nscene: {max_agents: 32}\n";
  }
  auto o = EvalOptions::LoadFile(dir + "/a.yaml");
  ASSERT_TRUE(o.ok()) << o.status();
  std::vector<std::string> want;
  for (const MethodInfo& info : Methods())
    if (info.in_default_plan) want.push_back(info.kind);
  std::vector<std::string> got;
  for (const MethodOptions& m : o->methods) got.push_back(m.kind);
  EXPECT_EQ(got, want);
  EXPECT_EQ(got, (std::vector<std::string>{"closest", "random", "attribution", "no_filter"}));
  // The paired comparison's references, in the registry's rank order (not the config's).
  EXPECT_EQ(PairedReferences(o.value()), (std::vector<std::string>{"no_filter", "closest"}));
  o->methods[0].name = "near";
  EXPECT_EQ(PairedReferences(o.value()), (std::vector<std::string>{"no_filter", "near"}));
  o->methods[0].name.clear();
  auto jobs = BuildJobs(o.value());
  ASSERT_TRUE(jobs.ok()) << jobs.status();
  std::map<std::string, std::set<int>> ks;
  for (const Job& j : jobs.value())
    if (j.kind == Job::kPolicy) ks[o->methods[j.method].kind].insert(j.k);
  for (const MethodOptions& m : o->methods)
    EXPECT_EQ(ks[m.kind], (FindMethod(m.kind)->sweeps_k ? std::set<int>{1, 3} : std::set<int>{kAllAgents})) << m.kind;
  fs::remove_all(dir);
}

// ---- Metrics and result files -------------------------------------------------------------------

TEST(Metrics, WilsonAndStudentIntervals) {
  Interval w = Wilson(0, 10);
  EXPECT_NEAR(w.low, 0.0, 1e-12);
  EXPECT_NEAR(w.high, 0.2775, 1e-3);
  w = Wilson(5, 10);
  EXPECT_NEAR(w.low, 0.2366, 1e-3);
  EXPECT_NEAR(w.high, 0.7634, 1e-3);
  w = Wilson(10, 10);
  EXPECT_NEAR(w.low, 0.7225, 1e-3);
  EXPECT_NEAR(StudentT975(9), 2.262, 1e-3);
  EXPECT_NEAR(StudentT975(60), 2.000, 2e-3);
  EXPECT_NEAR(StudentT975(1000000), 1.96, 1e-3);
  const Interval m = MeanInterval({1, 2, 3, 4, 5});
  EXPECT_NEAR(m.value, 3, 1e-12);
  EXPECT_NEAR(m.high - m.value, 2.776 * std::sqrt(2.5) / std::sqrt(5.0), 1e-3);
}

// A log run (SUMO drives the ego) that ran its course.
EpisodeRecord LogRun(const std::string& scenario, uint64_t seed, double progress_m) {
  EpisodeRecord log;
  log.method = kLogMethod;
  log.scenario = scenario;
  log.seed = seed;
  log.progress_m = progress_m;
  log.done_reason = "time_limit";
  return log;
}

TEST(Metrics, AggregateCountsRatesAndProgressAgainstTheLog) {
  std::vector<EpisodeRecord> recs;
  for (int s = 0; s < 4; ++s) {
    recs.push_back(LogRun("town", s, 100));
    EpisodeRecord r;
    r.method = "closest";
    r.k = 10;
    r.scenario = "town";
    r.seed = s;
    r.collision = s == 0;
    r.red_light = s < 2;
    r.comfort_mean = 0.5 + 0.1 * s;
    r.progress_m = 50 + 10 * s;
    recs.push_back(r);
  }
  EpisodeRecord f = recs[1];
  f.seed = 9;
  f.done_reason = "sim_error: boom";
  recs.push_back(f);
  const auto stats = Aggregate(recs);
  ASSERT_EQ(stats.size(), 1u);
  const MethodStats& m = stats[0];
  EXPECT_EQ(m.episodes, 4);
  EXPECT_EQ(m.failed, 1);
  EXPECT_EQ(m.collision.count, 1);
  EXPECT_EQ(m.red_light.count, 2);
  EXPECT_NEAR(m.collision.rate.value, 0.25, 1e-12);
  EXPECT_NEAR(m.comfort.value, 0.65, 1e-12);
  EXPECT_NEAR(m.progress_ratio.value, 0.65, 1e-12);
  EXPECT_EQ(m.progress_n, 4);
  // A log run that its own collision ended after 8 m is no reference for the method's 60 m.
  for (EpisodeRecord& r : recs)
    if (r.method == kLogMethod && r.seed == 1) {
      r.progress_m = 8;
      r.collision = true;
      r.done_reason = "collision";
    }
  const MethodStats cut = Aggregate(recs)[0];
  EXPECT_EQ(cut.progress_n, 3);
  EXPECT_EQ(cut.progress_missing, 1);
  EXPECT_NEAR(cut.progress_ratio.value, (0.5 + 0.7 + 0.8) / 3, 1e-12);
  // Ratios 0, 0, 3 (two episodes that never moved): the t interval reaches below 0, a ratio of
  // distances does not (the clip came before the interval was computed and was lost).
  std::vector<EpisodeRecord> spread;
  for (uint64_t s = 0; s < 3; ++s) {
    const EpisodeRecord log = LogRun("town", s, 10);
    spread.push_back(log);
    EpisodeRecord r = log;
    r.method = "closest";
    r.k = 10;
    r.progress_m = s == 2 ? 30 : 0;
    spread.push_back(r);
  }
  const MethodStats wide = Aggregate(spread)[0];
  EXPECT_NEAR(wide.progress_ratio.value, 1.0, 1e-12);
  EXPECT_EQ(wide.progress_ratio.low, 0.0);
  EXPECT_GT(wide.progress_ratio.high, 3.0);
}

// Table 1 per scenario: a section per network in order of appearance, the log's own counts first
// (the reference a driving policy is held to), then the methods at table_k and k = all.
TEST(Results, TableByScenarioHasTheLogAndEveryMethodPerNetwork) {
  std::vector<EpisodeRecord> recs;
  for (const char* sc : {"city_b", "city_a"})
    for (uint64_t s = 0; s < 4; ++s) {
      EpisodeRecord log = LogRun(sc, s, 40);
      log.off_road = std::string(sc) == "city_b" && s == 3;
      recs.push_back(log);
      EpisodeRecord r = log;
      r.off_road = false;
      r.method = "closest";
      r.k = 10;
      r.collision = std::string(sc) == "city_a" && s < 2;
      r.progress_m = 20;
      recs.push_back(r);
      EpisodeRecord curve = r;
      curve.k = 4;  // not a Table 1 row
      recs.push_back(curve);
      EpisodeRecord all = r;
      all.method = "no_filter";
      all.k = kAllAgents;
      all.collision = false;
      all.red_light = s == 0;
      recs.push_back(all);
    }
  const std::string dir = TmpDir("byscenario");
  ASSERT_TRUE(WriteTable1ByScenario(recs, 10, dir + "/t.md").ok());
  std::ifstream in(dir + "/t.md");
  const std::string t((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const size_t b = t.find("## city_b"), a = t.find("## city_a");
  ASSERT_NE(b, std::string::npos) << t;
  ASSERT_NE(a, std::string::npos) << t;
  EXPECT_LT(b, a) << "order of first appearance";
  const std::string sec_b = t.substr(b, a - b), sec_a = t.substr(a);
  EXPECT_NE(sec_b.find("| log | all | 4 | 0.00 [0.00, 48.99]"), std::string::npos) << sec_b;
  EXPECT_NE(sec_b.find("(0) | 1 | 0 | 0 | 1 |"), std::string::npos) << "the log's off-road in city_b:\n" << sec_b;
  EXPECT_NE(sec_a.find("| closest | 10 | 4 | 50.00"), std::string::npos) << sec_a;
  EXPECT_NE(sec_a.find("(2) | 0 | 0 | 0 | 0.500"), std::string::npos) << sec_a;
  EXPECT_NE(sec_a.find("| no_filter | all | 4 | 0.00"), std::string::npos) << sec_a;
  EXPECT_EQ(sec_a.find("| closest | 4 |"), std::string::npos) << "only table_k and k = all:\n" << sec_a;
  fs::remove_all(dir);
}

// The paired comparison from a hand-made episodes file: 14 pairs; RDAR collides alone on 10, no
// filter alone on 1, both on 1; one pair failed for RDAR (not counted), one exists only for no
// filter (not paired). Closest at k = 10 is a reference too; no filter's own row is compared
// against closest.
TEST(Results, PairedCollisionsFromAnEpisodesFile) {
  const std::string dir = TmpDir("paired");
  {
    std::ofstream f(dir + "/episodes.jsonl");
    auto put = [&](const std::string& m, int k, uint64_t seed, bool coll, const std::string& why = "time_limit") {
      EpisodeRecord r;
      r.method = m;
      r.k = k;
      r.scenario = "town";
      r.seed = seed;
      r.steps = 50;
      r.collision = coll;
      r.done_reason = coll ? "collision" : why;
      f << ToJsonLine(r) << "\n";
    };
    for (uint64_t seed = 0; seed < 14; ++seed) {
      put("rdar_full_scene", 10, seed, seed < 10 || seed == 11);
      put("no_filter", kAllAgents, seed, seed == 10 || seed == 11);
      put("closest", 10, seed, seed < 12);
    }
    put("rdar_full_scene", 10, 20, false, "sim_error: boom");
    put("no_filter", kAllAgents, 20, true);
    put("no_filter", kAllAgents, 21, true);
    put("log", kAllAgents, 0, false);
  }
  auto recs = ReadResults(dir + "/episodes.jsonl");
  ASSERT_TRUE(recs.ok()) << recs.status();
  const auto paired = PairedCollisions(*recs, 10, {"no_filter", "closest"});
  auto find = [&](const std::string& m, const std::string& ref) -> const PairedStat* {
    for (const auto& p : paired)
      if (p.method == m && p.reference == ref) return &p;
    return nullptr;
  };
  const PairedStat* r = find("rdar_full_scene", "no_filter");
  ASSERT_NE(r, nullptr);
  EXPECT_EQ(r->pairs, 14);
  EXPECT_EQ(r->method_only, 10);
  EXPECT_EQ(r->reference_only, 1);
  EXPECT_NEAR(r->p_value, 2.0 * 12 / 2048, 1e-12);  // P(X ≤ 1), X ~ Bin(11, 1/2), two-sided
  // Rates on the 14 pairs: 11 / 14 against 2 / 14; Var(ln R) = (10 + 1) / (11 · 2).
  EXPECT_EQ(r->both, 1);
  EXPECT_NEAR(r->ratio, 5.5, 1e-12);
  EXPECT_NEAR(r->ratio_low, 5.5 * std::exp(-1.96 * std::sqrt(0.5)), 2e-4);
  EXPECT_NEAR(r->ratio_high, 5.5 * std::exp(1.96 * std::sqrt(0.5)), 2e-3);
  const PairedStat* c = find("rdar_full_scene", "closest");
  ASSERT_NE(c, nullptr);
  EXPECT_EQ(c->method_only, 0);
  EXPECT_EQ(c->reference_only, 1);  // seed 10
  EXPECT_DOUBLE_EQ(c->p_value, 1.0);
  EXPECT_NEAR(c->ratio, 11.0 / 12, 1e-12);
  EXPECT_LT(c->ratio_low, c->ratio);
  EXPECT_GT(c->ratio_high, c->ratio);
  EXPECT_LT(c->ratio_high, 1.2) << "the pairs agree but on one: a narrow interval";
  // No discordant pair: the interval keeps a width (0.5 added to both discordant counts).
  PairedStat same;
  same.pairs = 100;
  same.both = 5;
  SetPairedRatio(&same);
  EXPECT_DOUBLE_EQ(same.ratio, 1.0);
  EXPECT_NEAR(same.ratio_low, std::exp(-1.96 * std::sqrt(1.0 / (5.5 * 5.5))), 1e-3);
  EXPECT_GT(same.ratio_high, 1.3);
  // Undefined ratios: a reference that never collided; a method that never did (no interval).
  PairedStat none;
  none.pairs = 5;
  none.method_only = 2;
  SetPairedRatio(&none);
  EXPECT_TRUE(std::isnan(none.ratio));
  none.method_only = 0;
  none.reference_only = 3;
  SetPairedRatio(&none);
  EXPECT_DOUBLE_EQ(none.ratio, 0.0);
  EXPECT_TRUE(std::isnan(none.ratio_low));
  const PairedStat* n = find("no_filter", "closest");
  ASSERT_NE(n, nullptr);
  EXPECT_EQ(n->pairs, 14);  // seeds 0–13: closest has no seed 20 or 21
  EXPECT_EQ(find("no_filter", "no_filter"), nullptr);
  EXPECT_EQ(find("log", "no_filter"), nullptr);
  EXPECT_DOUBLE_EQ(SignTestP(5, 0), 2.0 / 32);
  EXPECT_DOUBLE_EQ(SignTestP(0, 0), 1.0);
  EXPECT_GT(SignTestP(3000, 2900), 0.05);
  EXPECT_LT(SignTestP(3000, 2500), 1e-9);
  // The report writes the comparison under Table 1 and as CSV.
  ReportInputs in;
  in.stats = Aggregate(*recs);
  in.paired = paired;
  ASSERT_TRUE(WriteTable1Markdown(in, dir + "/table1.md").ok());
  ASSERT_TRUE(WritePairedCsv(in, dir + "/paired.csv").ok());
  std::ifstream md(dir + "/table1.md");
  const std::string text((std::istreambuf_iterator<char>(md)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("| rdar_full_scene | 10 | no_filter | 14 | 10 | 1 | 0.0117 | 5.50 [1.38, 21.99] |"), std::string::npos) << text;
  const auto csv = ReadCsv(dir + "/paired.csv");
  ASSERT_EQ(csv.size(), paired.size() + 1);
  ASSERT_EQ(csv[0].size(), 11u);
  EXPECT_EQ(csv[0][8], "ratio");
}

TEST(Results, JsonLinesRoundTripAndTornTail) {
  EpisodeRecord r;
  r.method = "rdar_full_scene";
  r.k = 10;
  r.scenario = "/tmp/a \"b\"/scenario.sumocfg";
  r.seed = 18446744073709551615ull;
  r.steps = 50;
  r.collision = true;
  r.comfort_mean = 0.123456789012345;
  r.progress_m = 87.5;
  r.done_reason = "collision";
  auto back = FromJsonLine(ToJsonLine(r));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->Key(), r.Key());
  EXPECT_EQ(back->seed, r.seed);
  EXPECT_TRUE(back->collision);
  EXPECT_EQ(back->comfort_mean, r.comfort_mean);
  const std::string dir = TmpDir("jsonl");
  {
    std::ofstream f(dir + "/e.jsonl");
    f << ToJsonLine(r) << "\n";
    r.seed = 3;
    const std::string l = ToJsonLine(r);
    f << l << "\n" << l.substr(0, l.size() / 2);  // torn write
  }
  int skipped = 0;
  auto all = ReadResults(dir + "/e.jsonl", &skipped);
  ASSERT_TRUE(all.ok()) << all.status();
  EXPECT_EQ(all->size(), 2u);
  EXPECT_EQ(skipped, 1);
  {
    std::ofstream f(dir + "/bad.jsonl");
    f << "garbage\n" << ToJsonLine(r) << "\n";
  }
  auto bad = ReadResults(dir + "/bad.jsonl");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().ToString().find("bad.jsonl:1"), std::string::npos) << bad.status();
  fs::remove_all(dir);
}

// Integer fields that are not integers of their type are Corruption, not a cast (a k of 8.9e20 was
// undefined behaviour in the cast to int; found by fuzz_episodes).
TEST(Results, IntegerFieldsOutOfTheirTypeAreCorruption) {
  EpisodeRecord rec;
  rec.method = "closest";
  rec.k = 4;
  rec.scenario = "town";
  rec.seed = 7;
  const std::string good = ToJsonLine(rec);
  ASSERT_TRUE(FromJsonLine(good).ok());
  for (const auto& [from, to] : std::vector<std::pair<std::string, std::string>>{{"\"k\":4", "\"k\":888888888888888888880"},
                                                                                 {"\"k\":4", "\"k\":4.5"},
                                                                                 {"\"k\":4", "\"k\":3000000000"},
                                                                                 {"\"seed\":7", "\"seed\":-1"},
                                                                                 {"\"steps\":0", "\"steps\":\"0\""}}) {
    std::string bad = good;
    const auto at = bad.find(from);
    ASSERT_NE(at, std::string::npos) << from << " in " << good;
    bad.replace(at, from.size(), to);
    const auto r = FromJsonLine(bad);
    EXPECT_TRUE(r.status().IsCorruption()) << bad;
  }
}

TEST(Results, ReadsLinesOfTheFormatStringWriter) {
  // A line of an episodes.jsonl written before the JSON library (fmt, %.17g): still read, with
  // the same values, so `rdar_eval` resumes runs started by older builds.
  const std::string old =
      "{\"method\":\"closest\",\"k\":4,\"scenario\":\"/tmp/wt18_eval/scen/eval/town_524288\",\"seed\":5767168000,\"steps\":26,"
      "\"collision\":1,\"off_road\":0,\"red_light\":0,\"stop_line\":0,\"comfort_mean\":0.94771467083295058,"
      "\"progress_m\":54.994000000000028,\"total_reward\":9.5243725878273935,\"done_reason\":\"collision\","
      "\"mean_present\":121.38461538461539,\"mean_visible\":4,\"score_s_per_step\":1.8897384615384618e-05,\"wall_s\":25.6227}";
  auto r = FromJsonLine(old);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->Key(), EpisodeKey("closest", 4, "/tmp/wt18_eval/scen/eval/town_524288", 5767168000ull));
  EXPECT_TRUE(r->collision);
  EXPECT_FALSE(r->off_road);
  EXPECT_EQ(r->comfort_mean, 0.94771467083295058);
  EXPECT_EQ(r->progress_m, 54.994000000000028);
  EXPECT_EQ(r->mean_present, 121.38461538461539);
  EXPECT_EQ(r->limit_progress, -1.0);  // not in files of that time
  // Written again: the same keys in the same order, the same values.
  auto again = FromJsonLine(ToJsonLine(*r));
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(ToJsonLine(*again), ToJsonLine(*r));
  const Json j = ParseJson(ToJsonLine(*r));
  std::vector<std::string> keys;
  for (auto it = j.begin(); it != j.end(); ++it) keys.push_back(it.key());
  EXPECT_EQ(keys, (std::vector<std::string>{"method", "k", "scenario", "seed", "steps", "collision", "off_road", "red_light",
                                             "stop_line", "comfort_mean", "progress_m", "limit_progress", "total_reward", "done_reason",
                                             "mean_present", "mean_visible", "score_s_per_step", "wall_s"}));
}

// ---- Pictures -------------------------------------------------------------------------------------

TEST(Pictures, EgoInBlackAndRelevanceDots) {
  const auto spec = SmallSpec();
  const scene::Scene sc = MakeScene(spec, {{15, 0.3}, {-10, 0}, {5, 20}, {25, -3}});
  ClosestScorer c;
  std::vector<SlotScores> s;
  ASSERT_TRUE(c.Score({&sc}, &s).ok());
  const std::vector<int> vis = GreedyTopKSlots(s[0], sc.agent_mask, 3);
  const std::string dir = TmpDir("pic");
  PictureOptions po;
  po.title = "closest, k = 3";
  ASSERT_TRUE(WriteScenePng(spec, sc, s[0], vis, po, dir + "/scene.png").ok());
  const Png p = ReadPng(dir + "/scene.png");
  ASSERT_EQ(p.w, 800);
  ASSERT_EQ(p.h, 800);
  // The ego (black box) sits at the ego position: forward_m below the picture centre.
  const double scale = 800 / (2 * po.view_m);
  const int ex = 400, ey = static_cast<int>(400 + po.forward_m * scale);
  EXPECT_EQ(p.px[static_cast<size_t>(ey) * p.w + ex], 0x000000u);
  // The top agent (nearest: (5, 20)? no — (-10,0) is 10 m, (15,0.3) 15 m, (5,20) 20.6 m) gets a red dot:
  // agent (-10, 0) is drawn 10 m behind the ego, i.e. further down.
  const int rx = 400, ry = static_cast<int>(400 + (po.forward_m + 10) * scale);
  const uint32_t red = p.px[static_cast<size_t>(ry) * p.w + rx];
  EXPECT_GT((red >> 16) & 255, 180u);
  EXPECT_LT((red >> 8) & 255, 60u);
  // The lowest of the three shown is light blue; the unshown agent (25, -3) has no dot.
  const int bx = static_cast<int>(400 - 20 * scale), by = static_cast<int>(400 - (5 - po.forward_m) * scale);
  const uint32_t blue = p.px[static_cast<size_t>(by) * p.w + bx];
  EXPECT_GT(blue & 255, 200u);
  EXPECT_LT((blue >> 16) & 255, 170u);
  // Legend colour bar: red and light-blue pixels exist; lanes drawn (grey).
  EXPECT_GT(CountPixels(p, [](int r, int g, int b) { return r > 180 && g < 60 && b < 60; }), 200);
  EXPECT_GT(CountPixels(p, [](int r, int g, int b) { return r == g && g == b && r >= 195 && r <= 202; }), 1000);
  fs::remove_all(dir);
}

// ---- A tiny evaluation on the fake simulator ------------------------------------------------------

namespace {

std::string WriteFakeConfig(const std::string& dir, int seeds, int steps) {
  const std::string path = dir + "/eval.yaml";
  std::ofstream f(path);
  f << "sim: {backend: fake}\n"
       "eval:\n"
       "  scenarios: [fake_road]\n"
    << "  seeds_per_scenario: " << seeds << "\n"
    << "  episode_steps: " << steps << "\n"
    << "  ks: [1, 4, 10]\n"
       "  table_k: 10\n"
       "  workers: 2\n"
       "  complexity_ns: [4, 16, 32]\n"
       "  complexity_reps: 2\n"
       "  pictures: {method: closest, k: 4, frames: 3, every: 2}\n"
       "methods:\n"
       "  - {kind: closest}\n"
       "  - {kind: random, seed: 3}\n"
       "  - {kind: attribution}\n"
       "  - {kind: rdar, name: rdar_untrained, model: {arch: agent_features, d_model: 16, heads: 2, mlp_hidden: 32, head_hidden: 16, latent_tokens: 2}}\n"
       "  - {kind: no_filter}\n"
       "scene: {max_agents: 32, max_road: 16}\n"
       "fake: {num_cars: 30, num_pedestrians: 20}\n";
  return path;
}

}  // namespace

TEST(TinyEvaluation, FakeSimulatorGivesAWellFormedReport) {
  const std::string dir = TmpDir("tiny");
  auto o = EvalOptions::LoadFile(WriteFakeConfig(dir, 2, 40));
  ASSERT_TRUE(o.ok()) << o.status();
  o->out_dir = dir;
  auto jobs = BuildJobs(o.value());
  ASSERT_TRUE(jobs.ok());
  // 2 seeds × (log + 4 methods × 3 k + no filter) jobs.
  EXPECT_EQ(jobs->size(), 2u * (1 + 4 * 3 + 1));
  auto fake = sim::FakeSimulator::Create(o->sim, sim::FakeOptions{30, 20, -1});
  ASSERT_TRUE(fake.ok());
  double flops = -1;
  auto policy = MakeDrivingPolicy(o->driving, o->sim.scene, &flops);
  ASSERT_TRUE(policy.ok());
  JobExecutor exec(o.value(), fake.value().get(), policy.value(), flops);
  std::vector<EpisodeRecord> recs;
  for (const Job& j : jobs.value()) {
    auto r = exec.Run(j);
    ASSERT_TRUE(r.ok()) << j.Key(o.value()) << ": " << r.status();
    EXPECT_EQ(r->Key(), j.Key(o.value()));
    EXPECT_GT(r->steps, 0);
    if (j.kind == Job::kPolicy && o->methods[j.method].kind != "no_filter") { EXPECT_LE(r->mean_visible, j.k + 1e-9); }
    recs.push_back(r.value());
  }
  // Scorer use is visible in the records: no filter shows every agent, k = 1 shows one.
  for (const EpisodeRecord& r : recs) {
    if (r.method == "no_filter") { EXPECT_NEAR(r.mean_visible, r.mean_present, 1e-9); }
    if (r.k == 1) { EXPECT_LE(r.mean_visible, 1.0); }
  }
  ReportInputs in;
  in.stats = Aggregate(recs);
  in.table_k = 10;
  for (const MethodOptions& m : o->methods) in.method_kinds[m.Label()] = m.kind;
  std::vector<std::unique_ptr<RelevanceScorer>> owned;
  std::vector<TimedMethod> timed;
  for (int m : {2, 3}) {
    owned.push_back(MakeScorer(o->methods[m], o->sim.scene, policy.value(), flops).value());
    timed.push_back({o->methods[m].Label(), o->methods[m].kind, owned.back().get()});
  }
  auto cx = MeasureComplexity(timed, o->sim.scene, o->complexity_ns, 2);
  ASSERT_TRUE(cx.ok()) << cx.status();
  in.complexity = cx.value();
  ASSERT_TRUE(WriteTable1Csv(in, dir + "/table1.csv").ok());
  ASSERT_TRUE(WriteTable1Markdown(in, dir + "/table1.md").ok());
  ASSERT_TRUE(WriteMetricsVsK(in, dir + "/fig4.png").ok());
  ASSERT_TRUE(WriteComplexityPlot(in.complexity, dir + "/complexity.png").ok());
  // CSV: header + one row per method at k = 10 + the no-filter row; numbers within their ranges.
  const auto rows = ReadCsv(dir + "/table1.csv");
  ASSERT_EQ(rows.size(), 1u + 4 + 1);
  const auto& head = rows[0];
  auto col = [&](const std::string& name) {
    const auto it = std::find(head.begin(), head.end(), name);
    EXPECT_NE(it, head.end()) << name;
    return static_cast<size_t>(it - head.begin());
  };
  std::set<std::string> methods;
  for (size_t i = 1; i < rows.size(); ++i) {
    ASSERT_EQ(rows[i].size(), head.size()) << i;
    methods.insert(rows[i][0]);
    EXPECT_EQ(rows[i][col("k")], rows[i][0] == "no_filter" ? "all" : "10");
    EXPECT_EQ(std::stoi(rows[i][col("episodes")]), 2);
    for (const char* r : {"collision", "off_road", "traffic_light", "stop_line"}) {
      const double p = std::stod(rows[i][col(std::string(r) + "_pct")]), lo = std::stod(rows[i][col(std::string(r) + "_lo")]),
                   hi = std::stod(rows[i][col(std::string(r) + "_hi")]);
      const int n = std::stoi(rows[i][col(std::string(r) + "_count")]);
      EXPECT_NEAR(p, 100.0 * n / 2, 1e-3);
      EXPECT_LE(lo, p + 1e-9);
      EXPECT_GE(hi, p - 1e-9);
      EXPECT_GT(hi, 0);  // Wilson upper bound of n = 2 is never 0
    }
    const double comfort = std::stod(rows[i][col("comfort")]);
    EXPECT_GE(comfort, 0);
    EXPECT_LE(comfort, 1);
    const double pr = std::stod(rows[i][col("progress_ratio")]);
    EXPECT_GT(pr, 0.0);
    EXPECT_LT(pr, 5);
  }
  EXPECT_EQ(methods, (std::set<std::string>{"closest", "random", "attribution", "rdar_untrained", "no_filter"}));
  for (size_t i = 1; i < rows.size(); ++i)
    EXPECT_EQ(rows[i][col("complexity")], rows[i][0] == "attribution" ? "O(N)" : rows[i][0] == "no_filter" ? "-" : "O(1)") << rows[i][0];
  std::ifstream md(dir + "/table1.md");
  std::string md_text((std::istreambuf_iterator<char>(md)), std::istreambuf_iterator<char>());
  EXPECT_NE(md_text.find("| attribution | 10 | 2 |"), std::string::npos) << md_text;
  // The Markdown's complexity cell starts with the CSV's class, for every row (closest and random
  // were not timed: the class is the registry's, not the timing's).
  for (size_t i = 1; i < rows.size(); ++i) {
    const std::string row_start = fmt::format("| {} | {} |", rows[i][0], rows[i][col("k")]);
    const size_t at = md_text.find(row_start);
    ASSERT_NE(at, std::string::npos) << row_start;
    const std::string line = md_text.substr(at, md_text.find('\n', at) - at);
    const std::string cell = line.substr(line.rfind('|', line.size() - 2) + 2);
    EXPECT_EQ(cell.rfind(rows[i][col("complexity")], 0), 0u) << line;
  }
  // Figures: the right size and actually drawn (many coloured, non-white pixels).
  const Png fig = ReadPng(dir + "/fig4.png");
  EXPECT_EQ(fig.w, 3 * 460);
  EXPECT_GE(fig.h, 2 * 320);
  EXPECT_GT(CountPixels(fig, [](int r, int g, int b) { return std::max({r, g, b}) - std::min({r, g, b}) > 60; }), 2000);
  const Png cpx = ReadPng(dir + "/complexity.png");
  EXPECT_GT(cpx.w, 500);
  // Attribution costs grow with N (N+1 passes), RDAR's is flat in FLOPs.
  double a4 = 0, a32 = 0;
  for (const ComplexityPoint& c : in.complexity) {
    if (c.method == "attribution" && c.n == 4) a4 = c.flops;
    if (c.method == "attribution" && c.n == 32) a32 = c.flops;
  }
  // (N + 1) passes of π^D over N agents each.
  EXPECT_NEAR(a32 / a4, policy.value()->FlopsPerScene(32) * 33.0 / (policy.value()->FlopsPerScene(4) * 5.0), 1e-6 * a32 / a4);
  EXPECT_GT(a32 / a4, 33.0 / 5.0);
  // Pictures of one episode.
  auto frames = exec.RunPictures(dir + "/pictures");
  ASSERT_TRUE(frames.ok()) << frames.status();
  EXPECT_EQ(frames.value(), 3);
  const Png f0 = ReadPng(dir + "/pictures/frame_000.png");
  EXPECT_EQ(f0.w, 800);
  EXPECT_GT(CountPixels(f0, [](int r, int g, int b) { return r == 0 && g == 0 && b == 0; }), 100);  // the ego
  EXPECT_TRUE(fs::exists(dir + "/pictures/frame_002.png"));
  EXPECT_FALSE(fs::exists(dir + "/pictures/frame_003.png"));
  fs::remove_all(dir);
}

// curve_episodes: Table 1's k on every scenario seed, the other ks (the curves) on the first n;
// the curve subset is what Fig. 4 aggregates, for every k alike.
TEST(TinyEvaluation, CurvesOnASubsetTableOnAll) {
  const std::string dir = TmpDir("curve");
  auto o = EvalOptions::LoadFile(WriteFakeConfig(dir, 3, 20));
  ASSERT_TRUE(o.ok()) << o.status();
  o->curve_episodes = 1;
  ASSERT_TRUE(o->Validate().ok());
  auto jobs = BuildJobs(o.value());
  ASSERT_TRUE(jobs.ok());
  // 3 seeds × (log + 4 methods at k = 10 + no filter) + 1 seed × 4 methods × the 2 other ks.
  EXPECT_EQ(jobs->size(), 3u * (1 + 4 + 1) + 4u * 2);
  std::map<uint64_t, std::set<int>> ks_of_seed;
  for (const Job& j : jobs.value())
    if (j.kind == Job::kPolicy) ks_of_seed[j.seed].insert(j.k);
  ASSERT_EQ(ks_of_seed.size(), 3u);
  EXPECT_EQ(ks_of_seed.begin()->second, (std::set<int>{1, 4, 10, kAllAgents}));
  EXPECT_EQ(ks_of_seed.rbegin()->second, (std::set<int>{10, kAllAgents}));
  std::vector<EpisodeRecord> recs;
  for (const Job& j : jobs.value()) {
    EpisodeRecord r;
    r.method = j.kind == Job::kLog ? kLogMethod : o->methods[j.method].kind;
    r.k = j.k;
    r.scenario = j.scenario;
    r.seed = j.seed;
    recs.push_back(r);
  }
  auto subset = CurveRecords(o.value(), recs);
  ASSERT_TRUE(subset.ok()) << subset.status();
  EXPECT_EQ(subset->size(), 1u + 4 * 3 + 1);
  for (const EpisodeRecord& r : subset.value()) EXPECT_EQ(r.seed, ks_of_seed.begin()->first);
  o->curve_episodes = -2;
  EXPECT_FALSE(o->Validate().ok());
  fs::remove_all(dir);
}

// table_first (the default): every episode's Table 1 jobs come before any other k, so a run cut
// short has Table 1 on all its finished pairs; the same jobs either way, only the order differs.
TEST(TinyEvaluation, TableJobsOfEveryEpisodeComeFirst) {
  const std::string dir = TmpDir("order");
  auto o = EvalOptions::LoadFile(WriteFakeConfig(dir, 3, 20));
  ASSERT_TRUE(o.ok()) << o.status();
  ASSERT_TRUE(o->table_first);
  auto first = BuildJobs(o.value());
  ASSERT_TRUE(first.ok()) << first.status();
  auto is_table = [&](const Job& j) { return j.kind == Job::kLog || j.k == kAllAgents || j.k == o->table_k; };
  const size_t n_table = static_cast<size_t>(std::count_if(first->begin(), first->end(), is_table));
  ASSERT_EQ(n_table, 3u * (1 + 4 + 1));
  for (size_t i = 0; i < first->size(); ++i) EXPECT_EQ(is_table((*first)[i]), i < n_table) << "job " << i;
  // Within the table part, episode by episode (the warm-up state of a seed is reused at once).
  EXPECT_EQ((*first)[0].seed, (*first)[5].seed);
  EXPECT_NE((*first)[0].seed, (*first)[6].seed);
  o->table_first = false;
  auto mixed = BuildJobs(o.value());
  ASSERT_TRUE(mixed.ok());
  EXPECT_FALSE(is_table((*mixed)[2])) << "episode-major: the first seed's other ks come before the second seed";
  std::multiset<std::string> a, b;
  for (const Job& j : first.value()) a.insert(j.Key(o.value()));
  for (const Job& j : mixed.value()) b.insert(j.Key(o.value()));
  EXPECT_EQ(a, b);
  fs::remove_all(dir);
}

// A method with `curves: false` runs at table_k only, on every scenario seed (its Table 1 row), and
// has no curve against k in the report: the curve subset leaves it out.
TEST(TinyEvaluation, AMethodWithoutCurvesRunsAtTheTableKOnly) {
  const std::string dir = TmpDir("nocurve");
  const std::string path = WriteFakeConfig(dir, 3, 20);
  {
    std::ifstream in(path);
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const std::string from = "  - {kind: random, seed: 3}\n";
    ASSERT_NE(text.find(from), std::string::npos);
    text.replace(text.find(from), from.size(), "  - {kind: random, seed: 3, curves: false}\n");
    std::ofstream(path, std::ios::trunc) << text;
  }
  auto o = EvalOptions::LoadFile(path);
  ASSERT_TRUE(o.ok()) << o.status();
  ASSERT_FALSE(o->methods[1].curves);
  auto jobs = BuildJobs(o.value());
  ASSERT_TRUE(jobs.ok()) << jobs.status();
  std::map<std::string, std::multiset<int>> ks;
  std::vector<EpisodeRecord> recs;
  for (const Job& j : jobs.value()) {
    if (j.kind == Job::kPolicy) ks[o->methods[j.method].kind].insert(j.k);
    EpisodeRecord r;
    r.method = j.kind == Job::kLog ? kLogMethod : o->methods[j.method].Label();
    r.k = j.k;
    r.scenario = j.scenario;
    r.seed = j.seed;
    r.steps = 20;
    recs.push_back(r);
  }
  EXPECT_EQ(ks["random"], (std::multiset<int>{10, 10, 10}));
  EXPECT_EQ(ks["closest"], (std::multiset<int>{1, 1, 1, 4, 4, 4, 10, 10, 10}));
  // 3 seeds × (log + closest, attribution, rdar at 3 ks + random at k = 10 + no filter).
  EXPECT_EQ(jobs->size(), 3u * (1 + 3 * 3 + 1 + 1));
  o->out_dir = dir + "/run";
  o->complexity_ns.clear();
  ASSERT_TRUE(WriteReportFolder(o.value(), recs).ok());
  std::ifstream table(dir + "/run/report/table1.md");
  std::string t((std::istreambuf_iterator<char>(table)), std::istreambuf_iterator<char>());
  EXPECT_NE(t.find("random"), std::string::npos) << "its Table 1 row";
  std::ifstream curves(dir + "/run/report/metrics_vs_k.csv");
  std::string c((std::istreambuf_iterator<char>(curves)), std::istreambuf_iterator<char>());
  EXPECT_NE(c.find("closest"), std::string::npos) << c;
  EXPECT_EQ(c.find("random"), std::string::npos) << "no curve for a method without curves:\n" << c;
  fs::remove_all(dir);
}

TEST(TinyEvaluation, ConfigErrorsNameTheKey) {
  const std::string dir = TmpDir("cfg");
  {
    std::ofstream f(dir + "/a.yaml");
    f << "eval: {scenarios: [x], ks: [1, 500]}\nsim: {backend: fake}\nscene: {max_agents: 32}\n";
  }
  auto a = EvalOptions::LoadFile(dir + "/a.yaml");
  ASSERT_FALSE(a.ok());
  EXPECT_NE(a.status().ToString().find("eval.ks[1]"), std::string::npos) << a.status();
  {
    std::ofstream f(dir + "/b.yaml");
    f << "eval: {scenarios: [x], workerz: 3}\nsim: {backend: fake}\n";
  }
  auto b = EvalOptions::LoadFile(dir + "/b.yaml");
  ASSERT_FALSE(b.ok());
  EXPECT_NE(b.status().ToString().find("workerz"), std::string::npos) << b.status();
  {
    std::ofstream f(dir + "/c.yaml");
    f << "eval: {simulator: fake, scenarios: [x]}\nmethods:\n  - {kind: closest}\n  - {kind: oracle}\n";
  }
  auto c = EvalOptions::LoadFile(dir + "/c.yaml");
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.status().ToString().find("methods[1]"), std::string::npos) << c.status();
  // The simulator setting's old name is still read, unless it contradicts the new one.
  {
    std::ofstream f(dir + "/d.yaml");
    f << "eval: {simulator: fake, scenarios: [x]}\n";
  }
  auto d = EvalOptions::LoadFile(dir + "/d.yaml");
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->sim.backend, "fake");
  {
    std::ofstream f(dir + "/e.yaml");
    f << "eval: {simulator: fake, scenarios: [x]}\nsim: {backend: sumo}\n";
  }
  auto e = EvalOptions::LoadFile(dir + "/e.yaml");
  ASSERT_FALSE(e.ok());
  EXPECT_NE(e.status().ToString().find("eval.simulator"), std::string::npos) << e.status();
  EXPECT_NE(e.status().ToString().find("sim.backend"), std::string::npos) << e.status();
  fs::remove_all(dir);
}

// ---- The command: a killed run resumes to the same results as an uninterrupted one ---------------

namespace {

const std::string kEvalBin = std::string(RDAR_BINARY_DIR) + "/bin/rdar_eval";

int RunCommand(const std::vector<std::string>& args, double kill_after_s = -1, const std::string& watch = "", size_t kill_at_lines = 0) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    std::vector<char*> argv;
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execv(args[0].c_str(), argv.data());
    ::_exit(127);
  }
  if (kill_after_s > 0) {
    const auto t0 = std::chrono::steady_clock::now();
    for (;;) {
      int st = 0;
      if (::waitpid(pid, &st, WNOHANG) == pid) return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      size_t lines = 0;
      std::ifstream f(watch);
      std::string l;
      while (std::getline(f, l)) ++lines;
      if (lines >= kill_at_lines || std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > kill_after_s) {
        ::kill(pid, SIGKILL);  // no chance to clean up: workers die with their parent (PDEATHSIG)
        ::waitpid(pid, &st, 0);
        return -9;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  int st = 0;
  ::waitpid(pid, &st, 0);
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

std::map<std::string, EpisodeRecord> ByKey(const std::string& path) {
  std::map<std::string, EpisodeRecord> m;
  auto r = ReadResults(path);
  EXPECT_TRUE(r.ok()) << r.status();
  if (r.ok())
    for (const EpisodeRecord& e : r.value()) m[e.Key()] = e;
  return m;
}

}  // namespace

TEST(Command, KilledRunResumesToTheSameResults) {
  if (!fs::exists(kEvalBin)) GTEST_SKIP() << kEvalBin << " not built (build target rdar_eval)";
  const std::string dir = TmpDir("cmd");
  const std::string cfg = WriteFakeConfig(dir, 3, 30);
  const std::string a = dir + "/uninterrupted", b = dir + "/resumed";
  ASSERT_EQ(RunCommand({kEvalBin, "--config", cfg, "--out", a, "--workers", "2"}), 0);
  // Killed after a few episodes (SIGKILL of the master), then resumed twice (the second is a no-op).
  const int killed = RunCommand({kEvalBin, "--config", cfg, "--out", b, "--workers", "2", "--no-pictures"}, 60.0, b + "/episodes.jsonl", 9);
  ASSERT_EQ(killed, -9) << "the run finished before it could be killed";
  const size_t partial = ByKey(b + "/episodes.jsonl").size();
  EXPECT_GE(partial, 9u);
  ASSERT_EQ(RunCommand({kEvalBin, "--config", cfg, "--out", b, "--workers", "2"}), 0);
  ASSERT_EQ(RunCommand({kEvalBin, "--config", cfg, "--out", b, "--workers", "2"}), 0);
  const auto ra = ByKey(a + "/episodes.jsonl"), rb = ByKey(b + "/episodes.jsonl");
  EXPECT_EQ(ra.size(), 3u * (1 + 4 * 3 + 1));
  ASSERT_EQ(ra.size(), rb.size());
  {
    // No episode was run twice: the file has exactly one line per key.
    std::ifstream f(b + "/episodes.jsonl");
    size_t lines = 0;
    std::string l;
    while (std::getline(f, l)) lines += !l.empty();
    EXPECT_EQ(lines, rb.size());
  }
  for (const auto& [key, x] : ra) {
    ASSERT_TRUE(rb.count(key)) << key;
    const EpisodeRecord& y = rb.at(key);
    EXPECT_EQ(x.steps, y.steps) << key;
    EXPECT_EQ(x.collision, y.collision) << key;
    EXPECT_EQ(x.off_road, y.off_road) << key;
    EXPECT_EQ(x.red_light, y.red_light) << key;
    EXPECT_EQ(x.stop_line, y.stop_line) << key;
    EXPECT_EQ(x.comfort_mean, y.comfort_mean) << key;
    EXPECT_EQ(x.progress_m, y.progress_m) << key;
    EXPECT_EQ(x.done_reason, y.done_reason) << key;
  }
  // Both reports have the same Table 1 numbers (the complexity timing column aside).
  const auto ta = ReadCsv(a + "/report/table1.csv"), tb = ReadCsv(b + "/report/table1.csv");
  ASSERT_EQ(ta.size(), tb.size());
  ASSERT_GT(ta.size(), 1u);
  for (size_t i = 0; i < ta.size(); ++i)
    for (size_t c = 0; c < ta[i].size(); ++c)
      if (ta[0][c] != "score_ms_per_step" && ta[0][c] != "complexity") { EXPECT_EQ(ta[i][c], tb[i][c]) << i << "," << ta[0][c]; }
  EXPECT_TRUE(fs::exists(a + "/report/metrics_vs_k.png"));
  EXPECT_TRUE(fs::exists(a + "/report/complexity.png"));
  EXPECT_TRUE(fs::exists(a + "/report/pictures/frame_000.png"));
  EXPECT_TRUE(fs::exists(b + "/report/pictures/frame_000.png"));
  // --help works and names the options.
  fs::remove_all(dir);
}

// ---- Real city (SUMO) -----------------------------------------------------------------------------

TEST(RealCity, Ingolstadt7EpisodeAndLogRun) {
  const std::string cfg = std::string(RDAR_SHARED_DIR) + "/scenarios/ingolstadt7/ingolstadt7.sumocfg";
  if (!fs::exists(cfg)) GTEST_SKIP() << "SKIP: " << cfg << " not found (the shared scenarios folder is absent)";
  const std::string dir = TmpDir("city");
  {
    std::ofstream f(dir + "/eval.yaml");
    f << "eval:\n  scenarios: [" << cfg << "]\n  seeds_per_scenario: 1\n  episode_steps: 40\n  ks: [4]\n"
      << "  table_k: 4\nmethods:\n  - {kind: closest}\n  - {kind: attribution}\nsim: {warmup_s: 60, start_jitter_s: 10}\n";
  }
  auto o = EvalOptions::LoadFile(dir + "/eval.yaml");
  ASSERT_TRUE(o.ok()) << o.status();
  auto sumo = sim::SumoSimulator::Create(o->sim);
  ASSERT_TRUE(sumo.ok()) << sumo.status();
  double flops = -1;
  auto policy = MakeDrivingPolicy(o->driving, o->sim.scene, &flops);
  ASSERT_TRUE(policy.ok());
  JobExecutor exec(o.value(), sumo.value().get(), policy.value(), flops);
  auto jobs = BuildJobs(o.value());
  ASSERT_TRUE(jobs.ok());
  ASSERT_EQ(jobs->size(), 3u);
  std::vector<EpisodeRecord> recs;
  for (const Job& j : jobs.value()) {
    auto r = exec.Run(j);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_FALSE(r->failed()) << r->done_reason;
    EXPECT_GT(r->steps, 0);
    std::printf("ingolstadt7 %s k=%d: %d steps, %.1f agents, progress %.1f m, comfort %.2f, %s\n", r->method.c_str(), r->k, r->steps,
                r->mean_present, r->progress_m, r->comfort_mean, r->done_reason.c_str());
    recs.push_back(r.value());
  }
  EXPECT_GT(recs[0].progress_m, 1.0);  // the log run moves
  EXPECT_GT(recs[1].mean_present, 1.0);  // a real city has traffic around the ego
  const auto stats = Aggregate(recs);
  ASSERT_EQ(stats.size(), 2u);
  for (const MethodStats& m : stats) EXPECT_EQ(m.progress_n, 1);
  auto frames = exec.RunPictures(dir + "/pictures");
  ASSERT_TRUE(frames.ok()) << frames.status();
  EXPECT_GT(frames.value(), 0);
  fs::remove_all(dir);
}

// The main job's π^D (configs/quick.yaml, `driving:`): the committed model file loads for the
// experiment's scene spec (its model family, architecture and spec hashes match this code; a
// feature change without retraining fails here) and drives fake-simulator episodes, with every
// agent visible and with 4.
TEST(DefaultDrivingPolicy, MainJobConfigLoadsTheCommittedModelAndItDrives) {
  const std::string cfg = std::string(RDAR_SOURCE_DIR) + "/configs/quick.yaml";
  auto root = LoadYamlFile(cfg);
  ASSERT_TRUE(root.ok()) << root.status();
  ConfigSection top(*root, cfg);
  auto sec = top.Section("driving");
  ASSERT_TRUE(sec.ok()) << sec.status();
  DrivingOptions d;
  ASSERT_TRUE(d.LoadFrom(*sec).ok());
  ASSERT_TRUE(d.Validate().ok());
  EXPECT_EQ(d.kind, "model");
  ASSERT_TRUE(fs::exists(d.model_file)) << d.model_file;
  sim::SimOptions so;
  auto scene_sec = top.Section("scene");
  ASSERT_TRUE(scene_sec.ok());
  ASSERT_TRUE(LoadAndValidate(*scene_sec, &so.scene).ok());
  double flops = -1;
  auto pol = MakeDrivingPolicy(d, so.scene, &flops);
  ASSERT_TRUE(pol.ok()) << pol.status();
  so.episode_steps = 120;
  auto fake = sim::FakeSimulator::Create(so);
  ASSERT_TRUE(fake.ok());
  for (int k : {-1, 4}) {
    driving::RolloutOptions ro;
    ro.driver = driving::Driver::kPolicy;
    ro.visible_k = k;
    ro.seed = 7;
    auto ep = driving::RunEpisode(fake->get(), {"fake", 11}, pol->get(), ro);
    ASSERT_TRUE(ep.ok()) << ep.status();
    EXPECT_FALSE(ep->summary.off_road) << "visible " << k;
    EXPECT_GT(ep->summary.progress_m, 30.0) << "visible " << k << ": " << ep->summary.done_reason;
  }
}

// The committed evaluation config loads; every RDAR method's committed weight file (configs/models)
// loads into the architecture its entry names (a fresh clone evaluates them without training);
// and its first RDAR method, the paper's, has the architecture the training configs produce:
// weights from deploy/train_rdar.sh (configs/train.yaml) and from the main job (configs/quick.yaml)
// fit it (the same architecture hash).
TEST(CommittedConfigs, EvalConfigFitsTheTrainedModels) {
  const std::string src = RDAR_SOURCE_DIR;
  auto o = EvalOptions::LoadFile(src + "/configs/eval.yaml");
  ASSERT_TRUE(o.ok()) << o.status();
  const MethodOptions* rdar = nullptr;
  for (const MethodOptions& m : o->methods) {
    if (m.kind != "rdar") continue;
    if (!rdar) rdar = &m;
    MethodOptions committed = m;
    ASSERT_EQ(committed.weights.rfind("configs/models/", 0), 0u) << m.Label() << ": " << m.weights;
    committed.weights = src + "/" + m.weights;
    auto scorer = MakeRdarScorer(committed, o->sim.scene);
    EXPECT_TRUE(scorer.ok()) << m.Label() << ": " << scorer.status();
  }
  ASSERT_NE(rdar, nullptr);
  auto eval_model = rl::RdarModel::Create(rdar->model, o->sim.scene);
  ASSERT_TRUE(eval_model.ok()) << eval_model.status();
  for (const char* name : {"train.yaml", "quick.yaml"}) {
    const std::string cfg = src + "/configs/" + name;
    auto root = LoadYamlFile(cfg);
    ASSERT_TRUE(root.ok()) << root.status();
    ConfigSection top(*root, cfg);
    auto rs = top.Section("rdar");
    ASSERT_TRUE(rs.ok()) << rs.status();
    auto ms = rs->Section("model");
    ASSERT_TRUE(ms.ok()) << ms.status();
    rl::ModelOptions mo;
    ASSERT_TRUE(mo.LoadFrom(*ms).ok());
    scene::SceneSpec spec;
    auto ss = top.Section("scene");
    ASSERT_TRUE(ss.ok());
    ASSERT_TRUE(LoadAndValidate(*ss, &spec).ok());
    auto trained = rl::RdarModel::Create(mo, spec);
    ASSERT_TRUE(trained.ok()) << trained.status();
    EXPECT_EQ(trained.value()->InitParams().layout().ArchHash(), eval_model.value()->InitParams().layout().ArchHash()) << name;
  }
}

// ---- Preflight: a bad scenario or missing weights stop the command before any job ----------------

namespace {

// Runs a command line through the shell, returns (exit code, stderr+stdout).
std::pair<int, std::string> Capture(const std::string& cmd) {
  std::string out;
  FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return {-1, ""};
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  const int st = ::pclose(p);
  return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, out};
}

}  // namespace

TEST(Preflight, RefusesAMissingOrBrokenScenarioAndMissingWeights) {
  const std::string dir = TmpDir("preflight");
  auto o = EvalOptions::LoadFile(WriteFakeConfig(dir, 2, 10));
  ASSERT_TRUE(o.ok()) << o.status();
  const ScenarioProbe probe = [](const std::string& s) { return sim::ProbeSumoScenario(s, 120); };
  auto check = [&](const std::string& scenario) {
    EvalOptions x = o.value();
    x.scenarios = {scenario};
    return Preflight(x, probe);
  };
  // A good scenario: a small generated grid with one car route.
  ASSERT_EQ(std::system(("netgenerate --grid --grid.number 3 --grid.length 100 --no-turnarounds -o " + dir + "/grid.net.xml >/dev/null 2>&1").c_str()), 0);
  auto write = [&](const std::string& name, const std::string& text) {
    std::ofstream(dir + "/" + name) << text;
    return dir + "/" + name;
  };
  const std::string good = write("good.sumocfg", "<configuration><input><net-file value=\"grid.net.xml\"/></input></configuration>\n");
  Status ok = check(good);
  EXPECT_TRUE(ok.ok()) << ok;
  // A scenario that does not exist.
  Status s = check("/nonexistent.sumocfg");
  EXPECT_TRUE(s.IsNotFound()) << s;
  EXPECT_NE(s.message().find("/nonexistent.sumocfg"), std::string::npos) << s;
  EXPECT_NE(s.message().find("does not exist"), std::string::npos) << s;
  // Its net file is missing: the message names the net file.
  s = check(write("nonet.sumocfg", "<configuration><input><net-file value=\"missing.net.xml\"/></input></configuration>\n"));
  EXPECT_TRUE(s.IsNotFound()) << s;
  EXPECT_NE(s.message().find("missing.net.xml"), std::string::npos) << s;
  // Not a SUMO config at all.
  s = check(write("garbage.sumocfg", "this is not xml\n"));
  EXPECT_TRUE(s.IsInvalidArgument()) << s;
  EXPECT_NE(s.message().find("garbage.sumocfg"), std::string::npos) << s;
  // Files exist but SUMO cannot load them: a route over an edge the net does not have.
  write("bad.rou.xml", "<routes><vehicle id=\"v\" depart=\"0\"><route edges=\"no_such_edge\"/></vehicle></routes>\n");
  s = check(write("badroute.sumocfg",
                  "<configuration><input><net-file value=\"grid.net.xml\"/><route-files value=\"bad.rou.xml\"/></input></configuration>\n"));
  EXPECT_TRUE(s.IsInvalidArgument()) << s;
  EXPECT_NE(s.message().find("badroute.sumocfg"), std::string::npos) << s;
  EXPECT_NE(s.message().find("no_such_edge"), std::string::npos) << s;
  // A net without car lanes.
  write("walk.nod.xml", "<nodes><node id=\"a\" x=\"0\" y=\"0\"/><node id=\"b\" x=\"100\" y=\"0\"/></nodes>\n");
  write("walk.edg.xml", "<edges><edge id=\"ab\" from=\"a\" to=\"b\" allow=\"pedestrian\"/></edges>\n");
  ASSERT_EQ(std::system(("netconvert -n " + dir + "/walk.nod.xml -e " + dir + "/walk.edg.xml -o " + dir + "/walk.net.xml >/dev/null 2>&1").c_str()), 0);
  s = check(dir + "/walk.net.xml");
  EXPECT_TRUE(s.IsInvalidArgument()) << s;
  EXPECT_NE(s.message().find("passenger"), std::string::npos) << s;
  // A method whose weights are missing: named with the file.
  {
    EvalOptions x = o.value();
    x.scenarios = {good};
    x.methods[3].weights = dir + "/no_such_weights.rdarw";
    s = Preflight(x, probe);
    EXPECT_FALSE(s.ok());
    EXPECT_NE(s.message().find("no_such_weights.rdarw"), std::string::npos) << s;
    EXPECT_NE(s.message().find("rdar_untrained"), std::string::npos) << s;
  }
  // π^D's weights missing.
  {
    EvalOptions x = o.value();
    x.scenarios = {good};
    x.driving.kind = "model";
    x.driving.model_file = dir + "/no_such_pi_d.bin";
    s = Preflight(x, probe);
    EXPECT_FALSE(s.ok());
    EXPECT_NE(s.message().find("no_such_pi_d.bin"), std::string::npos) << s;
  }
  fs::remove_all(dir);
}

TEST(Command, BadScenarioStopsBeforeAnyJobWithOneLine) {
  if (!fs::exists(kEvalBin)) GTEST_SKIP() << kEvalBin << " not built (build target rdar_eval)";
  const std::string dir = TmpDir("badcmd");
  const std::string cfg = WriteFakeConfig(dir, 3, 10);
  const auto t0 = std::chrono::steady_clock::now();
  auto [rc, out] = Capture(kEvalBin + " --config " + cfg + " --out " + dir + "/run --backend sumo --scenario /nonexistent.sumocfg");
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(rc, 2) << out;
  EXPECT_LT(s, 20.0);
  // Exactly one line, naming the file and why; no job ran.
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1) << out;
  EXPECT_NE(out.find("/nonexistent.sumocfg"), std::string::npos) << out;
  EXPECT_NE(out.find("does not exist"), std::string::npos) << out;
  std::ifstream f(dir + "/run/episodes.jsonl");
  std::string line;
  EXPECT_FALSE(std::getline(f, line) && !line.empty()) << "a job ran: " << line;
  fs::remove_all(dir);
}
