#include "common/driving/model_options.h"

#include <cmath>

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

namespace rdar::driving {

namespace {
Status CheckIncreasing(const std::string& key, const std::vector<double>& v, size_t min_size) {
  if (v.size() < min_size) return Status::InvalidArgument(fmt::format("key '{}': needs at least {} values", key, min_size));
  for (size_t i = 0; i < v.size(); ++i) {
    if (!std::isfinite(v[i])) return Status::InvalidArgument(fmt::format("key '{}'[{}]: not finite", key, i));
    if (i > 0 && !(v[i] > v[i - 1])) return Status::InvalidArgument(fmt::format("key '{}'[{}] = {}: values must increase", key, i, v[i]));
  }
  return Status::Ok();
}
}  // namespace

Status ActionSpaceOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("accel_bins", &accel_bins));
  RDAR_RETURN_IF_ERROR(s.Read("curvature_offsets", &curvature_offsets));
  RDAR_RETURN_IF_ERROR(pursuit.LoadFrom(s));
  RDAR_RETURN_IF_ERROR(s.Read("max_abs_curvature", &max_abs_curvature));
  return Status::Ok();
}

Status ActionSpaceOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckIncreasing("accel_bins", accel_bins, 2));
  RDAR_RETURN_IF_ERROR(CheckIncreasing("curvature_offsets", curvature_offsets, 1));
  if (accel_bins.front() < -10.0 || accel_bins.back() > 6.0)
    return Status::OutOfRange("key 'accel_bins': values must lie in the ego's range -10..6 m/s²");
  RDAR_RETURN_IF_ERROR(pursuit.Validate(""));
  RDAR_RETURN_IF_ERROR(CheckRange("max_abs_curvature", max_abs_curvature, 0.01, 0.5));
  return Status::Ok();
}

Status DrivingModelOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("d_model", &d_model));
  RDAR_RETURN_IF_ERROR(s.Read("heads", &heads));
  RDAR_RETURN_IF_ERROR(s.Read("mlp_hidden", &mlp_hidden));
  RDAR_RETURN_IF_ERROR(s.Read("self_blocks", &self_blocks));
  RDAR_RETURN_IF_ERROR(s.Read("head_hidden", &head_hidden));
  RDAR_RETURN_IF_ERROR(s.Read("init_seed", &init_seed));
  RDAR_RETURN_IF_ERROR(s.Read("choice", &choice));
  RDAR_RETURN_IF_ERROR(s.Read("decode", &decode));
  RDAR_RETURN_IF_ERROR(s.Read("corridor_vehicle_m", &corridor.vehicle_m));
  RDAR_RETURN_IF_ERROR(s.Read("corridor_pedestrian_m", &corridor.pedestrian_m));
  RDAR_ASSIGN_OR_RETURN(ConfigSection i, s.Section("idm"));  // absent in files written before it was recorded: the defaults
  RDAR_RETURN_IF_ERROR(idm.LoadFrom(i));
  RDAR_RETURN_IF_ERROR(i.Finish());
  RDAR_ASSIGN_OR_RETURN(ConfigSection a, s.Section("actions"));
  RDAR_RETURN_IF_ERROR(actions.LoadFrom(a));
  RDAR_RETURN_IF_ERROR(a.Finish());
  return Status::Ok();
}

Status DrivingModelOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("d_model", d_model, 4, 1024));
  RDAR_RETURN_IF_ERROR(CheckRange("heads", heads, 1, 64));
  if (d_model % heads != 0)
    return Status::InvalidArgument(fmt::format("key 'heads' = {}: must divide d_model = {}", heads, d_model));
  RDAR_RETURN_IF_ERROR(CheckRange("mlp_hidden", mlp_hidden, 1, 8192));
  RDAR_RETURN_IF_ERROR(CheckRange("self_blocks", self_blocks, 0, 8));
  RDAR_RETURN_IF_ERROR(CheckRange("head_hidden", head_hidden, 1, 8192));
  if (choice != "mode" && choice != "sample")
    return Status::InvalidArgument(fmt::format("key 'choice' = '{}': expected mode | sample", choice));
  if (decode != "bin" && decode != "local_mean")
    return Status::InvalidArgument(fmt::format("key 'decode' = '{}': expected bin | local_mean", decode));
  RDAR_RETURN_IF_ERROR(actions.Validate().WithContext("actions"));
  RDAR_RETURN_IF_ERROR(CheckRange("corridor_vehicle_m", corridor.vehicle_m, 0.2, 5));
  RDAR_RETURN_IF_ERROR(CheckRange("corridor_pedestrian_m", corridor.pedestrian_m, 0.2, 5));
  RDAR_RETURN_IF_ERROR(idm.Validate("idm."));
  return Status::Ok();
}

std::string DrivingModelOptions::ToYaml() const {
  YAML::Emitter e;
  e << YAML::BeginMap;
  e << YAML::Key << "d_model" << YAML::Value << d_model;
  e << YAML::Key << "heads" << YAML::Value << heads;
  e << YAML::Key << "mlp_hidden" << YAML::Value << mlp_hidden;
  e << YAML::Key << "self_blocks" << YAML::Value << self_blocks;
  e << YAML::Key << "head_hidden" << YAML::Value << head_hidden;
  e << YAML::Key << "init_seed" << YAML::Value << static_cast<long long>(init_seed);
  e << YAML::Key << "choice" << YAML::Value << choice;
  e << YAML::Key << "decode" << YAML::Value << decode;
  e << YAML::Key << "corridor_vehicle_m" << YAML::Value << corridor.vehicle_m;
  e << YAML::Key << "corridor_pedestrian_m" << YAML::Value << corridor.pedestrian_m;
  e << YAML::Key << "idm" << YAML::Value << YAML::BeginMap;
  idm.EmitYaml(&e);
  e << YAML::EndMap;
  e << YAML::Key << "actions" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "accel_bins" << YAML::Value << YAML::Flow << actions.accel_bins;
  e << YAML::Key << "curvature_offsets" << YAML::Value << YAML::Flow << actions.curvature_offsets;
  e << YAML::Key << "lookahead_min_m" << YAML::Value << actions.pursuit.lookahead_min_m;
  e << YAML::Key << "lookahead_time_s" << YAML::Value << actions.pursuit.lookahead_time_s;
  e << YAML::Key << "max_abs_curvature" << YAML::Value << actions.max_abs_curvature;
  e << YAML::EndMap << YAML::EndMap;
  return e.c_str();
}

}  // namespace rdar::driving
