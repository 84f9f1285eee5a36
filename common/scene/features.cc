#include "common/scene/features.h"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace rdar::scene {
namespace {

// Scales bring SI values of a city scene (±60 m, ~15 m/s) to order 1. The values are those the
// committed π^D was trained with.
constexpr double kPos = 1.0 / 20, kVel = 1.0 / 10, kSize = 1.0 / 5, kOne = 1.0;

std::vector<FeatureInfo> MakeEgo() {
  std::vector<FeatureInfo> t(kEgoDim, FeatureInfo{"", "", kOne});
  t[kEgoSpeed] = {"speed", "m/s", static_cast<double>(0.1f)};
  t[kEgoAccel] = {"accel", "m/s^2", static_cast<double>(1.f / 3)};
  t[kEgoYawRate] = {"yaw_rate", "rad/s", 2.0};
  t[kEgoLength] = {"length", "m", static_cast<double>(0.2f)};
  t[kEgoWidth] = {"width", "m", 0.5};
  t[kEgoAllowedSpeed] = {"allowed_speed", "m/s", static_cast<double>(0.1f)};
  t[kEgoStopLineDist] = {"stop_line_dist", "m", static_cast<double>(0.05f)};
  static const char* kCtrl[kNumControls] = {"control_red", "control_yellow", "control_green",
                                            "control_stop_sign", "control_all_way_stop", "control_none"};
  for (int c = 0; c < kNumControls; ++c) t[kEgoControl0 + c] = {kCtrl[c], "1", kOne};
  t[kEgoHasStopped] = {"has_stopped", "1", kOne};
  t[kEgoJunctionDist] = {"junction_dist", "m", static_cast<double>(0.05f)};
  return t;
}

std::vector<FeatureInfo> MakeAgent() {
  std::vector<FeatureInfo> t(kAgentDim, FeatureInfo{"", "", kOne});
  t[kAgX] = {"x", "m", kPos};
  t[kAgY] = {"y", "m", kPos};
  t[kAgCosH] = {"cos_heading", "1", kOne};
  t[kAgSinH] = {"sin_heading", "1", kOne};
  t[kAgVx] = {"vx", "m/s", kVel};
  t[kAgVy] = {"vy", "m/s", kVel};
  t[kAgLength] = {"length", "m", kSize};
  t[kAgWidth] = {"width", "m", 0.5};
  static const char* kType[kNumAgentTypes] = {"type_car", "type_truck_bus", "type_bicycle", "type_pedestrian"};
  for (int c = 0; c < kNumAgentTypes; ++c) t[kAgType0 + c] = {kType[c], "1", kOne};
  t[kAgConflict] = {"conflict", "1", kOne};
  return t;
}

std::vector<FeatureInfo> MakeAgentRoute() {
  std::vector<FeatureInfo> t(kAgentRouteDim, FeatureInfo{"", "", kOne});
  t[kArS] = {"route_s", "m", kPos, -60.0, 120.0};
  t[kArLat] = {"route_lat", "m", 0.25, -20.0, 20.0};
  t[kArVAlong] = {"route_v_along", "m/s", kVel};
  t[kArInCorridor] = {"in_corridor", "1", kOne};
  return t;
}

constexpr int kRouteSub = 4;  // densified points per route segment

}  // namespace

const std::vector<FeatureInfo>& EgoFeatures() {
  static const std::vector<FeatureInfo> t = MakeEgo();
  return t;
}
const std::vector<FeatureInfo>& AgentFeatures() {
  static const std::vector<FeatureInfo> t = MakeAgent();
  return t;
}
const std::vector<FeatureInfo>& AgentRouteFeatures() {
  static const std::vector<FeatureInfo> t = MakeAgentRoute();
  return t;
}
const FeatureInfo& RoadPointFeature() {
  static const FeatureInfo f{"road_point", "m", kPos};
  return f;
}
const FeatureInfo& RoadWidthFeature() {
  static const FeatureInfo f{"lane_width", "m", 1.0 / 3.5};
  return f;
}
const FeatureInfo& RoutePointFeature() {
  static const FeatureInfo f{"route_point", "m", kPos};
  return f;
}

uint64_t FeatureTableHash() {
  uint64_t h = 1469598103934665603ull;  // FNV-1a
  auto bytes = [&h](const void* p, size_t n) {
    const auto* b = static_cast<const unsigned char*>(p);
    for (size_t i = 0; i < n; ++i) {
      h ^= b[i];
      h *= 1099511628211ull;
    }
  };
  auto feature = [&](const FeatureInfo& f) {
    bytes(f.name, std::strlen(f.name) + 1);
    bytes(f.unit, std::strlen(f.unit) + 1);
    for (double v : {f.scale, f.lo, f.hi}) bytes(&v, sizeof v);
  };
  for (const auto* table : {&EgoFeatures(), &AgentFeatures(), &AgentRouteFeatures()})
    for (const auto& f : *table) feature(f);
  for (const auto* f : {&RoadPointFeature(), &RoadWidthFeature(), &RoutePointFeature()}) feature(*f);
  return h;
}

