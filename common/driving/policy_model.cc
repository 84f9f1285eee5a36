#include "common/driving/policy_model.h"

#include "common/core/bytes.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include "common/core/checksum.h"
#include "common/core/files.h"
#include "common/sim/episode_core.h"

namespace rdar::driving {

using nn::Mask;
using nn::Mat;

// ---- Options -------------------------------------------------------------------------------

namespace {
Status CheckIncreasing(const std::string& key, const std::vector<double>& v, size_t min_size) {
  if (v.size() < min_size) return Status::InvalidArgument(fmt::format("key '{}': needs at least {} values", key, min_size));
  for (size_t i = 0; i < v.size(); ++i) {
    if (!std::isfinite(v[i])) return Status::InvalidArgument(fmt::format("key '{}'[{}]: not finite", key, i));
    if (i > 0 && !(v[i] > v[i - 1])) return Status::InvalidArgument(fmt::format("key '{}'[{}] = {}: values must increase", key, i, v[i]));
  }
  return Status::Ok();
}
}  // namespace

Status ActionSpaceOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("accel_bins", &accel_bins));
  RDAR_RETURN_IF_ERROR(s.Read("curvature_offsets", &curvature_offsets));
  RDAR_RETURN_IF_ERROR(pursuit.LoadFrom(s));
  RDAR_RETURN_IF_ERROR(s.Read("max_abs_curvature", &max_abs_curvature));
  return Status::Ok();
}

Status ActionSpaceOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckIncreasing("accel_bins", accel_bins, 2));
  RDAR_RETURN_IF_ERROR(CheckIncreasing("curvature_offsets", curvature_offsets, 1));
  if (accel_bins.front() < -10.0 || accel_bins.back() > 6.0)
    return Status::OutOfRange("key 'accel_bins': values must lie in the ego's range -10..6 m/s²");
  RDAR_RETURN_IF_ERROR(pursuit.Validate(""));
  RDAR_RETURN_IF_ERROR(CheckRange("max_abs_curvature", max_abs_curvature, 0.01, 0.5));
  return Status::Ok();
}

Status DrivingModelOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("d_model", &d_model));
  RDAR_RETURN_IF_ERROR(s.Read("heads", &heads));
  RDAR_RETURN_IF_ERROR(s.Read("mlp_hidden", &mlp_hidden));
  RDAR_RETURN_IF_ERROR(s.Read("self_blocks", &self_blocks));
  RDAR_RETURN_IF_ERROR(s.Read("head_hidden", &head_hidden));
  RDAR_RETURN_IF_ERROR(s.Read("init_seed", &init_seed));
  RDAR_RETURN_IF_ERROR(s.Read("choice", &choice));
  RDAR_RETURN_IF_ERROR(s.Read("decode", &decode));
  RDAR_RETURN_IF_ERROR(s.Read("corridor_vehicle_m", &corridor.vehicle_m));
  RDAR_RETURN_IF_ERROR(s.Read("corridor_pedestrian_m", &corridor.pedestrian_m));
  RDAR_ASSIGN_OR_RETURN(ConfigSection i, s.Section("idm"));  // absent in files written before it was recorded: the defaults
  RDAR_RETURN_IF_ERROR(idm.LoadFrom(i));
  RDAR_RETURN_IF_ERROR(i.Finish());
  RDAR_ASSIGN_OR_RETURN(ConfigSection a, s.Section("actions"));
  RDAR_RETURN_IF_ERROR(actions.LoadFrom(a));
  RDAR_RETURN_IF_ERROR(a.Finish());
  return Status::Ok();
}

Status DrivingModelOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("d_model", d_model, 4, 1024));
  RDAR_RETURN_IF_ERROR(CheckRange("heads", heads, 1, 64));
  if (d_model % heads != 0)
    return Status::InvalidArgument(fmt::format("key 'heads' = {}: must divide d_model = {}", heads, d_model));
  RDAR_RETURN_IF_ERROR(CheckRange("mlp_hidden", mlp_hidden, 1, 8192));
  RDAR_RETURN_IF_ERROR(CheckRange("self_blocks", self_blocks, 0, 8));
  RDAR_RETURN_IF_ERROR(CheckRange("head_hidden", head_hidden, 1, 8192));
  if (choice != "mode" && choice != "sample")
    return Status::InvalidArgument(fmt::format("key 'choice' = '{}': expected mode | sample", choice));
  if (decode != "bin" && decode != "local_mean")
    return Status::InvalidArgument(fmt::format("key 'decode' = '{}': expected bin | local_mean", decode));
  RDAR_RETURN_IF_ERROR(actions.Validate().WithContext("actions"));
  RDAR_RETURN_IF_ERROR(CheckRange("corridor_vehicle_m", corridor.vehicle_m, 0.2, 5));
  RDAR_RETURN_IF_ERROR(CheckRange("corridor_pedestrian_m", corridor.pedestrian_m, 0.2, 5));
  RDAR_RETURN_IF_ERROR(idm.Validate("idm."));
  return Status::Ok();
}

