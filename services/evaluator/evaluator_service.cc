// evaluator: closed-loop evaluation of the relevance policy during training. Runs
// its own simulator (one SUMO per process), episodes on a fixed list of evaluation scenarios and
// seeds with greedy top-k for each configured k, and hot-reloads weights from the parameter server
// between episodes — never mid-episode, without restarting; the version used is recorded with
// every result. When a version has finished the list (or a newer one arrives), one EvalReport per
// k is published and appended to the reports file.
#include <filesystem>
#include <fstream>
#include <map>

#include <fmt/format.h>

#include "common/core/clock.h"
#include "common/core/json.h"
#include "common/core/log.h"
#include "common/eval/metrics.h"
#include "common/eval/runner.h"
#include "common/eval/scorer.h"
#include "common/service/reporter.h"
#include "common/service/service.h"
#include "common/sim/fake_simulator.h"
#include "common/sim/scenario_gen.h"
#include "common/sim/sumo_simulator.h"
#include "common/transport/msg_convert.h"
#include "idl/rdarPubSubTypes.h"
#include "services/common/driver_loader.h"
#include "services/common/rdar_config.h"

namespace rdar::evaluator {
namespace {

namespace fs = std::filesystem;

struct EvaluatorOptions {
  std::string legacy_backend;          // the old name of sim.backend ("" when absent)
  std::string scenario_sets;           // sets.yaml of rdar_scenarios; "" = <run_dir>/scenarios/sets.yaml
  std::vector<std::string> scenarios;  // alternatively: explicit scenario paths (seeds 0..episodes-1)
  int episodes = 8;                    // evaluation (scenario, seed) pairs used per version, ≥ 1
  std::vector<int> k = {10};           // agents shown to π^D; one report per k
  std::string label = "rdar";          // method name in results and reports
  std::string results_file;            // "" = <run_dir>/eval/results.jsonl (one episode a line)
  std::string reports_file;            // "" = <run_dir>/eval/reports.jsonl (one report a line)
  double report_period_s = 1.0;        // s between Throughput/Health reports
  // false: a newer version is taken at the next episode (a report may then cover part of the
  // list); true: the current version finishes the whole list first (complete reports).
  bool finish_set = false;

