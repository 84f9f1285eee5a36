#include "common/sim/sumo_options.h"

#include <filesystem>
#include <tuple>

#include <fmt/format.h>

namespace rdar::sim {
namespace fs = std::filesystem;

void SumoOptions::DefaultStateCacheDir(const std::string& folder) {
  if (state_cache_dir.empty()) state_cache_dir = (fs::absolute(folder) / "state_cache").string();
}

Status SumoOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("time_to_teleport_s", &time_to_teleport_s));
  RDAR_RETURN_IF_ERROR(s.Read("extra_args", &extra_args));
  RDAR_RETURN_IF_ERROR(s.Read("quiet", &quiet));
  RDAR_RETURN_IF_ERROR(s.Read("state_cache_dir", &state_cache_dir));
  RDAR_RETURN_IF_ERROR(s.Read("warmup_checkpoint_s", &warmup_checkpoint_s));
  RDAR_RETURN_IF_ERROR(s.Read("warmup_chains", &warmup_chains));
  RDAR_RETURN_IF_ERROR(s.Read("start_on_checkpoints", &start_on_checkpoints));
  RDAR_RETURN_IF_ERROR(s.Read("read_radius_m", &read_radius_m));
  RDAR_RETURN_IF_ERROR(s.Read("sumo_collision_check", &sumo_collision_check));
  RDAR_RETURN_IF_ERROR(s.Read("extra_bike_period_s", &extra_bike_period_s));
  RDAR_RETURN_IF_ERROR(s.Read("extra_ped_period_s", &extra_ped_period_s));
  RDAR_RETURN_IF_ERROR(s.Read("extra_car_period_s", &extra_car_period_s));
  RDAR_RETURN_IF_ERROR(s.Read("extra_bus_period_s", &extra_bus_period_s));
  RDAR_RETURN_IF_ERROR(s.Read("extra_car_per_km_h", &extra_car_per_km_h));
  RDAR_RETURN_IF_ERROR(s.Read("extra_bus_per_km_h", &extra_bus_per_km_h));
  RDAR_RETURN_IF_ERROR(s.Read("extra_bike_per_km_h", &extra_bike_per_km_h));
  RDAR_RETURN_IF_ERROR(s.Read("extra_ped_per_km_h", &extra_ped_per_km_h));
  RDAR_RETURN_IF_ERROR(s.Read("add_sidewalks", &add_sidewalks));
  RDAR_RETURN_IF_ERROR(s.Read("extra_demand_duration_s", &extra_demand_duration_s));
  RDAR_RETURN_IF_ERROR(s.Read("extra_demand_dir", &extra_demand_dir));
  return s.Finish();
}
Status SumoOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("sumo.time_to_teleport_s", time_to_teleport_s, -1, 1e6));
  RDAR_RETURN_IF_ERROR(CheckRange("sumo.warmup_checkpoint_s", warmup_checkpoint_s, 0, 86400));
  RDAR_RETURN_IF_ERROR(CheckRange("sumo.warmup_chains", warmup_chains, 1, 1000000));
  if (read_radius_m != 0) RDAR_RETURN_IF_ERROR(CheckRange("sumo.read_radius_m", read_radius_m, 200, 1e6));
  for (auto [k, v] : {std::pair{"sumo.extra_bike_period_s", extra_bike_period_s}, {"sumo.extra_ped_period_s", extra_ped_period_s},
                      {"sumo.extra_car_period_s", extra_car_period_s}, {"sumo.extra_bus_period_s", extra_bus_period_s}})
    if (v != 0) RDAR_RETURN_IF_ERROR(CheckRange(k, v, 0.05, 1e5));
  for (auto [k, v] : {std::pair{"sumo.extra_car_per_km_h", extra_car_per_km_h}, {"sumo.extra_bus_per_km_h", extra_bus_per_km_h},
                      {"sumo.extra_bike_per_km_h", extra_bike_per_km_h}, {"sumo.extra_ped_per_km_h", extra_ped_per_km_h}})
    if (v != 0) RDAR_RETURN_IF_ERROR(CheckRange(k, v, 0.01, 1e5));
  for (auto [kind, period, density] : {std::tuple{"car", extra_car_period_s, extra_car_per_km_h}, {"bus", extra_bus_period_s, extra_bus_per_km_h},
                                       {"bike", extra_bike_period_s, extra_bike_per_km_h}, {"ped", extra_ped_period_s, extra_ped_per_km_h}})
    if (period > 0 && density > 0)
      return Status::InvalidArgument(fmt::format("sumo.extra_{0}_period_s = {1} and sumo.extra_{0}_per_km_h = {2}: give extra {0} demand by "
                                                 "period or by density, not both", kind, period, density));
  return CheckRange("sumo.extra_demand_duration_s", extra_demand_duration_s, 1, 7 * 86400);
}

}  // namespace rdar::sim
