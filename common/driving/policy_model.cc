#include "common/driving/policy_model.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include <fmt/format.h>

namespace rdar::driving {

using nn::Mask;
using nn::Mat;

namespace {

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
    const scene::RouteFrame frame(s);
    const InteractionFeatures inter = ComputeInteractionFeatures(s, frame, opt_.corridor, opt_.idm);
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

}  // namespace rdar::driving
