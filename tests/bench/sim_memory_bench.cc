// Simulator memory over many episodes (issue #20's soak): SumoSimulator resets + short episodes on
// the towns a config's run generates (rdar_scenarios' train or eval towns, same seeds), with the
// config's sim: and sumo: sections, printing every --report-every resets the process's RSS and
// glibc's heap (mallinfo2: bytes in use, free bytes kept in the arenas, mmapped bytes), so that a
// growth shows whether memory is still allocated (a leak) or only kept by the allocator. Variants:
// --trim (malloc_trim(0) after every reset), --recreate-every M (destroy the SumoSimulator and create
// a new one every M resets). One line per report: resets, RSS MB, in use MB, free MB, mmap MB.
// --driver: the ego's controller — follow (pure pursuit at 8 m/s), expert (the simulator's expert),
// reckless (the expert with a per-episode speed bias and steering noise, seeded: it leaves lanes,
// cuts junction corners and hits agents, as an untrained relevance filter makes π^D do); with
// --first-seed, a loop that a SUMO abort ended can go on from the seed after the one logged.
#include <malloc.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <libsumo/libsumo.h>

#include "common/core/config.h"
#include "common/sim/scenario_gen.h"
#include "common/sim/sumo_simulator.h"
#include "common/testing/testing.h"

using namespace rdar;
using namespace rdar::sim;

namespace {

double RssMb() {
  std::ifstream f("/proc/self/statm");
  long size = 0, rss = 0;
  f >> size >> rss;
  return rss * static_cast<double>(sysconf(_SC_PAGESIZE)) / (1 << 20);
}

// Straight on towards 8 m/s along the observed route (as sim_bench's Follow).
Action Follow(const scene::Scene& s) {
  Action a{0, 0};
  a.accel = std::clamp(0.8 * (8.0 - s.ego[scene::kEgoSpeed]), -3.0, 1.5);
  for (size_t i = 0; i < s.route_mask.size(); ++i) {
    if (!s.route_mask[i]) continue;
    const double x = s.route[2 * i], y = s.route[2 * i + 1];
    if (x * x + y * y < 64) continue;
    a.curvature = std::clamp(2 * y / (x * x + y * y), -0.45, 0.45);
    break;
  }
  return a;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"sim_memory_bench: RSS and heap of a SumoSimulator over many resets"};
  std::string config = std::string(RDAR_SOURCE_DIR) + "/configs/quick.yaml";
  std::string set = "train";
  int resets = 200, every = 25, steps = 50, recreate_every = 0, towns = 3, eval_seeds = 2;
  bool trim = false;
  std::string driver = "follow";
  uint64_t first_seed = 1;
  app.add_option("--config", config, "experiment YAML whose sim: and sumo: sections the simulator uses");
  app.add_option("--set", set, "train (new seed each reset, towns in turn) | eval (the evaluator's fixed (town, seed) pairs in turn)");
  app.add_option("--towns", towns, "towns of the set (rdar_scenarios --train/--eval with --seed 1)");
  app.add_option("--eval-seeds", eval_seeds, "seeds per eval town");
  app.add_option("--resets", resets, "episodes");
  app.add_option("--report-every", every, "resets between report lines");
  app.add_option("--steps", steps, "steps per episode at most (the episode may end earlier)");
  app.add_flag("--trim", trim, "malloc_trim(0) after every reset");
  app.add_option("--recreate-every", recreate_every, "destroy and create the SumoSimulator every M resets (0 = never)");
  app.add_option("--driver", driver, "follow | expert | reckless");
  std::string episodes_out;
  app.add_option("--episodes-out", episodes_out, "file: one line per episode (town, seed, steps, end, reward, progress, agents), to diff runs");
  app.add_option("--first-seed", first_seed, "seed of the first train episode (then +1 per reset)");
  CLI11_PARSE(app, argc, argv);
  if (driver != "follow" && driver != "expert" && driver != "reckless") return std::fprintf(stderr, "--driver: follow | expert | reckless\n"), 1;
  (void)SettleSumoHome();

