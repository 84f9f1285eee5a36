// City traffic for any network: sidewalks and crossings guessed by netconvert where a network has
// none (cached per network file and mtime), and the randomTrips.py settings of each kind of extra
// road user (cars, buses, cyclists, pedestrians). Used by SumoSimulator's extra demand
// (SumoOptions::extra_*); plain functions over files, safe to call from several processes sharing
// the cache folder (temporary name + rename).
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
// once into `cache_dir` as <stem>_sw_<hash>.net.xml, keyed by the net's absolute path and mtime;
// a net that already has pedestrian ways is returned unchanged. FailedPrecondition-like
// InvalidArgument, naming the net and why, when netconvert fails (e.g. a broken net file) or adds
// no sidewalk.
Result<std::string> NetWithSidewalks(const std::string& net, const std::string& cache_dir);

// One kind of extra road user: randomTrips.py options and the id prefix of its trips.
struct ExtraKind {
  const char* name;       // "car", "bus", "bike", "ped": file suffix and id prefix rdar_x<name>
  double period_s;        // s between departures over the whole network (0: see per_km_h)
  double per_km_h;        // or departures / h / km of lane the kind may use (0 with period 0: none)
  const char* trip_args;  // randomTrips.py options of the kind
  int seed_offset;        // randomTrips --seed = (episode seed · 31 + offset) mod 2^31−1
};

// Trips (vehicles, or persons for "ped") whose id starts with `prefix` in a route file.
int CountTrips(const std::string& route_file, const std::string& prefix);

}  // namespace rdar::sim