  Status LoadFrom(ConfigSection& s) {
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
  Status Validate() const {
    RDAR_RETURN_IF_ERROR(CheckRange("evaluator.episodes", episodes, 1, 1e6));
    if (k.empty()) return Status::InvalidArgument("key 'evaluator.k': expected a non-empty list of agent counts");
    for (int v : k) RDAR_RETURN_IF_ERROR(CheckRange("evaluator.k", v, 1, 1024));
    RDAR_RETURN_IF_ERROR(CheckNonEmpty("evaluator.label", label));
    return CheckRange("evaluator.report_period_s", report_period_s, 0.05, 60);
  }
};

// Every result records the weight version that produced it and when the episode ran (first, then
// the record's own keys).
std::string WithVersion(const eval::EpisodeRecord& r, uint64_t version, int64_t start_ns, int64_t end_ns) {
  Json j = {{"version", version}, {"start_unix_ns", start_ns}, {"end_unix_ns", end_ns}};
  j.update(eval::ToJson(r));
  return JsonLine(j);
}

class EvaluatorService final : public service::Service {
 public:
  static Result<std::unique_ptr<service::Service>> Build(service::ServiceContext& ctx) {
    auto svc = std::unique_ptr<EvaluatorService>(new EvaluatorService());
    auto& o = svc->opt_;
    RDAR_RETURN_IF_ERROR(LoadAndValidate(*ctx.section, &o));
    const fs::path run(ctx.experiment.run_dir);
    if (o.results_file.empty()) o.results_file = (run / "eval" / "results.jsonl").string();
    if (o.reports_file.empty()) o.reports_file = (run / "eval" / "reports.jsonl").string();
    fs::create_directories(fs::path(o.results_file).parent_path());
    fs::create_directories(fs::path(o.reports_file).parent_path());
    services::RdarSection rdar;
    RDAR_RETURN_IF_ERROR(services::LoadRdarSection(ctx, &rdar));
    RDAR_ASSIGN_OR_RETURN(auto model, rl::RdarModel::Create(rdar.model, ctx.scene));
    svc->scorer_ = std::make_unique<eval::RdarScorer>(model, o.label);
    RDAR_ASSIGN_OR_RETURN(svc->driver_, services::LoadDriver(ctx));

    sim::SimOptions so;
    RDAR_ASSIGN_OR_RETURN(ConfigSection simsec, ctx.root->Section("sim"));
    RDAR_RETURN_IF_ERROR(so.LoadFrom(simsec));
    RDAR_RETURN_IF_ERROR(simsec.Finish());
    so.scene = ctx.scene;
    RDAR_RETURN_IF_ERROR(sim::ApplyDeprecatedBackend("evaluator.backend", o.legacy_backend, &so));
    RDAR_RETURN_IF_ERROR(so.Validate().WithContext(ctx.config_path.empty() ? "<defaults>" : ctx.config_path));
    if (so.backend == "fake") {
      RDAR_ASSIGN_OR_RETURN(svc->sim_, sim::FakeSimulator::Create(so));
      for (int i = 0; i < o.episodes; ++i) svc->pairs_.emplace_back("fake", static_cast<uint64_t>(i));
    } else {
      sim::SumoOptions sumo;
      RDAR_ASSIGN_OR_RETURN(ConfigSection sumosec, ctx.root->Section("sumo"));
      RDAR_RETURN_IF_ERROR(LoadAndValidate(sumosec, &sumo));
      // Every version is evaluated on the same pairs: their warm-ups run once (shared with the
      // sim_workers' cache folder unless `sumo.state_cache_dir` names another).
      sumo.DefaultStateCacheDir(run.string());
      RDAR_ASSIGN_OR_RETURN(svc->sim_, sim::SumoSimulator::Create(so, sumo));
      if (!o.scenarios.empty()) {
        for (int i = 0; i < o.episodes; ++i) svc->pairs_.emplace_back(o.scenarios[i % o.scenarios.size()], i);
      } else {
        const std::string sets = o.scenario_sets.empty() ? (run / "scenarios" / "sets.yaml").string() : o.scenario_sets;
        auto s = sim::ReadScenarioSets(sets);
        if (!s.ok()) return s.status().WithContext("key 'evaluator.scenario_sets'");
        for (int i = 0; i < o.episodes && i < static_cast<int>(s->eval.size()); ++i) svc->pairs_.push_back(s->eval[i]);
        if (svc->pairs_.empty()) return Status::NotFound(fmt::format("scenario sets '{}' have no evaluation scenarios", sets));
      }
    }
    RDAR_ASSIGN_OR_RETURN(svc->participant_, transport::Participant::Create(ctx.experiment, ctx.name()));
    auto& p = *svc->participant_;
    RDAR_ASSIGN_OR_RETURN(svc->weights_, p.MakeReader<msg::WeightSnapshotPubSubType>(transport::topics::kWeights,
                                                                                    transport::profiles::kWeightsReader));
    RDAR_ASSIGN_OR_RETURN(svc->reports_, p.MakeWriter<msg::EvalReportPubSubType>(transport::topics::kEvalReport,
                                                                                transport::profiles::kStatsWriter));
    RDAR_ASSIGN_OR_RETURN(svc->reporter_, service::Reporter::Create(p, ctx.role, ctx.id));
    svc->name_ = ctx.name();
    return std::unique_ptr<service::Service>(std::move(svc));
  }

