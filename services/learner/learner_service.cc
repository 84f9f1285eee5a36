// learner: consumes Trajectories from any number of actors, trains the RDAR relevance policy with
// V-trace (learner core, common/rl/learner.h), submits a WeightSnapshot to the parameter server
// every `publish_every` updates, and checkpoints model + optimizer + counters so that a restart
// resumes where it stopped. A version is checkpointed before it is submitted
// (checkpoint_on_publish), so a SIGKILLed learner resumes at a version at least as new as any it
// published: versions seen by the param server and actors only move forward across restarts.
// Never waits on actors beyond an empty queue.
#include <algorithm>
#include <array>
#include <cstdio>
#include <filesystem>

#include "common/core/clock.h"
#include "common/core/log.h"
#include "common/rl/learner.h"
#include "common/service/reporter.h"
#include "common/service/service.h"
#include "common/transport/msg_convert.h"
#include "common/transport/unroll_convert.h"
#include "idl/rdarPubSubTypes.h"
#include "services/common/rdar_config.h"

namespace rdar::learner {
namespace {

struct LearnerServiceOptions {
  int publish_every = 5;          // updates between snapshots submitted to the param server, ≥ 1
  int checkpoint_every = 50;      // updates between learner checkpoints, ≥ 1
  bool checkpoint_on_publish = true;  // checkpoint each version before submitting it (see above)
  std::string checkpoint_dir;     // "" = <run_dir>/learner
  // "" = fresh parameters (rdar.model.init_seed); else a weight file of this model (nn::SaveParams,
  // e.g. rdar_distill's warm start, or a parameter-server snapshot) that a learner without a
  // checkpoint starts from at version 0. A resumed learner keeps its checkpoint.
  std::string init_weights;
  int max_queue = 256;            // unrolls held at most; beyond, the oldest arrivals are dropped
  double report_period_s = 1.0;   // s between Throughput/Health reports
  // Serialized Trajectory size limit, bytes (1 KiB..1 GiB): a larger sample is refused as
  // "too_large" before it is converted (a genuine 16-step unroll of 128 agents is ~70 KB).
  double max_trajectory_bytes = 32.0 * 1024 * 1024;
  // "" = none; else one line "<actor_id> <trajectory_seq>" per accepted trajectory (audit, tests).
  std::string accepted_log;
  // s without a trajectory after a submit before the version is submitted again (0 = never,
  // else 1..3600). A version that reached no actor (lost on the way to or from the param server)
  // would stall training: no weights, no trajectories, no new version. The param server serves a
  // repeat again; actors and evaluators skip the version they hold.
  double resubmit_idle_s = 10.0;

