#include "common/eval/scripted_policy.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

namespace rdar::eval {
namespace {

struct RoutePt {
  double x, y, s;
};

// Route polyline from the scene (ego frame), with arc length from its first point (front bumper).
std::vector<RoutePt> RouteOf(const scene::SceneSpec& spec, const scene::Scene& sc) {
  std::vector<RoutePt> r;
  double s = 0;
  for (int k = 0; k < spec.route_points; ++k) {
    if (!sc.route_mask[k]) break;
    const double x = sc.route[2 * k], y = sc.route[2 * k + 1];
    if (!r.empty()) s += std::hypot(x - r.back().x, y - r.back().y);
    r.push_back({x, y, s});
  }
  return r;
}

// Projection of (px, py) on the polyline: arc length and unsigned lateral distance.
bool Project(const std::vector<RoutePt>& r, double px, double py, double* s_out, double* lat_out, double* hx, double* hy) {
  if (r.size() < 2) return false;
  double best = 1e18;
  for (size_t i = 0; i + 1 < r.size(); ++i) {
    const double dx = r[i + 1].x - r[i].x, dy = r[i + 1].y - r[i].y, l2 = dx * dx + dy * dy;
    if (l2 < 1e-9) continue;
    double t = ((px - r[i].x) * dx + (py - r[i].y) * dy) / l2;
    // Allow extrapolation before the first point (agents beside the ego's front) and after the last.
    if (i > 0) t = std::max(t, 0.0);
    if (i + 2 < r.size()) t = std::min(t, 1.0);
    const double qx = r[i].x + t * dx, qy = r[i].y + t * dy, d = std::hypot(px - qx, py - qy);
    if (d < best) {
      best = d;
      const double l = std::sqrt(l2);
      *s_out = r[i].s + t * l;
      *lat_out = d;
      *hx = dx / l;
      *hy = dy / l;
    }
  }
  return best < 1e17;
}

}  // namespace

Status ScriptedPolicyOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("accels", &accels));
  RDAR_RETURN_IF_ERROR(s.Read("sigma_mps2", &sigma_mps2));
  RDAR_RETURN_IF_ERROR(idm.LoadFrom(s));
  RDAR_RETURN_IF_ERROR(s.Read("corridor_half_width_m", &corridor.vehicle_m));
  RDAR_RETURN_IF_ERROR(s.Read("pedestrian_corridor_half_width_m", &corridor.pedestrian_m));
  RDAR_RETURN_IF_ERROR(s.Read("horizon_m", &horizon_m));
  RDAR_RETURN_IF_ERROR(pursuit.LoadFrom(s));
  RDAR_RETURN_IF_ERROR(s.Read("max_abs_curvature", &max_abs_curvature));
  return Status::Ok();
}

Status ScriptedPolicyOptions::Validate() const {
  if (accels.size() < 2) return Status::InvalidArgument("key 'accels': at least two accelerations");
  for (size_t i = 0; i < accels.size(); ++i)
    RDAR_RETURN_IF_ERROR(CheckRange(fmt::format("accels[{}]", i), accels[i], -10, 6));
  RDAR_RETURN_IF_ERROR(CheckRange("sigma_mps2", sigma_mps2, 1e-3, 10));
  RDAR_RETURN_IF_ERROR(idm.Validate(""));
  RDAR_RETURN_IF_ERROR(CheckRange("corridor_half_width_m", corridor.vehicle_m, 0.1, 10));
  RDAR_RETURN_IF_ERROR(CheckRange("pedestrian_corridor_half_width_m", corridor.pedestrian_m, 0.1, 10));
  RDAR_RETURN_IF_ERROR(CheckRange("horizon_m", horizon_m, 1, 500));
  RDAR_RETURN_IF_ERROR(pursuit.Validate(""));
  RDAR_RETURN_IF_ERROR(CheckRange("max_abs_curvature", max_abs_curvature, 0.01, 0.5));
  return Status::Ok();
}

ScriptedDrivingPolicy::ScriptedDrivingPolicy(const scene::SceneSpec& spec, ScriptedPolicyOptions options)
    : spec_(spec), opt_(std::move(options)) {}

