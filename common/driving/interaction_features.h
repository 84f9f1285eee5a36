// What π^D reads beside the scene tensors: the pure-pursuit reference curvature its actions are
// relative to, the route's curvature ahead, and the interaction features computed from the
// VISIBLE agents with the shared driving rules (common/sim/driving_rules.h). Pure functions of a
// scene; safe from any thread.
#pragma once

#include "common/driving/model_options.h"
#include "common/scene/features.h"
#include "common/scene/scene_spec.h"
#include "common/sim/driving_rules.h"

namespace rdar::driving {

// Pure-pursuit curvature (1/m, sim::PurePursuit) from the box centre to the point one lookahead
// ahead of the centre on the scene's route (ego frame; route point 0 is at the front bumper, the
// route is Catmull-Rom densified), clipped to max_abs_curvature; 0 without route.
double ReferenceCurvature(const scene::Scene& scene, const ActionSpaceOptions& a);

// Largest |curvature| (1/m) of the scene's route between s0 and s1 m ahead of the front bumper
// (turning angle between consecutive route segments / their spacing).
double RouteCurvatureAhead(const scene::Scene& scene, double s0, double s1);

// Extra ego features describing the interaction with the VISIBLE agents only (absent slots are
// never read, so masking semantics stay exact), mirroring the expert's leader search:
//  leader = nearest visible agent in the route corridor ahead (arc length > −1 m, |lateral| <
//  1.6 m + half its width): has-leader flag, gap along the route /20 (capped at 80 m), its speed
//  along the route /10, closing speed /10, inverse time-to-collision (1/s, ≤ 2), the IDM
//  acceleration towards it /3 (speed limit as desired speed; free-road value without leader),
//  the deceleration needed to match its speed before the gap closes /5 (≤ 2);
//  crossing = nearest visible agent 0–40 m ahead outside the corridor whose lateral motion
//  brings it into the corridor within 3 s: flag, arc length /20, time to enter /3;
//  stop line = the next line the expert would hold at (red, yellow, or a stop sign the ego has
//  not yet stopped for; from the ego features, not agents): flag, deceleration needed to stop
//  0.5 m before it /5 (≤ 2), the IDM acceleration towards it as a standing obstacle /3;
//  right of way = a visible agent flagged kAgConflict while the next junction's entry is within
//  sim::kYieldRangeM (40 m) ahead: flag, deceleration needed to stop at the entry /5 (≤ 2), IDM towards the entry /3.
constexpr int kEgoInteraction = 16;
struct InteractionFeatures {
  float v[kEgoInteraction] = {};
  // Diagnostics (not model inputs): slots of the leader / crossing agent (-1: none) and the
  // leader's signed lateral offset from the route, m.
  int leader_slot = -1, cross_slot = -1;
  float leader_lat = 0;
};
InteractionFeatures ComputeInteractionFeatures(const scene::Scene& scene, const scene::CorridorRule& corridor = {},
                                               const sim::IdmParams& idm = {});
// The same with the scene's route frame already built (the model packs many features from one).
InteractionFeatures ComputeInteractionFeatures(const scene::Scene& scene, const scene::RouteFrame& route,
                                               const scene::CorridorRule& corridor, const sim::IdmParams& idm);

}  // namespace rdar::driving