std::string DrivingModelOptions::ToYaml() const {
  YAML::Emitter e;
  e << YAML::BeginMap;
  e << YAML::Key << "d_model" << YAML::Value << d_model;
  e << YAML::Key << "heads" << YAML::Value << heads;
  e << YAML::Key << "mlp_hidden" << YAML::Value << mlp_hidden;
  e << YAML::Key << "self_blocks" << YAML::Value << self_blocks;
  e << YAML::Key << "head_hidden" << YAML::Value << head_hidden;
  e << YAML::Key << "init_seed" << YAML::Value << static_cast<long long>(init_seed);
  e << YAML::Key << "choice" << YAML::Value << choice;
  e << YAML::Key << "decode" << YAML::Value << decode;
  e << YAML::Key << "corridor_vehicle_m" << YAML::Value << corridor.vehicle_m;
  e << YAML::Key << "corridor_pedestrian_m" << YAML::Value << corridor.pedestrian_m;
  e << YAML::Key << "idm" << YAML::Value << YAML::BeginMap;
  idm.EmitYaml(&e);
  e << YAML::EndMap;
  e << YAML::Key << "actions" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "accel_bins" << YAML::Value << YAML::Flow << actions.accel_bins;
  e << YAML::Key << "curvature_offsets" << YAML::Value << YAML::Flow << actions.curvature_offsets;
  e << YAML::Key << "lookahead_min_m" << YAML::Value << actions.pursuit.lookahead_min_m;
  e << YAML::Key << "lookahead_time_s" << YAML::Value << actions.pursuit.lookahead_time_s;
  e << YAML::Key << "max_abs_curvature" << YAML::Value << actions.max_abs_curvature;
  e << YAML::EndMap << YAML::EndMap;
  return e.c_str();
}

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

namespace {

using scene::RouteFrame;
using scene::RouteProj;

void TwoHot(const std::vector<double>& bins, double v, int* i0, int* i1, double* w1) {
  const int n = static_cast<int>(bins.size());
  if (n == 1 || v <= bins.front()) { *i0 = *i1 = 0; *w1 = 0; return; }
  if (v >= bins.back()) { *i0 = *i1 = n - 1; *w1 = 0; return; }
  int k = static_cast<int>(std::upper_bound(bins.begin(), bins.end(), v) - bins.begin()) - 1;
  k = std::clamp(k, 0, n - 2);
  *i0 = k;
  *i1 = k + 1;
  *w1 = (v - bins[k]) / (bins[k + 1] - bins[k]);
}

}  // namespace

// ---- Interaction features ------------------------------------------------------------------

