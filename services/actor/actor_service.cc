// actor: discovers free sim_workers (Health topic), claims up to `max_workers` of them, keeps them
// all busy with batched π^R (Gumbel top-k) and π^D inference (ActorCore), publishes unrolls as
// Trajectories tagged with the behaviour policy version, and swaps in newer weights from the
// parameter server between steps. A worker that dies or stalls is dropped (its partial unroll
// discarded) and claimed again when it reports itself free.
#include <cstdio>
#include <map>
#include <thread>

#include "common/core/clock.h"
#include "common/core/log.h"
#include "common/service/reporter.h"
#include "common/service/service.h"
#include "common/transport/msg_convert.h"
#include "common/transport/unroll_convert.h"
#include "idl/rdarPubSubTypes.h"
#include "services/actor/actor_core.h"
#include "services/actor/dds_endpoint.h"
#include "services/common/driver_loader.h"
#include "services/common/rdar_config.h"

namespace rdar::actor {
namespace {

class ActorService final : public service::Service {
 public:
  static Result<std::unique_ptr<service::Service>> Build(service::ServiceContext& ctx) {
    auto svc = std::unique_ptr<ActorService>(new ActorService());
    service::RdarSection rdar;
    RDAR_RETURN_IF_ERROR(service::LoadRdarSection(ctx, &rdar));
    RDAR_RETURN_IF_ERROR(LoadAndValidate(*ctx.section, &svc->opt_));
    RDAR_ASSIGN_OR_RETURN(auto model, rl::RdarModel::Create(rdar.model, ctx.scene));
    RDAR_ASSIGN_OR_RETURN(auto driver, service::LoadDriver(ctx));
    svc->name_ = ctx.name();
    svc->spec_ = ctx.scene;
    svc->num_params_ = model->layout()->size();
    svc->core_ = std::make_unique<ActorCore>(svc->opt_, model, driver, rdar.sampling.k_min, rdar.sampling.k_max,
                                             rdar.unroll_length, svc->name_);
    RDAR_ASSIGN_OR_RETURN(svc->participant_, transport::Participant::Create(ctx.experiment, ctx.name()));
    auto& p = *svc->participant_;
    RDAR_ASSIGN_OR_RETURN(svc->traj_, p.MakeWriter<msg::TrajectoryPubSubType>(transport::topics::kTrajectory,
                                                                              transport::profiles::kTrajectoryWriter));
    RDAR_ASSIGN_OR_RETURN(svc->weights_, p.MakeReader<msg::WeightSnapshotPubSubType>(transport::topics::kWeights,
                                                                                    transport::profiles::kWeightsReader));
    svc->weights_->NotifyOnData(svc->wake_);
    RDAR_ASSIGN_OR_RETURN(svc->health_, p.MakeReader<msg::HealthPubSubType>(transport::topics::kHealth,
                                                                           transport::profiles::kStatsReader));
    RDAR_ASSIGN_OR_RETURN(svc->reporter_, service::Reporter::Create(p, ctx.role, ctx.id));
    if (!svc->opt_.sent_log.empty()) {
      svc->sent_log_ = std::fopen(svc->opt_.sent_log.c_str(), "a");
      if (!svc->sent_log_) return Status::IoError("cannot open actor.sent_log '" + svc->opt_.sent_log + "'");
    }
    return std::unique_ptr<service::Service>(std::move(svc));
  }

  Status Run(const service::StopFlag& stop) override {
    std::vector<rl::Unroll> unrolls;
    msg::Trajectory out;
    uint64_t steps_before = 0, episodes_before = 0, resent_before = 0;
    TimeBudget budget;  // the service's own phases (the core's are in core_->budget())
    while (!stop.requested()) {
      {
        auto timed = budget.Time("weights_discovery");
        TakeWeights();
        Discover();
      }
      unrolls.clear();
      const int answered = core_->Tick(&unrolls);
      auto publish_timed = budget.Time("publish");
      // No learner matched (not started yet, restarting, or still authenticating with security):
      // the samples would go nowhere (the topic is volatile). Counted, not sent, not in the sent log.
      if (!unrolls.empty() && traj_->matched() == 0) {
        reporter_->Count("trajectories_unsent_no_learner", static_cast<double>(unrolls.size()));
      } else {
        for (auto& u : unrolls) {
          transport::UnrollToMsg(u, &out);
          Status st = traj_->Write(out, 5.0);
          if (!st.ok()) {
            log::Warn("trajectory dropped: {}", st.ToString());
            reporter_->Count("trajectories_dropped", 1);
            continue;
          }
          reporter_->Count("trajectories", 1);
          if (sent_log_) {
            std::fprintf(sent_log_, "%s %llu\n", u.actor_id.c_str(), static_cast<unsigned long long>(u.trajectory_seq));
            std::fflush(sent_log_);
          }
          reporter_->Count("bytes_out", static_cast<double>(transport::TrajectoryBytes(out)));
        }
      }
      publish_timed.Stop();
      reporter_->SetBudget(budget);
      reporter_->SetBudget(core_->budget());
      const auto st = core_->stats();
      reporter_->Count("env_steps", static_cast<double>(st.env_steps - steps_before));
      reporter_->Count("episodes", static_cast<double>(st.episodes - episodes_before));
      steps_before = st.env_steps;
      episodes_before = st.episodes;
      reporter_->Count("resent_commands", static_cast<double>(*resent_ - resent_before));
      resent_before = *resent_;
      reporter_->Set("version", static_cast<double>(st.version));
      reporter_->Set("workers", st.endpoints);
      reporter_->Set("mean_episode_return", st.mean_episode_return);
      reporter_->Set("dropped_workers", static_cast<double>(st.dropped_endpoints));
      reporter_->Set("policy_lag", static_cast<double>(latest_seen_ - st.version));
      Status r = reporter_->MaybeReport(opt_.report_period_s,
                                        core_->has_weights() ? msg::HEALTH_OK : msg::HEALTH_STARTING,
                                        core_->has_weights() ? "" : "waiting for weights from the param server");
      if (!r.ok()) log::Debug("stats not published: {}", r.ToString());
      if (answered == 0 && unrolls.empty()) {
        // Asleep until an answer or a snapshot arrives (at most 5 ms: discovery and reports go on).
        auto idle = budget.Time("idle");
        wake_->WaitFor(0.005);
      }
    }
    // A reliable sample not yet acknowledged is lost when the writer goes with the process: every
    // trajectory written (and in the sent log) is delivered first, if the learner is there to take it.
    if (Status st = traj_->WaitForAcks(5.0); !st.ok()) log::Warn("at exit: {}", st.ToString());
    return Status::Ok();
  }