double ScriptedDrivingPolicy::TargetAccel(const scene::Scene& sc) const {
  const double v = sc.ego[scene::kEgoSpeed];
  const double v0 = std::max(1.0, static_cast<double>(sc.ego[scene::kEgoAllowedSpeed]));
  const std::vector<RoutePt> route = RouteOf(spec_, sc);
  double gap = 1e9, v_lead = 0, s0 = opt_.idm.min_gap_m;
  const int ad = spec_.agent_dim();
  for (int i = 0; i < spec_.max_agents; ++i) {
    if (!sc.agent_mask[i]) continue;
    const float* a = sc.agent(i, ad);
    double s = 0, lat = 0, hx = 1, hy = 0;
    if (!Project(route, a[scene::kAgX], a[scene::kAgY], &s, &lat, &hx, &hy)) continue;
    if (s < -1.0 || s > opt_.horizon_m) continue;
    if (lat > opt_.corridor.HalfWidth(a)) continue;
    const double g = s - a[scene::kAgLength] / 2;
    if (g < gap) {
      gap = g;
      v_lead = std::max(0.0, a[scene::kAgVx] * hx + a[scene::kAgVy] * hy);
    }
  }
  const double dist = sc.ego[scene::kEgoStopLineDist];
  bool hold = false;
  if (sc.ego[scene::kEgoControl0 + scene::kCtrlRed] > 0.5) hold = true;
  if (sc.ego[scene::kEgoControl0 + scene::kCtrlYellow] > 0.5) hold = sim::HoldsAtYellow(opt_.idm, v, dist);
  if ((sc.ego[scene::kEgoControl0 + scene::kCtrlStopSign] > 0.5 || sc.ego[scene::kEgoControl0 + scene::kCtrlAllWayStop] > 0.5) &&
      sc.ego[scene::kEgoHasStopped] < 0.5)
    hold = true;
  if (hold && dist < gap) {
    gap = dist;
    v_lead = 0;
    s0 = sim::kHoldGapM;
  }
  double acc = gap < 1e8 ? sim::IdmAccel(opt_.idm, v, v0, gap, v_lead, s0) : sim::IdmFreeAccel(opt_.idm, v, v0);
  if (gap < 1e8 && sim::WaitsStanding(v, gap, v_lead, s0)) acc = std::min(acc, 0.0);  // waits, no inching up
  if (v < 0.05 && acc < 0) acc = 0;
  return acc;
}

Status ScriptedDrivingPolicy::Distribution(const std::vector<const scene::Scene*>& scenes,
                                          std::vector<driving::ActionProbs>* out) const {
  out->resize(scenes.size());
  const size_t na = opt_.accels.size();
  for (size_t b = 0; b < scenes.size(); ++b) {
    const scene::Scene* s = scenes[b];
    if (!s || s->ego.size() != static_cast<size_t>(spec_.ego_dim()) || s->agent_mask.size() != static_cast<size_t>(spec_.max_agents) ||
        s->route.size() != static_cast<size_t>(spec_.route_points) * 2 || s->route_mask.size() != static_cast<size_t>(spec_.route_points))
      return Status::Mismatch(fmt::format("scene {}: sizes do not match the policy's scene spec", b));
    const double target = TargetAccel(*s);
    driving::ActionProbs& p = (*out)[b];
    p.resize(na);
    double mx = -1e300;
    std::vector<double> l(na);
    for (size_t i = 0; i < na; ++i) {
      const double d = (opt_.accels[i] - target) / opt_.sigma_mps2;
      l[i] = -0.5 * d * d;
      mx = std::max(mx, l[i]);
    }
    double z = 0;
    for (size_t i = 0; i < na; ++i) z += std::exp(l[i] - mx);
    for (size_t i = 0; i < na; ++i) p[i] = static_cast<float>(std::exp(l[i] - mx) / z);
  }
  return Status::Ok();
}

sim::Action ScriptedDrivingPolicy::ActionOf(const scene::Scene& sc, int index) const {
  sim::Action a;
  a.accel = opt_.accels[static_cast<size_t>(std::clamp(index, 0, num_actions() - 1))];
  const double v = sc.ego[scene::kEgoSpeed];
  if (v < 0.05 && a.accel < 0) a.accel = 0;
  // Pure pursuit from the box centre (the frame origin) to the route point one lookahead ahead.
  const std::vector<RoutePt> route = RouteOf(spec_, sc);
  if (route.size() >= 2) {
    const double ld = opt_.pursuit.Lookahead(v);
    RoutePt t = route.back();
    for (size_t i = 0; i + 1 < route.size(); ++i) {
      if (route[i + 1].s >= ld) {
        const double f = (ld - route[i].s) / std::max(1e-9, route[i + 1].s - route[i].s);
        t = {route[i].x + f * (route[i + 1].x - route[i].x), route[i].y + f * (route[i + 1].y - route[i].y), ld};
        break;
      }
    }
    const double d2 = std::max(t.x * t.x + t.y * t.y, 1e-6);
    a.curvature = std::clamp(2.0 * t.y / d2, -opt_.max_abs_curvature, opt_.max_abs_curvature);
  }
  return a;
}

}  // namespace rdar::eval
