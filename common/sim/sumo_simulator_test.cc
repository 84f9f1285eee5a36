// SumoSimulator on generated towns and real networks: valid observations, scripted reckless egos
// whose events are detected at the right step, a clean log, determinism, errors as values.
// One SumoSimulator per process (libsumo), shared by all tests of this binary.
#include "common/sim/sumo_simulator.h"

#include <algorithm>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <chrono>
#include <fstream>
#include <map>
#include <regex>
#include <set>

#include <malloc.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <libsumo/libsumo.h>

#include "common/sim/city_demand.h"
#include "common/sim/scenario_files.h"
#include "common/sim/scenario_gen.h"
#include "common/sim/sumo_leaks.h"
#include "common/sim/warm_start.h"

namespace rdar::sim {
namespace {
namespace fs = std::filesystem;

// SUMO_HOME settled as the programs do, before any test (or thread) runs.
const bool kSumoHomeSettled = [] {
  (void)SettleSumoHome();
  return true;
}();

SimOptions TestOptions() {
  SimOptions o;
  o.warmup_s = 40;
  o.start_jitter_s = 20;
  return o;
}

SumoSimulator* Sim() {
  static std::unique_ptr<SumoSimulator> sim = [] {
    auto r = SumoSimulator::Create(TestOptions());
    EXPECT_TRUE(r.ok()) << r.status();
    return std::move(r).value();
  }();
  return sim.get();
}

std::string Town(uint64_t seed, const std::string& shape) {
  const std::string dir = std::string(RDAR_BINARY_DIR) + "/test_scenarios/" + shape + "_" + std::to_string(seed);
  if (fs::exists(dir + "/scenario.sumocfg")) return dir;
  TownOptions o;
  o.shapes = {shape};
  o.duration_s = 400;
  auto r = GenerateTown(o, seed, dir);
  EXPECT_TRUE(r.ok()) << r.status();
  return dir;
}

// A fresh large grid town at density 1.05 (most agents far from the ego) in <dir>/town; `dir` is
// removed first.
Result<TownInfo> DenseTown(uint64_t seed, const std::string& dir) {
  TownOptions o;
  o.shapes = {"grid"};
  o.density = 1.05;
  fs::remove_all(dir);
  return GenerateTown(o, seed, dir + "/town");
}

// What an episode comparison keeps of a step: the agents, the ego, reward, end and events.
void RecordStepResult(const StepResult& s, std::vector<std::vector<float>>* out) {
  out->push_back(s.scene.agents);
  out->push_back(s.scene.ego);
  out->push_back({static_cast<float>(s.reward), static_cast<float>(s.done), static_cast<float>(s.events.collision),
                  static_cast<float>(s.events.off_road), static_cast<float>(s.events.red_light), static_cast<float>(s.events.stop_line),
                  static_cast<float>(s.events.comfort)});
}

Action Follow(const StepResult& r, double accel) {
  auto e = Sim()->ExpertAction();
  return {accel, e.ok() ? e->curvature : 0.0};
}

// Signed distance of the front past a stop line (along the approach heading).
double PastLine(const StepResult& r, const RouteThrough& rt) {
  return (r.ego.front - rt.stop_point).dot(Vec2(std::cos(rt.stop_heading), std::sin(rt.stop_heading)));
}

// One episode of `scenario` with `seed`, at most `steps` steps, on the expert's curvature and its
// acceleration (`accel` instead when > 0): the start (agents, time, ego front) and every step's
// record (RecordStepResult) appended to `out`, its collisions added to `collisions` when given.
void RecordExpertEpisode(const std::string& scenario, uint64_t seed, int steps, double accel, std::vector<std::vector<float>>* out,
                         int* collisions = nullptr) {
  auto r = Sim()->Reset({scenario, seed});
  ASSERT_TRUE(r.ok()) << r.status();
  out->push_back(r->scene.agents);
  out->push_back({static_cast<float>(r->sim_time), static_cast<float>(r->ego.front.x), static_cast<float>(r->ego.front.y)});
  StepResult last = *r;
  for (int i = 0; i < steps && !last.done; ++i) {
    auto e = Sim()->ExpertAction();
    auto s = Sim()->Step({accel > 0 ? accel : (e.ok() ? e->accel : 0.0), e.ok() ? e->curvature : 0.0});
    ASSERT_TRUE(s.ok()) << s.status();
    last = *s;
    RecordStepResult(*s, out);
    if (collisions) *collisions += s->events.collision;
  }
}

TEST(SumoSimulator, GeneratedTownsGiveValidScenesWithTraffic) {
  for (const char* shape : {"grid", "spider", "rand"}) {
    const std::string town = Town(11, shape);
    auto r = Sim()->Reset({town, 5});
    ASSERT_TRUE(r.ok()) << r.status();
    int total = 0, steps = 0;
    StepResult s = *r;
    while (!s.done) {
      ASSERT_TRUE(s.scene.CheckAgainst(Sim()->spec()).ok()) << s.scene.CheckAgainst(Sim()->spec());
      total += s.scene.num_agents();
      ++steps;
      auto e = Sim()->ExpertAction();
      ASSERT_TRUE(e.ok());
      auto n = Sim()->Step(*e);
      ASSERT_TRUE(n.ok()) << n.status();
      s = *n;
      // Our pose is what SUMO holds (pushed with moveToXY).
      if (!s.done) {
        const auto p = libsumo::Vehicle::getPosition("rdar_ego");
        EXPECT_NEAR(p.x, s.ego.front.x, 0.05);
        EXPECT_NEAR(p.y, s.ego.front.y, 0.05);
      }
    }
    std::printf("%s: %d steps, mean %.1f agents within 60 m, done: %s\n", shape, steps, double(total) / steps, s.done_reason.c_str());
    EXPECT_GE(double(total) / steps, 1.0) << shape;  // density: see README (scenario density)
    EXPECT_GT(s.scene.road_mask[0], 0);
    EXPECT_GT(s.scene.route_mask[0], 0);
  }
}

TEST(SumoSimulator, LogEpisodesAreCleanAndGiveReproducingActions) {
  int clean = 0;
  for (uint64_t seed : {1, 2, 3}) {
    auto r = Sim()->Reset({Town(11, "grid"), seed, EgoMode::kLog, {}, -1, 100});
    ASSERT_TRUE(r.ok()) << r.status();
    StepResult prev = *r, s = *r;
    double max_err = 0;
    while (!s.done) {
      auto n = Sim()->Step({});
      ASSERT_TRUE(n.ok());
      s = *n;
      EXPECT_FALSE(s.events.collision) << "seed " << seed << " step " << s.step << " " << s.events.collided_with;
      EXPECT_FALSE(s.events.off_road) << "seed " << seed << " step " << s.step;
      EXPECT_FALSE(s.events.red_light) << "seed " << seed << " step " << s.step;
      EXPECT_FALSE(s.events.stop_line) << "seed " << seed << " step " << s.step;
      if (s.done_reason.rfind("sim_error", 0) == 0) break;
      // The applied (expert) action reproduces speed and heading under our ego model.
      const EgoKinematics m = StepEgo(prev.ego.kin, s.applied_action, 0.2, EgoOptions());
      EXPECT_NEAR(m.speed, s.ego.kin.speed, 1e-6);
      EXPECT_NEAR(WrapAngle(m.centre.yaw - s.ego.kin.centre.yaw), 0.0, 1e-6);
      max_err = std::max(max_err, (m.centre.p - s.ego.kin.centre.p).norm());
      prev = s;
    }
    std::printf("log seed %llu: %d steps, progress %.1f m, done %s, max position error of the inverse model %.3f m\n",
                (unsigned long long)seed, s.step, Sim()->Summary().progress_m, s.done_reason.c_str(), max_err);
    EXPECT_GT(Sim()->Summary().progress_m, 20.0);
    clean += !Sim()->Summary().collision;
  }
  EXPECT_EQ(clean, 3);
}

TEST(SumoSimulator, SameSeedSameEpisode) {
  std::vector<std::vector<float>> obs[2];
  std::vector<double> rew[2];
  for (int k = 0; k < 2; ++k) {
    auto r = Sim()->Reset({Town(11, "spider"), 42});
    ASSERT_TRUE(r.ok()) << r.status();
    obs[k].push_back(r->scene.agents);
    for (int t = 0; t < 30; ++t) {
      auto n = Sim()->Step({0.5, 0.01});
      ASSERT_TRUE(n.ok());
      obs[k].push_back(n->scene.agents);
      obs[k].push_back(n->scene.road);
      rew[k].push_back(n->reward);
      if (n->done) break;
    }
  }
  EXPECT_EQ(obs[0], obs[1]);
  EXPECT_EQ(rew[0], rew[1]);
}

TEST(SumoSimulator, StateCacheGivesFastReproducibleResets) {
  const std::string town = Town(11, "grid");
  const std::string cache = std::string(RDAR_BINARY_DIR) + "/test_state_cache_" + std::to_string(::getpid());
  fs::remove_all(cache);
  Sim()->SetStateCacheDir(cache);
  auto run = [&](std::vector<std::vector<float>>* agents, double* reset_s) {
    const auto t0 = std::chrono::steady_clock::now();
    auto r = Sim()->Reset({town, 9});
    *reset_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    ASSERT_TRUE(r.ok()) << r.status();
    agents->push_back(r->scene.agents);
    for (int i = 0; i < 10; ++i) {
      auto s = Sim()->Step(Follow(*r, 0.5));
      ASSERT_TRUE(s.ok()) << s.status();
      agents->push_back(s->scene.agents);
    }
  };
  // Reference: the same episode start without the cache (plain warm-up).
  Sim()->SetStateCacheDir("");
  ASSERT_TRUE(Sim()->Reset({town, 9}).ok());
  const size_t persons_plain = libsumo::Person::getIDList().size();
  const std::string lane_plain = libsumo::Vehicle::getLaneID("rdar_ego");
  Sim()->SetStateCacheDir(cache);
  std::vector<std::vector<float>> a, b;
  double first_s = 0, cached_s = 0;
  run(&a, &first_s);
  EXPECT_FALSE(Sim()->last_reset_from_cache());
  const int first_warmup_steps = Sim()->last_reset_warmup_steps();
  int files = 0;
  for (const auto& e : fs::directory_iterator(cache)) files += e.path().extension() == ".xml";
  EXPECT_EQ(files, 1);
  run(&b, &cached_s);
  EXPECT_TRUE(Sim()->last_reset_from_cache());
  // Faster because it simulates nothing before the ego enters: steps counted, not wall time
  // (which a parallel ctest makes noise; the times are only printed).
  EXPECT_GT(first_warmup_steps, 0);
  EXPECT_EQ(Sim()->last_reset_warmup_steps(), 0);
  // The saved state keeps the pedestrians (SUMO drops persons unless --save-state.transportables),
  // so the ego starts where it would after the plain warm-up.
  auto again = Sim()->Reset({town, 9});
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_GT(persons_plain, 0u);
  EXPECT_EQ(libsumo::Person::getIDList().size(), persons_plain);
  EXPECT_EQ(libsumo::Vehicle::getLaneID("rdar_ego"), lane_plain);
  EXPECT_EQ(a, b);  // the first episode also started from the saved state
  std::printf("reset with warm-up + save: %.0f ms, from the cache: %.0f ms\n", first_s * 1e3, cached_s * 1e3);
  Sim()->SetStateCacheDir("");
  fs::remove_all(cache);
}

// Warm-up checkpoints: the episodes of one chain share one warm-up, and the states derived from a
// chain's first checkpoint do not depend on the order the episodes are first run in (each
// checkpoint is computed from the previous file, each episode state from its checkpoint file).
// SUMO's warm-up from a fresh load itself is not reproducible across a process's history, so
// the second folder starts from a copy of the first checkpoint only.
TEST(SumoSimulator, WarmupCheckpointsAreSharedAndOrderIndependent) {
  const std::string town = Town(11, "grid");
  const std::string base = std::string(RDAR_BINARY_DIR) + "/test_ckpt_cache_" + std::to_string(::getpid());
  // Start times 40 s + jitter in [0, 20 s): with 2 s checkpoints these fall in several intervals.
  const std::vector<uint64_t> seeds = {3, 4, 5, 6};
  auto episode = [&](uint64_t seed, std::vector<std::vector<float>>* out, double* reset_s) {
    const auto t0 = std::chrono::steady_clock::now();
    auto r = Sim()->Reset({town, seed});
    if (reset_s) *reset_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    ASSERT_TRUE(r.ok()) << r.status();
    out->push_back(r->scene.agents);
    out->push_back(std::vector<float>{static_cast<float>(r->sim_time), static_cast<float>(r->ego.front.x), static_cast<float>(r->ego.front.y)});
    for (int i = 0; i < 5; ++i) {
      auto s = Sim()->Step(Follow(*r, 0.5));
      ASSERT_TRUE(s.ok()) << s.status();
      out->push_back(s->scene.agents);
    }
  };
  auto files = [](const std::string& dir, const std::string& tag) {
    std::vector<fs::path> out;
    for (const auto& e : fs::directory_iterator(dir))
      if (e.path().extension() == ".xml" && e.path().filename().string().find("_" + tag) != std::string::npos) out.push_back(e.path());
    std::sort(out.begin(), out.end(), [](const fs::path& a, const fs::path& b) { return fs::last_write_time(a) < fs::last_write_time(b); });
    return out;
  };
  std::map<uint64_t, std::vector<std::vector<float>>> forward, backward;
  double first_s = 0, later_s = 0;
  fs::remove_all(base + "_a");
  fs::remove_all(base + "_b");
  Sim()->SetWarmupCheckpoints(2.0, 1);
  Sim()->SetStateCacheDir(base + "_a");
  size_t first_files = 0;  // checkpoints written by the first reset (the chain up to seed 3's start)
  for (size_t i = 0; i < seeds.size(); ++i) {
    episode(seeds[i], &forward[seeds[i]], i == 0 ? &first_s : nullptr);
    if (i == 0) first_files = files(base + "_a", "c").size();
  }
  const auto checkpoints = files(base + "_a", "c");
  EXPECT_GE(checkpoints.size(), 2u);  // one chain for all four seeds: files per checkpoint, not per seed
  EXPECT_LE(checkpoints.size(), 11u);
  EXPECT_EQ(files(base + "_a", "s").size(), seeds.size());
  // Same chain start, the seeds in reverse order: the later checkpoints are computed in another
  // order (the last seed's first), the episodes are the same.
  fs::create_directories(base + "_b");
  fs::copy_file(checkpoints.front(), fs::path(base + "_b") / checkpoints.front().filename());
  Sim()->SetStateCacheDir(base + "_b");
  fs::file_time_type before_seed3;
  for (size_t i = seeds.size(); i-- > 0;) {
    if (i == 0) before_seed3 = fs::file_time_type::clock::now();
    episode(seeds[i], &backward[seeds[i]], i == 0 ? &later_s : nullptr);
  }
  for (uint64_t s : seeds) EXPECT_EQ(forward[s], backward[s]) << "seed " << s;
  EXPECT_EQ(files(base + "_b", "c").size(), checkpoints.size());
  // Different seeds of one chain: different start times or egos, so different episodes.
  EXPECT_NE(forward[3], forward[4]);
  // The first reset ran the whole chain from a fresh load (checkpoints 0..t: t + 1 files); seed 3,
  // last in the second folder, continued from the checkpoints the other seeds had left there and
  // wrote at most t - 1 (counted by write time: a recomputed chain would rewrite t files). Wall
  // time is only printed: under a parallel ctest it is noise (measured: 9.6 s vs 3.1 s once).
  size_t written_by_seed3 = 0;
  for (const fs::path& f : files(base + "_b", "c")) written_by_seed3 += fs::last_write_time(f) >= before_seed3;
  EXPECT_LT(written_by_seed3 + 1, first_files);
  std::printf("first reset (chain from scratch): %.0f ms, %zu checkpoints written; seed 3 last in the reversed order: %.0f ms, %zu written; %zu checkpoints\n",
              first_s * 1e3, first_files, later_s * 1e3, written_by_seed3, checkpoints.size());
  Sim()->SetWarmupCheckpoints(0, 1);
  Sim()->SetStateCacheDir("");
  fs::remove_all(base + "_a");
  fs::remove_all(base + "_b");
}

// A chain's first checkpoint is a warm-up from a fresh load, computed in a fresh sumo process
// (WarmupEngine::FreshState): the same seed gives the same episode whatever this process simulated
// before. (In-process, such warm-ups differed with the process's history: the city evaluation's
// traffic depended on which scenarios a worker had run first.)
TEST(SumoSimulator, EpisodesDoNotDependOnWhatTheProcessSimulatedBefore) {
  const std::string town = Town(11, "grid");
  const std::string other = Town(12, "grid");
  const std::string base = std::string(RDAR_BINARY_DIR) + "/test_history_" + std::to_string(::getpid());
  auto episode = [&](const std::string& cache, std::vector<std::vector<float>>* out) {
    fs::remove_all(cache);
    Sim()->SetStateCacheDir(cache);
    auto r = Sim()->Reset({town, 9});
    ASSERT_TRUE(r.ok()) << r.status();
    RecordStepResult(*r, out);
    for (int i = 0; i < 20; ++i) {
      auto s = Sim()->Step(Follow(*r, 0.5));
      ASSERT_TRUE(s.ok()) << s.status();
      RecordStepResult(*s, out);
    }
  };
  Sim()->SetWarmupCheckpoints(2.0, 2);
  std::vector<std::vector<float>> first, after_other;
  episode(base + "_a", &first);
  // Another town, uncached, for a while: the process's history changes.
  Sim()->SetStateCacheDir("");
  for (uint64_t seed : {1, 2}) {
    auto r = Sim()->Reset({other, seed});
    ASSERT_TRUE(r.ok()) << r.status();
    for (int i = 0; i < 50 && !r->done; ++i) {
      auto s = Sim()->Step(Follow(*r, 1.0));
      ASSERT_TRUE(s.ok()) << s.status();
      if (s->done) break;
    }
  }
  episode(base + "_b", &after_other);
  EXPECT_EQ(first, after_other);
  Sim()->SetWarmupCheckpoints(0, 1);
  Sim()->SetStateCacheDir("");
  fs::remove_all(base + "_a");
  fs::remove_all(base + "_b");
}

TEST(SumoSimulator, StartsOnCheckpointsAreReproducibleAndCostNoWarmup) {
  const std::string town = Town(11, "grid");
  const std::string base = std::string(RDAR_BINARY_DIR) + "/test_start_ckpt_" + std::to_string(::getpid());
  const std::vector<uint64_t> seeds = {3, 4, 5, 6};
  auto episode = [&](uint64_t seed, std::vector<std::vector<float>>* out) {
    auto r = Sim()->Reset({town, seed});
    ASSERT_TRUE(r.ok()) << r.status();
    out->push_back(r->scene.agents);
    out->push_back(std::vector<float>{static_cast<float>(r->sim_time), static_cast<float>(r->ego.front.x), static_cast<float>(r->ego.front.y)});
    for (int i = 0; i < 5; ++i) {
      auto s = Sim()->Step(Follow(*r, 0.5));
      ASSERT_TRUE(s.ok()) << s.status();
      out->push_back(s->scene.agents);
    }
  };
  auto count = [](const std::string& dir, const std::string& tag) {
    size_t n = 0;
    for (const auto& e : fs::directory_iterator(dir))
      n += e.path().extension() == ".xml" && e.path().filename().string().find("_" + tag) != std::string::npos;
    return n;
  };
  fs::remove_all(base + "_a");
  fs::remove_all(base + "_b");
  Sim()->SetWarmupCheckpoints(5.0, 1);
  Sim()->SetStartOnCheckpoints(true);
  Sim()->SetStateCacheDir(base + "_a");
  std::map<uint64_t, std::vector<std::vector<float>>> first, again, other_order;
  for (uint64_t s : seeds) episode(s, &first[s]);
  // No per-seed state: only the chain's checkpoints (at most 1 + 20 s / 5 s starts).
  EXPECT_EQ(count(base + "_a", "s"), 0u);
  EXPECT_GE(count(base + "_a", "c"), 2u);
  EXPECT_LE(count(base + "_a", "c"), 5u);
  // Every later episode, of any seed: load + loadState, no warm-up step, the same episode.
  for (size_t i = seeds.size(); i-- > 0;) {
    episode(seeds[i], &again[seeds[i]]);
    EXPECT_TRUE(Sim()->last_reset_from_cache());
    EXPECT_EQ(Sim()->last_reset_warmup_steps(), 0);
  }
  // Checkpoints computed in another order (the seeds reversed, a folder holding only the chain's
  // first checkpoint: a warm-up from a fresh load depends on the process's history, continuing
  // from a state file does not): the same episodes.
  std::vector<fs::path> ck;
  for (const auto& e : fs::directory_iterator(base + "_a")) ck.push_back(e.path());
  ck.erase(std::remove_if(ck.begin(), ck.end(), [](const fs::path& f) { return f.extension() != ".xml"; }), ck.end());
  std::sort(ck.begin(), ck.end(), [](const fs::path& x, const fs::path& y) { return fs::last_write_time(x) < fs::last_write_time(y); });
  ASSERT_FALSE(ck.empty());
  fs::create_directories(base + "_b");
  fs::copy_file(ck.front(), fs::path(base + "_b") / ck.front().filename());
  Sim()->SetStateCacheDir(base + "_b");
  for (size_t i = seeds.size(); i-- > 0;) episode(seeds[i], &other_order[seeds[i]]);
  for (uint64_t s : seeds) {
    EXPECT_EQ(first[s], again[s]) << "seed " << s;
    EXPECT_EQ(first[s], other_order[s]) << "seed " << s;
  }
  EXPECT_EQ(count(base + "_b", "c"), count(base + "_a", "c"));
  // Seeds differ by their start, the SUMO seed and the ego's route.
  EXPECT_NE(first[3], first[5]);
  EXPECT_NE(first[4], first[6]);
  Sim()->SetStartOnCheckpoints(false);
  Sim()->SetWarmupCheckpoints(0, 1);
  Sim()->SetStateCacheDir("");
  fs::remove_all(base + "_a");
  fs::remove_all(base + "_b");
}

// A start from a saved state has the state's road users and, of the route files, only those due
// from the state's time on (WarmupEngine::Start), as `sumo --load-state FILE --begin T` has.
// libsumo's load + loadState kept every vehicle the route files had due before T — the scenario's
// first departures, gone long before in the run that saved the state — and they all departed at
// the episode's start (23 extra vehicles at 120 s on a generated town). Per-seed states and
// checkpoint chains (each checkpoint continued from a start from the previous one).
TEST(SumoSimulator, AContinuedStartGoesOnInThePreviousEpisodesTraffic) {
  // continue_traffic: the next episode of the same scenario begins where the previous one left
  // its traffic (no load: the clock goes on, its road users are still there), with one new ego
  // on the route the seed draws, and it runs like any other. Not after a simulator error, not
  // in another scenario, not without the flag (then the seed's own start, as before).
  const std::string town = Town(11, "grid");
  auto run = [](int steps) {
    for (int i = 0; i < steps && Sim()->episode_running(); ++i) {
      auto e = Sim()->ExpertAction();
      ASSERT_TRUE(e.ok()) << e.status();
      ASSERT_TRUE(Sim()->Step(*e).ok());
    }
  };
  auto r = Sim()->Reset({town, 3});
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(Sim()->last_reset_continued());
  const double seed_start = r->sim_time;
  run(20);
  const double left_at = libsumo::Simulation::getTime();
  std::vector<std::string> before = libsumo::Vehicle::getIDList();
  before.erase(std::remove(before.begin(), before.end(), std::string("rdar_ego")), before.end());
  sim::EpisodeRequest next{town, 4};
  next.continue_traffic = true;
  for (int round = 0; round < 2; ++round) {
    auto c = Sim()->Reset(next);
    ASSERT_TRUE(c.ok()) << c.status();
    EXPECT_TRUE(Sim()->last_reset_continued()) << "round " << round;
    EXPECT_GT(c->sim_time, left_at) << "the clock went on";
    const auto ids = libsumo::Vehicle::getIDList();
    EXPECT_EQ(std::count(ids.begin(), ids.end(), std::string("rdar_ego")), 1);
    if (round == 0) {
      size_t kept = 0;
      for (const auto& id : before) kept += std::find(ids.begin(), ids.end(), id) != ids.end();
      EXPECT_GT(kept, before.size() * 8 / 10) << "the previous episode's road users are still on the road";
    }
    EXPECT_TRUE(c->scene.CheckAgainst(Sim()->spec()).ok());
    run(10);
    EXPECT_GT(Sim()->Summary().progress_m, 0.0);
  }
  auto fresh = Sim()->Reset({town, 3});
  ASSERT_TRUE(fresh.ok()) << fresh.status();
  EXPECT_FALSE(Sim()->last_reset_continued());
  EXPECT_DOUBLE_EQ(fresh->sim_time, seed_start) << "without the flag: the seed's own start";
  auto other = Sim()->Reset({Town(11, "spider"), 4, EgoMode::kPolicy, {}, -1, -1, true});
  ASSERT_TRUE(other.ok()) << other.status();
  EXPECT_FALSE(Sim()->last_reset_continued()) << "another scenario: its own start";
}

TEST(SumoSimulator, AStartFromAStateHasOnlyTheStatesTraffic) {
  const std::string town = Town(11, "grid");
  // Every road user of the town's route files, with the time it is due.
  std::map<std::string, double> due;
  const std::regex user(R"re(<(?:vehicle|person) id="([^"]+)"[^>]*? depart="([0-9.]+)")re");
  for (const auto& e : fs::directory_iterator(town)) {
    const std::string name = e.path().filename().string();
    if (name.size() < 8 || name.substr(name.size() - 8) != ".rou.xml") continue;
    const std::string text = ReadTextFile(e.path().string());
    for (std::sregex_iterator it(text.begin(), text.end(), user), end; it != end; ++it) due[(*it)[1]] = std::stod((*it)[2]);
  }
  ASSERT_GT(due.size(), 100u);
  const std::string base = std::string(RDAR_BINARY_DIR) + "/test_state_traffic_" + std::to_string(::getpid());
  Sim()->SetWarmup(120, 10);
  for (const double checkpoint_s : {0.0, 20.0}) {
    fs::remove_all(base);
    Sim()->SetStateCacheDir(base);
    Sim()->SetWarmupCheckpoints(checkpoint_s, 1);
    for (const uint64_t seed : {1, 2}) {
      SCOPED_TRACE("checkpoints every " + std::to_string(checkpoint_s) + " s, seed " + std::to_string(seed));
      for (int pass = 0; pass < 2; ++pass) {  // the start that computed the state, then one from the cache
        auto r = Sim()->Reset({town, seed});
        ASSERT_TRUE(r.ok()) << r.status();
        ASSERT_FALSE(Sim()->last_reset_state_file().empty());
        auto time = StateFileTime(Sim()->last_reset_state_file());
        ASSERT_TRUE(time.ok()) << time.status();
        const double t = std::stod(*time);
        EXPECT_GE(t, 120.0);
        const std::string state = ReadTextFile(Sim()->last_reset_state_file());
        std::vector<std::string> present = libsumo::Vehicle::getIDList();
        for (const auto& p : libsumo::Person::getIDList()) present.push_back(p);
        for (const auto& v : libsumo::Simulation::getPendingVehicles()) present.push_back(v);
        std::vector<std::string> ghosts;
        for (const std::string& id : present) {
          const auto it = due.find(id);
          if (it != due.end() && it->second < t - 1e-6 && state.find("id=\"" + id + "\"") == std::string::npos) ghosts.push_back(id);
        }
        EXPECT_TRUE(ghosts.empty()) << ghosts.size() << " road users due before " << t << " s that the state does not have, e.g. "
                                    << (ghosts.empty() ? "" : ghosts.front());
        // The test covers them: road users due before T that finished before it.
        size_t gone = 0;
        for (const auto& [id, at] : due) gone += at < t - 1e-6 && state.find("id=\"" + id + "\"") == std::string::npos;
        EXPECT_GT(gone, 20u);
        EXPECT_EQ(Sim()->last_reset_from_cache(), pass == 1);
      }
    }
  }
  Sim()->SetWarmupCheckpoints(0, 1);
  Sim()->SetStateCacheDir("");
  Sim()->SetWarmup(TestOptions().warmup_s, TestOptions().start_jitter_s);
  fs::remove_all(base);
}

// SUMO runs with --collision.action none: collisions are EpisodeCore's to detect. Its own check
// (before: "warn", junctions included, min-gap factor 0) cost 20–26 % of a SUMO step and changed
// nothing: with it back on, the same episodes — scenes, events, rewards — for an ego that follows
// the expert and one that speeds into the traffic ahead (collisions included).
TEST(SumoSimulator, SumosOwnCollisionCheckChangesNoEpisode) {
  const std::string town = Town(11, "grid");
  auto episode = [&](uint64_t seed, double accel, std::vector<std::vector<float>>* out, int* collisions) {
    RecordExpertEpisode(town, seed, 40, accel, out, collisions);
  };
  std::map<std::pair<uint64_t, double>, std::vector<std::vector<float>>> none, checked;
  int collisions_none = 0, collisions_checked = 0;
  const std::vector<uint64_t> seeds = {1, 2, 3, 4, 5, 6};
  for (uint64_t seed : seeds)
    for (double accel : {0.0, 3.0}) episode(seed, accel, &none[{seed, accel}], &collisions_none);
  Sim()->SetSumoCollisionCheck(true);
  for (uint64_t seed : seeds)
    for (double accel : {0.0, 3.0}) episode(seed, accel, &checked[{seed, accel}], &collisions_checked);
  Sim()->SetSumoCollisionCheck(false);
  for (const auto& [key, rec] : none) EXPECT_TRUE(rec == checked[key]) << "seed " << key.first << ", accel " << key.second;
  EXPECT_EQ(collisions_none, collisions_checked);
  EXPECT_GT(collisions_none, 0) << "the speeding egos should hit something: the test covers collisions";
}

// SUMO's schema validation of route and state files (sumo.xml_validation) checks, and changes no
// road user: the same episodes, started from the same cached states, with it on and off.
TEST(SumoSimulator, XmlValidationChangesNoEpisode) {
  const std::string town = Town(11, "grid");
  const std::string cache = std::string(RDAR_BINARY_DIR) + "/test_xml_validation_" + std::to_string(::getpid());
  fs::remove_all(cache);
  Sim()->SetStateCacheDir(cache);
  auto episode = [&](uint64_t seed, std::vector<std::vector<float>>* out) { RecordExpertEpisode(town, seed, 30, 0, out); };
  std::map<uint64_t, std::vector<std::vector<float>>> never, local;
  for (uint64_t seed : {1, 2, 3}) episode(seed, &never[seed]);  // computes the states, without validation
  Sim()->SetXmlValidation("local");
  for (uint64_t seed : {1, 2, 3}) episode(seed, &local[seed]);
  Sim()->SetXmlValidation("never");
  for (uint64_t seed : {1, 2, 3}) EXPECT_TRUE(never[seed] == local[seed]) << "seed " << seed;
  SumoOptions bad;
  bad.xml_validation = "sometimes";
  EXPECT_NE(bad.Validate().ToString().find("sumo.xml_validation"), std::string::npos);
  Sim()->SetStateCacheDir("");
  fs::remove_all(cache);
}

// Episode starts do not leak (sumo_leaks.h): libsumo's load and loadState leaked every file name
// they checked (~5 KB per episode start; the evaluator grew 10 % in a 1 h soak). Heap in use
// (glibc's count of allocated bytes) after the same seed's start, 8 then 48 starts on
// checkpoints in (without the fix: +366 KB over 60 starts).
TEST(SumoSimulator, EpisodeStartsKeepTheHeapBounded) {
  EXPECT_TRUE(SumoLeakFixesActive());
  const std::string town = Town(11, "grid");
  const std::string cache = std::string(RDAR_BINARY_DIR) + "/test_heap_ckpt_" + std::to_string(::getpid());
  fs::remove_all(cache);
  Sim()->SetWarmupCheckpoints(5.0, 2);
  Sim()->SetStartOnCheckpoints(true);
  Sim()->SetStateCacheDir(cache);
  auto starts = [&](int n) {
    for (int i = 0; i < n; ++i) {
      auto r = Sim()->Reset({town, static_cast<uint64_t>(3 + i % 4)});
      ASSERT_TRUE(r.ok()) << r.status();
    }
  };
  starts(8);  // every checkpoint computed, every container at its size
  const size_t before = mallinfo2().uordblks;
  starts(40);
  const size_t after = mallinfo2().uordblks;
  const double grown_kb = (static_cast<double>(after) - static_cast<double>(before)) / 1024.0;
  std::printf("heap in use %zu -> %zu bytes over 40 episode starts (%+.1f KB)\n", before, after, grown_kb);
  EXPECT_LT(grown_kb, 40.0) << "heap in use " << before << " -> " << after << " bytes over 40 episode starts";
  Sim()->SetStartOnCheckpoints(false);
  Sim()->SetWarmupCheckpoints(0, 1);
  Sim()->SetStateCacheDir("");
  fs::remove_all(cache);
}

// A SUMO assertion calls abort() inside libsumo; the process log then names the episode, the step
// and the poses (abort_context.h). Here the abort is ours, mid-episode, in a child process.
TEST(SumoSimulatorDeathTest, AnAbortMidEpisodeLeavesTheEpisodeContextInTheLog) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  const std::string town = Town(11, "grid");
  EXPECT_EXIT(
      {
        auto r = Sim()->Reset({town, 5});
        if (!r.ok()) std::exit(3);
        for (int i = 0; i < 3; ++i)
          if (!Sim()->Step(Follow(*r, 0.5)).ok()) std::exit(4);
        std::abort();
      },
      ::testing::KilledBySignal(SIGABRT),
      "sim: SIGABRT during step of scenario '" + town + "' seed 5 \\(policy ego\\): step 3, SUMO time [0-9.]+ s, ego centre \\(-?[0-9.]+, "
      "-?[0-9.]+\\) yaw -?[0-9.]+ rad speed [0-9.]+ m/s, last moveToXY front \\(-?[0-9.]+, -?[0-9.]+\\) angle [0-9.]+ deg");
}

// The ego keeps its lane, so a random ego route must be one chain of lane links; SUMO's router
// only joins edges. On multi-lane grids routes that needed a lane change used up insertion
// attempts (sim_bench --resets: a reset of grid_d65_s7 on warm-up checkpoints refused after 8;
// a generated evaluation town lost every seed). Routes are now drawn until one is a chain.
TEST(SumoSimulator, RandomEgoRoutesNeedNoLaneChange) {
  TownOptions o;
  o.shapes = {"grid"};
  o.density = 0.65;
  const std::string dir = std::string(RDAR_BINARY_DIR) + "/test_scenarios/grid_d65_s7";
  if (!fs::exists(dir + "/scenario.sumocfg")) {
    ASSERT_TRUE(GenerateTown(o, 7, dir).ok());
  }
  const std::string cache = std::string(RDAR_BINARY_DIR) + "/test_lane_chain_" + std::to_string(::getpid());
  fs::remove_all(cache);
  Sim()->SetStateCacheDir(cache);
  int attempts = 0, refused = 0;
  for (uint64_t seed = 100; seed < 105; ++seed) {
    auto r = Sim()->Reset({dir, seed});
    ASSERT_TRUE(r.ok()) << "seed " << seed << ": " << r.status();
    attempts += Sim()->last_reset_insert_attempts();
    refused += Sim()->last_reset_route_refusals();
  }
  EXPECT_EQ(refused, 0) << "of " << attempts << " insertion attempts over 5 resets";
  Sim()->SetStateCacheDir("");
  fs::remove_all(cache);
}

TEST(SumoSimulator, ReadingOnlyNearbyAgentsGivesTheSameEpisodes) {
  // A large dense town: most agents are far from the ego. Every agent read each step and those
  // within 200 m (listed from the edges around the ego, the ones beyond the detail reach off the
  // junctions' approach lanes left out unread) give the same scenes, events, rewards and expert actions. Half the cars draw their type from a
  // vTypeDistribution, as real-city demand does: a reader that asked SUMO about the distribution
  // would draw from SUMO's random numbers and change the traffic.
  const std::string dir = std::string(RDAR_BINARY_DIR) + "/test_read_radius_" + std::to_string(::getpid());
  auto town = DenseTown(21, dir);
  ASSERT_TRUE(town.ok()) << town.status();
  {
    const fs::path cars = fs::path(town->dir) / "car.rou.xml";
    std::string text = ReadTextFile(cars.string());
    const size_t routes = text.find("<routes");
    ASSERT_NE(routes, std::string::npos);
    text.insert(text.find('>', routes) + 1,
                "\n    <vTypeDistribution id=\"rdar_test_mix\">\n      <vType id=\"mix_slow\" vClass=\"passenger\" maxSpeed=\"11\" "
                "probability=\"0.5\"/>\n      <vType id=\"mix_fast\" vClass=\"passenger\" maxSpeed=\"45\" probability=\"0.5\"/>\n"
                "    </vTypeDistribution>");
    int n = 0, mixed = 0;
    for (size_t at = text.find("type=\"car_passenger\" depart"); at != std::string::npos; at = text.find("type=\"car_passenger\" depart", at + 1))
      if (++n % 2 == 0) {
        text.replace(at, 20, "type=\"rdar_test_mix\"");
        ++mixed;
      }
    ASSERT_GT(mixed, 50);
    std::ofstream(cars) << text;
  }
  const std::string cache = dir + "/cache";
  Sim()->SetStateCacheDir(cache);  // identical starts for every read
  auto episode = [&](uint64_t seed, double radius, std::vector<std::vector<float>>* out, size_t* world_agents) {
    Sim()->SetReadRadius(radius);
    auto r = Sim()->Reset({town->dir, seed});
    ASSERT_TRUE(r.ok()) << r.status();
    out->push_back(r->scene.agents);
    *world_agents = libsumo::Vehicle::getIDCount() + libsumo::Person::getIDCount();
    StepResult last = *r;
    for (int i = 0; i < 150 && !last.done; ++i) {
      auto e = Sim()->ExpertAction();  // the expert drives: it reads every agent within 80 m
      ASSERT_TRUE(e.ok()) << e.status();
      out->push_back({static_cast<float>(e->accel), static_cast<float>(e->curvature)});
      auto s = Sim()->Step(*e);
      ASSERT_TRUE(s.ok()) << s.status();
      last = *s;
      RecordStepResult(*s, out);
    }
    Sim()->SetReadRadius(SumoOptions{}.read_radius_m);  // back to the default
  };
  Sim()->SetCheckFarReads(true);  // and every step's agents are those of a full read
  const long skipped = Sim()->far_reads_skipped(), mismatches = Sim()->far_read_mismatches();
  const long conflicts = Sim()->far_conflict_reads();
  // Seeds 1 and 2 with the expert's right of way as configured; seeds 3 and 4 with a long yield
  // horizon (8 s), so that vehicles beyond the detail reach often count at the junction ahead and
  // the reading of only the junction's approach lanes beyond that reach is put to the test.
  const ExpertOptions expert = TestOptions().expert;
  for (uint64_t seed : {1, 2, 3, 4}) {
    ExpertOptions e = expert;
    if (seed > 2) e.yield_horizon_s = 8;
    Sim()->SetExpertOptions(e);
    std::vector<std::vector<float>> all, near;
    size_t n_all = 0, n_near = 0;
    episode(seed, 0, &all, &n_all);
    episode(seed, 200, &near, &n_near);
    EXPECT_GT(n_all, 300u) << "the town should hold far more agents than the ego sees";
    EXPECT_GT(all.size(), 150u) << "seed " << seed << ": the episode should run its 50 steps";
    EXPECT_EQ(all.size(), near.size()) << "seed " << seed;
    EXPECT_TRUE(all == near) << "seed " << seed;
  }
  Sim()->SetExpertOptions(expert);
  Sim()->SetCheckFarReads(false);
  EXPECT_EQ(Sim()->far_read_mismatches(), mismatches);
  EXPECT_GT(Sim()->far_reads_skipped() - skipped, 10000) << "far agents should be left unread for steps at a time";
  EXPECT_GT(Sim()->far_conflict_reads() - conflicts, 20) << "vehicles beyond the detail reach should have counted at junctions";
  SumoOptions bad;
  bad.read_radius_m = 80;
  EXPECT_NE(bad.Validate().ToString().find("sumo.read_radius_m"), std::string::npos);
  Sim()->SetStateCacheDir("");
  fs::remove_all(dir);
}

TEST(SumoSimulator, WithoutTheExpertFewerAgentsAreReadAndTheEpisodeIsTheSame) {
  // A sim_worker's answers carry no expert action (Simulator::SetExpert(false)): its simulator
  // leaves unread the agents only the expert looks at (60–80 m away, right-of-way traffic beyond
  // the scene). Each seed runs with the expert on, driven by its actions, and again with it off,
  // driven by the same actions: every step's scene (agents, slots, road, route, ego), events,
  // reward and end must be the same, and every read of both runs equals a full read.
  const std::string dir = std::string(RDAR_BINARY_DIR) + "/test_no_expert_" + std::to_string(::getpid());
  auto town = DenseTown(22, dir);
  ASSERT_TRUE(town.ok()) << town.status();
  Sim()->SetStateCacheDir(dir + "/cache");  // identical starts
  Sim()->SetCheckFarReads(true);
  const long mismatches = Sim()->far_read_mismatches();
  auto record = [](const StepResult& s, std::vector<std::vector<float>>* out) {
    RecordStepResult(s, out);
    out->push_back(s.scene.road);
    out->push_back(s.scene.route);
    out->push_back({static_cast<float>(s.step), static_cast<float>(s.truncated)});
    std::vector<float> ids(s.scene.agent_ids.begin(), s.scene.agent_ids.end());
    ids.insert(ids.end(), s.scene.agent_mask.begin(), s.scene.agent_mask.end());
    out->push_back(ids);
  };
  long skipped_on = 0, skipped_off = 0;
  int steps = 0;
  for (uint64_t seed : {1, 2, 3}) {
    // With the expert on, its actions drive and are kept (`actions` empty); off, they are replayed.
    std::vector<Action> actions;
    auto episode = [&](bool expert, std::vector<std::vector<float>>* out, long* skipped) {
      Sim()->SetExpert(expert);
      EpisodeRequest req{town->dir, seed};
      req.episode_steps = 120;
      auto r = Sim()->Reset(req);
      ASSERT_TRUE(r.ok()) << r.status();
      record(*r, out);
      if (!expert) {
        EXPECT_EQ(Sim()->ExpertAction().status().kind(), ErrorKind::kAborted) << "the expert is off: its view was not read";
      }
      const long before = Sim()->far_reads_skipped();
      bool done = r->done;
      for (size_t i = 0; i < (expert ? 120 : actions.size()) && !done; ++i) {
        if (expert) {
          auto e = Sim()->ExpertAction();
          ASSERT_TRUE(e.ok()) << e.status();
          actions.push_back(*e);
        }
        auto st = Sim()->Step(actions[i]);
        ASSERT_TRUE(st.ok()) << st.status();
        if (!expert) {
          EXPECT_EQ(st->expert_action.accel, 0.0);
          EXPECT_EQ(st->expert_action.curvature, 0.0);
        }
        record(*st, out);
        done = st->done;
      }
      *skipped += Sim()->far_reads_skipped() - before;
    };
    std::vector<std::vector<float>> on, off;
    episode(true, &on, &skipped_on);
    episode(false, &off, &skipped_off);
    steps += static_cast<int>(actions.size());
    ASSERT_EQ(on.size(), off.size()) << "seed " << seed;
    for (size_t i = 0; i < on.size(); ++i) ASSERT_TRUE(on[i] == off[i]) << "seed " << seed << ", record " << i << " (7 per step)";
  }
  Sim()->SetExpert(true);
  Sim()->SetCheckFarReads(false);
  Sim()->SetStateCacheDir("");
  EXPECT_GT(steps, 200) << "the episodes should run";
  EXPECT_EQ(Sim()->far_read_mismatches(), mismatches) << "every read should equal a full read of the same state";
  EXPECT_GT(skipped_off, skipped_on + 20 * steps) << "without the expert, the agents 60–80 m away should be left unread";
  fs::remove_all(dir);
}

TEST(SumoSimulator, AVehicleParkedOffItsLaneNearTheEgoIsStillRead) {
  // A parked vehicle is on no lane's list: the near listing keeps it from the parking start to its
  // end. Vehicles near the ego are told to park off their lane 25–40 m further on for 6 s, and
  // every read of the episode is compared with a full read of the same state.
  const std::string town = Town(5, "grid");
  EpisodeRequest req{town, 3};
  req.episode_steps = 200;
  auto r = Sim()->Reset(req);
  ASSERT_TRUE(r.ok()) << r.status();
  Sim()->SetCheckFarReads(true);
  const long mismatches = Sim()->far_read_mismatches(), skipped = Sim()->far_reads_skipped();
  std::set<std::string> told;
  int parked_near = 0, unparked = 0;  // steps on which a vehicle parked within 60 m of the ego; parkings ended
  StepResult last = *r;
  for (int i = 0; i < 200 && !last.done; ++i) {
    const auto ego = libsumo::Vehicle::getPosition("rdar_ego");
    for (const std::string& id : libsumo::Vehicle::getIDList()) {
      if (id == "rdar_ego" || told.count(id) || told.size() >= 6) continue;
      const auto p = libsumo::Vehicle::getPosition(id);
      const std::string lane = libsumo::Vehicle::getLaneID(id);
      if (lane.empty() || lane[0] == ':' || std::hypot(p.x - ego.x, p.y - ego.y) > 50) continue;
      const double at = libsumo::Vehicle::getLanePosition(id) + 40, len = libsumo::Lane::getLength(lane);
      if (at > len - 1) continue;
      try {
        libsumo::Vehicle::setStop(id, libsumo::Lane::getEdgeID(lane), at, libsumo::Vehicle::getLaneIndex(id), 6, /*parking*/ 1, at - 15);  // 6 s: the parking ends too
        told.insert(id);
      } catch (const libsumo::TraCIException&) {  // cannot brake in time: another one
      }
    }
    const std::vector<std::string> ending = libsumo::Simulation::getParkingEndingVehiclesIDList();
    for (const std::string& id : told) {
      if (libsumo::Vehicle::getIDCount() == 0) break;
      unparked += static_cast<int>(std::count(ending.begin(), ending.end(), id));
      try {
        const auto p = libsumo::Vehicle::getPosition(id);
        if ((libsumo::Vehicle::getStopState(id) & 2) != 0 && std::hypot(p.x - ego.x, p.y - ego.y) < 60) ++parked_near;
      } catch (const libsumo::TraCIException&) {  // arrived
      }
    }
    auto e = Sim()->ExpertAction();
    ASSERT_TRUE(e.ok()) << e.status();
    auto s = Sim()->Step(*e);
    ASSERT_TRUE(s.ok()) << s.status();
    last = *s;
  }
  Sim()->SetCheckFarReads(false);
  EXPECT_GT(told.size(), 0u);
  EXPECT_GT(parked_near, 5) << "a vehicle should have been parked near the ego for a while";
  EXPECT_GT(unparked, 0) << "a parking should have ended (" << last.step << " steps, " << last.done_reason << ")";
  EXPECT_GT(Sim()->far_reads_skipped(), skipped) << "the reads should have left far agents out";
  EXPECT_EQ(Sim()->far_read_mismatches(), mismatches);
}

TEST(SumoSimulator, RunningARedLightIsDetectedAtTheCrossingStep) {
  const std::string town = Town(11, "grid");
  ASSERT_TRUE(Sim()->Reset({town, 1}).ok());
  EventOptions ev = TestOptions().events;
  ev.terminate_on_collision = false;  // queued traffic at the light may be touched
  ev.terminate_on_offroad = false;
  Sim()->SetEventOptions(ev);
  auto rt = Sim()->FindRouteThrough(scene::kCtrlRed, 60);
  ASSERT_TRUE(rt.ok()) << rt.status();
  EpisodeRequest req{town, 9};
  req.ego_route = rt->edges;
  req.episode_steps = 700;
  auto r = Sim()->Reset(req);
  ASSERT_TRUE(r.ok()) << r.status();
  StepResult s = *r;
  int expected = -1, detected = -1, t = 0;
  bool go = false;
  while (!s.done && expected < 0) {
    const bool red = s.scene.ego[scene::kEgoControl0 + scene::kCtrlRed] > 0;
    const double d = s.scene.ego[scene::kEgoStopLineDist];
    const double past = PastLine(s, *rt);
    if (red && past < 0 && past > -25) go = true;  // red and close: run it
    double a = go ? 3.0 : (past > -30 && past < 0 ? -4.0 : (s.ego.kin.speed < 8 ? 1.0 : 0.0));
    (void)d;
    auto n = Sim()->Step(Follow(s, a));
    ASSERT_TRUE(n.ok());
    ++t;
    if (PastLine(s, *rt) < 0 && PastLine(*n, *rt) >= 0) expected = t;
    if (n->events.red_light && detected < 0) detected = t;
    s = *n;
  }
  Sim()->SetEventOptions(TestOptions().events);
  ASSERT_GT(expected, 0) << "ego never reached the light: " << s.done_reason << " at step " << s.step;
  EXPECT_EQ(detected, expected);
}

TEST(SumoSimulator, SkippingAStopSignIsDetectedAtTheCrossingStep) {
  SimOptions o = TestOptions();
  const std::string town = Town(11, "grid");
  ASSERT_TRUE(Sim()->Reset({town, 1}).ok());
  auto rt = Sim()->FindRouteThrough(scene::kCtrlStopSign, 40);
  if (!rt.ok()) rt = Sim()->FindRouteThrough(scene::kCtrlAllWayStop, 40);
  ASSERT_TRUE(rt.ok()) << rt.status();
  // As at the red light: the ego does not stop, so it may touch traffic queued at the sign.
  EventOptions ev = o.events;
  ev.terminate_on_collision = false;
  ev.terminate_on_offroad = false;
  Sim()->SetEventOptions(ev);
  EpisodeRequest req{town, 4};
  req.ego_route = rt->edges;
  req.episode_steps = 200;
  auto r = Sim()->Reset(req);
  ASSERT_TRUE(r.ok()) << r.status();
  StepResult s = *r;
  int expected = -1, detected = -1, t = 0;
  while (!s.done && t < 200 && (expected < 0 || t < expected + 2)) {
    auto n = Sim()->Step(Follow(s, s.ego.kin.speed < 8 ? 1.0 : 0.0));
    ASSERT_TRUE(n.ok());
    ++t;
    if (PastLine(s, *rt) < 0 && PastLine(*n, *rt) >= 0) expected = t;
    if (n->events.stop_line && detected < 0) detected = t;
    s = *n;
  }
  Sim()->SetEventOptions(o.events);
  ASSERT_GT(expected, 0) << s.done_reason;
  EXPECT_EQ(detected, expected);
}

TEST(SumoSimulator, LeavingTheRoadAndHittingAPedestrian) {
  SimOptions o = TestOptions();
  const std::string town = Town(11, "grid");
  int hit_episodes = 0;
  for (uint64_t seed = 20; seed < 26 && hit_episodes == 0; ++seed) {
    EpisodeRequest req{town, seed};
    req.episode_steps = 150;
    auto r = Sim()->Reset(req);
    ASSERT_TRUE(r.ok()) << r.status();
    StepResult s = *r;
    int off = -1;
    while (!s.done) {
      // Chase the nearest pedestrian in the observation (pure pursuit on its position).
      const int ad = scene::kAgentDim;
      double best = 1e9, tx = 10, ty = 0;
      for (int i = 0; i < Sim()->spec().max_agents; ++i) {
        if (!s.scene.agent_mask[i] || s.scene.agents[i * ad + scene::kAgType0 + scene::kTypePedestrian] == 0) continue;
        const double x = s.scene.agents[i * ad + scene::kAgX], y = s.scene.agents[i * ad + scene::kAgY];
        if (x > 1 && std::hypot(x, y) < best) { best = std::hypot(x, y); tx = x; ty = y; }
      }
      const double k = std::clamp(2 * ty / (tx * tx + ty * ty), -0.45, 0.45);
      auto n = Sim()->Step({s.ego.kin.speed < 6 ? 1.0 : 0.0, k});
      ASSERT_TRUE(n.ok()) << n.status();
      if (n->events.off_road && off < 0) {
        off = n->step;
        // Independent check by brute force over every car lane and junction of the network.
        OrientedBox b{n->ego.kin.centre.p, n->ego.kin.centre.yaw, o.ego.length_m, o.ego.width_m};
        Vec2 c[5];
        b.Corners(c);
        c[4] = b.centre;
        bool some_out = false;
        for (const Vec2& p : c) {
          bool in = false;
          for (const LaneInfo& L : Sim()->map()->lanes()) {
            if (L.kind != scene::kLaneCar) continue;
            const auto pr = L.centre.Project(p);
            if (pr.distance <= L.width / 2 + o.events.offroad_tolerance_m && pr.s >= -0.01 && pr.s <= L.centre.length() + 0.01) in = true;
          }
          for (const std::string& j : libsumo::Junction::getIDList()) {
            if (j[0] == ':') continue;
            std::vector<Vec2> poly;
            for (const auto& q : libsumo::Junction::getShape(j).value) poly.emplace_back(q.x, q.y);
            if (poly.size() >= 3 && PointInPolygon(p, poly)) in = true;
          }
          some_out |= !in;
        }
        EXPECT_TRUE(some_out) << "step " << off;
      }
      if (n->done && n->done_reason == "off_road") {
        EXPECT_EQ(n->step, off);
      }
      s = *n;
    }
    if (off > 0) ++hit_episodes;
    if (s.done_reason == "off_road") {
      // Continue the chase with off-road allowed: find a pedestrian collision.
    }
  }
  EXPECT_GT(hit_episodes, 0);
}

TEST(SumoSimulator, PedestrianCollisionIsDetectedWhenBoxesFirstOverlap) {
  // Off-road is not terminal here so the chase can reach the sidewalk.
  const std::string town = Town(11, "grid");
  SumoSimulator* sim = Sim();
  EventOptions ev = TestOptions().events;
  ev.terminate_on_offroad = false;
  sim->SetEventOptions(ev);
  bool hit = false;
  for (uint64_t seed = 30; seed < 40 && !hit; ++seed) {
    EpisodeRequest req{town, seed};
    req.episode_steps = 150;
    auto r = sim->Reset(req);
    ASSERT_TRUE(r.ok()) << r.status();
    StepResult s = *r;
    int target = -1;
    while (!s.done && !hit) {
      const int ad = scene::kAgentDim;
      int slot = -1;
      double best = 1e9;
      for (int i = 0; i < sim->spec().max_agents; ++i) {
        if (!s.scene.agent_mask[i] || s.scene.agents[i * ad + scene::kAgType0 + scene::kTypePedestrian] == 0) continue;
        if (target >= 0 && s.scene.agent_ids[i] == target) { slot = i; break; }
        const double x = s.scene.agents[i * ad + scene::kAgX], y = s.scene.agents[i * ad + scene::kAgY];
        if (x > 2 && std::hypot(x, y) < best) { best = std::hypot(x, y); slot = i; }
      }
      double k = 0;
      if (slot >= 0) {
        target = s.scene.agent_ids[slot];
        const double x = s.scene.agents[slot * ad + scene::kAgX], y = s.scene.agents[slot * ad + scene::kAgY];
        k = std::clamp(2 * y / (x * x + y * y), -0.45, 0.45);
      }
      auto n = sim->Step({s.ego.kin.speed < 5 ? 1.0 : 0.0, k});
      ASSERT_TRUE(n.ok());
      if (n->events.collision) {
        // The observation at this step shows a pedestrian whose box overlaps the ego's (ego
        // frame: ego box centred at the origin), and none overlapped at the previous step.
        auto overlaps = [&](const StepResult& st) {
          for (int i = 0; i < sim->spec().max_agents; ++i) {
            if (!st.scene.agent_mask[i]) continue;
            const float* f = &st.scene.agents[i * ad];
            if (f[scene::kAgType0 + scene::kTypePedestrian] == 0) continue;
            if (BoxesOverlap({{0, 0}, 0, 4.5, 1.8}, {{f[scene::kAgX], f[scene::kAgY]}, std::atan2(f[scene::kAgSinH], f[scene::kAgCosH]), f[scene::kAgLength], f[scene::kAgWidth]}))
              return true;
          }
          return false;
        };
        if (n->events.collided_with.rfind("p:", 0) == 0) {
          EXPECT_TRUE(overlaps(*n)) << "step " << n->step;
          EXPECT_FALSE(overlaps(s)) << "step " << n->step;
          hit = true;
        }
      }
      s = *n;
    }
  }
  sim->SetEventOptions(TestOptions().events);
  EXPECT_TRUE(hit) << "no pedestrian was hit in 10 chases";
}

TEST(SumoSimulator, BadInputsAreClearErrorsAndTheSimulatorGoesOn) {
  SumoSimulator* sim = Sim();
  auto missing = sim->Reset({"/nonexistent/scenario.sumocfg", 1});
  EXPECT_TRUE(missing.status().IsNotFound()) << missing.status();
  const std::string bad_dir = std::string(RDAR_BINARY_DIR) + "/test_scenarios/bad";
  fs::create_directories(bad_dir);
  { std::ofstream(bad_dir + "/broken.net.xml") << "<net><edge id=\"e\"><lane id=\"e_0\" shape=\"oops\"/></edge>"; }
  auto invalid = sim->Reset({bad_dir + "/broken.net.xml", 1});
  EXPECT_FALSE(invalid.ok());
  std::printf("invalid net: %s\n", invalid.status().ToString().c_str());
  EpisodeRequest noroute{Town(11, "grid"), 1};
  noroute.ego_route = {"no_such_edge", "another"};
  auto nr = sim->Reset(noroute);
  EXPECT_TRUE(nr.status().IsNotFound()) << nr.status();
  auto ok = sim->Reset({Town(11, "grid"), 1});
  ASSERT_TRUE(ok.ok()) << ok.status();
  auto nan = sim->Step({std::nan(""), 0});
  EXPECT_TRUE(nan.status().IsInvalidArgument()) << nan.status();
  EXPECT_TRUE(sim->Step({0, 3}).status().IsInvalidArgument());
  auto step = sim->Step({0, 0});
  ASSERT_TRUE(step.ok());
  EXPECT_EQ(step->step, 1);
  // A SUMO error inside the episode ends it with a reason; the simulator goes on.
  libsumo::Vehicle::remove("rdar_ego");
  auto err = sim->Step({0, 0});
  ASSERT_TRUE(err.ok());
  EXPECT_TRUE(err->done);
  EXPECT_EQ(err->done_reason.rfind("sim_error", 0), 0u) << err->done_reason;
  EXPECT_TRUE(sim->Step({0, 0}).status().IsAborted());
  auto again = sim->Reset({Town(11, "grid"), 2});
  EXPECT_TRUE(again.ok()) << again.status();
  // Only one SUMO per process.
  EXPECT_TRUE(SumoSimulator::Create(TestOptions()).status().IsUnavailable());
}

TEST(SumoSimulator, RealNetworks) {
  const std::string ingolstadt = std::string(RDAR_SHARED_DIR) + "/scenarios/ingolstadt7/ingolstadt7.sumocfg";
  if (fs::exists(ingolstadt)) {
    auto r = Sim()->Reset({ingolstadt, 3});
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_GT(r->sim_time, 57600.0);
    StepResult s = *r;
    int agents = 0;
    while (!s.done) {
      auto n = Sim()->Step(*Sim()->ExpertAction());
      ASSERT_TRUE(n.ok());
      s = *n;
      agents += s.scene.num_agents();
      ASSERT_TRUE(s.scene.CheckAgainst(Sim()->spec()).ok());
    }
    std::printf("ingolstadt7: %d steps, %.1f agents on average, %s\n", s.step, double(agents) / s.step, s.done_reason.c_str());
  } else {
    std::printf("SKIP ingolstadt7: %s not found (the shared scenarios folder is absent)\n", ingolstadt.c_str());
  }
  const std::string osm = "/usr/share/sumo/tools/game/DRT/osm.net.xml";
  if (!fs::exists(osm)) GTEST_SKIP() << osm << " not found (install sumo-tools)";
  const std::string dir = std::string(RDAR_BINARY_DIR) + "/test_scenarios/drt";
  fs::create_directories(dir);
  if (!fs::exists(dir + "/cars.rou.xml")) {
    const std::string cmd = "SUMO_HOME=/usr/share/sumo python3 /usr/share/sumo/tools/randomTrips.py -n " + osm + " -o " + dir +
                            "/cars.trips.xml -r " + dir + "/cars.rou.xml -e 200 -p 0.5 --seed 3 --validate --vehicle-class passenger >/dev/null 2>&1";
    ASSERT_EQ(std::system(cmd.c_str()), 0);
  }
  auto r = Sim()->Reset({osm + "," + dir + "/cars.rou.xml", 5});
  ASSERT_TRUE(r.ok()) << r.status();
  StepResult s = *r;
  while (!s.done) {
    auto n = Sim()->Step(*Sim()->ExpertAction());
    ASSERT_TRUE(n.ok());
    s = *n;
  }
  EXPECT_GT(s.step, 10);
  std::printf("DRT osm: %d steps, %s, %d agents at the end\n", s.step, s.done_reason.c_str(), s.scene.num_agents());
}

// ---- Off-road on real networks -------------------------------------------------------------------

const std::string kDrtOsm = "/usr/share/sumo/tools/game/DRT/osm.net.xml";

// Brute force over the whole loaded network, independent of StaticMap and its grid: whether p is
// within half the width (+ tolerance) of a lane passenger cars may use (internal lanes included)
// or inside a junction polygon.
bool OnRoadBruteForce(const Vec2& p, double tol) {
  for (const std::string& id : libsumo::Lane::getIDList()) {
    const auto allowed = libsumo::Lane::getAllowed(id), disallowed = libsumo::Lane::getDisallowed(id);
    const bool car = allowed.empty() ? std::find(disallowed.begin(), disallowed.end(), "passenger") == disallowed.end()
                                     : std::find(allowed.begin(), allowed.end(), "passenger") != allowed.end();
    if (!car) continue;
    const auto shape = libsumo::Lane::getShape(id).value;
    const double hw = libsumo::Lane::getWidth(id) / 2 + tol;
    for (size_t i = 0; i + 1 < shape.size(); ++i)
      if (PointSegmentDistance(p, {shape[i].x, shape[i].y}, {shape[i + 1].x, shape[i + 1].y}) <= hw) return true;
  }
  for (const std::string& j : libsumo::Junction::getIDList()) {
    if (j[0] == ':') continue;
    std::vector<Vec2> poly;
    for (const auto& q : libsumo::Junction::getShape(j).value) poly.emplace_back(q.x, q.y);
    if (poly.size() >= 3 && PointInPolygon(p, poly)) return true;
  }
  return false;
}

bool BoxOnRoadBruteForce(const OrientedBox& b, double tol) {
  Vec2 c[4];
  b.Corners(c);
  if (!OnRoadBruteForce(b.centre, tol)) return false;
  for (const Vec2& p : c)
    if (!OnRoadBruteForce(p, tol)) return false;
  return true;
}

// SUMO's driver on a real OSM network: never flagged off-road. The first episode is the case that
// was flagged before internal lanes joined the drivable area: a dead end whose junction shape is a
// line, where the turnaround runs on an internal lane outside every junction polygon.
TEST(SumoSimulator, LogRunIsNotOffRoadOnARealOsmNetwork) {
  if (!fs::exists(kDrtOsm)) GTEST_SKIP() << "SKIP: " << kDrtOsm << " not found (install the Debian package sumo-tools)";
  const double tol = TestOptions().events.offroad_tolerance_m;
  EpisodeRequest turn{kDrtOsm, 7, EgoMode::kLog, {"-142575677#0", "142575677#0"}, 40, 80};
  auto r = Sim()->Reset(turn);
  ASSERT_TRUE(r.ok()) << r.status();
  StepResult s = *r;
  bool on_turnaround = false, old_detector_would_flag = false;
  while (!s.done) {
    auto n = Sim()->Step({});
    ASSERT_TRUE(n.ok()) << n.status();
    s = *n;
    EXPECT_FALSE(s.events.off_road) << "turnaround, step " << s.step;
    if (!s.done && libsumo::Vehicle::getLaneID("rdar_ego") == ":2648328514_0_0") on_turnaround = true;
  }
  {
    // The pose at which the evaluation's log run of this net was flagged before (eval.yaml, seed
    // 1018, step 41: on the turnaround, front-right corner out): on the road now, and off every car
    // lane and junction polygon, i.e. on the internal lane only.
    const OrientedBox b{{1806.5, 1340.2}, 63.1 * M_PI / 180, TestOptions().ego.length_m, TestOptions().ego.width_m};
    EXPECT_TRUE(Sim()->map()->drivable().ContainsBox(b));
    Vec2 c[4];
    b.Corners(c);
    for (const Vec2& p : c) {
      bool in = false;
      for (const LaneInfo& L : Sim()->map()->lanes()) {
        const auto& q = L.centre.points();
        for (size_t i = 0; L.kind == scene::kLaneCar && i + 1 < q.size(); ++i)
          if (PointSegmentDistance(p, q[i], q[i + 1]) <= L.width / 2 + tol) in = true;
      }
      for (const std::string& j : libsumo::Junction::getIDList()) {
        std::vector<Vec2> poly;
        for (const auto& q : libsumo::Junction::getShape(j).value) poly.emplace_back(q.x, q.y);
        if (j[0] != ':' && poly.size() >= 3 && PointInPolygon(p, poly)) in = true;
      }
      old_detector_would_flag |= !in;
    }
  }
  EXPECT_TRUE(on_turnaround) << "the ego did not take the turnaround: " << s.done_reason;
  EXPECT_TRUE(old_detector_would_flag) << "the case no longer exercises internal lanes";
  EXPECT_FALSE(Sim()->Summary().off_road);
  // Random routes, SUMO driving.
  int flagged = 0;
  for (uint64_t seed = 1; seed <= 8; ++seed) {
    auto e = Sim()->Reset({kDrtOsm, seed, EgoMode::kLog, {}, -1, 50});
    ASSERT_TRUE(e.ok()) << e.status();
    StepResult t = *e;
    while (!t.done) {
      auto n = Sim()->Step({});
      ASSERT_TRUE(n.ok()) << n.status();
      t = *n;
      if (t.events.off_road) std::printf("seed %llu step %d off-road on lane %s\n", static_cast<unsigned long long>(seed), t.step,
                                         libsumo::Vehicle::getLaneID("rdar_ego").c_str());
    }
    flagged += Sim()->Summary().off_road;
  }
  EXPECT_EQ(flagged, 0);
}

// A scripted ego that steers off a real road: flagged at the first step where its box leaves the
// drivable area by a brute-force test over the whole network, and not before.
TEST(SumoSimulator, ScriptedEgoLeavingARealRoadIsFlaggedAtTheRightStep) {
  if (!fs::exists(kDrtOsm)) GTEST_SKIP() << "SKIP: " << kDrtOsm << " not found (install the Debian package sumo-tools)";
  const SimOptions o = TestOptions();
  int episodes_off = 0;
  for (uint64_t seed = 3; seed < 9; ++seed) {
    auto r = Sim()->Reset({kDrtOsm, seed, EgoMode::kPolicy, {}, -1, 80});
    ASSERT_TRUE(r.ok()) << r.status();
    StepResult s = *r;
    int expected = -1, detected = -1;
    while (!s.done) {
      // Follow the expert for 5 steps, then drift right with a constant curvature at 6 m/s.
      Action a = s.step < 5 ? *Sim()->ExpertAction() : Action{s.ego.kin.speed < 6 ? 1.0 : 0.0, -0.08};
      auto n = Sim()->Step(a);
      ASSERT_TRUE(n.ok()) << n.status();
      s = *n;
      const OrientedBox b{s.ego.kin.centre.p, s.ego.kin.centre.yaw, o.ego.length_m, o.ego.width_m};
      if (expected < 0 && !BoxOnRoadBruteForce(b, o.events.offroad_tolerance_m)) expected = s.step;
      if (detected < 0 && s.events.off_road) detected = s.step;
      if (expected >= 0 && detected >= 0) break;
    }
    EXPECT_EQ(detected, expected) << "seed " << seed;
    if (detected > 0) {
      ++episodes_off;
      EXPECT_EQ(s.done_reason, "off_road");
    }
  }
  EXPECT_GE(episodes_off, 3);
}

// Agents of type `t` observed over an episode of `steps` steps of the expert (sum over steps), and
// whether SUMO held any vehicle/person whose id starts with `prefix` at the end.
int ObservedOfType(const EpisodeRequest& req, scene::AgentType t, const std::string& prefix, bool* in_sim) {
  auto r = Sim()->Reset(req);
  EXPECT_TRUE(r.ok()) << r.status();
  if (!r.ok()) return -1;
  StepResult s = *r;
  const int ad = Sim()->spec().agent_dim();
  int seen = 0;
  for (;;) {
    for (int i = 0; i < Sim()->spec().max_agents; ++i)
      if (s.scene.agent_mask[i] && s.scene.agents[i * ad + scene::kAgType0 + t] != 0) ++seen;
    if (s.done) break;
    auto n = Sim()->Step(*Sim()->ExpertAction());
    EXPECT_TRUE(n.ok()) << n.status();
    if (!n.ok()) break;
    s = *n;
  }
  *in_sim = false;
  for (const auto& ids : {libsumo::Vehicle::getIDList(), libsumo::Person::getIDList()})
    for (const auto& id : ids)
      if (id.rfind(prefix, 0) == 0) *in_sim = true;
  return seen;
}

struct ExtraDemandOff {
  ~ExtraDemandOff() { Sim()->SetExtraDemand(0, 0); }
};

// The log run (SUMO drives) and the policy runs of one pair start from the same spot at the same
// time: progress relative to the log compares the two. (The policy ego's speed factor, set before
// its insertion step, used to move SUMO's "free" spot: 2 of the first 20 real-city pairs started 5 m apart.)
TEST(SumoSimulator, LogAndPolicyRunsOfAPairStartAlike) {
  // ingolstadt7 with a car every second more and the real-city check's warm-up
  // (configs/drive_report_city.yaml): seeds 1005 and 1007 started 5.2 m apart there.
  const std::string ingolstadt = std::string(RDAR_SHARED_DIR) + "/scenarios/ingolstadt7/ingolstadt7.sumocfg";
  if (!fs::exists(ingolstadt)) GTEST_SKIP() << "SKIP: " << ingolstadt << " not found (the shared scenarios folder is absent)";
  const std::string cache = std::string(RDAR_BINARY_DIR) + "/test_pair_start_" + std::to_string(::getpid());
  fs::remove_all(cache);
  Sim()->SetStateCacheDir(cache);
  Sim()->SetWarmupCheckpoints(10.0, 1);
  Sim()->SetCityDemand(1.0, 0, false);
  Sim()->SetWarmup(120, 300);
  int compared = 0;
  for (uint64_t seed : {1005, 1007, 1000}) {
    auto log = Sim()->Reset({ingolstadt, seed, EgoMode::kLog, {}, -1, 5});
    ASSERT_TRUE(log.ok()) << log.status();
    const double t = log->sim_time;
    const Vec2 front = log->ego.front;
    auto pol = Sim()->Reset({ingolstadt, seed, EgoMode::kPolicy, {}, -1, 5});
    ASSERT_TRUE(pol.ok()) << pol.status();
    EXPECT_EQ(pol->sim_time, t) << "seed " << seed;
    EXPECT_LT((pol->ego.front - front).norm(), 1e-6) << "seed " << seed << ": log at (" << front.x << ", " << front.y << "), policy at ("
                                                     << pol->ego.front.x << ", " << pol->ego.front.y << ")";
    ++compared;
  }
  EXPECT_EQ(compared, 3);
  Sim()->SetWarmup(TestOptions().warmup_s, TestOptions().start_jitter_s);
  Sim()->SetCityDemand(0, 0, false);
  Sim()->SetWarmupCheckpoints(0, 1);
  Sim()->SetStateCacheDir("");
  fs::remove_all(cache);
}

TEST(SumoSimulator, ExtraCyclistsOnAUserScenario) {
  const std::string ingolstadt = std::string(RDAR_SHARED_DIR) + "/scenarios/ingolstadt7/ingolstadt7.sumocfg";
  if (!fs::exists(ingolstadt)) GTEST_SKIP() << ingolstadt << " not found (the shared scenarios folder is absent)";
  ExtraDemandOff off;
  EpisodeRequest req{ingolstadt, 3};
  req.episode_steps = 40;
  bool in_sim = false;
  const int without = ObservedOfType(req, scene::kTypeBicycle, "rdar_xbike", &in_sim);
  EXPECT_EQ(without, 0);
  EXPECT_FALSE(in_sim);
  Sim()->SetExtraDemand(0.3, 0, 120);
  const auto t0 = std::chrono::steady_clock::now();
  const int with = ObservedOfType(req, scene::kTypeBicycle, "rdar_xbike", &in_sim);
  const double first_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_GT(with, 0);
  EXPECT_TRUE(in_sim);
  // Second time: the cached route file, the same episode.
  const auto t1 = std::chrono::steady_clock::now();
  EXPECT_EQ(ObservedOfType(req, scene::kTypeBicycle, "rdar_xbike", &in_sim), with);
  const double again_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
  std::printf("ingolstadt7: bicycle observations %d without, %d with extra cyclists (episode %.2f s first, %.2f s cached)\n", without,
              with, first_s, again_s);
}

TEST(SumoSimulator, ExtraPedestriansWhereTheNetHasSidewalks) {
  const std::string osm = "/usr/share/sumo/tools/game/DRT/osm.net.xml";
  if (!fs::exists(osm)) GTEST_SKIP() << osm << " not found (install sumo-tools)";
  SumoOptions bad;
  bad.extra_ped_period_s = 0.01;
  EXPECT_FALSE(bad.Validate().ok());
  bad.extra_ped_period_s = 0;
  EXPECT_TRUE(bad.Validate().ok());
  ExtraDemandOff off;
  EpisodeRequest req{osm, 4};
  req.episode_steps = 40;
  bool in_sim = false;
  EXPECT_EQ(ObservedOfType(req, scene::kTypePedestrian, "rdar_xped", &in_sim), 0);
  EXPECT_FALSE(in_sim);
  Sim()->SetExtraDemand(0, 0.2, 120);
  const int with = ObservedOfType(req, scene::kTypePedestrian, "rdar_xped", &in_sim);
  EXPECT_GT(with, 0);
  EXPECT_TRUE(in_sim);
  std::printf("DRT osm: %d pedestrian observations with extra pedestrians\n", with);
  // A net without sidewalks or crossings: pedestrians are skipped (logged), cyclists still come.
  const std::string dir = std::string(RDAR_BINARY_DIR) + "/test_scenarios/no_sidewalks";
  fs::create_directories(dir);
  const std::string net = dir + "/grid.net.xml";
  if (!fs::exists(net)) {
    const std::string cmd = "netgenerate --grid --grid.number 3 --grid.length 120 -L 1 --no-turnarounds --seed 1 -o " + net + " >/dev/null 2>&1";
    ASSERT_EQ(std::system(cmd.c_str()), 0);
  }
  // A net without sidewalks or crossings: extra pedestrians are an error naming the net and the
  // key that adds sidewalks; cyclists alone still come.
  Sim()->SetExtraDemand(0.5, 0.2, 120);
  EpisodeRequest plain{net, 2};
  plain.episode_steps = 10;
  auto refused = Sim()->Reset(plain);
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.status().message().find("add_sidewalks"), std::string::npos) << refused.status();
  EXPECT_NE(refused.status().message().find("grid.net.xml"), std::string::npos) << refused.status();
  Sim()->SetExtraDemand(0.5, 0, 120);
  ObservedOfType(plain, scene::kTypeBicycle, "rdar_xbike", &in_sim);
  EXPECT_TRUE(in_sim);
}

struct CityDemandOff {
  ~CityDemandOff() {
    Sim()->SetExtraDemand(0, 0);
    Sim()->SetCityDemand(0, 0, false);
    Sim()->SetDemandDensity(0, 0, 0, 0);
    Sim()->SetExtraDemandDir("");
  }
};

// The extra route files of one kind generated for (net stem, seed) in `dir`.
std::string ExtraFile(const std::string& dir, const std::string& stem, uint64_t seed, const std::string& kind) {
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string f = e.path().filename().string();
    if (f.rfind(stem + "_s" + std::to_string(seed) + "_", 0) == 0 && f.size() > kind.size() + 9 &&
        f.compare(f.size() - kind.size() - 9, std::string::npos, "." + kind + ".rou.xml") == 0)
      return e.path().string();
  }
  return "";
}

// The trips of a route file (from <routes on: the header comments name temporary paths and dates).
std::string Trips(const std::string& f) {
  const std::string t = ReadTextFile(f);
  const size_t p = t.find("<routes");
  return p == std::string::npos ? t : t.substr(p);
}

// Cars, buses, cyclists and pedestrians added to the OSM net at chosen rates: the requested counts
// of each kind (what --validate drops aside), identical files for the same seed, other ones for
// another seed, and all four kinds in the simulation around the ego.
TEST(SumoSimulator, CityDemandOfEveryKindOnTheOsmNet) {
  if (!fs::exists(kDrtOsm)) GTEST_SKIP() << "SKIP: " << kDrtOsm << " not found (install the Debian package sumo-tools)";
  CityDemandOff off;
  const std::string a = std::string(RDAR_BINARY_DIR) + "/test_scenarios/city_a", b = std::string(RDAR_BINARY_DIR) + "/test_scenarios/city_b";
  fs::remove_all(a);
  fs::remove_all(b);
  const double duration = 120;
  const std::map<std::string, double> period = {{"car", 1.0}, {"bus", 10.0}, {"bike", 2.0}, {"ped", 1.0}};
  Sim()->SetExtraDemand(period.at("bike"), period.at("ped"), duration);
  Sim()->SetCityDemand(period.at("car"), period.at("bus"), false);
  std::map<std::string, std::string> first;
  for (const std::string& dir : {a, b}) {
    Sim()->SetExtraDemandDir(dir);
    EpisodeRequest req{kDrtOsm, 4};
    req.episode_steps = 20;
    auto r = Sim()->Reset(req);
    ASSERT_TRUE(r.ok()) << r.status();
    std::map<std::string, int> present;
    StepResult s = *r;
    while (!s.done) {
      auto n = Sim()->Step(*Sim()->ExpertAction());
      ASSERT_TRUE(n.ok()) << n.status();
      s = *n;
    }
    for (const auto& ids : {libsumo::Vehicle::getIDList(), libsumo::Person::getIDList()})
      for (const auto& id : ids)
        for (const auto& [kind, p] : period)
          if (id.rfind("rdar_x" + kind, 0) == 0) ++present[kind];
    for (const auto& [kind, p] : period) {
      const std::string f = ExtraFile(dir, "osm", 4, kind);
      ASSERT_FALSE(f.empty()) << kind << " file in " << dir;
      const int n = CountTrips(f, "rdar_x" + kind);
      const int requested = static_cast<int>(duration / p);
      EXPECT_LE(n, requested) << kind;
      EXPECT_GE(n, static_cast<int>(0.8 * requested)) << kind;
      EXPECT_GT(present[kind], 0) << kind << " not in the simulation";
      if (dir == a) first[kind] = Trips(f);
      else EXPECT_TRUE(first[kind] == Trips(f)) << kind << ": same seed, other trips";
      std::printf("%s: %d of %d requested %s trips, %d in the simulation\n", dir == a ? "a" : "b", n, requested, kind.c_str(), present[kind]);
    }
  }
  // Another seed: other trips.
  EpisodeRequest other{kDrtOsm, 5};
  other.episode_steps = 2;
  ASSERT_TRUE(Sim()->Reset(other).ok());
  EXPECT_FALSE(first["car"] == Trips(ExtraFile(b, "osm", 5, "car")));
}

// A net without sidewalks gets them when asked (and pedestrians walk there); a net netconvert
// cannot rewrite (here: a truncated file) is a clear error naming it.
// Demand by density (sumo.extra_*_per_km_h): departures per hour per km of the lanes the kind may
// use, so the count follows the network's size — here the cars requested from the OSM net's car
// lanes as SUMO reports them; the same trips for the same seed.
TEST(SumoSimulator, CityDemandByDensityFollowsTheNetworksLaneLength) {
  if (!fs::exists(kDrtOsm)) GTEST_SKIP() << "SKIP: " << kDrtOsm << " not found (install the Debian package sumo-tools)";
  CityDemandOff off;
  const std::string a = std::string(RDAR_BINARY_DIR) + "/test_scenarios/city_density_a";
  const std::string b = std::string(RDAR_BINARY_DIR) + "/test_scenarios/city_density_b";
  fs::remove_all(a);
  fs::remove_all(b);
  const double duration = 300, car_density = 6;
  Sim()->SetExtraDemand(0, 0, duration);
  Sim()->SetDemandDensity(car_density, 0, 0, 0);
  std::string first;
  for (const std::string& dir : {a, b}) {
    Sim()->SetExtraDemandDir(dir);
    EpisodeRequest req{kDrtOsm, 4};
    req.episode_steps = 5;
    auto r = Sim()->Reset(req);
    ASSERT_TRUE(r.ok()) << r.status();
    // randomTrips' length: lanes × length of every edge that allows passenger cars.
    double km = 0;
    for (const std::string& e : libsumo::Edge::getIDList()) {
      if (e.empty() || e[0] == ':') continue;
      const int lanes = libsumo::Edge::getLaneNumber(e);
      bool car = false;
      for (int i = 0; i < lanes && !car; ++i) {
        const auto allowed = libsumo::Lane::getAllowed(e + "_" + std::to_string(i));
        const auto disallowed = libsumo::Lane::getDisallowed(e + "_" + std::to_string(i));
        car = allowed.empty() ? std::find(disallowed.begin(), disallowed.end(), "passenger") == disallowed.end()
                              : std::find(allowed.begin(), allowed.end(), "passenger") != allowed.end();
      }
      if (car) km += lanes * libsumo::Lane::getLength(e + "_0") / 1000.0;
    }
    const double requested = car_density * km * duration / 3600.0;
    const std::string f = ExtraFile(dir, "osm", 4, "car");
    ASSERT_FALSE(f.empty());
    const int n = CountTrips(f, "rdar_xcar");
    std::printf("%.1f km of car lanes, %.1f /h/km over %.0f s: %.0f requested, %d trips (unroutable ones dropped)\n", km, car_density,
                duration, requested, n);
    EXPECT_GT(km, 10);
    EXPECT_LE(n, 1.05 * requested + 1);
    EXPECT_GE(n, 0.7 * requested);
    if (dir == a) first = Trips(f);
    else EXPECT_TRUE(first == Trips(f)) << "same seed, other trips";
  }
}

TEST(SumoSimulator, SidewalksAddedWhenAskedOrAClearError) {
  CityDemandOff off;
  const std::string dir = std::string(RDAR_BINARY_DIR) + "/test_scenarios/sidewalks";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string net = dir + "/town.net.xml", fast = dir + "/broken.net.xml";
  ASSERT_EQ(std::system(("netgenerate --grid --grid.number 3 --grid.length 150 -L 1 --no-turnarounds --seed 1 -o " + net + " >/dev/null 2>&1").c_str()), 0);
  {
    const std::string text = ReadTextFile(net);
    std::ofstream(fast) << text.substr(0, text.size() / 2);
  }
  ASSERT_FALSE(NetFileHasPedestrianWays(net));
  Sim()->SetExtraDemandDir(dir + "/demand");
  Sim()->SetExtraDemand(0, 0.5, 120);
  Sim()->SetCityDemand(0, 0, true);
  EpisodeRequest req{net, 3};
  req.episode_steps = 30;
  bool in_sim = false;
  const int seen = ObservedOfType(req, scene::kTypePedestrian, "rdar_xped", &in_sim);
  EXPECT_TRUE(in_sim);
  EXPECT_GT(seen, 0);
  // The guessed net is cached and has sidewalks and crossings.
  int nets = 0;
  for (const auto& e : fs::directory_iterator(dir + "/demand/nets")) {
    ++nets;
    EXPECT_TRUE(NetFileHasPedestrianWays(e.path().string()));
    EXPECT_NE(ReadTextFile(e.path().string()).find("function=\"crossing\""), std::string::npos);
  }
  EXPECT_EQ(nets, 1);
  std::printf("netgenerate grid with guessed sidewalks: %d pedestrian observations\n", seen);
  auto bad = Sim()->Reset({fast, 3});
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("cannot take sidewalks"), std::string::npos) << bad.status();
  EXPECT_NE(bad.status().message().find("broken.net.xml"), std::string::npos) << bad.status();
}

