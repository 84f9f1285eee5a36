#include "services/evaluator/evaluator_core.h"

#include <fmt/format.h>

#include "common/core/json.h"
#include "common/core/log.h"
#include "common/eval/runner.h"

namespace rdar::evaluator {
namespace {

// Every result records the weight version that produced it and when the episode ran (first, then
// the record's own keys).
std::string WithVersion(const eval::EpisodeRecord& r, uint64_t version, int64_t start_ns, int64_t end_ns) {
  Json j = {{"version", version}, {"start_unix_ns", start_ns}, {"end_unix_ns", end_ns}};
  j.update(eval::ToJson(r));
  return JsonLine(j);
}

}  // namespace

Status EvaluatorOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("backend", &legacy_backend));
  RDAR_RETURN_IF_ERROR(s.Read("scenario_sets", &scenario_sets));
  RDAR_RETURN_IF_ERROR(s.Read("scenarios", &scenarios));
  RDAR_RETURN_IF_ERROR(s.Read("episodes", &episodes));
  RDAR_RETURN_IF_ERROR(s.Read("k", &k));
  RDAR_RETURN_IF_ERROR(s.Read("label", &label));
  RDAR_RETURN_IF_ERROR(s.Read("results_file", &results_file));
  RDAR_RETURN_IF_ERROR(s.Read("reports_file", &reports_file));
  RDAR_RETURN_IF_ERROR(s.Read("report_period_s", &report_period_s));
  RDAR_RETURN_IF_ERROR(s.Read("finish_set", &finish_set));
  return Status::Ok();
}

Status EvaluatorOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("evaluator.episodes", episodes, 1, 1e6));
  if (k.empty()) return Status::InvalidArgument("key 'evaluator.k': expected a non-empty list of agent counts");
  for (int v : k) RDAR_RETURN_IF_ERROR(CheckRange("evaluator.k", v, 1, 1024));
  RDAR_RETURN_IF_ERROR(CheckNonEmpty("evaluator.label", label));
  return CheckRange("evaluator.report_period_s", report_period_s, 0.05, 60);
}

EvaluatorCore::EvaluatorCore(const EvaluatorOptions& options, std::unique_ptr<eval::RdarScorer> scorer,
                             std::shared_ptr<const driving::DrivingPolicy> driver, sim::Simulator* sim,
                             std::vector<std::pair<std::string, uint64_t>> pairs, WeightsSource* weights, EvaluatorSink* sink,
                             const Clock& clock)
    : opt_(options),
      scorer_(std::move(scorer)),
      driver_(std::move(driver)),
      sim_(sim),
      pairs_(std::move(pairs)),
      weights_(weights),
      sink_(sink),
      clock_(&clock) {}

Result<std::unique_ptr<EvaluatorCore>> EvaluatorCore::Create(const EvaluatorOptions& options, std::unique_ptr<eval::RdarScorer> scorer,
                                                             std::shared_ptr<const driving::DrivingPolicy> driver, sim::Simulator* sim,
                                                             std::vector<std::pair<std::string, uint64_t>> pairs,
                                                             WeightsSource* weights, EvaluatorSink* sink, const Clock& clock) {
  RDAR_RETURN_IF_ERROR(options.Validate());
  if (!scorer || !driver || !sim || !weights || !sink) return Status::InvalidArgument("evaluator core: a null scorer, policy, simulator or seam");
  if (pairs.empty()) return Status::InvalidArgument("evaluator core: no evaluation (scenario, seed) pairs");
  auto core = std::unique_ptr<EvaluatorCore>(
      new EvaluatorCore(options, std::move(scorer), std::move(driver), sim, std::move(pairs), weights, sink, clock));
  core->results_.open(options.results_file, std::ios::app);
  if (!core->results_) return Status::IoError(fmt::format("cannot append to '{}'", options.results_file));
  return core;
}

