#include "common/sim/sim_options.h"

#include <fmt/format.h>

#include "common/core/log.h"

namespace rdar::sim {

Status EventOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("offroad_tolerance_m", &offroad_tolerance_m));
  RDAR_RETURN_IF_ERROR(s.Read("stop_speed_mps", &stop_speed_mps));
  RDAR_RETURN_IF_ERROR(s.Read("stop_zone_m", &stop_zone_m));
  RDAR_RETURN_IF_ERROR(s.Read("terminate_on_collision", &terminate_on_collision));
  RDAR_RETURN_IF_ERROR(s.Read("terminate_on_offroad", &terminate_on_offroad));
  return s.Finish();
}
Status EventOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("sim.events.offroad_tolerance_m", offroad_tolerance_m, 0, 2));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.events.stop_speed_mps", stop_speed_mps, 0.01, 5));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.events.stop_zone_m", stop_zone_m, 0.5, 50));
  return Status::Ok();
}

Status ComfortOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("lon_accel_min_mps2", &lon_accel_min_mps2));
  RDAR_RETURN_IF_ERROR(s.Read("lon_accel_max_mps2", &lon_accel_max_mps2));
  RDAR_RETURN_IF_ERROR(s.Read("lat_accel_max_mps2", &lat_accel_max_mps2));
  RDAR_RETURN_IF_ERROR(s.Read("lon_jerk_max_mps3", &lon_jerk_max_mps3));
  RDAR_RETURN_IF_ERROR(s.Read("jerk_max_mps3", &jerk_max_mps3));
  RDAR_RETURN_IF_ERROR(s.Read("yaw_rate_max_rps", &yaw_rate_max_rps));
  RDAR_RETURN_IF_ERROR(s.Read("yaw_accel_max_rps2", &yaw_accel_max_rps2));
  RDAR_RETURN_IF_ERROR(s.Read("weights", &weights));
  return s.Finish();
}
Status ComfortOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("sim.comfort.lon_accel_min_mps2", lon_accel_min_mps2, -20, -0.1));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.comfort.lon_accel_max_mps2", lon_accel_max_mps2, 0.1, 20));
  RDAR_RETURN_IF_ERROR(CheckPositive("sim.comfort.lat_accel_max_mps2", lat_accel_max_mps2));
  RDAR_RETURN_IF_ERROR(CheckPositive("sim.comfort.lon_jerk_max_mps3", lon_jerk_max_mps3));
  RDAR_RETURN_IF_ERROR(CheckPositive("sim.comfort.jerk_max_mps3", jerk_max_mps3));
  RDAR_RETURN_IF_ERROR(CheckPositive("sim.comfort.yaw_rate_max_rps", yaw_rate_max_rps));
  RDAR_RETURN_IF_ERROR(CheckPositive("sim.comfort.yaw_accel_max_rps2", yaw_accel_max_rps2));
  if (weights.size() != 6) return Status::InvalidArgument("sim.comfort.weights: expected 6 weights (lon accel, lat accel, lon jerk, jerk, yaw rate, yaw accel)");
  double sum = 0;
  for (size_t i = 0; i < weights.size(); ++i) {
    RDAR_RETURN_IF_ERROR(CheckRange("sim.comfort.weights[" + std::to_string(i) + "]", weights[i], 0, 1e6));
    sum += weights[i];
  }
  if (sum <= 0) return Status::OutOfRange("sim.comfort.weights: sum must be > 0");
  return Status::Ok();
}

Status RewardOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("progress", &progress));
  RDAR_RETURN_IF_ERROR(s.Read("progress_cap", &progress_cap));
  RDAR_RETURN_IF_ERROR(s.Read("collision", &collision));
  RDAR_RETURN_IF_ERROR(s.Read("off_road", &off_road));
  RDAR_RETURN_IF_ERROR(s.Read("red_light", &red_light));
  RDAR_RETURN_IF_ERROR(s.Read("stop_line", &stop_line));
  RDAR_RETURN_IF_ERROR(s.Read("comfort", &comfort));
  return s.Finish();
}
Status RewardOptions::Validate() const {
  for (auto [k, v] : {std::pair{"progress", progress}, {"collision", collision}, {"off_road", off_road},
                      {"red_light", red_light}, {"stop_line", stop_line}, {"comfort", comfort}})
    RDAR_RETURN_IF_ERROR(CheckRange(std::string("sim.reward.") + k, v, 0, 1e6));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.reward.progress_cap", progress_cap, 0.1, 10));
  if (collision <= progress + comfort)
    return Status::InvalidArgument(fmt::format(
        "key 'sim.reward.collision' = {}: must exceed progress + comfort = {} (one collision must outweigh any progress gain)",
        collision, progress + comfort));
  return Status::Ok();
}

