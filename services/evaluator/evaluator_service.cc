// evaluator: closed-loop evaluation of the relevance policy during training. Runs
// its own simulator (one SUMO per process), episodes on a fixed list of evaluation scenarios and
// seeds with greedy top-k for each configured k, and hot-reloads weights from the parameter server
// between episodes — never mid-episode, without restarting; the version used is recorded with
// every result. When a version has finished the list (or a newer one arrives), one EvalReport per
// k is published and appended to the reports file. This file is the shell: options, the simulator
// and evaluation list, and the DDS adapters of the core's seams (evaluator_core.h).
#include <filesystem>

#include <fmt/format.h>

#include "common/core/log.h"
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
#include "services/evaluator/evaluator_core.h"

namespace rdar::evaluator {
namespace {

namespace fs = std::filesystem;

// The weights topic as the core's WeightsSource.
class DdsWeights final : public WeightsSource {
 public:
  explicit DdsWeights(std::unique_ptr<transport::Reader<msg::WeightSnapshotPubSubType>> reader) : reader_(std::move(reader)) {}
  bool Take(WeightSnapshotData* snapshot) override {
    if (!reader_->Take(&msg_)) return false;
    *snapshot = transport::SnapshotFromMsg(msg_);
    return true;
  }

 private:
  std::unique_ptr<transport::Reader<msg::WeightSnapshotPubSubType>> reader_;
  msg::WeightSnapshot msg_;
};

// The EvalReport topic and the stats reporter as the core's EvaluatorSink.
class DdsSink final : public EvaluatorSink {
 public:
  DdsSink(std::string evaluator_id, std::unique_ptr<transport::Writer<msg::EvalReportPubSubType>> writer, service::Reporter* reporter)
      : id_(std::move(evaluator_id)), writer_(std::move(writer)), reporter_(reporter) {}
  void Publish(const VersionReport& r) override {
    msg::EvalReport rep;
    rep.evaluator_id(id_);
    rep.policy_version(r.version);
    rep.method(r.method);
    rep.k(r.k);
    rep.episodes(static_cast<uint32_t>(r.episodes));
    rep.unix_ns(r.unix_ns);
    for (const ReportMetric& m : r.metrics) {
      msg::MetricCI c;
      c.name(m.name);
      c.value(m.value.value);
      c.ci_low(m.value.low);
      c.ci_high(m.value.high);
      c.count(static_cast<uint32_t>(m.count));
      rep.metrics().push_back(c);
    }
    Status st = writer_->Write(rep, 1.0);
    if (!st.ok()) log::Warn("eval report not published: {}", st.ToString());
  }
  void Count(const std::string& counter, double n) override { reporter_->Count(counter, n); }
  void Set(const std::string& gauge, double value) override { reporter_->Set(gauge, value); }

 private:
  std::string id_;
  std::unique_ptr<transport::Writer<msg::EvalReportPubSubType>> writer_;
  service::Reporter* reporter_;
};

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
    service::RdarSection rdar;
    RDAR_RETURN_IF_ERROR(service::LoadRdarSection(ctx, &rdar));
    RDAR_ASSIGN_OR_RETURN(auto model, rl::RdarModel::Create(rdar.model, ctx.scene));
    auto scorer = std::make_unique<eval::RdarScorer>(model, o.label);
    RDAR_ASSIGN_OR_RETURN(auto driver, service::LoadDriver(ctx));
    std::vector<std::pair<std::string, uint64_t>> pairs;

