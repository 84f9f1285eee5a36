// sim_worker: one simulator per process (SUMO via libsumo, or the fake one for fast tests) served
// over DDS. Thin adapter over WorkerCore: DriveCommands from rdar/<prefix>/sim/<id>/cmd are
// answered one for one on rdar/<prefix>/sim/<id>/obs; Health (owner) and Throughput go to the
// shared stats topics. A SUMO abort kills the process: whoever launched it restarts it and the
// episode in flight is lost (never half-recorded, since answers are only written after the step).
#include <filesystem>

#include <fmt/format.h>

#include "common/core/affinity.h"
#include "common/core/clock.h"
#include "common/core/log.h"
#include "common/core/malloc_info.h"
#include "common/service/reporter.h"
#include "common/service/service.h"
#include "common/sim/fake_simulator.h"
#include "common/sim/sim_options.h"
#include "common/sim/sumo_simulator.h"
#include "idl/rdarPubSubTypes.h"
#include "services/sim_worker/worker_core.h"

namespace rdar::sim_worker {
namespace {

// --cpu: the CPU the simulator thread is pinned to (-1: none).
int g_cpu = -1;

// Pins the calling thread (the one that steps SUMO) and every other thread of the process (DDS's)
// to the `n`-th CPU this process may run on, counted modulo their number. A worker that stays on one
// core keeps SUMO's working set in that core's caches: measured (sim_bench, density 0.30) the
// worker's SUMO step fell from 13–20 % above the same step in one process to 3 %. With DDS's
// receive thread on the same core, a command reaches the simulator thread without waking another
// CPU: measured (perf, ipi:ipi_send_cpu, 300 lock-step steps) the worker and its requester sent
// 3.8 inter-processor wake-ups per step instead of 6.0 with the simulator thread alone pinned.
Status PinWorker(int n) {
  RDAR_ASSIGN_OR_RETURN(const int cpu, NthAllowedCpu(n));
  RDAR_ASSIGN_OR_RETURN(const int threads, PinAllThreadsTo(cpu));
  log::Info("simulator thread and the process's {} other threads pinned to CPU {} (--cpu {})", threads - 1, cpu, n);
  return Status::Ok();
}

class SimWorkerService final : public service::Service {
 public:
  static Result<std::unique_ptr<service::Service>> Build(service::ServiceContext& ctx) {
    WorkerOptions opt;
    RDAR_RETURN_IF_ERROR(LoadAndValidate(*ctx.section, &opt));
    sim::SimOptions sim_opt;
    {
      RDAR_ASSIGN_OR_RETURN(ConfigSection s, ctx.root->Section("sim"));
      RDAR_RETURN_IF_ERROR(sim_opt.LoadFrom(s));
      RDAR_RETURN_IF_ERROR(s.Finish());
    }
    sim_opt.scene = ctx.scene;
    RDAR_RETURN_IF_ERROR(sim::ApplyDeprecatedBackend("sim_worker.backend", opt.legacy_backend, &sim_opt));
    if (Status v = sim_opt.Validate(); !v.ok()) return v.WithContext(ctx.config_path.empty() ? "<defaults>" : ctx.config_path);
    // The simulator's own options: the top-level `sumo:` / `fake:` sections (sim_worker.sumo /
    // sim_worker.fake are their old places).
    auto shared = [&ctx](const char* key, bool nested_given, auto* opts) -> Status {
      if (!ctx.root->Has(key)) {
        if (nested_given) log::Warn("key 'sim_worker.{}' is deprecated: move it to the top-level '{}:' section", key, key);
        return Status::Ok();
      }
      if (nested_given)
        return Status::InvalidArgument(fmt::format("keys 'sim_worker.{}' and '{}': give these options once, in the top-level '{}:' section", key, key, key));
      RDAR_ASSIGN_OR_RETURN(ConfigSection s, ctx.root->Section(key));
      return LoadAndValidate(s, opts);
    };
    RDAR_RETURN_IF_ERROR(shared("sumo", opt.sumo_given, &opt.sumo));
    RDAR_RETURN_IF_ERROR(shared("fake", opt.fake_given, &opt.fake));

    std::unique_ptr<sim::Simulator> sim;
    ScenarioCatalog catalog;
    std::string sets_path = opt.scenarios;
    if (sets_path.empty() && sim_opt.backend == "sumo") {
      RDAR_ASSIGN_OR_RETURN(sets_path, EnsureDefaultScenarioSets(opt, ctx.experiment.run_dir));
    }
    if (!sets_path.empty()) {
      auto sets = sim::ReadScenarioSets(sets_path);
      if (!sets.ok()) return sets.status().WithContext("sim_worker.scenarios");
      catalog = ScenarioCatalog(std::move(sets).value());
      log::Info("scenario sets {}: {} train towns, {} eval scenarios", sets_path, catalog.sets().train.size(),
                catalog.sets().eval.size());
    }
    if (sim_opt.backend == "sumo") {
      sim::SumoOptions so = opt.sumo;
      if (!opt.state_cache) so.state_cache_dir.clear();
      else so.DefaultStateCacheDir(ctx.experiment.run_dir);
      RDAR_ASSIGN_OR_RETURN(auto s, sim::SumoSimulator::Create(sim_opt, so));
      sim = std::move(s);
    } else {
      RDAR_ASSIGN_OR_RETURN(auto s, sim::FakeSimulator::Create(sim_opt, opt.fake));
      sim = std::move(s);
    }
    auto svc = std::unique_ptr<SimWorkerService>(new SimWorkerService(opt));
    svc->core_ = std::make_unique<WorkerCore>(ctx.id, std::move(sim), std::move(catalog), opt.owner_timeout_s);
    svc->core_->set_continue_episodes(opt.continue_episodes);
    RDAR_ASSIGN_OR_RETURN(svc->participant_, transport::Participant::Create(ctx.experiment, ctx.name()));
    RDAR_ASSIGN_OR_RETURN(svc->cmd_, svc->participant_->MakeReader<msg::DriveCommandPubSubType>(
                                         transport::topics::SimCommand(ctx.id), transport::profiles::kCommandReader));
    RDAR_ASSIGN_OR_RETURN(svc->obs_, svc->participant_->MakeWriter<msg::ObservationPubSubType>(
                                         transport::topics::SimObservation(ctx.id), transport::profiles::kCommandWriter));
    RDAR_ASSIGN_OR_RETURN(svc->reporter_, service::Reporter::Create(*svc->participant_, ctx.role, ctx.id));
    log::Info("backend {}, serving {} / {}, malloc: {}", sim_opt.backend, svc->cmd_->topic(), svc->obs_->topic(), CurrentMalloc().name);
    return std::unique_ptr<service::Service>(std::move(svc));
  }