EvaluatorCore::Step EvaluatorCore::RunOnce() {
  const size_t n_jobs = jobs();
  // Hot reload between episodes only (with finish_set, only once the list is done).
  const bool newer = (opt_.finish_set && has_weights_ && next_job_ < n_jobs) ? false : TakeWeights();
  if (newer) {
    if (!records_.empty()) PublishReports(/*complete=*/false);  // the old version's partial set
    report_version_ = version_;
  }
  if (!has_weights_ || next_job_ >= n_jobs) return Step::kWaiting;
  const int k = opt_.k[next_job_ / pairs_.size()];
  const auto& [scenario, seed] = pairs_[next_job_ % pairs_.size()];
  sim::EpisodeRequest req;
  req.scenario = scenario;
  req.seed = seed;
  if (!logs_.count({scenario, seed})) {
    // The progress reference of this pair first; the next call re-checks the weights, so the
    // policy episode that follows uses the newest ones.
    const int64_t t0 = clock_->UnixNanos();
    auto log_rec = eval::RunLogEpisode(sim_, req);
    if (!log_rec.ok()) {
      log::Warn("log episode {} seed {} failed: {}", scenario, seed, log_rec.status().ToString());
      ++next_job_;
      return Step::kLogEpisode;
    }
    logs_[{scenario, seed}] = *log_rec;
    results_ << WithVersion(*log_rec, 0, t0, clock_->UnixNanos()) << "\n";
    return Step::kLogEpisode;
  }
  ++next_job_;
  eval::RunnerOptions ro;
  ro.k = k;
  const int64_t t0 = clock_->UnixNanos();
  log::Debug("v{} episode started: {} seed {} k {}", version_, scenario, seed, k);
  auto rec = eval::RunEpisode(sim_, *driver_, scorer_.get(), req, ro);
  if (!rec.ok()) {
    log::Warn("episode {} seed {} k {} failed: {}", scenario, seed, k, rec.status().ToString());
    if (next_job_ >= n_jobs && !records_.empty()) PublishReports(/*complete=*/true);
    return Step::kFailed;
  }
  records_.push_back(*rec);
  results_ << WithVersion(*rec, version_, t0, clock_->UnixNanos()) << "\n";
  results_.flush();
  sink_->Count("episodes", 1);
  sink_->Count("env_steps", rec->steps);
  if (next_job_ >= n_jobs) PublishReports(/*complete=*/true);
  return Step::kEpisode;
}

// Takes every snapshot received; true when the weights changed (the next episode uses them).
bool EvaluatorCore::TakeWeights() {
  bool changed = false;
  WeightSnapshotData snap;
  while (weights_->Take(&snap)) {
    if (has_weights_ && snap.version == version_) continue;  // re-delivery of the one in use
    // The one accept path: architecture, size, checksum and not older than the weights in use.
    Status st = scorer_->SetWeights(snap, has_weights_ ? std::optional<uint64_t>(version_) : std::nullopt);
    if (!st.ok()) {
      log::Error("weight snapshot v{} from '{}' refused: {}", snap.version, snap.producer, st.ToString());
      sink_->Count("snapshots_refused", 1);
      sink_->Count("refused", 1);
      sink_->Count(std::string("refused_") + SnapshotRefusalReason(st, snap.params.size(), scorer_->model().layout()->size()), 1);
      continue;
    }
    has_weights_ = true;
    version_ = snap.version;
    next_job_ = 0;
    changed = true;
    // From the learner's publication to its first use (the next episode starts now).
    sink_->Set("weights_delay_ms", (clock_->UnixNanos() - snap.created_unix_ns) / 1e6);
    log::Info("evaluating weights v{}", version_);
  }
  return changed;
}

void EvaluatorCore::PublishReports(bool complete) {
  std::vector<eval::EpisodeRecord> all = records_;
  for (const auto& [key, r] : logs_) all.push_back(r);
  std::ofstream out(opt_.reports_file, std::ios::app);
  for (const auto& m : eval::Aggregate(all)) {
    VersionReport rep;
    rep.version = report_version_;
    rep.complete = complete;
    rep.method = m.method;
    rep.k = m.k;
    rep.episodes = m.episodes;
    rep.unix_ns = clock_->UnixNanos();
    rep.metrics = {{"collision_rate", m.collision.rate, m.collision.count},
                   {"off_road_rate", m.off_road.rate, m.off_road.count},
                   {"red_light_rate", m.red_light.rate, m.red_light.count},
                   {"stop_line_rate", m.stop_line.rate, m.stop_line.count},
                   {"comfort", m.comfort, m.episodes},
                   {"progress_ratio", m.progress_ratio, m.progress_n}};
    sink_->Publish(rep);
    Json line = {{"version", rep.version}, {"complete", complete}, {"method", m.method}, {"k", m.k}, {"episodes", m.episodes}};
    for (const ReportMetric& c : rep.metrics)
      line[c.name] = {{"value", c.value.value}, {"ci_low", c.value.low}, {"ci_high", c.value.high}, {"count", static_cast<uint32_t>(c.count)}};
    out << JsonLine(line) << "\n";
    log::Info("v{} {} k={}: {} episodes, collisions {:.3f} [{:.3f}, {:.3f}], progress ratio {:.3f}", report_version_, m.method, m.k,
              m.episodes, m.collision.rate.value, m.collision.rate.low, m.collision.rate.high, m.progress_ratio.value);
  }
  records_.clear();
}

}  // namespace rdar::evaluator