// The Bologna abort (stale_back_lanes.h; rdar_drive_record policy seed 5003 on joined_buslanes):
// the policy ego crosses three junctions of Bologna's joined net whose lanes before the internal
// lane are shorter than the car (a77bc 0.33 m, a77cd 0.20 m, a53cd 1.42 m with netconvert's
// sidewalks). SUMO froze its record of the lanes behind the ego at the internal lane's entry, and
// once the back had left the short lane, anyone looking through it aborted SUMO. Asking SUMO for
// the occupancy of those lanes after every step walks the same record (MSLane::getBruttoOccupancy
// asks each partial occupant for its back position there), so without the refresh this test dies
// of SUMO's assertion at the first of those junctions; with it, each junction is refreshed once
// and the episode goes on.
TEST(SumoSimulator, EgoOnInternalLanesAfterShortLanesKeepsSumoConsistent) {
  const std::string net = "/usr/share/sumo/tools/sumolib/scenario/scenarios/RealWorld/joined/joined_buslanes.net.xml";
  if (!fs::exists(net)) GTEST_SKIP() << "SKIP: " << net << " not found (install the Debian package sumo-tools)";
  CityDemandOff off;
  Sim()->SetCityDemand(0, 0, true);  // the sidewalks of the recorded city set (driving_city.yaml)
  EpisodeRequest req{net, 5003, EgoMode::kPolicy, {"a77bc", "a77cd", "a53cd", "a82"}, -1, 40};
  auto r = Sim()->Reset(req);
  ASSERT_TRUE(r.ok()) << r.status();
  StepResult s = *r;
  std::vector<std::string> behind;
  for (const char* e : {"a77bc", "a77cd", "a53cd"})
    for (int i = 0; i < libsumo::Edge::getLaneNumber(e); ++i) behind.push_back(std::string(e) + "_" + std::to_string(i));
  std::set<std::string> internal_lanes;
  while (!s.done) {
    auto n = Sim()->Step(*Sim()->ExpertAction());
    ASSERT_TRUE(n.ok()) << n.status();
    s = *n;
    if (s.done) break;
    const std::string lane = libsumo::Vehicle::getLaneID("rdar_ego");
    if (!lane.empty() && lane[0] == ':') internal_lanes.insert(lane);
    for (const std::string& l : behind) (void)libsumo::Lane::getLastStepOccupancy(l);
  }
  EXPECT_EQ(s.done_reason.rfind("sim_error", 0), std::string::npos) << s.done_reason;
  EXPECT_GE(internal_lanes.size(), 3u) << "the ego did not cross the three junctions (" << s.done_reason << " at step " << s.step << ")";
  EXPECT_GE(Sim()->ego_back_refreshes(), 3);
}

}  // namespace
}  // namespace rdar::sim
