#include "common/eval/driving_factory.h"

#include <filesystem>

#include <fmt/format.h>

#include "common/driving/policy_file.h"

namespace rdar::eval {

Status DrivingOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("kind", &kind));
  RDAR_RETURN_IF_ERROR(s.Read("flops_per_scene", &flops_per_scene));
  RDAR_RETURN_IF_ERROR(s.Read("model_file", &model_file));
  // A relative model path is relative to the config file that names it.
  if (!model_file.empty() && std::filesystem::path(model_file).is_relative() && s.file().find('/') != std::string::npos) {
    model_file = (std::filesystem::path(s.file()).parent_path() / model_file).lexically_normal().string();
  }
  RDAR_ASSIGN_OR_RETURN(ConfigSection sc, s.Section("scripted"));
  RDAR_RETURN_IF_ERROR(scripted.LoadFrom(sc));
  RDAR_RETURN_IF_ERROR(sc.Finish());
  return Status::Ok();
}

Status DrivingOptions::Validate() const {
  if (kind != "scripted" && kind != "model")
    return Status::InvalidArgument(fmt::format("key 'driving.kind' = '{}': expected scripted | model", kind));
  if (kind == "model" && model_file.empty())
    return Status::InvalidArgument("key 'driving.model_file': required with driving.kind = model (a frozen π^D file, RDARPID1)");
  Status s = scripted.Validate();
  return s.ok() ? s : s.WithContext("driving.scripted");
}

Result<std::shared_ptr<const driving::DrivingPolicy>> MakeDrivingPolicy(const DrivingOptions& o, const scene::SceneSpec& spec,
                                                                        double* flops_per_scene) {
  RDAR_RETURN_IF_ERROR(o.Validate());
  if (o.kind == "model") {
    auto p = driving::LoadDrivingPolicy(o.model_file, spec);
    if (!p.ok()) return p.status().WithContext("driving.model_file");
    if (flops_per_scene) *flops_per_scene = o.flops_per_scene;
    return p.value();
  }
  auto p = std::make_shared<ScriptedDrivingPolicy>(spec, o.scripted);
  if (flops_per_scene) *flops_per_scene = o.flops_per_scene;
  return std::shared_ptr<const driving::DrivingPolicy>(p);
}

}  // namespace rdar::eval
