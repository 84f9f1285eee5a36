// When SUMO 1.15's record of the lanes a moveToXY-driven ego's back occupies turns unsafe.
// SUMO keeps, per vehicle, its "further lanes" (the lanes behind its front lane that its body still
// reaches into, nearest first), and each such lane lists the vehicle as a partial occupant.
// MSVehicle::getBackPositionOnLane(lane) walks that list, subtracting lane lengths from the part of
// the body behind the front lane's start; when the lane asked for is not reached before that part
// is used up (and is not the last entry, which it answers from a stored back position) it hits
// `assert(false)` (MSVehicle.cpp:4713), and Debian's build aborts the process.
// The list goes stale for our ego: moveToXY moves a vehicle in two parts, the regular move of the
// step by the route distance to the target (MSVehicle::Influencer::implicitDeltaPosRemote, which
// updates the further lanes) and, at the end of the step, a jump to the target (postProcessRemoteControl).
// When the target is on the lane the vehicle is on, the jump only sets the position. On a
// junction-internal lane the route distance to a target on the same internal lane is "not on the
// route" (MSRoute::getDistanceBetween), the regular move is 0 and the jump advances the vehicle
// without touching its further lanes: they stay as they were when it entered that lane. Once its
// back has passed two lane starts since then (the internal lane's own and the one of the lane
// before it, which must be shorter than the car: OSM junction clusters, 1.4 m in Bologna's joined
// net), SUMO still lists a lane the back has left, not as the last one, and the next vehicle or
// pedestrian that looks for a leader through that lane aborts SUMO.
// BackLaneStartsPassed counts those starts, from lengths only (no SUMO), for SumoSimulator::Step.
#pragma once

#include <vector>

namespace rdar::sim {

// behind_m: lengths of the lanes behind the front lane, nearest first, as SUMO recorded them (the
// ones the back reached when it did). back_then_m / back_now_m: how far the back reached behind the
// front lane's start then and now (vehicle length − position on the front lane; ≤ 0: the back is
// on the front lane). Returns the number of lane starts in [back_now_m, back_then_m): the front
// lane's own start (0) and the starts of the recorded lanes but the last one (cumulative lengths).
// ≥ 2 means SUMO still lists a lane the back has left that is not its last recorded lane: unsafe.
int BackLaneStartsPassed(const std::vector<double>& behind_m, double back_then_m, double back_now_m);

}  // namespace rdar::sim
