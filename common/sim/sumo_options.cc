#include "common/sim/sumo_options.h"

#include <filesystem>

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
  RDAR_RETURN_IF_ERROR(s.Read("xml_validation", &xml_validation));
  for (const ExtraUserKind& k : kExtraUserKinds) {
    RDAR_RETURN_IF_ERROR(s.Read(fmt::format("extra_{}_period_s", k.name), &(this->*k.period_s)));
    RDAR_RETURN_IF_ERROR(s.Read(fmt::format("extra_{}_per_km_h", k.name), &(this->*k.per_km_h)));
  }
  RDAR_RETURN_IF_ERROR(s.Read("add_sidewalks", &add_sidewalks));
  RDAR_RETURN_IF_ERROR(s.Read("extra_demand_duration_s", &extra_demand_duration_s));
  RDAR_RETURN_IF_ERROR(s.Read("extra_demand_dir", &extra_demand_dir));
  return s.Finish();
}
bool SumoOptions::HasExtraUsers() const {
  for (const ExtraUserKind& k : kExtraUserKinds)
    if (this->*k.period_s > 0 || this->*k.per_km_h > 0) return true;
  return false;
}

Status SumoOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("sumo.time_to_teleport_s", time_to_teleport_s, -1, 1e6));
  RDAR_RETURN_IF_ERROR(CheckRange("sumo.warmup_checkpoint_s", warmup_checkpoint_s, 0, 86400));
  RDAR_RETURN_IF_ERROR(CheckRange("sumo.warmup_chains", warmup_chains, 1, 1000000));
  if (read_radius_m != 0) RDAR_RETURN_IF_ERROR(CheckRange("sumo.read_radius_m", read_radius_m, 200, 1e6));
  if (xml_validation != "never" && xml_validation != "local" && xml_validation != "auto")
    return Status::InvalidArgument(fmt::format("sumo.xml_validation = '{}': expected never, local or auto", xml_validation));
  for (const ExtraUserKind& k : kExtraUserKinds) {
    const double period = this->*k.period_s, density = this->*k.per_km_h;
    if (period != 0) RDAR_RETURN_IF_ERROR(CheckRange(fmt::format("sumo.extra_{}_period_s", k.name), period, 0.05, 1e5));
    if (density != 0) RDAR_RETURN_IF_ERROR(CheckRange(fmt::format("sumo.extra_{}_per_km_h", k.name), density, 0.01, 1e5));
    if (period > 0 && density > 0)
      return Status::InvalidArgument(fmt::format("sumo.extra_{0}_period_s = {1} and sumo.extra_{0}_per_km_h = {2}: give extra {0} demand by "
                                                 "period or by density, not both", k.name, period, density));
  }
  return CheckRange("sumo.extra_demand_duration_s", extra_demand_duration_s, 1, 7 * 86400);
}

}  // namespace rdar::sim