double CorridorRule::HalfWidth(const float* agent) const {
  return HalfWidthFor(agent[kAgType0 + kTypePedestrian] > 0.5f, agent[kAgWidth]);
}

int RoutePointCount(const Scene& s) {
  int n = 0;
  while (n < static_cast<int>(s.route_mask.size()) && s.route_mask[n]) ++n;
  return n;
}

RouteFrame::RouteFrame(const Scene& sc) : n_(RoutePointCount(sc)) {
  const int n = n_;
  auto& d = pts_;
  if (n < 2) {
    for (int k = 0; k < n; ++k) d.insert(d.end(), {sc.route[2 * k], sc.route[2 * k + 1]});
    return;
  }
  d.reserve(static_cast<size_t>(2 * ((n - 1) * kRouteSub + 1)));
  auto P = [&](int k, int c) -> double {
    // End points extrapolated on the parabola through the last three route points (a reflected
    // end point starts the curve along its chord, ~half a chord angle inside a bend).
    if (k < 0) return n >= 3 ? 3 * sc.route[c] - 3 * sc.route[2 + c] + sc.route[4 + c] : 2 * sc.route[c] - sc.route[2 + c];
    if (k >= n)
      return n >= 3 ? 3 * sc.route[2 * (n - 1) + c] - 3 * sc.route[2 * (n - 2) + c] + sc.route[2 * (n - 3) + c]
                    : 2 * sc.route[2 * (n - 1) + c] - sc.route[2 * (n - 2) + c];
    return sc.route[2 * k + c];
  };
  for (int k = 0; k + 1 < n; ++k) {
    for (int j = 0; j < kRouteSub; ++j) {
      const double t = static_cast<double>(j) / kRouteSub, t2 = t * t, t3 = t2 * t;
      for (int c = 0; c < 2; ++c) {
        const double p0 = P(k - 1, c), p1 = P(k, c), p2 = P(k + 1, c), p3 = P(k + 2, c);
        d.push_back(0.5 * (2 * p1 + (-p0 + p2) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t2 + (-p0 + 3 * p1 - 3 * p2 + p3) * t3));
      }
    }
  }
  d.insert(d.end(), {sc.route[2 * (n - 1)], sc.route[2 * (n - 1) + 1]});
  // Segment directions and lengths once per scene (Project runs once per agent).
  const int np = static_cast<int>(d.size() / 2);
  seg_.reserve(static_cast<size_t>(4 * (np - 1)));
  double s_acc = 0;
  for (int k = 0; k + 1 < np; ++k) {
    const double ex = d[2 * k + 2] - d[2 * k], ey = d[2 * k + 3] - d[2 * k + 1];
    const double len = std::max(1e-6, std::hypot(ex, ey));
    seg_.insert(seg_.end(), {ex / len, ey / len, len, s_acc});
    s_acc += len;
  }
}

RouteProj RouteFrame::Project(double px, double py) const {
  RouteProj best;
  const auto& pts = pts_;
  const int n = static_cast<int>(pts.size() / 2);
  if (n == 0) {
    best.s = px;
    best.lat = py;
    return best;
  }
  if (n == 1) {
    best.s = px - pts[0];
    best.lat = py - pts[1];
    return best;
  }
  double best_d2 = 1e36;
  for (int k = 0; k + 1 < n; ++k) {
    const double ax = pts[2 * k], ay = pts[2 * k + 1];
    const double* sg = &seg_[4 * static_cast<size_t>(k)];
    const double ux = sg[0], uy = sg[1], len = sg[2];
    double t = (px - ax) * ux + (py - ay) * uy;
    if (k > 0) t = std::max(0.0, t);
    if (k + 2 < n) t = std::min(len, t);
    const double qx = ax + ux * t, qy = ay + uy * t;
    const double d2 = (px - qx) * (px - qx) + (py - qy) * (py - qy);  // squared distance orders as the distance
    if (d2 < best_d2) {
      best_d2 = d2;
      best.s = sg[3] + t;
      best.lat = ux * (py - ay) - uy * (px - ax);
      best.dx = ux;
      best.dy = uy;
    }
  }
  return best;
}

void RouteFrame::AgentOnRoute(const Scene& scene, int slot, const CorridorRule& rule, double out[kAgentRouteDim],
                              RouteProj* proj) const {
  const float* f = scene.agent(slot, kAgentDim);
  const RouteProj pr = Project(f[kAgX], f[kAgY]);
  if (proj) *proj = pr;
  out[kArS] = pr.s;
  out[kArLat] = pr.lat;
  out[kArVAlong] = f[kAgVx] * pr.dx + f[kAgVy] * pr.dy;
  out[kArInCorridor] = std::abs(pr.lat) < rule.HalfWidth(f) && pr.s > -3.0 ? 1.0 : 0.0;
}

}  // namespace rdar::scene
