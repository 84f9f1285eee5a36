#include "services/actor/dds_endpoint.h"

#include <algorithm>

#include <fmt/format.h>

#include "common/transport/msg_convert.h"

namespace rdar::actor {

Result<std::unique_ptr<DdsEnvEndpoint>> DdsEnvEndpoint::Create(transport::Participant& p, const std::string& worker_id,
                                                               const std::string& actor_id, const scene::SceneSpec& spec,
                                                               std::shared_ptr<WakeSignal> on_answer, const Clock& clock,
                                                               ResendPolicy resend) {
  std::unique_ptr<DdsEnvEndpoint> e(new DdsEnvEndpoint());
  e->worker_ = worker_id;
  e->actor_ = actor_id;
  e->spec_ = spec;
  e->clock_ = &clock;
  e->resend_ = std::move(resend);
  // Request numbers start high and fresh per endpoint: a late answer to a previous connection
  // to the same worker can never match a new request.
  e->seq_ = static_cast<uint64_t>(clock.UnixNanos());
  RDAR_ASSIGN_OR_RETURN(e->cmd_, p.MakeWriter<msg::DriveCommandPubSubType>(transport::topics::SimCommand(worker_id),
                                                                           transport::profiles::kCommandWriter));
  RDAR_ASSIGN_OR_RETURN(e->obs_, p.MakeReader<msg::ObservationPubSubType>(transport::topics::SimObservation(worker_id),
                                                                          transport::profiles::kCommandReader));
  if (on_answer) e->obs_->NotifyOnData(std::move(on_answer));
  return e;
}

DdsEnvEndpoint::~DdsEnvEndpoint() {
  if (!cmd_ || cmd_->matched() == 0) return;
  msg::DriveCommand c;
  c.worker_id(worker_);
  c.actor_id(actor_);
  c.kind(msg::CMD_RELEASE);
  c.request_seq(++seq_);
  (void)cmd_->Write(c, 0.2);
}

Status DdsEnvEndpoint::Send(msg::DriveCommand cmd) {
  cmd.worker_id(worker_);
  cmd.actor_id(actor_);
  cmd.request_seq(++seq_);
  cmd.episode_id(episode_);
  unsent_ = std::move(cmd);
  pending_ = true;
  sent_at_ = clock_->NowSeconds();
  return Flush();
}

Status DdsEnvEndpoint::Flush() {
  if (!unsent_) return Status::Ok();
  if (cmd_->matched() == 0 || obs_->matched() == 0) return Status::Ok();  // not connected yet: keep it
  Status st = cmd_->Write(*unsent_, 0.5);
  if (st.ok()) {
    last_ = std::move(*unsent_);
    unsent_.reset();
    written_at_ = clock_->NowSeconds();
    resend_wait_ = resend_.first_s;
  }
  return st;
}

Status DdsEnvEndpoint::SendReset(const std::string& scenario_set, uint64_t seed) {
  ++episode_;
  msg::DriveCommand c;
  c.kind(msg::CMD_RESET);
  c.scenario_set(scenario_set);
  c.scenario_seed(static_cast<uint32_t>(seed));
  return Send(std::move(c));
}

Status DdsEnvEndpoint::SendStep(const sim::Action& action) {
  msg::DriveCommand c;
  c.kind(msg::CMD_STEP);
  c.accel(static_cast<float>(action.accel));
  c.curvature(static_cast<float>(action.curvature));
  return Send(std::move(c));
}

bool DdsEnvEndpoint::Poll(EnvObservation* out, Status* error) {
  if (!pending_) return false;
  if (unsent_) {
    Status st = Flush();
    if (!st.ok()) {
      pending_ = false;
      *error = st;
      return true;
    }
    return false;
  }
  while (obs_->Take(&in_)) {
    if (in_.actor_id() != actor_ || in_.request_seq() != seq_) continue;  // another actor's, or stale
    pending_ = false;
    bytes_in_ += msg::Observation::getCdrSerializedSize(in_);
    if (in_.refusal() != msg::REFUSAL_NONE) {
      const std::string why = fmt::format("sim worker '{}' refused request {}: {}", worker_, seq_, in_.error());
      switch (in_.refusal()) {
        case msg::REFUSAL_OWNED: *error = Status::PermissionDenied(why); break;
        case msg::REFUSAL_BAD_COMMAND: *error = Status::InvalidArgument(why); break;
        default: *error = Status::Unavailable(why); break;
      }
      return true;
    }
    if (in_.spec_hash() != spec_.Hash()) {
      *error = Status::Mismatch(fmt::format("sim worker '{}' uses another scene spec ({:016x}, expected {:016x})", worker_,
                                            in_.spec_hash(), spec_.Hash()));
      return true;
    }
    Status st = transport::SceneFromMsg(in_.scene(), spec_, &out->scene);
    if (!st.ok()) {
      *error = st.WithContext("observation from sim worker '" + worker_ + "'");
      return true;
    }
    *error = Status::Ok();
    out->episode_id = in_.episode_id();
    out->step = static_cast<int>(in_.step());
    out->reward = in_.reward();
    out->done = in_.done();
    out->truncated = in_.truncated();
    out->done_reason = in_.done_reason();
    out->events.collision = in_.events().collision();
    out->events.off_road = in_.events().off_road();
    out->events.red_light = in_.events().red_light();
    out->events.stop_line = in_.events().stop_line();
    out->events.comfort = in_.events().comfort();
    out->events.progress_m = in_.events().progress_m();
    return true;
  }
  // Unanswered for resend_wait_: the command or its answer may be lost (best-effort topics).
  const double now = clock_->NowSeconds();
  if (now - written_at_ >= resend_wait_) {
    Status st = cmd_->Write(last_, 0.5);
    if (!st.ok()) {
      pending_ = false;
      *error = st;
      return true;
    }
    ++resent_;
    if (resend_.count) ++*resend_.count;
    written_at_ = now;
    resend_wait_ = std::min(2 * resend_wait_, std::max(resend_.max_s, resend_.first_s));
  }
  return false;
}

double DdsEnvEndpoint::PendingSeconds() const { return pending_ ? clock_->NowSeconds() - sent_at_ : 0.0; }

}  // namespace rdar::actor
