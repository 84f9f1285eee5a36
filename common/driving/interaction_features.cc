#include "common/driving/interaction_features.h"

#include <algorithm>
#include <cmath>

#include "common/sim/ego_model.h"
#include "common/sim/episode_core.h"
#include "common/sim/geometry.h"

namespace rdar::driving {

// ---- Geometry helpers ----------------------------------------------------------------------

double RouteCurvatureAhead(const scene::Scene& sc, double s0, double s1) {
  const int R = static_cast<int>(sc.route_mask.size());
  int n = 0;
  while (n < R && sc.route_mask[n]) ++n;
  double best = 0, s = 0;
  for (int k = 1; k + 1 < n; ++k) {
    const double ax = sc.route[2 * k] - sc.route[2 * k - 2], ay = sc.route[2 * k + 1] - sc.route[2 * k - 1];
    const double bx = sc.route[2 * k + 2] - sc.route[2 * k], by = sc.route[2 * k + 3] - sc.route[2 * k + 1];
    const double la = std::hypot(ax, ay), lb = std::hypot(bx, by);
    s += la;
    if (la < 1e-3 || lb < 1e-3 || s < s0 || s > s1) continue;
    const double ang = std::atan2(ax * by - ay * bx, ax * bx + ay * by);
    best = std::max(best, std::abs(ang) / (0.5 * (la + lb)));
  }
  return best;
}

// ---- Interaction features ------------------------------------------------------------------

namespace {
// `route`: the scene's route frame (built once per scene by the caller).
InteractionFeatures InteractionFeaturesOn(const scene::Scene& s, const scene::RouteFrame& route, const scene::CorridorRule& corridor,
                                          const sim::IdmParams& idm_law) {
  constexpr double kMaxGap = 80.0;
  InteractionFeatures out;
  const int ad = scene::kAgentDim;
  const int N = static_cast<int>(s.agent_mask.size());
  const double v = std::max(0.0, static_cast<double>(s.ego[scene::kEgoSpeed]));
  const double v0 = std::max(1.0, static_cast<double>(s.ego[scene::kEgoAllowedSpeed]));
  double gap = 1e9, v_lead = 0, cross_s = 1e9, cross_t = 0;
  bool cross = false;
  for (int i = 0; i < N; ++i) {
    if (!s.agent_mask[i]) continue;  // only visible agents are read
    const float* f = s.agent(i, ad);
    if (std::hypot(f[scene::kAgX], f[scene::kAgY]) > kMaxGap + 20) continue;
    const scene::RouteProj pr = route.Project(f[scene::kAgX], f[scene::kAgY]);
    const double half_w = corridor.HalfWidth(f);
    const double v_along = f[scene::kAgVx] * pr.dx + f[scene::kAgVy] * pr.dy;
    if (pr.s > -1.0 && std::abs(pr.lat) < half_w) {
      const double g = pr.s - f[scene::kAgLength] / 2;
      if (g < gap) {
        gap = g;
        v_lead = std::max(0.0, v_along);
        out.leader_slot = i;
        out.leader_lat = static_cast<float>(pr.lat);
      }
    } else if (pr.s > 0.0 && pr.s < 40.0) {
      const double v_lat = -f[scene::kAgVx] * pr.dy + f[scene::kAgVy] * pr.dx;  // left +
      const double toward = pr.lat > 0 ? -v_lat : v_lat;
      if (toward > 0.2) {
        const double t = (std::abs(pr.lat) - half_w) / toward;
        if (t < 3.0 && pr.s < cross_s) {
          cross = true;
          out.cross_slot = i;
          cross_s = pr.s;
          cross_t = t;
        }
      }
    }
  }
  // Unclamped IDM, clamped to −8..2 below (the same values as clamping v/v0 first).
  double idm = sim::IdmFreeAccel(idm_law, v, v0);
  if (gap < 1e8) {
    const double closing = v - v_lead;
    idm = sim::IdmAccel(idm_law, v, v0, gap, v_lead, idm_law.min_gap_m);
    out.v[0] = 1.f;
    out.v[1] = static_cast<float>(std::clamp(gap, -2.0, kMaxGap) / 20.0);
    out.v[2] = static_cast<float>(v_lead / 10.0);
    out.v[3] = static_cast<float>(closing / 10.0);
    out.v[4] = static_cast<float>(std::min(2.0, std::max(0.0, closing) / std::max(gap, 0.5)));
    out.v[6] = static_cast<float>(std::min(2.0, std::max(0.0, v * v - v_lead * v_lead) / (2 * std::max(gap - 1.0, 0.5)) / 5.0));
  }
  out.v[5] = static_cast<float>(std::clamp(idm, -8.0, 2.0) / 3.0);
  if (cross) {
    out.v[7] = 1.f;
    out.v[8] = static_cast<float>(cross_s / 20.0);
    out.v[9] = static_cast<float>(cross_t / 3.0);
  }
  // The stop line the expert holds at (sim/episode_core.cc, Expert): without its deceleration
  // rule the model braked for red lights by the distance alone, too late at speed.
  const bool red = s.ego[scene::kEgoControl0 + scene::kCtrlRed] > 0.5f, yellow = s.ego[scene::kEgoControl0 + scene::kCtrlYellow] > 0.5f;
  const bool stop_sign = s.ego[scene::kEgoControl0 + scene::kCtrlStopSign] > 0.5f || s.ego[scene::kEgoControl0 + scene::kCtrlAllWayStop] > 0.5f;
  // A hold at distance d (a standing obstacle for the IDM, s0 sim::kHoldGapM): flag, deceleration
  // needed to stop there /5 (≤ 2), IDM acceleration towards it /3, into out.v[i0 … i0 + 2].
  auto hold_at = [&](double d, int i0) {
    const double idm_hold = sim::IdmAccel(idm_law, v, v0, d, 0.0, sim::kHoldGapM);
    out.v[i0] = 1.f;
    out.v[i0 + 1] = static_cast<float>(std::min(2.0, v * v / (2 * d) / 5.0));
    out.v[i0 + 2] = static_cast<float>(std::clamp(idm_hold, -8.0, 2.0) / 3.0);
  };
  if (red || yellow || (stop_sign && s.ego[scene::kEgoHasStopped] < 0.5f))
    hold_at(std::max(0.1, static_cast<double>(s.ego[scene::kEgoStopLineDist]) - sim::kHoldGapM), 10);
  // Right of way (the expert's yield, sim/episode_core.cc): a *visible* agent in conflict with
  // the ego's passage through the next junction, and the braking that holding at its entry needs.
  bool conflict = false;
  for (size_t i = 0; i < s.agent_mask.size() && !conflict; ++i)
    conflict = s.agent_mask[i] && s.agent(static_cast<int>(i), scene::kAgentDim)[scene::kAgConflict] > 0.5f;
  const double jd = s.ego[scene::kEgoJunctionDist];
  if (conflict && jd <= sim::kYieldRangeM) hold_at(std::max(0.1, jd), 13);
  return out;
}
}  // namespace

double ReferenceCurvature(const scene::Scene& scene, const ActionSpaceOptions& a) {
  const int n = scene::RoutePointCount(scene);
  if (n == 0) return 0.0;
  const double v = std::max(0.0, static_cast<double>(scene.ego[scene::kEgoSpeed]));
  // Route point 0 is at the front bumper, ~half a length ahead of the centre along the route.
  const double along = std::max(0.0, a.pursuit.Lookahead(v) - scene.ego[scene::kEgoLength] / 2.0);
  sim::Vec2 target(scene.route[0], scene.route[1]);
  if (n >= 2) {
    const scene::RouteFrame frame(scene);
    const std::vector<double>& d = frame.points();
    std::vector<sim::Vec2> pts;
    pts.reserve(d.size() / 2);
    for (size_t k = 0; k + 1 < d.size(); k += 2) pts.emplace_back(d[k], d[k + 1]);
    const sim::Polyline line(std::move(pts));
    target = line.PointAt(along);
    if (along > line.length()) {  // beyond the route's end: straight on along its last direction
      const auto& p = line.points();
      const sim::Vec2 e = p.back() - p[p.size() - 2];
      target = p.back() + e * ((along - line.length()) / std::max(1e-6, e.norm()));
    }
  }
  return std::clamp(sim::PursuitCurvature(target), -a.max_abs_curvature, a.max_abs_curvature);
}

InteractionFeatures ComputeInteractionFeatures(const scene::Scene& s, const scene::CorridorRule& corridor, const sim::IdmParams& idm) {
  return InteractionFeaturesOn(s, scene::RouteFrame(s), corridor, idm);
}

InteractionFeatures ComputeInteractionFeatures(const scene::Scene& s, const scene::RouteFrame& route, const scene::CorridorRule& corridor,
                                               const sim::IdmParams& idm) {
  return InteractionFeaturesOn(s, route, corridor, idm);
}

}  // namespace rdar::driving