    sim::SimOptions so;
    RDAR_ASSIGN_OR_RETURN(ConfigSection simsec, ctx.root->Section("sim"));
    RDAR_RETURN_IF_ERROR(so.LoadFrom(simsec));
    RDAR_RETURN_IF_ERROR(simsec.Finish());
    so.scene = ctx.scene;
    RDAR_RETURN_IF_ERROR(sim::ApplyDeprecatedBackend("evaluator.backend", o.legacy_backend, &so));
    RDAR_RETURN_IF_ERROR(so.Validate().WithContext(ctx.config_path.empty() ? "<defaults>" : ctx.config_path));
    if (so.backend == "fake") {
      RDAR_ASSIGN_OR_RETURN(svc->sim_, sim::FakeSimulator::Create(so));
      for (int i = 0; i < o.episodes; ++i) pairs.emplace_back("fake", static_cast<uint64_t>(i));
    } else {
      sim::SumoOptions sumo;
      RDAR_ASSIGN_OR_RETURN(ConfigSection sumosec, ctx.root->Section("sumo"));
      RDAR_RETURN_IF_ERROR(LoadAndValidate(sumosec, &sumo));
      // Every version is evaluated on the same pairs: their warm-ups run once (shared with the
      // sim_workers' cache folder unless `sumo.state_cache_dir` names another).
      sumo.DefaultStateCacheDir(run.string());
      RDAR_ASSIGN_OR_RETURN(svc->sim_, sim::SumoSimulator::Create(so, sumo));
      svc->sim_->SetExpert(false);  // the evaluated policy drives; the expert's action is not used
      if (!o.scenarios.empty()) {
        for (int i = 0; i < o.episodes; ++i) pairs.emplace_back(o.scenarios[i % o.scenarios.size()], i);
      } else {
        const std::string sets = o.scenario_sets.empty() ? (run / "scenarios" / "sets.yaml").string() : o.scenario_sets;
        auto s = sim::ReadScenarioSets(sets);
        if (!s.ok()) return s.status().WithContext("key 'evaluator.scenario_sets'");
        for (int i = 0; i < o.episodes && i < static_cast<int>(s->eval.size()); ++i) pairs.push_back(s->eval[i]);
        if (pairs.empty()) return Status::NotFound(fmt::format("scenario sets '{}' have no evaluation scenarios", sets));
      }
    }
    RDAR_ASSIGN_OR_RETURN(svc->participant_, transport::Participant::Create(ctx.experiment, ctx.name()));
    auto& p = *svc->participant_;
    RDAR_ASSIGN_OR_RETURN(auto weights, p.MakeReader<msg::WeightSnapshotPubSubType>(transport::topics::kWeights,
                                                                                   transport::profiles::kWeightsReader));
    RDAR_ASSIGN_OR_RETURN(auto reports, p.MakeWriter<msg::EvalReportPubSubType>(transport::topics::kEvalReport,
                                                                               transport::profiles::kStatsWriter));
    RDAR_ASSIGN_OR_RETURN(svc->reporter_, service::Reporter::Create(p, ctx.role, ctx.id));
    svc->weights_ = std::make_unique<DdsWeights>(std::move(weights));
    svc->sink_ = std::make_unique<DdsSink>(ctx.name(), std::move(reports), svc->reporter_.get());
    RDAR_ASSIGN_OR_RETURN(svc->core_, EvaluatorCore::Create(o, std::move(scorer), std::move(driver), svc->sim_.get(), std::move(pairs),
                                                            svc->weights_.get(), svc->sink_.get()));
    return std::unique_ptr<service::Service>(std::move(svc));
  }

  Status Run(const service::StopFlag& stop) override {
    while (!stop.requested()) {
      const EvaluatorCore::Step step = core_->RunOnce();
      if (step == EvaluatorCore::Step::kLogEpisode || step == EvaluatorCore::Step::kFailed) continue;
      const bool waiting = step == EvaluatorCore::Step::kWaiting;
      const uint64_t v = core_->version();
      reporter_->Set("version", static_cast<double>(v));
      const msg::HealthState health = !waiting || core_->has_weights() ? msg::HEALTH_OK : msg::HEALTH_STARTING;
      const std::string message = !waiting             ? fmt::format("v{}: episode {}/{}", v, core_->next_job(), core_->jobs())
                                  : core_->has_weights() ? fmt::format("v{} evaluated; waiting for a newer version", v)
                                                         : std::string("waiting for weights");
      Status r = reporter_->MaybeReport(opt_.report_period_s, health, message);
      if (!r.ok()) log::Debug("stats not published: {}", r.ToString());
      if (waiting) stop.WaitFor(0.1);
    }
    return Status::Ok();
  }

 private:
  EvaluatorService() = default;

  EvaluatorOptions opt_;
  // Declaration order is destruction order reversed: the core goes first, then its seams.
  std::unique_ptr<sim::Simulator> sim_;
  std::unique_ptr<transport::Participant> participant_;
  std::unique_ptr<service::Reporter> reporter_;
  std::unique_ptr<DdsWeights> weights_;
  std::unique_ptr<DdsSink> sink_;
  std::unique_ptr<EvaluatorCore> core_;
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
