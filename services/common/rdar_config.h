// The `rdar:` section shared by the learner, actors and evaluators of one experiment: the
// relevance model's architecture, the k-sample range and the unroll length. One loader so that
// every process builds the same model (same architecture hash). Plain values; start-up only.
#pragma once

#include <string>

#include "common/core/config.h"
#include "common/core/status.h"
#include "common/rl/model.h"
#include "common/rl/rl_options.h"
#include "common/service/service.h"

namespace rdar::service {

struct RdarSection {
  rl::ModelOptions model;        // sub-section `model`
  rl::SamplingOptions sampling;  // sub-section `sampling`
  int unroll_length = 32;        // steps per Trajectory (T), 1..1000

  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// Reads and validates the `rdar` section of the context's config file.
Status LoadRdarSection(const service::ServiceContext& ctx, RdarSection* out);

}  // namespace rdar::service