Status ExpertOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(idm.LoadFrom(s));
  RDAR_RETURN_IF_ERROR(s.Read("max_decel_mps2", &max_decel_mps2));
  RDAR_RETURN_IF_ERROR(s.Read("limit_decel_mps2", &limit_decel_mps2));
  RDAR_RETURN_IF_ERROR(s.Read("corridor_half_width_m", &corridor.vehicle_m));
  RDAR_RETURN_IF_ERROR(s.Read("pedestrian_corridor_half_width_m", &corridor.pedestrian_m));
  RDAR_RETURN_IF_ERROR(s.Read("yield_horizon_s", &yield_horizon_s));
  RDAR_RETURN_IF_ERROR(s.Read("yield_min_speed_mps", &yield_min_speed_mps));
  RDAR_RETURN_IF_ERROR(pursuit.LoadFrom(s));
  return s.Finish();
}
Status ExpertOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(idm.Validate("sim.expert."));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.expert.max_decel_mps2", max_decel_mps2, 0.1, 15));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.expert.limit_decel_mps2", limit_decel_mps2, 0.1, 15));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.expert.corridor_half_width_m", corridor.vehicle_m, 0.2, 5));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.expert.pedestrian_corridor_half_width_m", corridor.pedestrian_m, 0.2, 5));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.expert.yield_horizon_s", yield_horizon_s, 0, 20));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.expert.yield_min_speed_mps", yield_min_speed_mps, 0, 20));
  RDAR_RETURN_IF_ERROR(pursuit.Validate("sim.expert."));
  return Status::Ok();
}

Status SimOptions::LoadFrom(ConfigSection& s) {
  backend_given = s.Has("backend");
  RDAR_RETURN_IF_ERROR(s.Read("backend", &backend));
  RDAR_RETURN_IF_ERROR(s.Read("step_s", &step_s));
  RDAR_RETURN_IF_ERROR(s.Read("episode_steps", &episode_steps));
  RDAR_RETURN_IF_ERROR(s.Read("warmup_s", &warmup_s));
  RDAR_RETURN_IF_ERROR(s.Read("start_jitter_s", &start_jitter_s));
  RDAR_RETURN_IF_ERROR(s.Read("min_route_m", &min_route_m));
  RDAR_RETURN_IF_ERROR(s.Read("ego_insert_attempts", &ego_insert_attempts));
  RDAR_RETURN_IF_ERROR(s.Read("ego_start_busy_fraction", &ego_start_busy_fraction));
  auto sub = [&s](const char* key, auto* opts) -> Status {
    auto sec = s.Section(key);
    if (!sec.ok()) return sec.status();
    return opts->LoadFrom(sec.value());
  };
  RDAR_RETURN_IF_ERROR(sub("ego", &ego));
  RDAR_RETURN_IF_ERROR(sub("events", &events));
  RDAR_RETURN_IF_ERROR(sub("comfort", &comfort));
  RDAR_RETURN_IF_ERROR(sub("reward", &reward));
  RDAR_RETURN_IF_ERROR(sub("expert", &expert));
  return Status::Ok();
}

Status SimOptions::Validate() const {
  if (backend != "sumo" && backend != "fake")
    return Status::InvalidArgument(fmt::format("key 'sim.backend' = '{}': expected sumo | fake", backend));
  RDAR_RETURN_IF_ERROR(scene.Validate());
  RDAR_RETURN_IF_ERROR(CheckRange("sim.step_s", step_s, 0.01, 2));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.episode_steps", episode_steps, 1, 100000));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.warmup_s", warmup_s, 0, 86400));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.start_jitter_s", start_jitter_s, 0, 86400));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.min_route_m", min_route_m, 0, 100000));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.ego_insert_attempts", ego_insert_attempts, 1, 1000));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.ego_start_busy_fraction", ego_start_busy_fraction, 0.01, 1));
  RDAR_RETURN_IF_ERROR(ego.Validate());
  RDAR_RETURN_IF_ERROR(events.Validate());
  RDAR_RETURN_IF_ERROR(comfort.Validate());
  RDAR_RETURN_IF_ERROR(reward.Validate());
  RDAR_RETURN_IF_ERROR(expert.Validate());
  return Status::Ok();
}

Status ApplyDeprecatedBackend(const std::string& old_key, const std::string& old_value, SimOptions* so) {
  if (old_value.empty()) return Status::Ok();
  if (so->backend_given && so->backend != old_value) {
    return Status::InvalidArgument(fmt::format("key '{}' = '{}' is the old name of 'sim.backend', which says '{}': remove '{}'",
                                               old_key, old_value, so->backend, old_key));
  }
  log::Warn("key '{}' is deprecated: it is 'sim.backend' now (read as sim.backend: {})", old_key, old_value);
  so->backend = old_value;
  return Status::Ok();
}

}  // namespace rdar::sim