  Status Run(const service::StopFlag& stop) override {
    std::ofstream results(opt_.results_file, std::ios::app);
    if (!results) return Status::IoError(fmt::format("cannot append to '{}'", opt_.results_file));
    const size_t jobs = opt_.k.size() * pairs_.size();
    while (!stop.requested()) {
      // Hot reload between episodes only (with finish_set, only once the list is done).
      const bool newer = (opt_.finish_set && has_weights_ && next_job_ < jobs) ? false : TakeWeights();
      if (newer) {
        if (!records_.empty()) PublishReports(/*complete=*/false);  // the old version's partial set
        report_version_ = version_;
      }
      if (!has_weights_ || next_job_ >= jobs) {
        reporter_->Set("version", static_cast<double>(version_));
        Status r = reporter_->MaybeReport(opt_.report_period_s, has_weights_ ? msg::HEALTH_OK : msg::HEALTH_STARTING,
                                          has_weights_ ? fmt::format("v{} evaluated; waiting for a newer version", version_)
                                                       : "waiting for weights");
        if (!r.ok()) log::Debug("stats not published: {}", r.ToString());
        stop.WaitFor(0.1);
        continue;
      }
      const int k = opt_.k[next_job_ / pairs_.size()];
      const auto& [scenario, seed] = pairs_[next_job_ % pairs_.size()];
      sim::EpisodeRequest req;
      req.scenario = scenario;
      req.seed = seed;
      if (!logs_.count({scenario, seed})) {
        // The progress reference of this pair first; the loop then re-checks the weights, so the
        // policy episode that follows uses the newest ones.
        const int64_t t0 = SystemClock::Get().UnixNanos();
        auto log_rec = eval::RunLogEpisode(sim_.get(), req);
        if (!log_rec.ok()) {
          log::Warn("log episode {} seed {} failed: {}", scenario, seed, log_rec.status().ToString());
          ++next_job_;
          continue;
        }
        logs_[{scenario, seed}] = *log_rec;
        results << WithVersion(*log_rec, 0, t0, SystemClock::Get().UnixNanos()) << "\n";
        continue;
      }
      ++next_job_;
      eval::RunnerOptions ro;
      ro.k = k;
      const int64_t t0 = SystemClock::Get().UnixNanos();
      log::Debug("v{} episode started: {} seed {} k {}", version_, scenario, seed, k);
      auto rec = eval::RunEpisode(sim_.get(), *driver_, scorer_.get(), req, ro);
      if (!rec.ok()) {
        log::Warn("episode {} seed {} k {} failed: {}", scenario, seed, k, rec.status().ToString());
        if (next_job_ >= jobs && !records_.empty()) PublishReports(/*complete=*/true);
        continue;
      }
      records_.push_back(*rec);
      results << WithVersion(*rec, version_, t0, SystemClock::Get().UnixNanos()) << "\n";
      results.flush();
      reporter_->Count("episodes", 1);
      reporter_->Count("env_steps", rec->steps);
      if (next_job_ >= jobs) PublishReports(/*complete=*/true);
      reporter_->Set("version", static_cast<double>(version_));
      Status r = reporter_->MaybeReport(opt_.report_period_s, msg::HEALTH_OK,
                                        fmt::format("v{}: episode {}/{}", version_, next_job_, jobs));
      if (!r.ok()) log::Debug("stats not published: {}", r.ToString());
    }
    return Status::Ok();
  }

 private:
  EvaluatorService() = default;

  // Takes the newest snapshot if any; true when the weights changed (the next episode uses them).
  bool TakeWeights() {
    bool changed = false;
    while (weights_->Take(&snap_)) {
      if (has_weights_ && snap_.version() == version_) continue;  // re-delivery of the one in use
      Status st = has_weights_ && snap_.version() < version_
                      ? Status::OutOfRange(fmt::format("v{} is older than the weights in use (v{})", snap_.version(), version_))
                      : scorer_->SetWeights(transport::SnapshotFromMsg(snap_));
      if (!st.ok()) {
        log::Error("weight snapshot v{} from '{}' refused: {}", snap_.version(), snap_.producer(), st.ToString());
        reporter_->Count("snapshots_refused", 1);
        reporter_->Count("refused", 1);
        reporter_->Count(std::string("refused_") +
                             SnapshotRefusalReason(st, snap_.params().size(), scorer_->model().layout()->size()), 1);
        continue;
      }
      has_weights_ = true;
      version_ = snap_.version();
      next_job_ = 0;
      changed = true;
      // From the learner's publication to its first use (the next episode starts now).
      reporter_->Set("weights_delay_ms", (SystemClock::Get().UnixNanos() - snap_.created_unix_ns()) / 1e6);
      log::Info("evaluating weights v{}", version_);
    }
    return changed;
  }

