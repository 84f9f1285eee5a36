#include "common/sim/ego_model.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

namespace rdar::sim {

Status EgoOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("length_m", &length_m));
  RDAR_RETURN_IF_ERROR(s.Read("width_m", &width_m));
  RDAR_RETURN_IF_ERROR(s.Read("max_speed_mps", &max_speed_mps));
  RDAR_RETURN_IF_ERROR(s.Read("accel_min_mps2", &accel_min_mps2));
  RDAR_RETURN_IF_ERROR(s.Read("accel_max_mps2", &accel_max_mps2));
  RDAR_RETURN_IF_ERROR(s.Read("max_abs_curvature", &max_abs_curvature));
  RDAR_RETURN_IF_ERROR(s.Read("depart_speed_mps", &depart_speed_mps));
  return Status::Ok();
}

Status EgoOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("sim.ego.length_m", length_m, 1, 20));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.ego.width_m", width_m, 0.5, 4));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.ego.max_speed_mps", max_speed_mps, 1, 80));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.ego.accel_min_mps2", accel_min_mps2, -30, -0.1));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.ego.accel_max_mps2", accel_max_mps2, 0.1, 30));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.ego.max_abs_curvature", max_abs_curvature, 0.01, 2));
  RDAR_RETURN_IF_ERROR(CheckRange("sim.ego.depart_speed_mps", depart_speed_mps, 0, max_speed_mps));
  return Status::Ok();
}

Status EgoOptions::CheckAction(const Action& a) const {
  if (!std::isfinite(a.accel)) return Status::InvalidArgument(fmt::format("action accel is not finite ({})", a.accel));
  if (!std::isfinite(a.curvature)) return Status::InvalidArgument(fmt::format("action curvature is not finite ({})", a.curvature));
  if (a.accel < accel_min_mps2 || a.accel > accel_max_mps2)
    return Status::InvalidArgument(fmt::format("action accel = {} m/s² outside [{}, {}]", a.accel, accel_min_mps2, accel_max_mps2));
  if (std::abs(a.curvature) > max_abs_curvature)
    return Status::InvalidArgument(fmt::format("action curvature = {} 1/m outside [-{}, {}]", a.curvature, max_abs_curvature, max_abs_curvature));
  return Status::Ok();
}

EgoKinematics StepEgo(const EgoKinematics& s, const Action& a, double dt, const EgoOptions& o) {
  EgoKinematics n;
  double v1 = std::clamp(s.speed + a.accel * dt, 0.0, o.max_speed_mps);
  if (v1 < 1e-9) v1 = 0.0;  // rounding residue of an exact stop (accel = -v/dt)
  const double d = 0.5 * (s.speed + v1) * dt;
  const double dyaw = a.curvature * d;
  Vec2 delta;
  if (std::abs(dyaw) < 1e-9) {
    delta = Vec2(std::cos(s.centre.yaw), std::sin(s.centre.yaw)) * d;
  } else {
    const double r = 1.0 / a.curvature;
    delta = Vec2(r * (std::sin(s.centre.yaw + dyaw) - std::sin(s.centre.yaw)),
                 -r * (std::cos(s.centre.yaw + dyaw) - std::cos(s.centre.yaw)));
  }
  n.centre.p = s.centre.p + delta;
  n.centre.yaw = WrapAngle(s.centre.yaw + dyaw);
  n.speed = v1;
  n.accel = (v1 - s.speed) / dt;
  n.yaw_rate = dyaw / dt;
  return n;
}

Action InverseEgo(const EgoKinematics& from, const EgoKinematics& to, double dt) {
  Action a;
  a.accel = (to.speed - from.speed) / dt;
  const double d = 0.5 * (from.speed + to.speed) * dt;
  a.curvature = d > 1e-3 ? WrapAngle(to.centre.yaw - from.centre.yaw) / d : 0.0;
  return a;
}

Status PurePursuit::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("lookahead_min_m", &lookahead_min_m));
  RDAR_RETURN_IF_ERROR(s.Read("lookahead_time_s", &lookahead_time_s));
  return Status::Ok();
}

Status PurePursuit::Validate(const std::string& prefix) const {
  RDAR_RETURN_IF_ERROR(CheckRange(prefix + "lookahead_min_m", lookahead_min_m, 0.5, 50));
  RDAR_RETURN_IF_ERROR(CheckRange(prefix + "lookahead_time_s", lookahead_time_s, 0, 10));
  return Status::Ok();
}

double PursuitCurvature(const Vec2& target) {
  const double d2 = target.dot(target);
  return d2 > 1e-9 ? 2.0 * target.y / d2 : 0.0;
}

}  // namespace rdar::sim