  Status Run(const service::StopFlag& stop) override {
    if (g_cpu >= 0)
      if (Status st = PinWorker(g_cpu); !st.ok()) log::Warn("--cpu {} not applied: {}", g_cpu, st.ToString());
    const Clock& clock = SystemClock::Get();
    msg::DriveCommand cmd;
    msg::Observation out;  // reused: scene sequences keep their capacity
    WorkerCore::Counters last = core_->counters();
    std::string reported_owner = "-";
    double last_report_s = -1e300;
    TimeBudget budget;  // the service's own phases: waiting for, taking and writing messages
    while (!stop.requested()) {
      auto idle = budget.Time("idle");
      const bool woke = cmd_->Wait(0.05);
      idle.Stop();
      if (woke) {
        while (!stop.requested()) {
          auto take = budget.Time("dds_take");
          const bool got = cmd_->Take(&cmd);
          take.Stop();
          if (!got) break;
          core_->Handle(cmd, clock.NowSeconds(), &out);
          if (out.refusal() != msg::REFUSAL_NONE) {
            reporter_->Count(out.refusal() == msg::REFUSAL_OWNED         ? "refused_owned"
                             : out.refusal() == msg::REFUSAL_BAD_COMMAND ? "refused_bad_command"
                                                                         : "refused_failed",
                             1);
          }
          if (!out.error().empty()) log::Debug("refused {} from '{}' (seq {}): {}", static_cast<int>(cmd.kind()), cmd.actor_id(), cmd.request_seq(), out.error());
          auto write = budget.Time("dds_write");
          // A command arrived, so its sender exists; its reader of our answers may not be matched
          // yet (discovery is not symmetric in time), and an answer written to no reader is lost.
          if (obs_->matched() == 0 && !obs_->WaitForMatched(1, 2.0))
            log::Warn("no reader of '{}' matched within 2 s: the answer to '{}' seq {} may be lost", obs_->topic(),
                      cmd.actor_id(), cmd.request_seq());
          Status w = obs_->Write(out, 5.0);
          write.Stop();
          if (!w.ok()) log::Warn("answer to '{}' seq {} not written: {}", cmd.actor_id(), cmd.request_seq(), w.ToString());
        }
      }
      const double now = clock.NowSeconds();
      core_->ExpireOwner(now);
      // The stats are gathered only when they are published (every report_period_s, and at once
      // on an ownership change), not after every command: that is ~6 µs per env step.
      const bool owner_changed = core_->owner() != reported_owner;
      if (!owner_changed && now - last_report_s < opt_.report_period_s) continue;
      last_report_s = now;
      const auto& c = core_->counters();
      reporter_->Count("env_steps", static_cast<double>(c.env_steps - last.env_steps));
      reporter_->Count("episodes", static_cast<double>(c.episodes - last.episodes));
      reporter_->Count("resets", static_cast<double>(c.resets - last.resets));
      reporter_->Count("refused", static_cast<double>(c.refused - last.refused));
      reporter_->Count("repeated", static_cast<double>(c.repeated - last.repeated));
      last = c;
      for (const TimeBudget* b : Budgets(budget)) reporter_->SetBudget(*b);
      reporter_->Set("agents_in_view", c.agents_in_view);
      reporter_->Set("step_ms", c.step_ms);
      reporter_->Set("reset_ms", c.reset_ms);
      reporter_->Set("sim_errors", static_cast<double>(c.sim_errors));
      reporter_->Set("owned", core_->owner().empty() ? 0.0 : 1.0);
      reporter_->SetOwner(core_->owner());
      reported_owner = core_->owner();
      const Status r = reporter_->Report(msg::HEALTH_OK, reported_owner.empty() ? "free" : "owned");
      if (!r.ok()) log::Debug("stats not published: {}", r.ToString());
    }
    (void)reporter_->Report(msg::HEALTH_STOPPING, "stopping");
    // Where this worker's time went, per env step (the same phases the monitor's budget shows).
    const double n = static_cast<double>(std::max<unsigned long long>(1, core_->counters().env_steps));
    std::string phases;
    for (const TimeBudget* b : Budgets(budget))
      for (const auto& ph : b->phases()) phases += fmt::format(" {} {:.3f}", ph.name, 1e3 * ph.seconds / n);
    log::Info("time budget, ms per env step over {} env steps:{}", core_->counters().env_steps, phases);
    return Status::Ok();
  }

