// The actor's seam to a simulator it drives asynchronously: send a reset or a step, later poll for
// the answer. Implementations: DdsEnvEndpoint (a sim_worker process over DDS, actor/dds_endpoint.h)
// and LocalEnvEndpoint (an in-process sim::Simulator, answers at once; used by tests and by
// single-process runs). An endpoint is driven by one thread (the actor's loop).
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "common/core/status.h"
#include "common/scene/scene_spec.h"
#include "common/sim/simulator.h"

namespace rdar::actor {

// One answer of a simulator (the fields of the Observation topic the actor needs).
struct EnvObservation {
  uint64_t episode_id = 0;
  int step = 0;
  scene::Scene scene;
  double reward = 0;
  bool done = false;
  bool truncated = false;  // with done: cut, not ended (sim::StepResult::truncated)
  std::string done_reason;
  sim::DrivingEvents events;
};

class EnvEndpoint {
 public:
  virtual ~EnvEndpoint() = default;
  virtual const std::string& id() const = 0;
  // Requests a new episode of `scenario_set` with `seed`. The answer arrives through Poll.
  virtual Status SendReset(const std::string& scenario_set, uint64_t seed) = 0;
  virtual Status SendStep(const sim::Action& action) = 0;
  // Non-blocking: true and *out filled when the answer to the last request has arrived. An
  // answer that is an error (command refused, worker lost) sets *error and returns true.
  virtual bool Poll(EnvObservation* out, Status* error) = 0;
  // Seconds since the last request was sent without an answer (0 when none is pending).
  virtual double PendingSeconds() const = 0;
};

// An in-process simulator behind the endpoint seam; scenarios are chosen by seed from a list.
class LocalEnvEndpoint final : public EnvEndpoint {
 public:
  LocalEnvEndpoint(std::string id, std::unique_ptr<sim::Simulator> sim, std::vector<std::string> scenarios);
  const std::string& id() const override { return id_; }
  Status SendReset(const std::string& scenario_set, uint64_t seed) override;
  Status SendStep(const sim::Action& action) override;
  bool Poll(EnvObservation* out, Status* error) override;
  double PendingSeconds() const override { return 0; }

 private:
  void Answer(Result<sim::StepResult> r);
  std::string id_;
  std::unique_ptr<sim::Simulator> sim_;
  std::vector<std::string> scenarios_;
  uint64_t episode_ = 0;
  bool has_answer_ = false;
  EnvObservation answer_;
  Status error_;
};

}  // namespace rdar::actor