  Status LoadFrom(ConfigSection& s) {
    RDAR_RETURN_IF_ERROR(s.Read("max_trajectory_bytes", &max_trajectory_bytes));
    RDAR_RETURN_IF_ERROR(s.Read("accepted_log", &accepted_log));
    RDAR_RETURN_IF_ERROR(s.Read("publish_every", &publish_every));
    RDAR_RETURN_IF_ERROR(s.Read("checkpoint_every", &checkpoint_every));
    RDAR_RETURN_IF_ERROR(s.Read("checkpoint_on_publish", &checkpoint_on_publish));
    RDAR_RETURN_IF_ERROR(s.Read("checkpoint_dir", &checkpoint_dir));
    RDAR_RETURN_IF_ERROR(s.Read("init_weights", &init_weights));
    RDAR_RETURN_IF_ERROR(s.Read("max_queue", &max_queue));
    RDAR_RETURN_IF_ERROR(s.Read("report_period_s", &report_period_s));
    RDAR_RETURN_IF_ERROR(s.Read("resubmit_idle_s", &resubmit_idle_s));
    return Status::Ok();
  }
  Status Validate() const {
    RDAR_RETURN_IF_ERROR(CheckRange("learner.publish_every", publish_every, 1, 1e6));
    RDAR_RETURN_IF_ERROR(CheckRange("learner.checkpoint_every", checkpoint_every, 1, 1e9));
    RDAR_RETURN_IF_ERROR(CheckRange("learner.max_queue", max_queue, 1, 100000));
    RDAR_RETURN_IF_ERROR(CheckRange("learner.report_period_s", report_period_s, 0.05, 60));
    RDAR_RETURN_IF_ERROR(CheckRange("learner.max_trajectory_bytes", max_trajectory_bytes, 1024, 1024.0 * 1024 * 1024));
    if (resubmit_idle_s != 0) RDAR_RETURN_IF_ERROR(CheckRange("learner.resubmit_idle_s", resubmit_idle_s, 1, 3600));
    return Status::Ok();
  }
};

class LearnerService final : public service::Service {
 public:
  static Result<std::unique_ptr<service::Service>> Build(service::ServiceContext& ctx) {
    auto svc = std::unique_ptr<LearnerService>(new LearnerService());
    service::RdarSection rdar;
    RDAR_RETURN_IF_ERROR(service::LoadRdarSection(ctx, &rdar));
    rl::LearnerOptions core;
    RDAR_RETURN_IF_ERROR(core.LoadFrom(*ctx.section));
    RDAR_RETURN_IF_ERROR(svc->opt_.LoadFrom(*ctx.section));
    RDAR_RETURN_IF_ERROR(ctx.section->Finish());
    if (core.unroll_length == 0) core.unroll_length = rdar.unroll_length;
    Status v = core.Validate();
    if (v.ok()) v = svc->opt_.Validate();
    if (!v.ok()) return v.WithContext(ctx.config_path);
    if (svc->opt_.checkpoint_dir.empty()) {
      svc->opt_.checkpoint_dir = (std::filesystem::path(ctx.experiment.run_dir) / "learner").string();
    }
    RDAR_ASSIGN_OR_RETURN(svc->learner_, rl::Learner::Create(core, rdar.model, ctx.scene));
    const bool resumed = std::filesystem::exists(rl::Learner::CheckpointMarker(svc->opt_.checkpoint_dir));
    if (resumed) {
      RDAR_RETURN_IF_ERROR(svc->learner_->LoadCheckpoint(svc->opt_.checkpoint_dir));
      log::Info("resumed from checkpoint '{}' at version {}", svc->opt_.checkpoint_dir, svc->learner_->version());
    } else if (!svc->opt_.init_weights.empty()) {
      // The one accept path (nn::ImportSnapshot inside ImportWeights) checks model, hash and size.
      auto init = ReadSnapshotFile(svc->opt_.init_weights);
      Status st = init.ok() ? svc->learner_->ImportWeights(init.value(), 0) : init.status();
      if (!st.ok()) return st.WithContext(fmt::format("learner.init_weights '{}' of {}", svc->opt_.init_weights, ctx.config_path));
      log::Info("starting from the weights in '{}' (learner.init_weights)", svc->opt_.init_weights);
    }
    // The parameter server's folder, as it resolves it (a folder on another host is not seen).
    std::string served_dir = (std::filesystem::path(ctx.experiment.run_dir) / "weights").string();
    if (ctx.root && ctx.root->Has("param_server")) {
      RDAR_ASSIGN_OR_RETURN(ConfigSection ps, ctx.root->Section("param_server"));
      RDAR_RETURN_IF_ERROR(ps.Read("checkpoint_dir", &served_dir));
    }
    // Behind the served weights is an operator error (a lost or replaced learner folder) unless
    // versions were published without a checkpoint (checkpoint_on_publish off: a kill loses them).
    if (Status behind = svc->learner_->CheckNotBehind(svc->opt_.checkpoint_dir, served_dir); !behind.ok()) {
      if (resumed && !svc->opt_.checkpoint_on_publish) log::Warn("{} (versions published after the last checkpoint were lost)", behind.ToString());
      else return behind;
    }
    svc->name_ = ctx.name();
    RDAR_ASSIGN_OR_RETURN(svc->participant_, transport::Participant::Create(ctx.experiment, ctx.name()));
    RDAR_ASSIGN_OR_RETURN(svc->traj_, svc->participant_->MakeReader<msg::TrajectoryPubSubType>(
                                          transport::topics::kTrajectory, transport::profiles::kTrajectoryReader));
    RDAR_ASSIGN_OR_RETURN(svc->submit_, svc->participant_->MakeWriter<msg::WeightSnapshotPubSubType>(
                                            transport::topics::kWeightsSubmit, transport::profiles::kSubmitWriter));
    RDAR_ASSIGN_OR_RETURN(svc->reporter_, service::Reporter::Create(*svc->participant_, ctx.role, ctx.id));
    if (!svc->opt_.accepted_log.empty()) {
      svc->accepted_log_ = std::fopen(svc->opt_.accepted_log.c_str(), "a");
      if (!svc->accepted_log_) return Status::IoError("cannot open learner.accepted_log '" + svc->opt_.accepted_log + "'");
    }
    return std::unique_ptr<service::Service>(std::move(svc));
  }