 private:
  ActorService() = default;
 public:
  ~ActorService() override {
    if (sent_log_) std::fclose(sent_log_);
  }

 private:

  void TakeWeights() {
    while (weights_->Take(&snap_)) {
      if (core_->has_weights() && snap_.version() == core_->version()) continue;  // re-delivery of the one in use
      Status v = core_->SetWeights(transport::SnapshotFromMsg(snap_));
      if (!v.ok()) {
        log::Error("weight snapshot v{} from '{}' refused: {}", snap_.version(), snap_.producer(), v.ToString());
        reporter_->Count("snapshots_refused", 1);
        reporter_->Count("refused", 1);
        reporter_->Count(std::string("refused_") +
                             SnapshotRefusalReason(v, snap_.params().size(), num_params_), 1);
        continue;
      }
      latest_seen_ = std::max<uint64_t>(latest_seen_, snap_.version());
      // From the learner's publication (created_unix_ns) to its use here.
      reporter_->Set("weights_delay_ms", (SystemClock::Get().UnixNanos() - snap_.created_unix_ns()) / 1e6);
      log::Info("using weights v{}", snap_.version());
    }
  }

  // Claims free workers seen on the Health topic; lets go of workers another actor owns.
  void Discover() {
    msg::Health h;
    while (health_->Take(&h)) {
      if (h.role() != "sim_worker") continue;
      const std::string& id = h.id();
      bool mine = core_->HasEndpoint(id);
      // A worker that restarted (new pid) lost our episode: drop it now rather than at the stall
      // timeout, and claim it again below.
      if (mine && claimed_pid_.count(id) && claimed_pid_[id] != h.pid()) {
        core_->RemoveEndpoint(id, Status::Aborted("restarted (pid " + std::to_string(h.pid()) + ")"));
        mine = false;
      }
      if (!h.owner().empty() && h.owner() != name_) {
        if (mine) core_->RemoveEndpoint(id, Status::PermissionDenied("owned by " + h.owner()));
        continue;
      }
      if (mine || h.state() == msg::HEALTH_STOPPING) continue;
      if (static_cast<int>(core_->EndpointIds().size()) >= opt_.max_workers) continue;
      auto ep = DdsEnvEndpoint::Create(*participant_, id, name_, spec_, wake_, SystemClock::Get(),
                                       ResendPolicy{opt_.resend_after_s, 2.0, resent_});
      if (!ep.ok()) {
        log::Warn("cannot connect to sim worker '{}': {}", id, ep.status().ToString());
        continue;
      }
      log::Info("claiming sim worker '{}' (pid {})", id, h.pid());
      claimed_pid_[id] = h.pid();
      (void)core_->AddEndpoint(std::move(ep).value());
    }
  }

  ActorOptions opt_;
  std::string name_;
  scene::SceneSpec spec_;
  std::unique_ptr<ActorCore> core_;
  msg::WeightSnapshot snap_;
  uint64_t latest_seen_ = 0;
  std::shared_ptr<uint64_t> resent_ = std::make_shared<uint64_t>(0);  // requests written again (all endpoints)
  size_t num_params_ = 0;
  std::FILE* sent_log_ = nullptr;  // of this actor's model: a snapshot of another size is refused as "size"
  std::map<std::string, long> claimed_pid_;  // worker id → pid it had when claimed
  std::unique_ptr<transport::Participant> participant_;
  std::unique_ptr<transport::Writer<msg::TrajectoryPubSubType>> traj_;
  std::unique_ptr<transport::Reader<msg::WeightSnapshotPubSubType>> weights_;
  std::shared_ptr<WakeSignal> wake_ = std::make_shared<WakeSignal>();  // answers and snapshots wake the loop
  std::unique_ptr<transport::Reader<msg::HealthPubSubType>> health_;
  std::unique_ptr<service::Reporter> reporter_;
};

}  // namespace
}  // namespace rdar::actor

int main(int argc, char** argv) {
  return rdar::service::ServiceMain(
      argc, argv,
      {"actor",
       "RDAR actor: drives several sim_workers at once with the relevance policy (Gumbel top-k) and the frozen "
       "driving policy, publishes trajectories to the learner, hot-swaps weights from the parameter server.",
       nullptr, &rdar::actor::ActorService::Build});
}
