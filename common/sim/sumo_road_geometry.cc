#include "common/sim/sumo_road_geometry.h"

#include <algorithm>
#include <cmath>

#include <libsumo/libsumo.h>

namespace rdar::sim {

namespace {

std::vector<Vec2> ToPoints(const libsumo::TraCIPositionVector& v) {
  std::vector<Vec2> out;
  out.reserve(v.value.size());
  for (const auto& p : v.value) out.emplace_back(p.x, p.y);
  return out;
}

double PolygonArea(const std::vector<Vec2>& p) {
  double a = 0;
  for (size_t i = 0; i < p.size(); ++i) a += p[i].cross(p[(i + 1) % p.size()]);
  return std::abs(a) / 2;
}

}  // namespace

bool LaneAllowsPassenger(const std::vector<std::string>& allowed, const std::vector<std::string>& disallowed) {
  if (!allowed.empty()) return std::find(allowed.begin(), allowed.end(), "passenger") != allowed.end();
  return std::find(disallowed.begin(), disallowed.end(), "passenger") == disallowed.end();
}

RoadGeometryStats AddSumoJunctionGeometry(const std::vector<std::string>& lanes, StaticMap* map) {
  RoadGeometryStats st;
  std::vector<std::string> junctions = libsumo::Junction::getIDList();
  std::sort(junctions.begin(), junctions.end());
  for (const auto& j : junctions) {
    if (j[0] == ':') continue;
    const std::vector<Vec2> shape = ToPoints(libsumo::Junction::getShape(j));
    if (shape.size() < 3 || PolygonArea(shape) < 0.01) {
      ++st.degenerate_junctions;
      continue;
    }
    map->AddJunction(shape);
    ++st.junctions;
  }
  for (const std::string& id : lanes) {
    if (id.empty() || id[0] != ':') continue;
    if (!LaneAllowsPassenger(libsumo::Lane::getAllowed(id), libsumo::Lane::getDisallowed(id))) continue;
    const std::vector<Vec2> shape = ToPoints(libsumo::Lane::getShape(id));
    if (shape.size() < 2) continue;
    map->AddDrivableLane(shape, libsumo::Lane::getWidth(id));
    ++st.internal_lanes;
  }
  return st;
}

}  // namespace rdar::sim
