// The evaluator's core, without DDS: closed-loop episodes of the relevance policy on a fixed list
// of (scenario, seed) pairs for each configured k, the log run of each pair first (the progress
// reference), with weights taken from a WeightsSource between episodes only — never mid-episode —
// and the version used recorded with every result. When a version has finished the list (or a
// newer one arrives first) one report per k goes to the ReportSink and to the reports file; a
// newer version starts the list again. The evaluator service wires the seams to the parameter
// server's weights topic, the EvalReport topic and its stats reporter.
// Thread-safety: none; one thread calls every method (the service's loop).
#pragma once

#include <fstream>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "common/core/clock.h"
#include "common/core/config.h"
#include "common/core/weights.h"
#include "common/driving/driving_policy.h"
#include "common/eval/metrics.h"
#include "common/eval/scorer.h"
#include "common/sim/simulator.h"

namespace rdar::evaluator {

struct EvaluatorOptions {
  std::string legacy_backend;          // the old name of sim.backend ("" when absent)
  std::string scenario_sets;           // sets.yaml of rdar_scenarios; "" = <run_dir>/scenarios/sets.yaml
  std::vector<std::string> scenarios;  // alternatively: explicit scenario paths (seeds 0..episodes-1)
  int episodes = 8;                    // evaluation (scenario, seed) pairs used per version, ≥ 1
  std::vector<int> k = {10};           // agents shown to π^D; one report per k
  std::string label = "rdar";          // method name in results and reports
  std::string results_file;            // "" = <run_dir>/eval/results.jsonl (one episode a line)
  std::string reports_file;            // "" = <run_dir>/eval/reports.jsonl (one report a line)
  double report_period_s = 1.0;        // s between Throughput/Health reports (service)
  // false: a newer version is taken at the next episode (a report may then cover part of the
  // list); true: the current version finishes the whole list first (complete reports).
  bool finish_set = false;

  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// Where new weights come from (the weights topic). Take returns the next snapshot received since
// the last call, false when there is none.
class WeightsSource {
 public:
  virtual ~WeightsSource() = default;
  virtual bool Take(WeightSnapshotData* snapshot) = 0;
};

// One metric of a report: its value with a 95 % interval and the episodes behind it.
struct ReportMetric {
  std::string name;  // "collision_rate", "off_road_rate", "red_light_rate", "stop_line_rate", "comfort", "progress_ratio"
  eval::Interval value;
  int count = 0;
};

// One report of a version at one k (from eval::Aggregate).
struct VersionReport {
  uint64_t version = 0;
  bool complete = false;  // the version ran the whole list
  std::string method;
  int k = 0;
  int episodes = 0;
  std::vector<ReportMetric> metrics;
  int64_t unix_ns = 0;
};

// Where reports and counters go (the EvalReport topic and the stats reporter).
class EvaluatorSink {
 public:
  virtual ~EvaluatorSink() = default;
  virtual void Publish(const VersionReport& report) = 0;
  // Counters ("episodes", "env_steps", "snapshots_refused", "refused", "refused_<reason>") and
  // gauges ("weights_delay_ms").
  virtual void Count(const std::string& counter, double n) = 0;
  virtual void Set(const std::string& gauge, double value) = 0;
};

class EvaluatorCore {
 public:
  // `pairs` is the evaluation list (non-empty); the sources, sinks and simulator must outlive the
  // core. Opens options.results_file for appending (IoError when it cannot); reports are appended
  // to options.reports_file.
  static Result<std::unique_ptr<EvaluatorCore>> Create(const EvaluatorOptions& options, std::unique_ptr<eval::RdarScorer> scorer,
                                                       std::shared_ptr<const driving::DrivingPolicy> driver, sim::Simulator* sim,
                                                       std::vector<std::pair<std::string, uint64_t>> pairs, WeightsSource* weights,
                                                       EvaluatorSink* sink, const Clock& clock = SystemClock::Get());

  enum class Step {
    kWaiting,     // no weights yet, or this version has finished the list: nothing ran
    kLogEpisode,  // a pair's log run ran (or failed: the pair then has no log reference)
    kEpisode,     // a policy episode ran
    kFailed,      // a policy episode failed (its job is skipped)
  };
  // Takes newer weights (between episodes; with finish_set only when the list is done), then runs
  // the next episode of the list.
  Step RunOnce();

  bool has_weights() const { return has_weights_; }
  uint64_t version() const { return version_; }
  size_t next_job() const { return next_job_; }
  size_t jobs() const { return opt_.k.size() * pairs_.size(); }

 private:
  EvaluatorCore(const EvaluatorOptions& options, std::unique_ptr<eval::RdarScorer> scorer,
                std::shared_ptr<const driving::DrivingPolicy> driver, sim::Simulator* sim,
                std::vector<std::pair<std::string, uint64_t>> pairs, WeightsSource* weights, EvaluatorSink* sink,
                const Clock& clock);
  bool TakeWeights();
  void PublishReports(bool complete);

  EvaluatorOptions opt_;
  std::unique_ptr<eval::RdarScorer> scorer_;
  std::shared_ptr<const driving::DrivingPolicy> driver_;
  sim::Simulator* sim_;
  std::vector<std::pair<std::string, uint64_t>> pairs_;
  WeightsSource* weights_;
  EvaluatorSink* sink_;
  const Clock* clock_;
  std::ofstream results_;
  std::map<std::pair<std::string, uint64_t>, eval::EpisodeRecord> logs_;
  std::vector<eval::EpisodeRecord> records_;  // of report_version_
  bool has_weights_ = false;
  uint64_t version_ = 0, report_version_ = 0;
  size_t next_job_ = 0;
};

}  // namespace rdar::evaluator