  Status Run(const service::StopFlag& stop) override {
    // The current weights go out at once (after a wait for the param server), so actors can start.
    submit_->WaitForMatched(1, 10.0);
    RDAR_RETURN_IF_ERROR(Publish());
    msg::Trajectory in;
    rl::Unroll u;
    uint64_t last_ckpt = learner_->version();
    while (!stop.requested()) {
      bool any = false;
      auto idle = budget_.Time("idle");
      const bool batch_waits = learner_->queued() >= static_cast<size_t>(learner_->options().batch_size);
      const bool woke = traj_->Wait(batch_waits || learner_->ReplayDue() ? 0.0 : 0.05);
      idle.Stop();
      if (woke) {
        auto take_timed = budget_.Time("take_validate");
        while (traj_->Take(&in)) {
          any = true;
          last_heard_s_ = SystemClock::Get().NowSeconds();
          const size_t bytes = transport::TrajectoryBytes(in);
          reporter_->Count("bytes_in", static_cast<double>(bytes));
          reporter_->Count("trajectories", 1);
          if (static_cast<double>(bytes) > opt_.max_trajectory_bytes) {
            learner_->CountRefusal(rl::UnrollDefect::kTooLarge);
            log::Warn("trajectory {} from '{}' refused: {} bytes, limit learner.max_trajectory_bytes = {:.0f}",
                      in.trajectory_seq(), in.actor_id(), bytes, opt_.max_trajectory_bytes);
            in = msg::Trajectory();  // let the large buffers go
            continue;
          }
          transport::UnrollFromMsg(in, &u);
          auto verdict = learner_->Submit(std::move(u));
          if (!verdict.ok()) {
            log::Warn("trajectory {} from '{}' refused: {}", in.trajectory_seq(), in.actor_id(), verdict.status.ToString());
          } else {
            if (accepted_log_) {
              std::fprintf(accepted_log_, "%s %llu\n", in.actor_id().c_str(), static_cast<unsigned long long>(in.trajectory_seq()));
              std::fflush(accepted_log_);
            }
            // Every arrival is validated (and a refusal counted) first; a full queue loses its oldest.
            const size_t dropped = learner_->DropOldest(static_cast<size_t>(opt_.max_queue));
            if (dropped) reporter_->Count("dropped", static_cast<double>(dropped));
          }
        }
      }
      (void)any;
      RDAR_RETURN_IF_ERROR(MaybeResubmit());
      const bool fresh = learner_->queued() >= static_cast<size_t>(learner_->options().batch_size);
      // Replay (learner.replay_ratio) only while no fresh batch waits: it never delays one.
      if (fresh || learner_->ReplayDue()) {
        auto update_timed = budget_.Time(fresh ? "update" : "replay_update");
        auto up = fresh ? learner_->Update() : learner_->ReplayUpdate();
        update_timed.Stop();
        if (!up.ok()) return up.status();
        reporter_->Count(fresh ? "updates" : "replay_updates", 1);
        reporter_->Count(fresh ? "samples" : "replayed_samples", static_cast<double>(up->samples));
        // Losses from either; policy lag from fresh batches only (a replayed one is old by design).
        const double lag = last_.mean_policy_lag;
        const uint64_t lag_max = last_.max_policy_lag;
        last_ = *up;
        if (!fresh) {
          last_.mean_policy_lag = lag;
          last_.max_policy_lag = lag_max;
        }
        const bool publish = learner_->version() % opt_.publish_every == 0;
        if ((publish && opt_.checkpoint_on_publish) ||
            learner_->version() - last_ckpt >= static_cast<uint64_t>(opt_.checkpoint_every)) {
          auto timed = budget_.Time("checkpoint");
          RDAR_RETURN_IF_ERROR(Checkpoint());
          last_ckpt = learner_->version();
        }
        if (publish) {
          auto timed = budget_.Time("publish");
          RDAR_RETURN_IF_ERROR(Publish());
        }
      }
      reporter_->SetBudget(budget_);
      const auto st = learner_->stats();
      reporter_->Set("version", static_cast<double>(st.version));
      reporter_->Set("queue_depth", static_cast<double>(st.queued));
      reporter_->Set("rejected", static_cast<double>(st.rejected));
      CountRefusals(st);
      reporter_->Set("policy_lag", last_.mean_policy_lag);
      reporter_->Set("policy_lag_max", static_cast<double>(last_.max_policy_lag));
      reporter_->Set("loss_total", last_.loss.total);
      reporter_->Set("loss_policy", last_.loss.policy);
      reporter_->Set("loss_critic", last_.loss.critic);
      reporter_->Set("loss_entropy", last_.loss.entropy);
      reporter_->Set("loss_smooth", last_.loss.smooth);
      reporter_->Set("grad_norm", last_.grad_norm);
      if (learner_->options().return_norm) {
        reporter_->Set("value_mean", learner_->value_norm().mean);
        reporter_->Set("value_scale", learner_->value_norm().scale);
      }
      Status r = reporter_->MaybeReport(opt_.report_period_s);
      if (!r.ok()) log::Debug("stats not published: {}", r.ToString());
    }
    // A clean stop keeps every update: checkpoint and publish the final weights.
    RDAR_RETURN_IF_ERROR(Checkpoint());
    return Publish();
  }

 private:
  LearnerService() = default;
 public:
  ~LearnerService() override {
    if (accepted_log_) std::fclose(accepted_log_);
  }

 private:

