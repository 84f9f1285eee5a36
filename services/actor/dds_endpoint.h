// EnvEndpoint over DDS: one sim_worker process, through its per-worker topics sim/<id>/cmd
// (DriveCommand) and sim/<id>/obs (Observation). A command is held until both directions have
// matched (a reliable VOLATILE reader that has not matched yet would never see it), answers are
// matched to requests by request_seq, and answers meant for other actors or older requests are
// ignored. The command topics are best-effort: a request unanswered for ResendPolicy::first_s is written
// again unchanged, then after twice that, and so on up to ResendPolicy::max_s (the worker answers a
// repeated request_seq from its last answer). Driven by one thread (the actor's loop); the
// destructor releases the worker.
#pragma once

#include <memory>
#include <optional>
#include <string>

#include "common/core/clock.h"
#include "common/scene/scene_spec.h"
#include "common/transport/dds.h"
#include "idl/rdarPubSubTypes.h"
#include "services/actor/env_endpoint.h"

namespace rdar::actor {

// When DdsEnvEndpoint writes an unanswered request again (ActorOptions::resend_after_s).
struct ResendPolicy {
  double first_s = 0.2;  // after the first write, s
  double max_s = 2.0;    // the doubling wait stops growing here, s
  // Incremented on every resend when set (shared by an actor's endpoints; one thread).
  std::shared_ptr<uint64_t> count;
};

class DdsEnvEndpoint final : public EnvEndpoint {
 public:
  static Result<std::unique_ptr<DdsEnvEndpoint>> Create(transport::Participant& p, const std::string& worker_id,
                                                        const std::string& actor_id, const scene::SceneSpec& spec,
                                                        std::shared_ptr<WakeSignal> on_answer = nullptr,
                                                        const Clock& clock = SystemClock::Get(), ResendPolicy resend = {});
  ~DdsEnvEndpoint() override;

  const std::string& id() const override { return worker_; }
  Status SendReset(const std::string& scenario_set, uint64_t seed) override;
  Status SendStep(const sim::Action& action) override;
  bool Poll(EnvObservation* out, Status* error) override;
  double PendingSeconds() const override;
  size_t bytes_in() const { return bytes_in_; }
  uint64_t resent() const { return resent_; }

 private:
  DdsEnvEndpoint() = default;
  Status Send(msg::DriveCommand cmd);
  Status Flush();

  std::string worker_, actor_;
  scene::SceneSpec spec_;
  const Clock* clock_ = nullptr;
  std::unique_ptr<transport::Writer<msg::DriveCommandPubSubType>> cmd_;
  std::unique_ptr<transport::Reader<msg::ObservationPubSubType>> obs_;
  std::optional<msg::DriveCommand> unsent_;
  msg::DriveCommand last_;      // the pending request as written (resent unchanged)
  ResendPolicy resend_;
  double written_at_ = 0, resend_wait_ = 0;
  uint64_t resent_ = 0;
  uint64_t seq_ = 0, episode_ = 0;
  bool pending_ = false;
  double sent_at_ = 0;
  msg::Observation in_;
  size_t bytes_in_ = 0;
};

}  // namespace rdar::actor
