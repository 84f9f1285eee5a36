// rdar_drive_record: records behaviour-cloning data for π^D on the TRAIN scenario seeds of a
// scenario-set file (common/sim/scenario_gen.h): SUMO-driven log episodes (observation + the
// applied action that reproduces SUMO's motion), noisy-expert episodes (perturbed, off-distribution
// states labelled with the clean expert action) or π^D-driven episodes (DAgger, expert labels).
// Output format: common/driving/dataset.h. Thin main over the library.
#include <chrono>
#include <cstdio>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "common/core/log.h"
#include "common/driving/dataset.h"
#include "common/driving/rollout.h"
#include "common/driving/tools/tool_util.h"
#include "common/sim/scenario_gen.h"
#include "common/sim/sumo_simulator.h"

using namespace rdar;
using namespace rdar::driving;

namespace {
// Section 'record'.
struct RecordOptions {
  int episodes = 20;                // episodes to record
  long long first_seed = 1;         // episode seeds first_seed .. first_seed + episodes - 1
  std::string driver = "log";       // log | perturbed | policy
  double noise_accel_mps2 = 1.5;    // perturbed: σ of the accel perturbation, m/s²
  double noise_curvature = 0.03;    // perturbed: σ of the curvature perturbation, 1/m
  double noise_prob = 0.5;          // perturbed: share of hold periods that are perturbed
  double beta = 0.3;                // policy: probability per step of taking the expert action
  int visible_k = -1;               // policy: < 0 all agents visible, else a random k per step
  int episode_steps = -1;           // > 0 overrides sim.episode_steps
  Status LoadFrom(ConfigSection& s) {
    RDAR_RETURN_IF_ERROR(s.Read("episodes", &episodes));
    RDAR_RETURN_IF_ERROR(s.Read("first_seed", &first_seed));
    RDAR_RETURN_IF_ERROR(s.Read("driver", &driver));
    RDAR_RETURN_IF_ERROR(s.Read("noise_accel_mps2", &noise_accel_mps2));
    RDAR_RETURN_IF_ERROR(s.Read("noise_curvature", &noise_curvature));
    RDAR_RETURN_IF_ERROR(s.Read("noise_prob", &noise_prob));
    RDAR_RETURN_IF_ERROR(s.Read("beta", &beta));
    RDAR_RETURN_IF_ERROR(s.Read("visible_k", &visible_k));
    RDAR_RETURN_IF_ERROR(s.Read("episode_steps", &episode_steps));
    return Status::Ok();
  }
  Status Validate() const {
    RDAR_RETURN_IF_ERROR(CheckRange("record.episodes", episodes, 1, 1000000));
    if (driver != "log" && driver != "perturbed" && driver != "policy")
      return Status::InvalidArgument(fmt::format("key 'record.driver' = '{}': expected log | perturbed | policy", driver));
    RDAR_RETURN_IF_ERROR(CheckRange("record.noise_accel_mps2", noise_accel_mps2, 0, 10));
    RDAR_RETURN_IF_ERROR(CheckRange("record.noise_curvature", noise_curvature, 0, 0.5));
    RDAR_RETURN_IF_ERROR(CheckRange("record.noise_prob", noise_prob, 0, 1));
    RDAR_RETURN_IF_ERROR(CheckRange("record.beta", beta, 0, 1));
    RDAR_RETURN_IF_ERROR(CheckRange("record.visible_k", visible_k, -1, 4096));
    RDAR_RETURN_IF_ERROR(CheckRange("record.episode_steps", episode_steps, -1, 100000));
    return Status::Ok();
  }
};
}  // namespace

