// rdar_scenarios: generates synthetic towns (deterministic per seed) and writes the train/eval
// scenario-set file. Thin main over common/sim/scenario_gen.h.
#include <cstdio>
#include <filesystem>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "common/core/config.h"
#include "common/core/log.h"
#include "common/sim/scenario_gen.h"

int main(int argc, char** argv) {
  CLI::App app{"Generate synthetic SUMO towns and a train/eval scenario-set file (sets.yaml)"};
  std::string out = "scenarios", config;
  int n_train = 8, n_eval = 4, eval_seeds = 5;
  unsigned long long seed = 1;
  app.add_option("--out", out, "output directory (towns in <out>/train/*, <out>/eval/*, sets in <out>/sets.yaml)");
  app.add_option("--config", config, "YAML file with a 'town:' section (common/sim/scenario_gen.h TownOptions)");
  app.add_option("--train", n_train, "number of training towns")->check(CLI::Range(1, 10000));
  app.add_option("--eval", n_eval, "number of evaluation towns")->check(CLI::Range(0, 10000));
  app.add_option("--eval-seeds", eval_seeds, "episode seeds per evaluation town")->check(CLI::Range(1, 10000));
  app.add_option("--seed", seed, "master seed: train towns use seeds 2^20·seed + i, eval towns 2^20·seed + 2^19 + i");
  CLI11_PARSE(app, argc, argv);
  rdar::log::InitLogging("rdar_scenarios");
  rdar::sim::TownOptions opts;
  if (!config.empty()) {
    auto y = rdar::LoadYamlFile(config);
    if (!y.ok()) { fmt::print(stderr, "error: {}\n", y.status().ToString()); return 1; }
    rdar::ConfigSection root(y.value(), config);
    auto town = root.Section("town");
    if (!town.ok()) { fmt::print(stderr, "error: {}\n", town.status().ToString()); return 1; }
    root.Allow({"sim", "scene", "sumo", "fake"});
    rdar::Status s = rdar::LoadAndValidate(town.value(), &opts);
    if (s.ok()) s = root.Finish();
    if (!s.ok()) { fmt::print(stderr, "error: {}\n", s.ToString()); return 1; }
  }
  if (rdar::Status s = opts.Validate(); !s.ok()) { fmt::print(stderr, "error: {}\n", s.ToString()); return 1; }
  rdar::sim::ScenarioSets sets;
  std::vector<std::pair<std::string, uint64_t>> eval_towns;  // (dir, town seed)
  const uint64_t base = static_cast<uint64_t>(seed) << 20;
  for (int set = 0; set < 2; ++set) {
    const int n = set == 0 ? n_train : n_eval;
    for (int i = 0; i < n; ++i) {
      const uint64_t ts = base + (set == 0 ? 0 : (1u << 19)) + i;
      const std::string dir = fmt::format("{}/{}/town_{:06d}", out, set == 0 ? "train" : "eval", ts & 0xfffff);
      auto info = rdar::sim::GenerateTown(opts, ts, dir);
      if (!info.ok()) { fmt::print(stderr, "error: town {}: {}\n", ts, info.status().ToString()); return 1; }
      rdar::log::Info("{} town {}: {} ({} junctions, {} lights, {} all-way stops)", set == 0 ? "train" : "eval", ts, info->shape,
                      info->junctions, info->traffic_lights, info->allway_stops);
      if (set == 0) sets.train.push_back(info->dir);
      else eval_towns.emplace_back(info->dir, ts);
    }
  }
  // Seed-major (every town's first seed, then every town's second, …): the first n pairs — what
  // eval.max_episodes, eval.curve_episodes and the evaluator service's `episodes` take — cover
  // all towns instead of the first few.
  for (int k = 0; k < eval_seeds; ++k)
    for (const auto& [dir, ts] : eval_towns) sets.eval.emplace_back(dir, ts * 1000 + k);
  const std::string path = out + "/sets.yaml";
  if (rdar::Status s = rdar::sim::WriteScenarioSets(sets, path); !s.ok()) { fmt::print(stderr, "error: {}\n", s.ToString()); return 1; }
  fmt::print("wrote {} train and {} eval towns, sets in {}\n", sets.train.size(), n_eval, path);
  return 0;
}
