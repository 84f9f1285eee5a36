#include "common/rl/rl_options.h"

#include <fmt/format.h>

namespace rdar::rl {

Status SamplingOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("k_min", &k_min));
  RDAR_RETURN_IF_ERROR(s.Read("k_max", &k_max));
  return Status::Ok();
}

Status SamplingOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("k_min", k_min, 1, 4096));
  RDAR_RETURN_IF_ERROR(CheckRange("k_max", k_max, k_min, 4096));
  return Status::Ok();
}

Status LossOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("discount", &discount));
  RDAR_RETURN_IF_ERROR(s.Read("rho_bar", &rho_bar));
  RDAR_RETURN_IF_ERROR(s.Read("c_bar", &c_bar));
  RDAR_RETURN_IF_ERROR(s.Read("pg_rho_bar", &pg_rho_bar));
  RDAR_RETURN_IF_ERROR(s.Read("critic_weight", &critic_weight));
  RDAR_RETURN_IF_ERROR(s.Read("entropy_weight", &entropy_weight));
  RDAR_RETURN_IF_ERROR(s.Read("smooth_weight", &smooth_weight));
  return Status::Ok();
}

Status LossOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("loss.discount", discount, 0, 1));
  RDAR_RETURN_IF_ERROR(CheckPositive("loss.rho_bar", rho_bar));
  RDAR_RETURN_IF_ERROR(CheckPositive("loss.c_bar", c_bar));
  RDAR_RETURN_IF_ERROR(CheckPositive("loss.pg_rho_bar", pg_rho_bar));
  RDAR_RETURN_IF_ERROR(CheckRange("loss.critic_weight", critic_weight, 0, 1e6));
  RDAR_RETURN_IF_ERROR(CheckRange("loss.entropy_weight", entropy_weight, 0, 1e6));
  RDAR_RETURN_IF_ERROR(CheckRange("loss.smooth_weight", smooth_weight, 0, 1e6));
  return Status::Ok();
}

Status LearnerOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("batch_size", &batch_size));
  RDAR_RETURN_IF_ERROR(s.Read("learning_rate", &learning_rate));
  RDAR_RETURN_IF_ERROR(s.Read("adam_beta1", &adam_beta1));
  RDAR_RETURN_IF_ERROR(s.Read("adam_beta2", &adam_beta2));
  RDAR_RETURN_IF_ERROR(s.Read("adam_eps", &adam_eps));
  RDAR_RETURN_IF_ERROR(s.Read("max_grad_norm", &max_grad_norm));
  long long lag = max_policy_lag;
  RDAR_RETURN_IF_ERROR(s.Read("max_policy_lag", &lag));
  max_policy_lag = lag;
  RDAR_RETURN_IF_ERROR(s.Read("unroll_length", &unroll_length));
  RDAR_RETURN_IF_ERROR(s.Read("threads", &threads));
  RDAR_RETURN_IF_ERROR(s.Read("max_scenes_per_chunk", &max_scenes_per_chunk));
  RDAR_RETURN_IF_ERROR(s.Read("replay_ratio", &replay_ratio));
  RDAR_RETURN_IF_ERROR(s.Read("replay_buffer_unrolls", &replay_buffer_unrolls));
  RDAR_RETURN_IF_ERROR(s.Read("return_norm", &return_norm));
  RDAR_RETURN_IF_ERROR(s.Read("return_norm_decay", &return_norm_decay));
  RDAR_RETURN_IF_ERROR(s.Read("return_norm_min_scale", &return_norm_min_scale));
  RDAR_ASSIGN_OR_RETURN(ConfigSection loss_section, s.Section("loss"));
  RDAR_RETURN_IF_ERROR(loss.LoadFrom(loss_section));
  RDAR_RETURN_IF_ERROR(loss_section.Finish());
  return Status::Ok();
}

Status LearnerOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("batch_size", batch_size, 1, 1 << 16));
  RDAR_RETURN_IF_ERROR(CheckRange("learning_rate", learning_rate, 1e-12, 10));
  RDAR_RETURN_IF_ERROR(CheckRange("adam_beta1", adam_beta1, 0, 0.999999));
  RDAR_RETURN_IF_ERROR(CheckRange("adam_beta2", adam_beta2, 0, 0.99999999));
  RDAR_RETURN_IF_ERROR(CheckRange("adam_eps", adam_eps, 1e-16, 1));
  RDAR_RETURN_IF_ERROR(CheckRange("max_grad_norm", max_grad_norm, 0, 1e12));
  RDAR_RETURN_IF_ERROR(CheckRange("max_policy_lag", static_cast<double>(max_policy_lag), 0, 1e15));
  RDAR_RETURN_IF_ERROR(CheckRange("unroll_length", unroll_length, 0, 1 << 20));
  RDAR_RETURN_IF_ERROR(CheckRange("threads", threads, 1, 64));
  RDAR_RETURN_IF_ERROR(CheckRange("max_scenes_per_chunk", max_scenes_per_chunk, 1, 1 << 20));
  RDAR_RETURN_IF_ERROR(CheckRange("replay_ratio", replay_ratio, 0, 16));
  RDAR_RETURN_IF_ERROR(CheckRange("replay_buffer_unrolls", replay_buffer_unrolls, 0, 1 << 20));
  if (replay_ratio > 0 && replay_buffer_unrolls < batch_size)
    return Status::InvalidArgument(fmt::format("replay_buffer_unrolls = {}: with replay_ratio > 0 it must hold a batch (batch_size = {})",
                                               replay_buffer_unrolls, batch_size));
  RDAR_RETURN_IF_ERROR(CheckRange("return_norm_decay", return_norm_decay, 1e-9, 1));
  RDAR_RETURN_IF_ERROR(CheckRange("return_norm_min_scale", return_norm_min_scale, 1e-12, 1e12));
  return loss.Validate();
}

}  // namespace rdar::rl