int main(int argc, char** argv) {
  (void)rdar::sim::SettleSumoHome();  // before any thread (sumo_home.h): unset SUMO_HOME → /usr/share/sumo; neither → Create says so
  CLI::App app{"Record pi^D behaviour-cloning data on the train scenario seeds (SUMO)"};
  std::string config, sets_path, out, model_path, driver;
  int episodes = -1;
  long long first_seed = -1;
  app.add_option("--config", config, "YAML config (sections sim, sumo, record; others allowed)");
  app.add_option("--sets", sets_path, "scenario-set file (sets.yaml from rdar_scenarios)")->required();
  app.add_option("--out", out, "output data file (.rdd)")->required();
  app.add_option("--driver", driver, "overrides record.driver: log | perturbed | policy");
  app.add_option("--model", model_path, "pi^D model file (driver policy)");
  app.add_option("--episodes", episodes, "overrides record.episodes");
  app.add_option("--first-seed", first_seed, "overrides record.first_seed");
  CLI11_PARSE(app, argc, argv);
  log::InitLogging("rdar_drive_record");

  sim::SimOptions so;
  sim::SumoOptions sumo;
  RecordOptions ro;
  tools::DieIf(tools::LoadToolConfig(config, {"sim", "sumo", "record"},
                                     [&](const std::string& n, ConfigSection& s) -> Status {
                                       if (n == "sim") return LoadAndValidate(s, &so);
                                       if (n == "sumo") return LoadAndValidate(s, &sumo);
                                       return LoadAndValidate(s, &ro);
                                     }),
               "config");
  if (!driver.empty()) ro.driver = driver;
  if (episodes > 0) ro.episodes = episodes;
  if (first_seed >= 0) ro.first_seed = first_seed;
  tools::DieIf(ro.Validate(), "options");
  auto sets = sim::ReadScenarioSets(sets_path);
  tools::DieIf(sets.status(), "scenario sets");
  if (sets->train.empty()) tools::DieIf(Status::InvalidArgument(fmt::format("'{}' has no train scenarios", sets_path)), "scenario sets");
  std::shared_ptr<const DrivingPolicy> policy;
  if (ro.driver == "policy") {
    if (model_path.empty()) tools::DieIf(Status::InvalidArgument("--model is required with driver 'policy'"), "options");
    auto p = LoadDrivingPolicy(model_path, so.scene);
    tools::DieIf(p.status(), "model");
    policy = *p;
  }
  auto simr = sim::SumoSimulator::Create(so, sumo);
  tools::DieIf(simr.status(), "simulator");
  auto writer = DatasetWriter::Create(out, so.scene);
  tools::DieIf(writer.status(), "output");

  const SampleSource source = ro.driver == "log" ? SampleSource::kLog : ro.driver == "perturbed" ? SampleSource::kPerturbed : SampleSource::kPolicy;
  const auto t0 = std::chrono::steady_clock::now();
  int done = 0, failed = 0;
  for (int i = 0; i < ro.episodes; ++i) {
    const uint64_t seed = static_cast<uint64_t>(ro.first_seed + i);
    sim::EpisodeRequest req;
    req.scenario = sets->TrainScenario(seed);
    req.seed = seed;
    req.episode_steps = ro.episode_steps;
    RolloutOptions opt;
    opt.driver = source == SampleSource::kLog ? Driver::kLog : source == SampleSource::kPerturbed ? Driver::kExpert : Driver::kPolicy;
    opt.seed = seed;
    opt.noise_accel_mps2 = ro.noise_accel_mps2;
    opt.noise_curvature = ro.noise_curvature;
    opt.noise_prob = ro.noise_prob;
    opt.beta = ro.beta;
    opt.visible_k = ro.visible_k;
    opt.clip_accel_min = so.ego.accel_min_mps2;
    opt.clip_accel_max = so.ego.accel_max_mps2;
    opt.clip_curvature = so.ego.max_abs_curvature * 0.98;
    const uint64_t before = (*writer)->records();
    auto ep = RunEpisode(simr->get(), req, policy.get(), opt,
                         [&](const sim::StepResult& b, const sim::Action& taken, const sim::StepResult&) {
                           DrivingSample s;
                           s.source = source;
                           s.episode = static_cast<uint32_t>(i);
                           s.step = static_cast<uint32_t>(b.step);
                           s.applied = taken;
                           s.expert = b.expert_action;
                           s.scene = b.scene;
                           return (*writer)->Append(s);
                         });
    if (!ep.ok()) {
      ++failed;
      log::Warn("episode {} ({}, seed {}) skipped: {}", i, req.scenario, seed, ep.status().ToString());
      if ((*writer)->records() != before) tools::DieIf(Status::Internal("a failed episode left partial records"), "record");
      continue;
    }
    ++done;
    const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double eta = el / (i + 1) * (ro.episodes - i - 1);
    std::fprintf(stderr, "[record %s] episode %d/%d  steps %d  agents %.0f  %s  samples %llu  %.1fs elapsed, ETA %.0fs\n",
                 ro.driver.c_str(), i + 1, ro.episodes, ep->steps, ep->mean_agents, ep->summary.done_reason.c_str(),
                 static_cast<unsigned long long>((*writer)->records()), el, eta);
  }
  tools::DieIf((*writer)->Finish(), "finishing " + out);
  std::printf("wrote %llu samples from %d episodes (%d skipped) to %s\n", static_cast<unsigned long long>((*writer)->records()), done, failed,
              out.c_str());
  return 0;
}