namespace {
// `route`: the scene's route frame (built once per scene by the caller).
InteractionFeatures InteractionFeaturesOn(const scene::Scene& s, const RouteFrame& route, const scene::CorridorRule& corridor,
                                          const sim::IdmParams& idm_law) {
  constexpr double kMaxGap = 80.0;
  InteractionFeatures out;
  const int ad = scene::kAgentDim;
  const int N = static_cast<int>(s.agent_mask.size());
  const double v = std::max(0.0, static_cast<double>(s.ego[scene::kEgoSpeed]));
  const double v0 = std::max(1.0, static_cast<double>(s.ego[scene::kEgoSpeedLimit]));
  double gap = 1e9, v_lead = 0, cross_s = 1e9, cross_t = 0;
  bool cross = false;
  for (int i = 0; i < N; ++i) {
    if (!s.agent_mask[i]) continue;  // only visible agents are read
    const float* f = s.agent(i, ad);
    if (std::hypot(f[scene::kAgX], f[scene::kAgY]) > kMaxGap + 20) continue;
    const RouteProj pr = route.Project(f[scene::kAgX], f[scene::kAgY]);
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
    const RouteFrame frame(scene);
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
  return InteractionFeaturesOn(s, RouteFrame(s), corridor, idm);
}

// ---- Model ---------------------------------------------------------------------------------

DrivingModel::DrivingModel(const DrivingModelOptions& o, const scene::SceneSpec& spec) : opt_(o), spec_(spec) {
  layout_ = std::make_shared<nn::ParamLayout>("driving_policy_f3");
  nn::ParamLayout* L = layout_.get();
  const int d = o.d_model;
  const auto relu = nn::Activation::kReLU;
  ego_proj_ = nn::MLP(L, "ego_proj", {ego_in(), d, d}, relu);
  agent_proj_ = nn::MLP(L, "agent_proj", {agent_in(), d, d}, relu);
  road_proj_ = nn::MLP(L, "road_proj", {spec.road_dim(), d, d}, relu);
  route_proj_ = nn::MLP(L, "route_proj", {route_in(), d, d}, relu);
  for (int i = 0; i < o.self_blocks; ++i)
    blocks_.emplace_back(L, fmt::format("block{}", i), d, o.heads, o.mlp_hidden);
  query_ = nn::TransformerBlock(L, "query", d, o.heads, o.mlp_hidden, nn::Activation::kGELU, d);
  head_ = nn::MLP(L, "head", {d, o.head_hidden, num_actions()}, relu, false, 0.1f);
}

Result<std::shared_ptr<const DrivingModel>> DrivingModel::Create(const DrivingModelOptions& options, const scene::SceneSpec& spec) {
  RDAR_RETURN_IF_ERROR(options.Validate());
  RDAR_RETURN_IF_ERROR(spec.Validate());
  try {
    return std::shared_ptr<const DrivingModel>(new DrivingModel(options, spec));
  } catch (const std::exception& e) {
    return Status::InvalidArgument(std::string("building the driving model: ") + e.what());
  }
}

double DrivingModel::ForwardFlops(int agents, int roads) const {
  const double d = opt_.d_model, h = opt_.mlp_hidden, hh = opt_.head_hidden;
  const double na = agents, nr = roads, T = 2 + na + nr;
  auto mlp2 = [&](double rows, double in, double mid, double out) { return 2 * rows * (in * mid + mid * out); };
  // Per block: Q, K, V, O projections, scores and weighted sum over T tokens, the MLP.
  const double self_block = 8 * T * d * d + 4 * T * T * d + 4 * T * d * h;
  const double query = 4 * d * d + 4 * T * d * d + 4 * T * d + 4 * d * h;  // one query token over T
  return mlp2(1, ego_in(), d, d) + mlp2(na, agent_in(), d, d) + mlp2(nr, spec_.road_dim(), d, d) + mlp2(1, route_in(), d, d) +
         opt_.self_blocks * self_block + query + mlp2(1, d, hh, num_actions());
}

nn::Params<float> DrivingModel::InitParams() const {
  nn::Params<float> p(layout_);
  p.InitFromSeed(opt_.init_seed);
  return p;
}

template <typename T>
DrivingBatch<T> DrivingModel::Pack(const std::vector<const scene::Scene*>& scenes) const {
  const int B = static_cast<int>(scenes.size());
  const int N = spec_.max_agents, Lr = spec_.max_road, R = spec_.route_points;
  const int ed = spec_.ego_dim(), ad = spec_.agent_dim(), rd = spec_.road_dim();
  DrivingBatch<T> out;
  out.batch = B;
  int na = 1, nr = 1;
  for (const scene::Scene* s : scenes) {
    int a = 0, r = 0;
    for (int i = 0; i < N; ++i) a += s->agent_mask[i] != 0;
    for (int i = 0; i < Lr; ++i) r += s->road_mask[i] != 0;
    na = std::max(na, a);
    nr = std::max(nr, r);
  }
  out.agents = na;
  out.roads = nr;
  out.ego = Mat<T>::Zero(B, ego_in());
  out.agent = Mat<T>::Zero(static_cast<Eigen::Index>(B) * na, agent_in());
  out.agent_mask = Mask::Zero(B, na);
  out.road = Mat<T>::Zero(static_cast<Eigen::Index>(B) * nr, rd);
  out.road_mask = Mask::Zero(B, nr);
  out.route = Mat<T>::Zero(B, route_in());
  const auto& ego_table = scene::EgoFeatures();
  const auto& agent_table = scene::AgentFeatures();
  const auto& route_table = scene::AgentRouteFeatures();
  const scene::FeatureInfo &road_pt = scene::RoadPointFeature(), &road_w = scene::RoadWidthFeature(),
                           &route_pt = scene::RoutePointFeature();
  for (int b = 0; b < B; ++b) {
    const scene::Scene& s = *scenes[b];
    for (int f = 0; f < ed; ++f) out.ego(b, f) = static_cast<T>(ego_table[f].Input(s.ego[f]));
    out.ego(b, ed) = static_cast<T>(10.0 * ReferenceCurvature(s, opt_.actions));
    const double k_near = RouteCurvatureAhead(s, 0, 20), k_far = RouteCurvatureAhead(s, 20, 50);
    const double v = s.ego[scene::kEgoSpeed];
    out.ego(b, ed + 1) = static_cast<T>(std::min(10.0 * k_near, 5.0));
    out.ego(b, ed + 2) = static_cast<T>(std::min(10.0 * k_far, 5.0));
    out.ego(b, ed + 3) = static_cast<T>(std::min(v * v * std::max(k_near, k_far) / 4.0, 5.0));
    const RouteFrame frame(s);
    const InteractionFeatures inter = InteractionFeaturesOn(s, frame, opt_.corridor, opt_.idm);
    for (int k = 0; k < kEgoInteraction; ++k) out.ego(b, ed + 4 + k) = static_cast<T>(inter.v[k]);
    for (int i = 0; i < R; ++i) {
      const bool m = s.route_mask[i] != 0;
      out.route(b, 3 * i) = m ? static_cast<T>(route_pt.Input(s.route[2 * i])) : T(0);
      out.route(b, 3 * i + 1) = m ? static_cast<T>(route_pt.Input(s.route[2 * i + 1])) : T(0);
      out.route(b, 3 * i + 2) = m ? T(1) : T(0);
    }
    int j = 0;
    for (int i = 0; i < N; ++i) {
      if (!s.agent_mask[i]) continue;
      const float* f = s.agent(i, ad);
      T* o = out.agent.data() + (static_cast<size_t>(b) * na + j) * agent_in();
      for (int k = 0; k < ad; ++k) o[k] = static_cast<T>(agent_table[k].Input(f[k]));
      double on_route[scene::kAgentRouteDim];
      frame.AgentOnRoute(s, i, opt_.corridor, on_route);
      for (int k = 0; k < scene::kAgentRouteDim; ++k) o[ad + k] = static_cast<T>(route_table[k].Input(on_route[k]));
      out.agent_mask(b, j) = 1;
      ++j;
    }
    j = 0;
    for (int i = 0; i < Lr; ++i) {
      if (!s.road_mask[i]) continue;
      const float* f = s.road.data() + static_cast<size_t>(i) * rd;
      T* o = out.road.data() + (static_cast<size_t>(b) * nr + j) * rd;
      for (int k = 0; k < 2 * spec_.road_points; ++k) o[k] = static_cast<T>(road_pt.Input(f[k]));
      o[spec_.road_width_index()] = static_cast<T>(road_w.Input(f[spec_.road_width_index()]));
      for (int k = spec_.road_kind_index(); k < rd; ++k) o[k] = static_cast<T>(f[k]);
      out.road_mask(b, j) = 1;
      ++j;
    }
  }
  return out;
}

template <typename T>
void DrivingModel::Forward(const nn::Params<T>& p, const DrivingBatch<T>& in, Mat<T>* logits, Cache<T>* c) const {
  const int B = in.batch, Na = in.agents, Nr = in.roads;
  const Mask none;
  Mat<T> E, A, Rd, Rt, X;
  ego_proj_.Forward(p, in.ego, &E, c ? &c->ego_proj : nullptr);
  agent_proj_.Forward(p, in.agent, &A, c ? &c->agent_proj : nullptr);
  road_proj_.Forward(p, in.road, &Rd, c ? &c->road_proj : nullptr);
  route_proj_.Forward(p, in.route, &Rt, c ? &c->route_proj : nullptr);
  nn::ConcatTokens<T>({&E, &Rt, &A, &Rd}, B, &X);
  Mask mask = nn::ConcatMasks({&none, &none, &in.agent_mask, &in.road_mask}, {1, 1, Na, Nr}, B);
  if (c) {
    c->batch = B;
    c->agents = Na;
    c->roads = Nr;
    c->blocks.resize(blocks_.size());
  }
  for (size_t i = 0; i < blocks_.size(); ++i) {
    Mat<T> Y;
    blocks_[i].Forward(p, B, X, mask, &Y, c ? &c->blocks[i] : nullptr);
    X = std::move(Y);
  }
  const int T_all = 2 + Na + Nr;
  Mat<T> Q0(B, opt_.d_model), Q1;
  for (int b = 0; b < B; ++b) Q0.row(b) = X.row(static_cast<Eigen::Index>(b) * T_all);
  query_.Forward(p, B, Q0, X, mask, &Q1, c ? &c->query : nullptr);
  head_.Forward(p, Q1, logits, c ? &c->head : nullptr);
  if (c) c->ctx_mask = std::move(mask);
}

template <typename T>
void DrivingModel::Backward(const nn::Params<T>& p, const Cache<T>& c, const Mat<T>& dlogits, nn::Params<T>* grads) const {
  const int B = c.batch, Na = c.agents, Nr = c.roads, T_all = 2 + Na + Nr;
  Mat<T> dQ1, dQ0, dX;
  head_.Backward(p, c.head, dlogits, grads, &dQ1);
  query_.Backward(p, c.query, dQ1, grads, &dQ0, &dX);
  for (int b = 0; b < B; ++b) dX.row(static_cast<Eigen::Index>(b) * T_all) += dQ0.row(b);
  for (int i = static_cast<int>(blocks_.size()) - 1; i >= 0; --i) {
    Mat<T> dIn;
    blocks_[i].Backward(p, c.blocks[i], dX, grads, &dIn);
    dX = std::move(dIn);
  }
  Mat<T> dE, dRt, dA, dRd;
  nn::SplitTokens<T>(dX, B, {1, 1, Na, Nr}, {&dE, &dRt, &dA, &dRd});
  ego_proj_.Backward(p, c.ego_proj, dE, grads, static_cast<Mat<T>*>(nullptr));
  route_proj_.Backward(p, c.route_proj, dRt, grads, static_cast<Mat<T>*>(nullptr));
  agent_proj_.Backward(p, c.agent_proj, dA, grads, static_cast<Mat<T>*>(nullptr));
  road_proj_.Backward(p, c.road_proj, dRd, grads, static_cast<Mat<T>*>(nullptr));
}

void DrivingModel::EncodeTarget(const scene::Scene& scene, const sim::Action& a, float* target) const {
  const int nc = num_curv();
  std::fill(target, target + num_actions(), 0.f);
  int a0, a1, c0, c1;
  double wa, wc;
  TwoHot(opt_.actions.accel_bins, a.accel, &a0, &a1, &wa);
  TwoHot(opt_.actions.curvature_offsets, a.curvature - ReferenceCurvature(scene, opt_.actions), &c0, &c1, &wc);
  target[a0 * nc + c0] += static_cast<float>((1 - wa) * (1 - wc));
  target[a0 * nc + c1] += static_cast<float>((1 - wa) * wc);
  target[a1 * nc + c0] += static_cast<float>(wa * (1 - wc));
  target[a1 * nc + c1] += static_cast<float>(wa * wc);
}

sim::Action DrivingModel::ActionOf(const scene::Scene& scene, int index) const {
  const int nc = num_curv();
  index = std::clamp(index, 0, num_actions() - 1);
  sim::Action a;
  a.accel = opt_.actions.accel_bins[index / nc];
  const double k = ReferenceCurvature(scene, opt_.actions) + opt_.actions.curvature_offsets[index % nc];
  a.curvature = std::clamp(k, -opt_.actions.max_abs_curvature, opt_.actions.max_abs_curvature);
  return a;
}

sim::Action DrivingModel::Decode(const scene::Scene& scene, const ActionProbs& probs, int index) const {
  const int nc = num_curv(), na = static_cast<int>(opt_.actions.accel_bins.size());
  index = std::clamp(index, 0, num_actions() - 1);
  if (opt_.decode == "bin" || static_cast<int>(probs.size()) != num_actions()) return ActionOf(scene, index);
  const int ia = index / nc, ic = index % nc;
  double w = 0, acc = 0, curv = 0;
  for (int i = std::max(0, ia - 1); i <= std::min(na - 1, ia + 1); ++i)
    for (int j = std::max(0, ic - 1); j <= std::min(nc - 1, ic + 1); ++j) {
      const double p = probs[static_cast<size_t>(i * nc + j)];
      w += p;
      acc += p * opt_.actions.accel_bins[i];
      curv += p * opt_.actions.curvature_offsets[j];
    }
  if (!(w > 0)) return ActionOf(scene, index);
  sim::Action a;
  a.accel = acc / w;
  a.curvature = std::clamp(ReferenceCurvature(scene, opt_.actions) + curv / w, -opt_.actions.max_abs_curvature, opt_.actions.max_abs_curvature);
  return a;
}

#define RDAR_DRIVING_INSTANTIATE(T)                                                                           \
  template DrivingBatch<T> DrivingModel::Pack<T>(const std::vector<const scene::Scene*>&) const;              \
  template void DrivingModel::Forward<T>(const nn::Params<T>&, const DrivingBatch<T>&, Mat<T>*, Cache<T>*)   \
      const;                                                                                                  \
  template void DrivingModel::Backward<T>(const nn::Params<T>&, const Cache<T>&, const Mat<T>&,               \
                                          nn::Params<T>*) const;
RDAR_DRIVING_INSTANTIATE(float)
RDAR_DRIVING_INSTANTIATE(double)

// ---- Policy --------------------------------------------------------------------------------

Result<std::shared_ptr<const NeuralDrivingPolicy>> NeuralDrivingPolicy::Create(std::shared_ptr<const DrivingModel> model,
                                                                              nn::Params<float> params) {
  if (!model) return Status::InvalidArgument("NeuralDrivingPolicy: null model");
  if (params.size() != model->layout()->size() || params.layout().ArchHash() != model->arch_hash())
    return Status::Mismatch(fmt::format("driving policy parameters ({} values) do not fit the model (arch {:016x}, {} values)",
                                        params.size(), model->arch_hash(), model->layout()->size()));
  if (!params.AllFinite()) return Status::Corruption("driving policy parameters are not all finite");
  return std::shared_ptr<const NeuralDrivingPolicy>(new NeuralDrivingPolicy(std::move(model), std::move(params)));
}

Status NeuralDrivingPolicy::Distribution(const std::vector<const scene::Scene*>& scenes, std::vector<ActionProbs>* out) const {
  for (size_t i = 0; i < scenes.size(); ++i) {
    if (!scenes[i]) return Status::InvalidArgument(fmt::format("scene {} is null", i));
    const scene::Scene& s = *scenes[i];
    const scene::SceneSpec& sp = model_->spec();
    if (s.ego.size() != static_cast<size_t>(sp.ego_dim()) || s.agent_mask.size() != static_cast<size_t>(sp.max_agents) ||
        s.agents.size() != static_cast<size_t>(sp.max_agents) * sp.agent_dim() || s.road_mask.size() != static_cast<size_t>(sp.max_road) ||
        s.road.size() != static_cast<size_t>(sp.max_road) * sp.road_dim() || s.route_mask.size() != static_cast<size_t>(sp.route_points) ||
        s.route.size() != static_cast<size_t>(sp.route_points) * 2)
      return Status::Mismatch(fmt::format("scene {}: tensor sizes do not match the driving policy's scene spec", i));
  }
  out->assign(scenes.size(), {});
  const int A = num_actions();
  constexpr size_t kChunk = 8;  // measured (driving_bench): larger batches are slower per scene (memory-bound)
  for (size_t b0 = 0; b0 < scenes.size(); b0 += kChunk) {
    const size_t b1 = std::min(scenes.size(), b0 + kChunk);
    std::vector<const scene::Scene*> part(scenes.begin() + b0, scenes.begin() + b1);
    const DrivingBatch<float> in = model_->Pack<float>(part);
    Mat<float> logits;
    model_->Forward<float>(params_, in, &logits, nullptr);
    for (size_t b = b0; b < b1; ++b) {
      const auto row = logits.row(static_cast<Eigen::Index>(b - b0));
      const float mx = row.maxCoeff();
      ActionProbs& p = (*out)[b];
      p.resize(A);
      double z = 0;
      for (int k = 0; k < A; ++k) z += (p[k] = std::exp(row(k) - mx));
      for (int k = 0; k < A; ++k) p[k] = static_cast<float>(p[k] / z);
    }
  }
  return Status::Ok();
}

// ---- File ----------------------------------------------------------------------------------

namespace {
constexpr char kMagic[8] = {'R', 'D', 'A', 'R', 'P', 'I', 'D', '1'};
constexpr uint32_t kFormat = 1;

using Reader = bytes::Reader<std::vector<uint8_t>>;
using bytes::Put;
using bytes::PutStr;
}  // namespace

Status SaveDrivingPolicy(const DrivingModel& model, const nn::Params<float>& params, const std::string& path) {
  if (params.size() != model.layout()->size()) return Status::Mismatch("SaveDrivingPolicy: params do not fit the model");
  std::vector<uint8_t> b;
  b.insert(b.end(), kMagic, kMagic + 8);
  Put<uint32_t>(&b, kFormat);
  PutStr(&b, model.options().ToYaml());
  Put<uint64_t>(&b, model.spec().Hash());
  PutStr(&b, model.layout()->model_type());
  Put<uint64_t>(&b, model.arch_hash());
  Put<uint64_t>(&b, params.size());
  Put<uint64_t>(&b, ChecksumFloats(params.values()));
  const auto* pp = reinterpret_cast<const uint8_t*>(params.data());
  b.insert(b.end(), pp, pp + params.size() * sizeof(float));
  Put<uint64_t>(&b, Checksum64(b.data(), b.size()));
  return WriteFileAtomic(path, b);
}

Result<std::shared_ptr<const NeuralDrivingPolicy>> LoadNeuralDrivingPolicy(const std::string& path, const scene::SceneSpec& spec) {
  RDAR_ASSIGN_OR_RETURN(std::vector<uint8_t> b, ReadFileBytes(path));
  auto corrupt = [&](const std::string& what) { return Status::Corruption(fmt::format("driving policy file '{}': {}", path, what)); };
  if (b.size() < 8 + 4 + 8 || std::memcmp(b.data(), kMagic, 8) != 0) return corrupt("not a driving policy file (bad magic)");
  uint64_t stored = 0;
  std::memcpy(&stored, b.data() + b.size() - 8, 8);
  if (Checksum64(b.data(), b.size() - 8) != stored) return corrupt("file checksum mismatch (truncated or damaged)");
  Reader r{b, 8};
  uint32_t format = 0;
  std::string yaml, model_type;
  uint64_t spec_hash = 0, arch = 0, n = 0, psum = 0;
  if (!r.Get(&format) || format != kFormat) return corrupt(fmt::format("unsupported format {}", format));
  if (!r.GetStr(&yaml) || !r.Get(&spec_hash) || !r.GetStr(&model_type) || !r.Get(&arch) || !r.Get(&n) || !r.Get(&psum))
    return corrupt("truncated header");
  if (spec_hash != spec.Hash())
    return Status::Mismatch(fmt::format("driving policy file '{}': trained for scene spec {:016x}, caller uses {:016x}", path, spec_hash, spec.Hash()));
  DrivingModelOptions opt;
  try {
    YAML::Node node = YAML::Load(yaml);
    ConfigSection sec(node, path + " (embedded options)");
    RDAR_RETURN_IF_ERROR(LoadAndValidate(sec, &opt));
  } catch (const std::exception& e) {
    return corrupt(std::string("embedded options do not parse: ") + e.what());
  }
  RDAR_ASSIGN_OR_RETURN(std::shared_ptr<const DrivingModel> model, DrivingModel::Create(opt, spec));
  // Compared as a count (n * 4 can wrap around for a crafted n and "fit").
  if (b.size() < r.pos + 8 || n != (b.size() - r.pos - 8) / sizeof(float) || (b.size() - r.pos - 8) % sizeof(float) != 0)
    return corrupt("parameter block has the wrong length");
  WeightSnapshotData snap;
  snap.model_name = model_type;
  snap.arch_hash = arch;
  snap.checksum = psum;
  snap.params.resize(n);
  r.Get(snap.params.data(), n * sizeof(float));
  // The one accept path of weights (model, architecture against the model the options rebuild, size, checksum).
  nn::Params<float> params(model->layout());
  if (Status st = nn::ImportSnapshot(snap, &params); !st.ok()) return st.WithContext(fmt::format("driving policy file '{}'", path));
  return NeuralDrivingPolicy::Create(std::move(model), std::move(params));
}

Result<std::shared_ptr<const DrivingPolicy>> LoadDrivingPolicy(const std::string& path, const scene::SceneSpec& spec) {
  RDAR_ASSIGN_OR_RETURN(auto p, LoadNeuralDrivingPolicy(path, spec));
  return std::shared_ptr<const DrivingPolicy>(std::move(p));
}

}  // namespace rdar::driving