  SimOptions so;
  SumoOptions sumo;
  {
    auto y = LoadYamlFile(config);
    if (!y.ok()) return std::fprintf(stderr, "%s\n", y.status().ToString().c_str()), 1;
    ConfigSection root(y.value(), config);
    auto s = root.Section("sim");
    auto u = root.Section("sumo");
    if (!s.ok() || !u.ok() || !so.LoadFrom(s.value()).ok() || !sumo.LoadFrom(u.value()).ok() || !so.Validate().ok() || !sumo.Validate().ok())
      return std::fprintf(stderr, "cannot read sim:/sumo: of %s\n", config.c_str()), 1;
  }
  const std::string cache = testing::MakeTempDir("simmem_cache");
  sumo.state_cache_dir = cache;
  // The towns of `rdar_scenarios --seed 1` (default TownOptions = configs/sim.yaml's town: section).
  std::vector<std::pair<std::string, uint64_t>> pairs;  // (town, fixed seed or 0 = new seed per reset)
  const uint64_t base = 1ull << 20;
  for (int i = 0; i < towns; ++i) {
    const uint64_t ts = base + (set == "eval" ? (1u << 19) : 0) + i;
    const std::string dir = fmt::format("{}/bench_scenarios/quick_{}_{:06d}", RDAR_BINARY_DIR, set, ts & 0xfffff);
    if (!std::filesystem::exists(dir + "/scenario.sumocfg")) {
      auto g = GenerateTown(TownOptions{}, ts, dir);
      if (!g.ok()) return std::fprintf(stderr, "%s\n", g.status().ToString().c_str()), 1;
    }
    if (set == "eval")
      for (int k = 0; k < eval_seeds; ++k) pairs.emplace_back(dir, ts * 1000 + k);
    else
      pairs.emplace_back(dir, 0);
  }
  if (set == "eval") {  // seed-major, as sets.yaml
    std::vector<std::pair<std::string, uint64_t>> sorted;
    for (int k = 0; k < eval_seeds; ++k)
      for (int i = 0; i < towns; ++i) sorted.push_back(pairs[static_cast<size_t>(i * eval_seeds + k)]);
    pairs = sorted;
  }

  auto sim = std::move(SumoSimulator::Create(so, sumo).value());
  std::FILE* episodes = episodes_out.empty() ? nullptr : std::fopen(episodes_out.c_str(), "w");
  std::printf("| resets | RSS MB | heap in use MB | heap free MB | mmap MB | SUMO vehicles+persons | s |\n|---|---|---|---|---|---|---|\n");
  const auto t0 = std::chrono::steady_clock::now();
  uint64_t next_seed = first_seed;
  int failed = 0;
  for (int r = 0; r <= resets; ++r) {
    if (r % every == 0) {
      const struct mallinfo2 mi = mallinfo2();
      std::printf("| %d | %.1f | %.1f | %.1f | %.1f | %d | %.0f |\n", r, RssMb(), mi.uordblks / 1048576.0, mi.fordblks / 1048576.0,
                  mi.hblkhd / 1048576.0, r ? libsumo::Vehicle::getIDCount() + libsumo::Person::getIDCount() : 0,
                  std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      std::fflush(stdout);
    }
    if (r == resets) break;
    if (recreate_every > 0 && r > 0 && r % recreate_every == 0) {
      sim.reset();
      sim = std::move(SumoSimulator::Create(so, sumo).value());
    }
    const auto& [dir, fixed] = pairs[static_cast<size_t>(r) % pairs.size()];
    EpisodeRequest req;
    req.scenario = dir;
    req.seed = fixed ? fixed : next_seed++;
    auto st = sim->Reset(req);
    if (!st.ok()) {
      ++failed;
      std::fprintf(stderr, "reset %d: %s\n", r, st.status().ToString().c_str());
      continue;
    }
    scene::Scene s = st->scene;
    std::mt19937_64 noise(req.seed * 7919 + 17);
    std::normal_distribution<double> steer(0.0, 0.08);
    const double bias = std::uniform_real_distribution<double>(-1.0, 2.5)(noise);
    for (int k = 0; k < steps; ++k) {
      Action a = Follow(s);
      if (driver != "follow") {
        auto e = sim->ExpertAction();
        if (e.ok()) a = *e;
        if (driver == "reckless") {
          a.accel = std::clamp(a.accel + bias, -6.0, 4.0);
          a.curvature = std::clamp(a.curvature + steer(noise), -0.45, 0.45);
        }
      }
      auto x = sim->Step(a);
      if (!x.ok() || x->done) break;
      s = x->scene;
    }
    if (episodes) {
      const EpisodeSummary sum = sim->Summary();
      std::fprintf(episodes, "%s %llu %d %s %.9g %.9g %d\n", std::filesystem::path(dir).filename().c_str(),
                   static_cast<unsigned long long>(req.seed), sum.steps, sum.done_reason.c_str(), sum.total_reward, sum.progress_m,
                   libsumo::Vehicle::getIDCount() + libsumo::Person::getIDCount());
    }
    if (trim) malloc_trim(0);
  }
  std::printf("failed resets: %d\n", failed);
  if (episodes) std::fclose(episodes);
  sim.reset();
  std::filesystem::remove_all(cache);
  return 0;
}
