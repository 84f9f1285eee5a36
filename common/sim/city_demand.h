// City traffic for any network: sidewalks and crossings guessed by netconvert where a network has
// none (cached per network file content), and counting the trips of generated demand. Used by
// SumoSimulator's extra demand (SumoOptions::extra_*, the kinds in kExtraUserKinds); plain
// functions over files, safe to call from several processes sharing the cache folder (temporary
// name + rename).
#pragma once

#include <string>
#include <vector>

#include "common/core/status.h"

namespace rdar::sim {

// Whether a net.xml text has crossings, walking areas or non-internal lanes whose allow list
// names pedestrians (sidewalks, shared paths).
bool NetHasPedestrianWays(const std::string& net_xml);
// The same for a net file (plain or .gz).
bool NetFileHasPedestrianWays(const std::string& net_file);

// `net` with sidewalks (netconvert --sidewalks.guess, --crossings.guess, --walkingareas) written
// once into `cache_dir` as <stem>_sw_<hash>.net.xml, keyed by the net's content (FileContentHash);
// a net that already has pedestrian ways is returned unchanged. FailedPrecondition-like
// InvalidArgument, naming the net and why, when netconvert fails (e.g. a broken net file) or adds
// no sidewalk.
Result<std::string> NetWithSidewalks(const std::string& net, const std::string& cache_dir);

// Trips (vehicles, or persons for "ped") whose id starts with `prefix` in a route file.
int CountTrips(const std::string& route_file, const std::string& prefix);

}  // namespace rdar::sim