 private:
  explicit SimWorkerService(WorkerOptions opt) : opt_(std::move(opt)) {}
  // This worker's time budgets: the service's own phases (`own`), the core's, the simulator's.
  std::vector<const TimeBudget*> Budgets(const TimeBudget& own) const {
    std::vector<const TimeBudget*> out = {&own, &core_->budget()};
    if (const TimeBudget* b = core_->simulator().budget()) out.push_back(b);
    return out;
  }
  WorkerOptions opt_;
  std::unique_ptr<WorkerCore> core_;
  std::unique_ptr<transport::Participant> participant_;
  std::unique_ptr<transport::Reader<msg::DriveCommandPubSubType>> cmd_;
  std::unique_ptr<transport::Writer<msg::ObservationPubSubType>> obs_;
  std::unique_ptr<service::Reporter> reporter_;
};

}  // namespace
}  // namespace rdar::sim_worker

int main(int argc, char** argv) {
  (void)rdar::sim::SettleSumoHome();  // before any thread (sumo_home.h): unset SUMO_HOME → /usr/share/sumo; neither → Create says so
  return rdar::service::ServiceMain(
      argc, argv,
      {"sim_worker",
       "RDAR simulator worker: one SUMO (or fake) simulator served over DDS. Answers every DriveCommand on "
       "sim/<id>/cmd with one Observation on sim/<id>/obs; claimed by the first RESET, refuses other actors, "
       "freed by RELEASE or an owner silent for sim_worker.owner_timeout_s. Config: `sim_worker:` ("
       "scenarios, owner_timeout_s, report_period_s, town), `sim:` (backend: sumo | fake; common/sim/sim_options.h), `sumo:`, `fake:`.",
       [](CLI::App& app) {
         app.add_option("--cpu", rdar::sim_worker::g_cpu,
                        "pin the simulator thread, and DDS's threads with it, to the n-th CPU this process may use (modulo their number; -1: not pinned). "
                        "deploy/rdar gives each local worker its own with deploy.pin_workers")
             ->check(CLI::Range(-1, 1 << 20));
       },
       &rdar::sim_worker::SimWorkerService::Build});
}
