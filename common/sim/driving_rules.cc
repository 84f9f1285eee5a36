#include "common/sim/driving_rules.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>


namespace rdar::sim {

Status IdmParams::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("time_headway_s", &time_headway_s));
  RDAR_RETURN_IF_ERROR(s.Read("min_gap_m", &min_gap_m));
  RDAR_RETURN_IF_ERROR(s.Read("max_accel_mps2", &max_accel_mps2));
  RDAR_RETURN_IF_ERROR(s.Read("comfort_decel_mps2", &comfort_decel_mps2));
  return Status::Ok();
}

Status IdmParams::Validate(const std::string& prefix) const {
  RDAR_RETURN_IF_ERROR(CheckRange(prefix + "time_headway_s", time_headway_s, 0.1, 10));
  RDAR_RETURN_IF_ERROR(CheckRange(prefix + "min_gap_m", min_gap_m, 0, 20));
  RDAR_RETURN_IF_ERROR(CheckRange(prefix + "max_accel_mps2", max_accel_mps2, 0.1, 10));
  RDAR_RETURN_IF_ERROR(CheckRange(prefix + "comfort_decel_mps2", comfort_decel_mps2, 0.1, 10));
  return Status::Ok();
}

void IdmParams::EmitYaml(YAML::Emitter* e) const {
  *e << YAML::Key << "time_headway_s" << YAML::Value << time_headway_s;
  *e << YAML::Key << "min_gap_m" << YAML::Value << min_gap_m;
  *e << YAML::Key << "max_accel_mps2" << YAML::Value << max_accel_mps2;
  *e << YAML::Key << "comfort_decel_mps2" << YAML::Value << comfort_decel_mps2;
}

std::string IdmParams::ToString() const {
  return fmt::format("time_headway_s {}, min_gap_m {}, max_accel_mps2 {}, comfort_decel_mps2 {}", time_headway_s, min_gap_m,
                     max_accel_mps2, comfort_decel_mps2);
}

double IdmFreeAccel(const IdmParams& p, double v, double v0) { return p.max_accel_mps2 * (1.0 - std::pow(v / v0, 4)); }

double IdmAccel(const IdmParams& p, double v, double v0, double gap, double v_lead, double s0) {
  const double s_star =
      s0 + std::max(0.0, v * p.time_headway_s + v * (v - v_lead) / (2 * std::sqrt(p.max_accel_mps2 * p.comfort_decel_mps2)));
  return IdmFreeAccel(p, v, v0) - p.max_accel_mps2 * std::pow(s_star / std::max(gap, 0.1), 2);
}

bool WaitsStanding(double v, double gap, double v_lead, double s0) {
  return v < kHoldBelowMps && v_lead < kStandingLeadMps && gap < s0 + kMoveUpGapM;
}

bool HoldsAtYellow(const IdmParams& p, double v, double dist) { return v * v / (2 * std::max(dist, 0.1)) < p.comfort_decel_mps2; }

}  // namespace rdar::sim
