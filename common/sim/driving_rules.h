// The driving rules shared by everything that drives or describes driving: the expert controller
// (training labels, sim/episode_core), the scripted stand-in driver (eval/scripted_policy) and the
// interaction features of the learned driving policy (driving/policy_model). Each of them reads
// the same IDM law and parameters from here, so a changed `sim.expert.time_headway_s` changes the
// labels and the features together (the learned policy records the parameters in its model file).
// The path corridor rule is scene::CorridorRule (common/scene/features.h): the scene library below
// this one needs it for its route features.
// Plain values and pure functions: safe from any thread.
#pragma once

#include <string>

#include <yaml-cpp/yaml.h>

#include "common/core/config.h"
#include "common/core/status.h"

namespace rdar::sim {

// Intelligent Driver Model parameters (Treiber et al.): desired time headway, standstill gap,
// maximum acceleration and comfortable deceleration. The keys have these names in every section
// that holds them (sim.expert, driving.scripted, a π^D model's `idm` map).
struct IdmParams {
  double time_headway_s = 1.2;
  double min_gap_m = 2.5;
  double max_accel_mps2 = 2.0;
  double comfort_decel_mps2 = 3.0;
  // Reads the four keys from `s` (a section that may hold other keys).
  Status LoadFrom(ConfigSection& s);
  // `prefix` (e.g. "sim.expert.") names the section in the error message.
  Status Validate(const std::string& prefix) const;
  // Writes the four keys and values into the map `e` is in (model files record them).
  void EmitYaml(YAML::Emitter* e) const;
  // "time_headway_s 1.2, min_gap_m 2.5, max_accel_mps2 2, comfort_decel_mps2 3" (for messages).
  std::string ToString() const;
  bool operator==(const IdmParams& o) const {
    return time_headway_s == o.time_headway_s && min_gap_m == o.min_gap_m && max_accel_mps2 == o.max_accel_mps2 &&
           comfort_decel_mps2 == o.comfort_decel_mps2;
  }
};

// Standstill gap (m) kept to a stop line or a junction entry the driver holds at (a standing
// virtual obstacle), instead of IdmParams::min_gap_m behind a vehicle.
inline constexpr double kHoldGapM = 0.5;

// Below kHoldBelowMps a driver that brakes at all stops in one step, braking at
// max(kHoldBrakeMps2, v/dt) (m/s²). The speed stops at 0 (StepEgo), so the applied deceleration
// is −v/dt either way, but the expert's label of a hold is then a clear "brake" (a bin of π^D's
// action grid) instead of a value next to 0, between "keep speed" and "creep", which π^D's
// decoding turned into +0.06 m/s²: it crept past red lights at 0.1 m/s (DRT osm, 2 of 19).
inline constexpr double kHoldBelowMps = 0.5;
inline constexpr double kHoldBrakeMps2 = 1.2;

// A driver standing (below kHoldBelowMps) behind a standing obstacle — a red light's stop line, a
// junction entry it yields at, a stopped car or pedestrian — waits there unless the gap exceeds its
// standstill gap s0 by more than kMoveUpGapM (m): it does not inch up to the line. IDM alone
// labels +1.5 m/s² for a car standing 1 m before a red light's line (where SUMO's own driver
// stops); π^D learned that creep, overshot the 0.5 m hold point at walking pace and crossed the
// line on red (DRT osm net, seed 1002). Moving up a longer way, or behind a leader that drives
// off, is unaffected.
inline constexpr double kMoveUpGapM = 2.0;
inline constexpr double kStandingLeadMps = 0.1;

// IDM acceleration (m/s², unclamped) at speed `v` (m/s, ≥ 0) towards the desired speed `v0`
// (m/s, > 0) on a free road.
double IdmFreeAccel(const IdmParams& p, double v, double v0);

// IDM acceleration (m/s², unclamped) behind an obstacle `gap` m ahead (bumper to bumper; taken as
// at least 0.1 m) moving at `v_lead` m/s along the route, keeping the standstill gap `s0` m.
double IdmAccel(const IdmParams& p, double v, double v0, double gap, double v_lead, double s0);

// Whether a driver at `v` m/s holds at a yellow light `dist` m ahead: when the deceleration to
// stop there is below the comfortable one (otherwise it drives on through).
bool HoldsAtYellow(const IdmParams& p, double v, double dist);

// Whether a driver at `v` m/s waits behind an obstacle `gap` m ahead (bumper to bumper or to the
// line) moving at `v_lead` m/s, whose standstill gap is `s0` m (the kMoveUpGapM rule above): then
// its acceleration is at most 0, a hold.
bool WaitsStanding(double v, double gap, double v_lead, double s0);

}  // namespace rdar::sim
