// The one feature table of the scene: every ego and agent feature of the Scene tensors, and the
// route-relative agent features that models compute from a scene, each with its name, unit, the
// scale a network input multiplies it by and the clamp applied first. The driving policy π^D, every
// RDAR scorer and the rule-based path scorer read their inputs through it, so a feature is added
// or rescaled in one place; SceneSpec::Hash() covers the table, so a model trained on other
// features is refused at load time.
// Also the route geometry those features need (the scene's route ahead as a densified polyline and
// projections onto it) and the corridor rule (which agents are on the ego's path).
// Everything here is a pure function or immutable after construction: thread-safe.
#pragma once

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "common/scene/scene_spec.h"

namespace rdar::scene {

struct FeatureInfo {
  const char* name;
  const char* unit;
  double scale;                                           // network input = clamp(value) × scale
  double lo = -std::numeric_limits<double>::infinity();  // clamp bounds (unit of the feature)
  double hi = std::numeric_limits<double>::infinity();
  double Input(double v) const { return (v < lo ? lo : v > hi ? hi : v) * scale; }
};

// kEgoDim entries in EgoFeature order.
const std::vector<FeatureInfo>& EgoFeatures();
// kAgentDim entries in AgentFeature order.
const std::vector<FeatureInfo>& AgentFeatures();

// Agent features relative to the ego's route, computed from a scene (RouteFrame::AgentOnRoute):
// arc length of the agent's centre along the route ahead of the front bumper, signed lateral
// offset from the route (left +), speed along the route, and whether it is in the ego's path
// corridor (CorridorRule) no more than 3 m behind the front bumper.
enum AgentRouteFeature : int { kArS = 0, kArLat, kArVAlong, kArInCorridor, kAgentRouteDim };
const std::vector<FeatureInfo>& AgentRouteFeatures();

// Scales of the road and route tokens: point coordinates (m) and lane width (m).
const FeatureInfo& RoadPointFeature();
const FeatureInfo& RoadWidthFeature();
const FeatureInfo& RoutePointFeature();

// Hash of every name, unit, scale and clamp above (mixed into SceneSpec::Hash).
uint64_t FeatureTableHash();

// Half width of the ego's path corridor for an agent: a vehicle (or cyclist) is in the corridor
// within vehicle_m + its half width of the route centreline, a pedestrian within pedestrian_m +
// its half width. The one corridor rule of every driver and feature (the expert reads it as
// sim.expert.corridor_half_width_m and pedestrian_corridor_half_width_m).
struct CorridorRule {
  double vehicle_m = 1.6;
  double pedestrian_m = 1.1;
  double HalfWidth(const float* agent) const;  // agent: one row of Scene::agents
  double HalfWidthFor(bool pedestrian, double width_m) const { return (pedestrian ? pedestrian_m : vehicle_m) + width_m / 2; }
  bool operator==(const CorridorRule& o) const { return vehicle_m == o.vehicle_m && pedestrian_m == o.pedestrian_m; }
};

// Projection of a point (ego frame) onto the route: arc length from the front bumper (negative
// behind the first route point), signed lateral offset (left +), and the route's unit direction.
struct RouteProj {
  double s = 0, lat = 0, dx = 1, dy = 0;
};

// The scene's route as a Catmull-Rom densified polyline through every route point (the points are
// ~5 m apart: on a tight turn their chords cut the corner by up to a metre, which put pedestrians
// waiting at a corner "in the corridor"). Built once per scene.
class RouteFrame {
 public:
  explicit RouteFrame(const Scene& scene);
  RouteProj Project(double x, double y) const;
  // Raw (unscaled) AgentRouteFeature values of the agent in `slot` (present or not); `proj`, if
  // given, receives the projection they come from.
  void AgentOnRoute(const Scene& scene, int slot, const CorridorRule& rule, double out[kAgentRouteDim],
                    RouteProj* proj = nullptr) const;
  const std::vector<double>& points() const { return pts_; }  // x,y pairs, ego frame
  int route_points() const { return n_; }                    // masked-in route points of the scene

 private:
  std::vector<double> pts_;
  std::vector<double> seg_;  // per polyline segment: unit direction x, y, length, arc length at its start
  int n_ = 0;
};

// Number of leading masked-in route points of a scene.
int RoutePointCount(const Scene& scene);

}  // namespace rdar::scene