  void PublishReports(bool complete) {
    std::vector<eval::EpisodeRecord> all = records_;
    for (const auto& [key, r] : logs_) all.push_back(r);
    std::ofstream out(opt_.reports_file, std::ios::app);
    for (const auto& m : eval::Aggregate(all)) {
      msg::EvalReport rep;
      rep.evaluator_id(name_);
      rep.policy_version(report_version_);
      rep.method(m.method);
      rep.k(m.k);
      rep.episodes(static_cast<uint32_t>(m.episodes));
      rep.unix_ns(SystemClock::Get().UnixNanos());
      auto add = [&rep](const char* name, const eval::Interval& v, int count) {
        msg::MetricCI c;
        c.name(name);
        c.value(v.value);
        c.ci_low(v.low);
        c.ci_high(v.high);
        c.count(static_cast<uint32_t>(count));
        rep.metrics().push_back(c);
      };
      add("collision_rate", m.collision.rate, m.collision.count);
      add("off_road_rate", m.off_road.rate, m.off_road.count);
      add("red_light_rate", m.red_light.rate, m.red_light.count);
      add("stop_line_rate", m.stop_line.rate, m.stop_line.count);
      add("comfort", m.comfort, m.episodes);
      add("progress_ratio", m.progress_ratio, m.progress_n);
      Status st = reports_->Write(rep, 1.0);
      if (!st.ok()) log::Warn("eval report not published: {}", st.ToString());
      Json line = {{"version", report_version_}, {"complete", complete}, {"method", m.method}, {"k", m.k}, {"episodes", m.episodes}};
      for (const auto& c : rep.metrics())
        line[c.name()] = {{"value", c.value()}, {"ci_low", c.ci_low()}, {"ci_high", c.ci_high()}, {"count", c.count()}};
      out << JsonLine(line) << "\n";
      log::Info("v{} {} k={}: {} episodes, collisions {:.3f} [{:.3f}, {:.3f}], progress ratio {:.3f}", report_version_,
                m.method, m.k, m.episodes, m.collision.rate.value, m.collision.rate.low, m.collision.rate.high,
                m.progress_ratio.value);
    }
    records_.clear();
  }

  EvaluatorOptions opt_;
  std::string name_;
  std::unique_ptr<eval::RdarScorer> scorer_;
  std::shared_ptr<const driving::DrivingPolicy> driver_;
  std::unique_ptr<sim::Simulator> sim_;
  std::vector<std::pair<std::string, uint64_t>> pairs_;
  std::map<std::pair<std::string, uint64_t>, eval::EpisodeRecord> logs_;
  std::vector<eval::EpisodeRecord> records_;  // of report_version_
  msg::WeightSnapshot snap_;
  bool has_weights_ = false;
  uint64_t version_ = 0, report_version_ = 0;
  size_t next_job_ = 0;
  std::unique_ptr<transport::Participant> participant_;
  std::unique_ptr<transport::Reader<msg::WeightSnapshotPubSubType>> weights_;
  std::unique_ptr<transport::Writer<msg::EvalReportPubSubType>> reports_;
  std::unique_ptr<service::Reporter> reporter_;
};

}  // namespace
}  // namespace rdar::evaluator

int main(int argc, char** argv) {
  (void)rdar::sim::SettleSumoHome();  // before any thread (sumo_home.h): unset SUMO_HOME → /usr/share/sumo; neither → Create says so
  return rdar::service::ServiceMain(
      argc, argv,
      {"evaluator",
       "RDAR evaluator: closed-loop episodes on fixed evaluation scenarios with greedy top-k, hot-reloading new "
       "weights between episodes; publishes an EvalReport per version and k and appends them to a results file.",
       nullptr, &rdar::evaluator::EvaluatorService::Build});
}
