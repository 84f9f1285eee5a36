#include "common/transport/unroll_convert.h"

#include "common/transport/msg_convert.h"

namespace rdar::transport {

void UnrollToMsg(const rl::Unroll& u, msg::Trajectory* out) {
  out->actor_id(u.actor_id);
  out->trajectory_seq(u.trajectory_seq);
  out->policy_version(u.policy_version);
  out->arch_hash(u.arch_hash);
  out->spec_hash(u.spec_hash);
  out->unroll_length(u.unroll_length);
  out->k_max(u.k_max);
  out->scenes().resize(u.scenes.size());
  for (size_t i = 0; i < u.scenes.size(); ++i) SceneToMsg(u.scenes[i], &out->scenes()[i]);
  out->k(u.k);
  out->sample_idx(u.sample_idx);
  out->behaviour_logp(u.behaviour_logp);
  out->reward(u.reward);
  out->done(u.done);
  out->truncated(u.truncated);
  out->final_scenes().resize(u.final_scenes.size());
  for (size_t i = 0; i < u.final_scenes.size(); ++i) SceneToMsg(u.final_scenes[i], &out->final_scenes()[i]);
  out->episode_id().assign(u.episode_id.begin(), u.episode_id.end());
}

void UnrollFromMsg(const msg::Trajectory& m, rl::Unroll* out) {
  out->actor_id = m.actor_id();
  out->trajectory_seq = m.trajectory_seq();
  out->policy_version = m.policy_version();
  out->arch_hash = m.arch_hash();
  out->spec_hash = m.spec_hash();
  out->unroll_length = m.unroll_length();
  out->k_max = m.k_max();
  out->scenes.resize(m.scenes().size());
  for (size_t i = 0; i < m.scenes().size(); ++i) CopySceneFromMsg(m.scenes()[i], &out->scenes[i]);
  out->k = m.k();
  out->sample_idx = m.sample_idx();
  out->behaviour_logp = m.behaviour_logp();
  out->reward = m.reward();
  out->done = m.done();
  out->truncated = m.truncated();
  out->final_scenes.resize(m.final_scenes().size());
  for (size_t i = 0; i < m.final_scenes().size(); ++i) CopySceneFromMsg(m.final_scenes()[i], &out->final_scenes[i]);
  out->episode_id.assign(m.episode_id().begin(), m.episode_id().end());
}

size_t TrajectoryBytes(const msg::Trajectory& m) { return msg::Trajectory::getCdrSerializedSize(m); }

}  // namespace rdar::transport
