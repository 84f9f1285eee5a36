#include "services/common/driver_loader.h"

#include <filesystem>

#include <fmt/format.h>

#include "common/eval/scripted_policy.h"

namespace rdar::services {

namespace {
// The `driving:` section (same keys as the rdar_eval command's).
struct DriverSection {
  std::string kind = "scripted";          // "scripted" | "neural"
  std::string model;                      // neural: frozen π^D model file (relative: to the config)
  eval::ScriptedPolicyOptions scripted;   // sub-section `scripted`
  double flops_per_scene = -1;            // π^D cost per scene (reports only)

  Status LoadFrom(ConfigSection& s) {
    RDAR_RETURN_IF_ERROR(s.Read("kind", &kind));
    RDAR_RETURN_IF_ERROR(s.Read("model", &model));
    RDAR_RETURN_IF_ERROR(s.Read("flops_per_scene", &flops_per_scene));
    RDAR_ASSIGN_OR_RETURN(ConfigSection sc, s.Section("scripted"));
    RDAR_RETURN_IF_ERROR(LoadAndValidate(sc, &scripted));
    if (!model.empty() && std::filesystem::path(model).is_relative()) {
      model = (std::filesystem::path(s.file()).parent_path() / model).lexically_normal().string();
    }
    return Status::Ok();
  }
  Status Validate() const {
    if (kind != "scripted" && kind != "neural") {
      return Status::InvalidArgument(fmt::format("key 'driving.kind' = '{}': expected 'scripted' or 'neural'", kind));
    }
    if (kind == "neural" && model.empty()) {
      return Status::InvalidArgument("key 'driving.model': a neural driving policy needs its model file");
    }
    return Status::Ok();
  }
};
}  // namespace

Result<std::shared_ptr<const driving::DrivingPolicy>> LoadDriver(const service::ServiceContext& ctx) {
  if (!ctx.root) return Status::Internal("service context has no config root");
  RDAR_ASSIGN_OR_RETURN(ConfigSection s, ctx.root->Section("driving"));
  DriverSection o;
  RDAR_RETURN_IF_ERROR(LoadAndValidate(s, &o));
  if (o.kind == "scripted") {
    return std::shared_ptr<const driving::DrivingPolicy>(std::make_shared<eval::ScriptedDrivingPolicy>(ctx.scene, o.scripted));
  }
  return Status::Unavailable("driving.kind 'neural' is not available in this build yet");
}

}  // namespace rdar::services
