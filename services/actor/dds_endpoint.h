// EnvEndpoint over DDS: one sim_worker process, through its per-worker topics sim/<id>/cmd
// (DriveCommand) and sim/<id>/obs (Observation). A command is held until both directions have
// matched (a reliable VOLATILE reader that has not matched yet would never see it), answers are
// matched to requests by request_seq, and answers meant for other actors or older requests are
// ignored. Driven by one thread (the actor's loop); the destructor releases the worker.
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

class DdsEnvEndpoint final : public EnvEndpoint {
 public:
  static Result<std::unique_ptr<DdsEnvEndpoint>> Create(transport::Participant& p, const std::string& worker_id,
                                                        const std::string& actor_id, const scene::SceneSpec& spec,
                                                        std::shared_ptr<WakeSignal> on_answer = nullptr,
                                                        const Clock& clock = SystemClock::Get());
  ~DdsEnvEndpoint() override;

  const std::string& id() const override { return worker_; }
  Status SendReset(const std::string& scenario_set, uint64_t seed) override;
  Status SendStep(const sim::Action& action) override;
  bool Poll(EnvObservation* out, Status* error) override;
  double PendingSeconds() const override;
  size_t bytes_in() const { return bytes_in_; }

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
  uint64_t seq_ = 0, episode_ = 0;
  bool pending_ = false;
  double sent_at_ = 0;
  msg::Observation in_;
  size_t bytes_in_ = 0;
};

}  // namespace rdar::actor
