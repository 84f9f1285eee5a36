// The frozen driving policy π^D of an experiment, from the shared `driving:` section (same for
// actors and evaluators): `kind: scripted` (the rule-based stand-in) or a trained model file.
// Start-up only.
#pragma once

#include <memory>

#include "common/driving/driving_policy.h"
#include "common/service/service.h"

namespace rdar::service {

Result<std::shared_ptr<const driving::DrivingPolicy>> LoadDriver(const service::ServiceContext& ctx);

}  // namespace rdar::service
