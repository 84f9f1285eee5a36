// The drivable area of a loaded SUMO network as the off-road test sees it (besides the car lanes
// that StaticMap::AddLane adds with their road tokens): junction shapes and the junction-internal
// lanes passenger cars may use. Internal lanes matter on real (OSM) networks, where a junction's
// shape can be degenerate or simplified — a dead end's turnaround, a geometry node where lanes
// merge — and SUMO's own driver then runs on an internal lane outside every junction polygon.
// Reads libsumo (the network must be loaded); called once per network from one thread.
#pragma once

#include <string>
#include <vector>

#include "common/sim/episode_core.h"

namespace rdar::sim {

struct RoadGeometryStats {
  int junctions = 0;             // junction polygons added
  int degenerate_junctions = 0;  // shapes with < 3 distinct points or ~zero area (skipped)
  int internal_lanes = 0;        // internal car lanes added to the drivable area
};

// Whether a lane with these permissions admits passenger cars (an empty allow list means "all but
// the disallowed").
bool LaneAllowsPassenger(const std::vector<std::string>& allowed, const std::vector<std::string>& disallowed);

// Adds every junction shape and every internal lane allowing passenger cars (`lanes`: all lane
// ids of the net, in a fixed order) to the map's drivable area.
RoadGeometryStats AddSumoJunctionGeometry(const std::vector<std::string>& lanes, StaticMap* map);

}  // namespace rdar::sim
