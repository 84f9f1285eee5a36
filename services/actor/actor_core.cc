#include "services/actor/actor_core.h"

#include <algorithm>
#include <functional>
#include <numeric>

#include <fmt/format.h>

#include "common/core/log.h"
#include "common/rl/sampling.h"

namespace rdar::actor {

Status ActorOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("scenario_set", &scenario_set));
  RDAR_RETURN_IF_ERROR(s.Read("seed", &seed));
  RDAR_RETURN_IF_ERROR(s.Read("scenario_seeds", &scenario_seeds));
  RDAR_RETURN_IF_ERROR(s.Read("stall_timeout_s", &stall_timeout_s));
  RDAR_RETURN_IF_ERROR(s.Read("resend_after_s", &resend_after_s));
  RDAR_RETURN_IF_ERROR(s.Read("driving_action", &driving_action));
  RDAR_RETURN_IF_ERROR(s.Read("max_workers", &max_workers));
  RDAR_RETURN_IF_ERROR(s.Read("report_period_s", &report_period_s));
  RDAR_RETURN_IF_ERROR(s.Read("sent_log", &sent_log));
  RDAR_RETURN_IF_ERROR(s.Read("divergence_shaping", &divergence_shaping));
  return Status::Ok();
}

Status ActorOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckNonEmpty("actor.scenario_set", scenario_set));
  RDAR_RETURN_IF_ERROR(CheckRange("actor.scenario_seeds", static_cast<double>(scenario_seeds), 1, 1e12));
  RDAR_RETURN_IF_ERROR(CheckRange("actor.stall_timeout_s", stall_timeout_s, 0.5, 3600));
  RDAR_RETURN_IF_ERROR(CheckRange("actor.resend_after_s", resend_after_s, 0.005, 60));
  RDAR_RETURN_IF_ERROR(CheckRange("actor.max_workers", max_workers, 1, 256));
  RDAR_RETURN_IF_ERROR(CheckRange("actor.report_period_s", report_period_s, 0.05, 60));
  RDAR_RETURN_IF_ERROR(CheckRange("actor.divergence_shaping", divergence_shaping, 0, 1e3));
  if (driving_action != "mode" && driving_action != "sample") {
    return Status::InvalidArgument(fmt::format("key 'actor.driving_action' = '{}': expected 'mode' or 'sample'", driving_action));
  }
  return Status::Ok();
}

ActorCore::ActorCore(const ActorOptions& options, std::shared_ptr<const rl::RdarModel> model,
                     std::shared_ptr<const driving::DrivingPolicy> driver, int k_min, int k_max, int unroll_length,
                     std::string actor_id, const Clock& clock)
    : opt_(options),
      model_(std::move(model)),
      driver_(std::move(driver)),
      k_min_(k_min),
      k_max_(k_max),
      T_(unroll_length),
      actor_id_(std::move(actor_id)),
      clock_(&clock),
      params_(model_->InitParams()),
      rng_(static_cast<uint64_t>(options.seed) ^ std::hash<std::string>{}(actor_id_)),
      // Microseconds since the epoch: a restarted actor of the same id never reuses a sequence
      // number, so the learner can refuse replays (an actor sends far fewer than 10^6 unrolls/s).
      next_seq_(static_cast<uint64_t>(std::max<int64_t>(0, clock.UnixNanos() / 1000))) {}

Status ActorCore::SetWeights(const WeightSnapshotData& snapshot) {
  // Checks everything (architecture, size, checksum, not older than the weights in use) before it copies.
  Status st = nn::ImportSnapshot(snapshot, &params_, has_weights_ ? std::optional<uint64_t>(version_) : std::nullopt);
  if (!st.ok()) {
    ++stats_.snapshots_refused;
    return st.WithContext(fmt::format("snapshot v{}", snapshot.version));
  }
  const uint64_t version = snapshot.version;
  has_weights_ = true;
  version_ = version;
  stats_.version = version;
  return Status::Ok();
}

Status ActorCore::AddEndpoint(std::unique_ptr<EnvEndpoint> ep) {
  const std::string id = ep->id();
  if (slots_.count(id)) return Status::InvalidArgument(fmt::format("endpoint '{}' is already driven", id));
  Slot& s = slots_[id];
  s.ep = std::move(ep);
  StartEpisode(&s);
  return Status::Ok();
}

void ActorCore::RemoveEndpoint(const std::string& id, const Status& why) {
  auto it = slots_.find(id);
  if (it == slots_.end()) return;
  log::Warn("dropping sim worker '{}' ({}): its unfinished unroll of {} steps is discarded", id, why.ToString(),
            it->second.buf.k.size());
  slots_.erase(it);
  ++stats_.dropped_endpoints;
}

