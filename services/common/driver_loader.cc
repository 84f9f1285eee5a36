#include "services/common/driver_loader.h"

#include "common/core/log.h"
#include "common/eval/driving_factory.h"

namespace rdar::service {

Result<std::shared_ptr<const driving::DrivingPolicy>> LoadDriver(const service::ServiceContext& ctx) {
  if (!ctx.root) return Status::Internal("service context has no config root");
  RDAR_ASSIGN_OR_RETURN(ConfigSection s, ctx.root->Section("driving"));
  eval::DrivingOptions o;
  RDAR_RETURN_IF_ERROR(LoadAndValidate(s, &o));
  double flops = 0;
  auto p = eval::MakeDrivingPolicy(o, ctx.scene, &flops);
  if (p.ok()) {
    if (o.kind == "model") log::Info("driving policy: model '{}'", o.model_file);
    else log::Info("driving policy: scripted stand-in (driving.kind: scripted)");
  }
  return p;
}

}  // namespace rdar::service
