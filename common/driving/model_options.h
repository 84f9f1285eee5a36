// Options of the learned driving policy π^D: its discrete action set (acceleration bins ×
// curvature offsets around a pure-pursuit reference) and the network's architecture and
// behaviour, with the driving rules its interaction features follow. Plain values: LoadFrom /
// Validate / ToYaml (the text stored in the model file); safe to share once built.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"
#include "common/scene/features.h"
#include "common/sim/driving_rules.h"
#include "common/sim/ego_model.h"

namespace rdar::driving {

// The discrete action set and the label encoding. Units: m/s², 1/m.
struct ActionSpaceOptions {
  std::vector<double> accel_bins = {-7.0, -4.5, -3.0, -2.0, -1.2, -0.6, 0.0, 0.4, 0.8, 1.3, 1.9, 2.6};  // m/s², increasing
  std::vector<double> curvature_offsets = {-0.1, -0.04, -0.015, 0.0, 0.015, 0.04, 0.1};  // 1/m added to κ_ref, increasing
  // The reference curvature's lateral law (common/sim/ego_model.h): the same as the expert's, so
  // "follow the lane" is the zero offset. Keys lookahead_min_m, lookahead_time_s in this section.
  sim::PurePursuit pursuit;
  double max_abs_curvature = 0.45;   // |κ| of an action is clipped to this (1/m; ego limit is 0.5)
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// Architecture and behaviour options of the network.
struct DrivingModelOptions {
  int d_model = 48;        // token width
  int heads = 4;           // attention heads; must divide d_model
  int mlp_hidden = 96;     // hidden width of the transformer MLPs
  int self_blocks = 1;     // self-attention blocks over [ego | agents | road | route]
  int head_hidden = 96;    // hidden width of the action head
  uint64_t init_seed = 1;  // parameter initialisation seed
  std::string choice = "mode";  // "mode" | "sample": how a driver turns the distribution into an action
  // How the chosen bin becomes an action: "bin" = its accel and curvature offset; "local_mean" =
  // the probability-weighted mean of the accel bins and of the curvature offsets in the 3×3
  // neighbourhood of the chosen bin. Labels are two-hot encoded between neighbouring bins, so a
  // sharp distribution recovers the continuous label instead of snapping to a bin (the curvature
  // offsets are 0.015–0.06 1/m apart: one bin of steering error held through a turn drifts the
  // ego ~0.5 m towards the inside). The distribution itself is the same either way.
  std::string decode = "local_mean";
  // The driving rules of the interaction features, stored in the model file with every other
  // option: which agents are on the ego's path (m) and the IDM law (map `idm`). rdar_drive_train
  // copies both from sim.expert, so the features follow the rule the expert's labels follow.
  scene::CorridorRule corridor;
  sim::IdmParams idm;
  ActionSpaceOptions actions;
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
  // YAML text of every field (stored in the model file; LoadFrom of it gives the same options).
  std::string ToYaml() const;
};

}  // namespace rdar::driving