std::vector<std::string> ActorCore::EndpointIds() const {
  std::vector<std::string> ids;
  for (const auto& [id, s] : slots_) ids.push_back(id);
  return ids;
}

void ActorCore::StartEpisode(Slot* s) {
  std::uniform_int_distribution<long long> seed(0, opt_.scenario_seeds - 1);
  s->k = rl::SampleK(k_min_, k_max_, rng_);
  s->episode = next_episode_++;
  s->episode_return = 0;
  s->awaiting = s->awaiting_reset = true;
  s->has_scene = false;
  Status st = s->ep->SendReset(opt_.scenario_set, static_cast<uint64_t>(seed(rng_)));
  if (!st.ok()) log::Warn("reset on '{}' not sent: {}", s->ep->id(), st.ToString());
}

void ActorCore::NewBuffer(Slot* s, scene::Scene first) {
  s->buf = rl::Unroll();
  s->buf.actor_id = actor_id_;
  s->buf.arch_hash = model_->arch_hash();
  s->buf.spec_hash = model_->spec().Hash();
  s->buf.k_max = static_cast<uint32_t>(k_max_);
  s->buf.scenes.push_back(std::move(first));
  s->first_version = version_;
}

void ActorCore::Emit(Slot* s, std::vector<rl::Unroll>* out) {
  rl::Unroll& u = s->buf;
  u.unroll_length = static_cast<uint32_t>(T_);
  u.trajectory_seq = next_seq_++;
  u.policy_version = s->first_version;  // the oldest weights that acted in it (conservative lag)
  scene::Scene last = u.scenes.back();
  out->push_back(std::move(u));
  ++stats_.unrolls;
  NewBuffer(s, std::move(last));
}

void ActorCore::OnAnswer(Slot* s, EnvObservation&& o, std::vector<rl::Unroll>* out) {
  s->awaiting = false;
  if (s->awaiting_reset) {
    s->awaiting_reset = false;
    s->reset_failures = 0;
    if (s->buf.scenes.empty()) {
      NewBuffer(s, std::move(o.scene));
    } else {
      s->buf.scenes.push_back(std::move(o.scene));  // the first state of the new episode
    }
    s->has_scene = true;
  } else {
    ++stats_.env_steps;
    const size_t t = s->buf.k.size() - 1;  // the action this answers
    s->buf.reward[t] = static_cast<float>(o.reward + s->pending_shaping);  // the env's reward (monitored below) plus the shaping
    s->pending_shaping = 0;
    s->buf.done[t] = o.done ? 1 : 0;
    s->buf.truncated[t] = o.done && o.truncated ? 1 : 0;
    if (s->buf.truncated[t]) {
      // V-trace bootstraps from the episode's last state; a simulator error sends no state (an
      // all-zero ego, which no real ego has: its length and width are features), then the state
      // acted on stands in.
      const bool has_state = std::any_of(o.scene.ego.begin(), o.scene.ego.end(), [](float x) { return x != 0.f; }) &&
                             o.scene.CheckAgainst(model_->spec()).ok();
      s->buf.final_scenes.push_back(has_state ? std::move(o.scene) : s->buf.scenes.back());
    }
    s->episode_return += o.reward;
    if (o.done) {
      ++stats_.episodes;
      if (o.events.collision || o.done_reason == "collision") ++stats_.collisions;
      returns_.push_back(s->episode_return);
      if (returns_.size() > 100) returns_.erase(returns_.begin());
      s->has_scene = false;
    } else {
      s->buf.scenes.push_back(std::move(o.scene));
      s->has_scene = true;
    }
  }
  // T actions and T+1 scenes: publish. After a done the bootstrap scene is the next episode's
  // first, so emit only once it has arrived.
  if (static_cast<int>(s->buf.k.size()) == T_ && s->buf.scenes.size() == static_cast<size_t>(T_) + 1) Emit(s, out);
  if (!s->has_scene && !s->awaiting) StartEpisode(s);
}