  // The counters of the checkpoint are logged with it (deploy/rdar chaos reads them).
  Status Checkpoint() {
    RDAR_RETURN_IF_ERROR(learner_->SaveCheckpoint(opt_.checkpoint_dir));
    const auto st = learner_->stats();
    log::Info("checkpoint v{}: updates {} accepted {} rejected {} samples_trained {} batch {} unroll {}", st.version,
              st.updates, st.accepted, st.rejected, st.samples_trained, learner_->options().batch_size,
              learner_->options().unroll_length);
    return Status::Ok();
  }

  // The one guard against a version that reached no actor. Without it the param server has no
  // weights (or actors lost them), actors send no trajectories, and the learner never makes
  // another version. Sent again (1) at once when the last submit found no param server reader
  // and one has matched since (a slow, e.g. secure, discovery: a VOLATILE sample written to no
  // reader is lost), (2) when no trajectory came for resubmit_idle_s since the last submit (a
  // sample lost on the way despite a match: seen in a secure deployment under load).
  Status MaybeResubmit() {
    if (submit_->matched() == 0) return Status::Ok();
    if (unheard_) {
      log::Info("param server matched after v{} was submitted to no reader: submitting it again", learner_->version());
      return Publish();
    }
    if (opt_.resubmit_idle_s <= 0) return Status::Ok();
    const double quiet_s = SystemClock::Get().NowSeconds() - std::max(last_heard_s_, last_submit_s_);
    if (quiet_s < opt_.resubmit_idle_s) return Status::Ok();
    // Logged once per version (a learner with no actor for a while would repeat the line every period).
    if (resubmitted_version_ != learner_->version())
      log::Info("no trajectory for {:.0f} s since v{} was submitted: submitting it again (learner.resubmit_idle_s)", quiet_s,
                learner_->version());
    else
      log::Debug("no trajectory for {:.0f} s since v{} was submitted again: submitting it again", quiet_s, learner_->version());
    resubmitted_version_ = learner_->version();
    reporter_->Count("resubmits", 1);
    return Publish();
  }

  Status Publish() {
    WeightSnapshotData s = learner_->ExportWeights();  // sealed, of the learner's version
    s.producer = name_;
    s.created_unix_ns = SystemClock::Get().UnixNanos();
    transport::SnapshotToMsg(s, &out_);
    unheard_ = submit_->matched() == 0;
    last_submit_s_ = SystemClock::Get().NowSeconds();
    RDAR_RETURN_IF_ERROR(submit_->Write(out_, 10.0));
    reporter_->Count("snapshots_out", 1);
    reporter_->Count("bytes_out", static_cast<double>(s.params.size() * sizeof(float)));
    log::Info("submitted v{}", s.version);
    return Status::Ok();
  }

  // Counters "refused" and "refused_<defect>" (Throughput: *_total, *_per_s) from the core's tallies.
  void CountRefusals(const rl::LearnerStats& st) {
    for (size_t d = 1; d < st.rejected_by.size(); ++d) {
      const uint64_t n = st.rejected_by[d] - counted_[d];
      if (n == 0) continue;
      reporter_->Count("refused", static_cast<double>(n));
      reporter_->Count(std::string("refused_") + rl::UnrollDefectName(static_cast<rl::UnrollDefect>(d)), static_cast<double>(n));
      counted_[d] = st.rejected_by[d];
    }
  }

  LearnerServiceOptions opt_;
  std::array<uint64_t, static_cast<size_t>(rl::UnrollDefect::kNumDefects)> counted_{};
  std::FILE* accepted_log_ = nullptr;
  std::string name_;
  std::unique_ptr<rl::Learner> learner_;
  rl::UpdateStats last_;
  TimeBudget budget_;  // idle, take_validate, update, publish, checkpoint (wall s)
  msg::WeightSnapshot out_;
  std::unique_ptr<transport::Participant> participant_;
  std::unique_ptr<transport::Reader<msg::TrajectoryPubSubType>> traj_;
  std::unique_ptr<transport::Writer<msg::WeightSnapshotPubSubType>> submit_;
  bool unheard_ = false;  // the last Publish found no param server reader matched
  double last_submit_s_ = 0;  // SystemClock seconds of the last Publish
  double last_heard_s_ = 0;   // … of the last trajectory taken
  uint64_t resubmitted_version_ = ~0ull;  // the version last sent again for want of trajectories
  std::unique_ptr<service::Reporter> reporter_;
};

}  // namespace
}  // namespace rdar::learner

int main(int argc, char** argv) {
  return rdar::service::ServiceMain(
      argc, argv,
      {"learner",
       "RDAR learner: trains the relevance policy from actors' trajectories (V-trace, Adam), submits weight "
       "snapshots to the parameter server, checkpoints itself and resumes from its checkpoint.",
       nullptr, &rdar::learner::LearnerService::Build});
}
