// The ego's own dynamics: a kinematic bicycle model (rear-axle-free "unicycle on an arc" form)
// driven by the driving action (longitudinal acceleration, path curvature). SUMO never overrides
// it: the simulator pushes the resulting pose into SUMO. Also the inverse model, which recovers the
// action that reproduces an observed motion (expert actions of log episodes). Plain values.
#pragma once

#include <algorithm>
#include <string>

#include "common/core/config.h"
#include "common/core/status.h"
#include "common/sim/geometry.h"

namespace rdar::sim {

// The driving action. accel: m/s², longitudinal (negative brakes). curvature: 1/m of the path,
// positive turns left (for a bicycle with wheelbase L and front-wheel angle δ, κ = tan(δ)/L).
struct Action {
  double accel = 0;
  double curvature = 0;
};

// Ego vehicle parameters and the range an action must lie in (outside → InvalidArgument; inside
// it is applied as given, never clipped by SUMO).
struct EgoOptions {
  double length_m = 4.5;          // box length, m
  double width_m = 1.8;           // box width, m
  double max_speed_mps = 30.0;    // speed is clamped to [0, max_speed] (no reverse)
  double accel_min_mps2 = -10.0;  // allowed action range, m/s²
  double accel_max_mps2 = 6.0;
  double max_abs_curvature = 0.5;  // allowed |κ|, 1/m (0.5 = 2 m turning radius)
  double depart_speed_mps = 8.0;   // speed at insertion (policy mode), m/s

  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
  // InvalidArgument naming the field when the action is NaN/inf or outside the range.
  Status CheckAction(const Action& a) const;
};

// Kinematic state of the ego; the pose is the centre of its box.
struct EgoKinematics {
  Pose centre;
  double speed = 0;     // m/s
  double accel = 0;     // m/s², realised longitudinal
  double yaw_rate = 0;  // rad/s, realised
};

// One step of length dt: v' = clamp(v + a dt), distance d = (v + v')/2 dt travelled on an arc of
// curvature κ: yaw' = yaw + κ d, position along the exact arc.
EgoKinematics StepEgo(const EgoKinematics& s, const Action& a, double dt, const EgoOptions& o);

// The action that takes `from` to `to` in dt under StepEgo: accel = Δv/dt (exact), κ = Δyaw/d
// (exact in heading; the position then matches to the extent the motion was an arc). d < 1 mm →
// κ = 0.
Action InverseEgo(const EgoKinematics& from, const EgoKinematics& to, double dt);

// Lateral control law shared by the expert (sim.expert) and π^D's reference curvature
// (model.actions): pure pursuit from the box centre towards the route point one lookahead
// ahead, lookahead = max(lookahead_min_m, lookahead_time_s · v) measured along the route from the
// centre's arc length. The lookahead sets the corner cutting (≈ its square / 2R at the turn
// entry): 6 m cut an R = 8 m quarter turn by 0.36 m and on the eval towns' right turns the ego
// waited inside its lane where bicycles hit it; 3 m cuts 0.09 m (test
// EpisodeCore.ExpertTracksATightTurnWithoutCuttingTheCorner) and stays damped at 14 m/s with
// 0.2 s steps. A law with curvature feedforward (path heading and curvature) tracked even closer,
// but π^D's reference must be computed from the scene's route points 5 m apart, whose derivatives
// are too coarse in tight turns (reference − expert curvature: sd 0.06 1/m, max 0.29 on two eval
// pairs; pure pursuit: sd 0.026 — sim/README.md); a target point is not. Units: m, s.
struct PurePursuit {
  double lookahead_min_m = 3.0;
  double lookahead_time_s = 0.5;
  double Lookahead(double speed) const { return std::max(lookahead_min_m, lookahead_time_s * speed); }
  // Reads the two keys from `s` (a section that may hold other keys); `prefix` names it in errors.
  Status LoadFrom(ConfigSection& s);
  Status Validate(const std::string& prefix) const;
};

// Curvature (1/m, unclipped) of the arc from the box centre (origin, heading +x) through
// `target` (ego frame); 0 for a target at the origin.
double PursuitCurvature(const Vec2& target);

// Front-bumper centre of a box pose (SUMO's vehicle position convention).
inline Vec2 FrontOf(const Pose& centre, double length) {
  return centre.p + Vec2(std::cos(centre.yaw), std::sin(centre.yaw)) * (length / 2);
}
inline Vec2 CentreFromFront(const Vec2& front, double yaw, double length) {
  return front - Vec2(std::cos(yaw), std::sin(yaw)) * (length / 2);
}

}  // namespace rdar::sim
