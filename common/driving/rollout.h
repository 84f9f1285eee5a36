// Closed-loop episodes of π^D (or of SUMO's log driver, or a noisy expert) on any Simulator, with a
// visibility rule (all agents, or a random k each step), and the aggregation of the paper's Table 1 metrics
// metrics over episodes with counts and 95 % confidence intervals. Used by the data recorder
// (DAgger / perturbed states), the quality report and the tests. Not thread-safe: one thread
// drives one Simulator; the policy itself may be shared.
#pragma once

#include <functional>
#include <random>
#include <string>
#include <vector>

#include "common/core/status.h"
#include "common/driving/driving_policy.h"
#include "common/sim/simulator.h"

namespace rdar::driving {

enum class Driver {
  kLog,       // SUMO's own driver (EgoMode::kLog)
  kPolicy,    // π^D picks the action (mode or sample)
  kExpert,    // the expert controller, optionally with noise (perturbed states)
};

struct RolloutOptions {
  Driver driver = Driver::kPolicy;
  ActionChoice choice = ActionChoice::kMode;
  int visible_k = -1;            // < 0: every agent visible; else a random k agents each step
  // kExpert noise: accel N(0, σ_a) and curvature N(0, σ_k) held for a random 1–10 steps, applied
  // with probability noise_prob per hold period.
  double noise_accel_mps2 = 1.5;
  double noise_curvature = 0.03;
  double noise_prob = 0.5;
  // kPolicy with beta > 0: each step the expert action is taken instead with probability beta.
  double beta = 0.0;
  uint64_t seed = 0;             // visibility, sampling and noise draws
  double clip_accel_min = -10.0, clip_accel_max = 6.0, clip_curvature = 0.49;  // ego action range
};

// Per step: the observation the driver saw (before its action), the action taken (for kLog: the
// applied action reported by the next step), and the resulting step.
using StepCallback = std::function<Status(const sim::StepResult& before, const sim::Action& taken, const sim::StepResult& after)>;

struct EpisodeOutcome {
  sim::EpisodeSummary summary;
  double mean_agents = 0;  // present agents per observation
  int steps = 0;
  // At a collision: the nearest agent in the observation before it (ego frame, m; type) and the
  // ego speed — tells rear-end (x < 0), head-on/leader (x > 0) and side impacts apart.
  double hit_x = 0, hit_y = 0, hit_ego_speed = 0;
  int hit_type = -1;
};

// Runs one episode to its end. policy may be null for kLog/kExpert.
Result<EpisodeOutcome> RunEpisode(sim::Simulator* sim, sim::EpisodeRequest request, const DrivingPolicy* policy,
                                  const RolloutOptions& options, const StepCallback& on_step = {});

// A rate with its count and Wilson 95 % interval.
struct Rate {
  int hits = 0, n = 0;
  double rate() const { return n ? static_cast<double>(hits) / n : 0.0; }
  double lo = 0, hi = 0;
};
Rate WilsonRate(int hits, int n);

// A mean with a normal-approximation 95 % interval.
struct MeanCi {
  int n = 0;
  double mean = 0, lo = 0, hi = 0;
};
MeanCi MeanInterval(const std::vector<double>& v);

// One evaluated episode of a condition, paired with the log episode of the same scenario+seed.
struct EvalEpisode {
  sim::EpisodeSummary summary;
  double log_progress_m = 0;
  double mean_agents = 0;
  // Whether the log episode ran its course (time limit or route end): one that its own collision
  // or off-road cut short has no reference progress for the rest of the time.
  bool log_ran_out = true;
};

struct ConditionMetrics {
  Rate collision, off_road, red_light, stop_line;
  MeanCi comfort, progress_ratio, progress_m;
  int episodes = 0;
};
// Progress ratio is averaged over episodes whose log ran its course and progressed at least
// min_log_progress_m (a log that collided after 10 m is no reference for a 30 s episode).
ConditionMetrics Summarize(const std::vector<EvalEpisode>& episodes, double min_log_progress_m = 5.0);

}  // namespace rdar::driving