int ActorCore::Tick(std::vector<rl::Unroll>* out) {
  int answered = 0;
  std::vector<std::pair<std::string, Status>> lost;  // endpoint id, why
  auto poll_timed = budget_.Time("poll");
  for (auto& [id, s] : slots_) {
    if (!s.awaiting) continue;
    EnvObservation o;
    Status err;
    if (s.ep->Poll(&o, &err)) {
      if (!err.ok()) {
        // A reset that failed on this worker (not one owned by another actor): another scenario.
        if (s.awaiting_reset && !err.IsPermissionDenied() &&
            ++s.reset_failures < kMaxResetFailures) {
          ++stats_.reset_failures;
          log::Warn("reset on '{}' failed ({}); trying another scenario", id, err.ToString());
          StartEpisode(&s);
          continue;
        }
        lost.emplace_back(id, err);
        continue;
      }
      answered += s.awaiting_reset ? 0 : 1;
      OnAnswer(&s, std::move(o), out);
    } else if (s.ep->PendingSeconds() > opt_.stall_timeout_s) {
      lost.emplace_back(id, Status::Timeout(fmt::format("stalled for {:.1f} s", s.ep->PendingSeconds())));
    }
  }
  for (const auto& [id, why] : lost) RemoveEndpoint(id, why);
  poll_timed.Stop();
  if (!has_weights_) return answered;

  // Every endpoint whose current state is not yet acted on: one batched inference.
  std::vector<Slot*> ready;
  std::vector<const scene::Scene*> scenes;
  for (auto& [id, s] : slots_) {
    if (s.has_scene && !s.awaiting) {
      ready.push_back(&s);
      scenes.push_back(&s.buf.scenes.back());
    }
  }
  if (ready.empty()) return answered;
  auto pi_r_timed = budget_.Time("pi_r");
  const auto batch = rl::PackScenes<float>(model_->spec(), scenes);
  nn::Mat<float> logits;
  model_->Score(params_, batch, &logits);
  pi_r_timed.Stop();
  auto topk_timed = budget_.Time("topk");
  const int N = model_->spec().max_agents;
  std::vector<scene::Scene> visible(ready.size());
  std::vector<const scene::Scene*> vis_ptrs(ready.size());
  std::vector<rl::KSample> samples(ready.size());
  for (size_t i = 0; i < ready.size(); ++i) {
    Slot* s = ready[i];
    const scene::Scene& sc = s->buf.scenes.back();
    Eigen::VectorXd row = logits.row(static_cast<Eigen::Index>(i)).cast<double>().transpose();
    samples[i] = rl::SampleAction(row, sc.agent_mask.data(), s->k, rng_);
    visible[i] = driving::ApplyVisibility(sc, samples[i].agents);
    vis_ptrs[i] = &visible[i];
  }
  topk_timed.Stop();
  std::vector<driving::ActionProbs> probs;
  auto pi_d_timed = budget_.Time("pi_d");
  Status st = driver_->Distribution(vis_ptrs, &probs);
  pi_d_timed.Stop();
  if (!st.ok()) {
    log::Error("driving policy failed: {}", st.ToString());
    return answered;
  }
  if (opt_.divergence_shaping > 0) {
    // Extension (a): π^D on the full scenes too, and the divergence of its decision from the filtered one's.
    auto full_timed = budget_.Time("pi_d_full_scene");
    std::vector<driving::ActionProbs> full;
    Status fs = driver_->Distribution(scenes, &full);
    if (!fs.ok()) {
      log::Error("driving policy failed on the full scenes: {}", fs.ToString());
      return answered;
    }
    // Added to the reward when the step's answer comes (OnAnswer); 0 there without shaping.
    for (size_t i = 0; i < ready.size(); ++i) ready[i]->pending_shaping = -opt_.divergence_shaping * driving::JensenShannon(probs[i], full[i]);
  }
  const auto choice = opt_.driving_action == "sample" ? driving::ActionChoice::kSample : driving::ActionChoice::kMode;
  auto send_timed = budget_.Time("assemble_send");
  for (size_t i = 0; i < ready.size(); ++i) {
    Slot* s = ready[i];
    rl::Unroll& u = s->buf;
    if (u.k.empty()) s->first_version = version_;
    u.k.push_back(static_cast<int32_t>(samples[i].agents.size()));
    for (int j = 0; j < k_max_; ++j) {
      u.sample_idx.push_back(j < static_cast<int>(samples[i].agents.size()) ? samples[i].agents[j] : -1);
    }
    u.behaviour_logp.push_back(static_cast<float>(samples[i].logp));
    u.reward.push_back(0.f);
    u.done.push_back(0);
    u.truncated.push_back(0);
    u.episode_id.push_back(s->episode);
    Status sent = s->ep->SendStep(driving::DriveAction(*driver_, visible[i], probs[i], choice, &rng_));
    s->has_scene = false;
    s->awaiting = true;
    if (!sent.ok()) log::Warn("step to '{}' not sent: {}", s->ep->id(), sent.ToString());
  }
  (void)N;
  // Local endpoints answer at once: take those answers in the same pass.
  return answered;
}

ActorStats ActorCore::stats() const {
  ActorStats s = stats_;
  s.endpoints = static_cast<int>(slots_.size());
  s.mean_episode_return =
      returns_.empty() ? 0 : std::accumulate(returns_.begin(), returns_.end(), 0.0) / static_cast<double>(returns_.size());
  return s;
}

}  // namespace rdar::actor
