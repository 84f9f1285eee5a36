#include "services/common/rdar_config.h"

namespace rdar::service {

Status RdarSection::LoadFrom(ConfigSection& s) {
  RDAR_ASSIGN_OR_RETURN(ConfigSection m, s.Section("model"));
  RDAR_RETURN_IF_ERROR(LoadAndValidate(m, &model));
  RDAR_ASSIGN_OR_RETURN(ConfigSection k, s.Section("sampling"));
  RDAR_RETURN_IF_ERROR(LoadAndValidate(k, &sampling));
  RDAR_RETURN_IF_ERROR(s.Read("unroll_length", &unroll_length));
  return Status::Ok();
}

Status RdarSection::Validate() const { return CheckRange("rdar.unroll_length", unroll_length, 1, 1000); }

Status LoadRdarSection(const service::ServiceContext& ctx, RdarSection* out) {
  if (!ctx.root) return Status::Internal("service context has no config root");
  RDAR_ASSIGN_OR_RETURN(ConfigSection s, ctx.root->Section("rdar"));
  return LoadAndValidate(s, out);
}

}  // namespace rdar::service
