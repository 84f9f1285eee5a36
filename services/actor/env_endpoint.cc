#include "services/actor/env_endpoint.h"

namespace rdar::actor {

LocalEnvEndpoint::LocalEnvEndpoint(std::string id, std::unique_ptr<sim::Simulator> sim, std::vector<std::string> scenarios)
    : id_(std::move(id)), sim_(std::move(sim)), scenarios_(std::move(scenarios)) {
  if (scenarios_.empty()) scenarios_.push_back("fake");
}

void LocalEnvEndpoint::Answer(Result<sim::StepResult> r) {
  has_answer_ = true;
  if (!r.ok()) {
    error_ = r.status();
    return;
  }
  error_ = Status::Ok();
  answer_.episode_id = episode_;
  answer_.step = r->step;
  answer_.scene = std::move(r->scene);
  answer_.reward = r->reward;
  answer_.done = r->done;
  answer_.truncated = r->truncated;
  answer_.done_reason = r->done_reason;
  answer_.events = r->events;
}

Status LocalEnvEndpoint::SendReset(const std::string& scenario_set, uint64_t seed) {
  sim::EpisodeRequest req;
  req.scenario = scenarios_[seed % scenarios_.size()];
  req.seed = seed;
  ++episode_;
  Answer(sim_->Reset(req));
  return Status::Ok();
}

Status LocalEnvEndpoint::SendStep(const sim::Action& action) {
  Answer(sim_->Step(action));
  return Status::Ok();
}

bool LocalEnvEndpoint::Poll(EnvObservation* out, Status* error) {
  if (!has_answer_) return false;
  has_answer_ = false;
  *error = error_;
  if (error_.ok()) *out = std::move(answer_);
  return true;
}

}  // namespace rdar::actor
