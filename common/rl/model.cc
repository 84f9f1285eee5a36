#include "common/rl/model.h"

#include <stdexcept>

#include <fmt/format.h>

namespace rdar::rl {

using nn::Mask;
using nn::Mat;

Result<ScorerArch> ParseScorerArch(const std::string& s) {
  if (s == "agent_features" || s == "a") return ScorerArch::kAgentFeatures;
  if (s == "agent_encoder" || s == "b") return ScorerArch::kAgentEncoder;
  if (s == "full_scene" || s == "c") return ScorerArch::kFullScene;
  return Status::InvalidArgument(fmt::format(
      "key 'arch' = '{}': expected agent_features | agent_encoder | full_scene (or a | b | c)", s));
}

const char* ScorerArchName(ScorerArch a) {
  switch (a) {
    case ScorerArch::kAgentFeatures: return "agent_features";
    case ScorerArch::kAgentEncoder: return "agent_encoder";
    case ScorerArch::kFullScene: return "full_scene";
  }
  return "?";
}

Status ModelOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("arch", &arch));
  RDAR_RETURN_IF_ERROR(s.Read("d_model", &d_model));
  RDAR_RETURN_IF_ERROR(s.Read("heads", &heads));
  RDAR_RETURN_IF_ERROR(s.Read("mlp_hidden", &mlp_hidden));
  RDAR_RETURN_IF_ERROR(s.Read("latent_tokens", &latent_tokens));
  RDAR_RETURN_IF_ERROR(s.Read("head_hidden", &head_hidden));
  RDAR_RETURN_IF_ERROR(s.Read("init_seed", &init_seed));
  return Status::Ok();
}

Status ModelOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(ParseScorerArch(arch).status());
  RDAR_RETURN_IF_ERROR(CheckRange("d_model", d_model, 2, 4096));
  RDAR_RETURN_IF_ERROR(CheckRange("heads", heads, 1, 64));
  if (d_model % heads != 0)
    return Status::InvalidArgument(fmt::format("key 'heads' = {}: must divide d_model = {}", heads, d_model));
  RDAR_RETURN_IF_ERROR(CheckRange("mlp_hidden", mlp_hidden, 1, 65536));
  RDAR_RETURN_IF_ERROR(CheckRange("latent_tokens", latent_tokens, 1, 1024));
  RDAR_RETURN_IF_ERROR(CheckRange("head_hidden", head_hidden, 1, 65536));
  return Status::Ok();
}

template <typename T>
SceneBatch<T> PackScenes(const scene::SceneSpec& spec, const std::vector<const scene::Scene*>& scenes) {
  // Scales and the route-relative agent features from the scene's one feature table.
  const auto& ego_table = scene::EgoFeatures();
  const auto& agent_table = scene::AgentFeatures();
  const auto& route_table = scene::AgentRouteFeatures();
  const scene::FeatureInfo &road_pt = scene::RoadPointFeature(), &road_w = scene::RoadWidthFeature(),
                           &route_pt = scene::RoutePointFeature();
  const scene::CorridorRule corridor;
  const int B = static_cast<int>(scenes.size());
  const int N = spec.max_agents, L = spec.max_road, R = spec.route_points;
  const int ed = spec.ego_dim(), ad = spec.agent_dim(), rd = spec.road_dim();
  SceneBatch<T> out;
  out.batch = B;
  out.ego.resize(B, ed);
  const int ai = kAgentInputs;
  out.agents.setZero(static_cast<Eigen::Index>(B) * N, ai);
  out.agent_mask.resize(B, N);
  out.road.resize(static_cast<Eigen::Index>(B) * L, rd);
  out.road_mask.resize(B, L);
  out.route.resize(B, 3 * R);
  for (int b = 0; b < B; ++b) {
    const scene::Scene& s = *scenes[b];
    for (int f = 0; f < ed; ++f) out.ego(b, f) = static_cast<T>(ego_table[f].Input(s.ego[f]));
    const scene::RouteFrame frame(s);
    for (int i = 0; i < N; ++i) {
      if (!s.agent_mask[i]) continue;  // absent slots stay zero
      T* o = out.agents.data() + (static_cast<size_t>(b) * N + i) * ai;
      const float* f = s.agent(i, ad);
      for (int k = 0; k < ad; ++k) o[k] = static_cast<T>(agent_table[k].Input(f[k]));
      double on_route[scene::kAgentRouteDim];
      frame.AgentOnRoute(s, i, corridor, on_route);
      for (int k = 0; k < scene::kAgentRouteDim; ++k) o[ad + k] = static_cast<T>(route_table[k].Input(on_route[k]));
    }
    T* rp = out.road.data() + static_cast<size_t>(b) * L * rd;
    for (size_t i = 0; i < static_cast<size_t>(L) * rd; ++i) {
      const int f = static_cast<int>(i % rd);
      rp[i] = static_cast<T>(f < 2 * spec.road_points ? road_pt.Input(s.road[i])
                             : f == spec.road_width_index() ? road_w.Input(s.road[i])
                                                             : static_cast<double>(s.road[i]));
    }
    for (int i = 0; i < N; ++i) out.agent_mask(b, i) = s.agent_mask[i];
    for (int i = 0; i < L; ++i) out.road_mask(b, i) = s.road_mask[i];
    for (int i = 0; i < R; ++i) {
      const bool m = s.route_mask[i] != 0;
      out.route(b, 3 * i) = m ? static_cast<T>(route_pt.Input(s.route[2 * i])) : T(0);
      out.route(b, 3 * i + 1) = m ? static_cast<T>(route_pt.Input(s.route[2 * i + 1])) : T(0);
      out.route(b, 3 * i + 2) = m ? T(1) : T(0);
    }
  }
  return out;
}

RdarModel::RdarModel(const ModelOptions& o, const scene::SceneSpec& spec, ScorerArch arch)
    : options_(o), spec_(spec), arch_(arch) {
  layout_ = std::make_shared<nn::ParamLayout>(std::string("rdar_") + ScorerArchName(arch));
  nn::ParamLayout* L = layout_.get();
  const int d = o.d_model;
  const auto relu = nn::Activation::kReLU;
  ego_proj_ = nn::MLP(L, "ego_proj", {spec.ego_dim(), d, d}, relu);
  agent_proj_ = nn::MLP(L, "agent_proj", {kAgentInputs, d, d}, relu);
  road_proj_ = nn::MLP(L, "road_proj", {spec.road_dim(), d, d}, relu);
  route_proj_ = nn::MLP(L, "route_proj", {3 * spec.route_points, d, d}, relu);
  agent_enc_ = nn::TransformerBlock(L, "agent_enc", d, o.heads, o.mlp_hidden);
  latents_ = nn::LearnedTokens(L, "latents", o.latent_tokens, d);
  scene_cross_ = nn::TransformerBlock(L, "scene_cross", d, o.heads, o.mlp_hidden, nn::Activation::kGELU, d);
  scene_self_ = nn::TransformerBlock(L, "scene_self", d, o.heads, o.mlp_hidden);
  if (arch == ScorerArch::kFullScene)
    reproject_ = nn::TransformerBlock(L, "reproject", d, o.heads, o.mlp_hidden, nn::Activation::kGELU, d);
  // Small last layers: initial scores near 0 (uniform p) and values near 0.
  score_head_ = nn::MLP(L, "score_head", {d, o.head_hidden, 1}, relu, false, 0.1f);
  value_head_ = nn::MLP(L, "value_head", {d, o.head_hidden, 1}, relu, false, 0.1f);
}

Result<std::shared_ptr<const RdarModel>> RdarModel::Create(const ModelOptions& options, const scene::SceneSpec& spec) {
  RDAR_RETURN_IF_ERROR(options.Validate());
  RDAR_RETURN_IF_ERROR(spec.Validate());
  RDAR_ASSIGN_OR_RETURN(ScorerArch arch, ParseScorerArch(options.arch));
  try {
    return std::shared_ptr<const RdarModel>(new RdarModel(options, spec, arch));
  } catch (const std::exception& e) {
    return Status::InvalidArgument(std::string("building the RDAR model: ") + e.what());
  }
}

nn::Params<float> RdarModel::InitParams() const {
  nn::Params<float> p(layout_);
  p.InitFromSeed(options_.init_seed);
  return p;
}

template <typename T>
void RdarModel::Forward(const nn::Params<T>& p, const SceneBatch<T>& in, Mat<T>* logits, Mat<T>* values,
                        Cache<T>* c, bool want_values) const {
  const int B = in.batch, N = spec_.max_agents, L = spec_.max_road;
  const Mask none;  // all present
  auto score = [&](const Mat<T>& emb) {
    Mat<T> s;
    score_head_.Forward(p, emb, &s, c ? &c->score_head : nullptr);
    logits->resize(B, N);
    for (int b = 0; b < B; ++b)
      for (int i = 0; i < N; ++i) (*logits)(b, i) = in.agent_mask(b, i) ? s(static_cast<Eigen::Index>(b) * N + i, 0) : T(0);
  };
  if (c) {
    c->batch = B;
    c->agent_mask = in.agent_mask;
    c->has_values = want_values;
  }
  Mat<T> A0;
  agent_proj_.Forward(p, in.agents, &A0, c ? &c->agent_proj : nullptr);
  if (arch_ == ScorerArch::kAgentFeatures) {
    score(A0);
    if (!want_values) return;
  }
  Mat<T> E, X, H, E1, A1;
  ego_proj_.Forward(p, in.ego, &E, c ? &c->ego_proj : nullptr);
  Mask enc_mask = nn::ConcatMasks({&none, &in.agent_mask}, {1, N}, B);
  nn::ConcatTokens<T>({&E, &A0}, B, &X);
  agent_enc_.Forward(p, B, X, enc_mask, &H, c ? &c->agent_enc : nullptr);
  nn::SplitTokens<T>(H, B, {1, N}, {&E1, &A1});
  if (arch_ == ScorerArch::kAgentEncoder) {
    score(A1);
    if (!want_values) return;
  }
  Mat<T> R, Rt, ctx, Z0, Z1, Z2;
  road_proj_.Forward(p, in.road, &R, c ? &c->road_proj : nullptr);
  route_proj_.Forward(p, in.route, &Rt, c ? &c->route_proj : nullptr);
  nn::ConcatTokens<T>({&E1, &A1, &R, &Rt}, B, &ctx);
  Mask ctx_mask = nn::ConcatMasks({&none, &in.agent_mask, &in.road_mask, &none}, {1, N, L, 1}, B);
  latents_.Forward(p, B, &Z0);
  scene_cross_.Forward(p, B, Z0, ctx, ctx_mask, &Z1, c ? &c->scene_cross : nullptr);
  scene_self_.Forward(p, B, Z1, none, &Z2, c ? &c->scene_self : nullptr);
  if (arch_ == ScorerArch::kFullScene) {
    Mat<T> A2;
    reproject_.Forward(p, B, A1, Z2, none, &A2, c ? &c->reproject : nullptr);
    score(A2);
  }
  if (!want_values) return;
  Mat<T> P;
  nn::MaskedMeanPool<T>(Z2, B, none, &P);
  value_head_.Forward(p, P, values, c ? &c->value_head : nullptr);
  if (c) {
    c->enc_mask = std::move(enc_mask);
    c->ctx_mask = std::move(ctx_mask);
  }
}

template <typename T>
void RdarModel::Backward(const nn::Params<T>& p, const Cache<T>& c, const Mat<T>& dlogits, const Mat<T>& dvalues,
                         nn::Params<T>* grads) const {
  if (!c.has_values) throw std::logic_error("RdarModel::Backward needs a Forward with want_values = true");
  const int B = c.batch, N = spec_.max_agents, L = spec_.max_road, M = options_.latent_tokens, d = options_.d_model;
  const Mask none;
  // Scores of absent agents are constant 0: no gradient reaches the head there.
  Mat<T> dS(static_cast<Eigen::Index>(B) * N, 1);
  for (int b = 0; b < B; ++b)
    for (int i = 0; i < N; ++i) dS(static_cast<Eigen::Index>(b) * N + i, 0) = c.agent_mask(b, i) ? dlogits(b, i) : T(0);
  Mat<T> dEmb, dP, dZ2, dZ1, dZ0, dctx, dE1, dA1s, dR, dRt, dH, dX, dE, dA0x;
  Mat<T> dA0 = Mat<T>::Zero(static_cast<Eigen::Index>(B) * N, d);
  Mat<T> dA1 = Mat<T>::Zero(static_cast<Eigen::Index>(B) * N, d);
  value_head_.Backward(p, c.value_head, dvalues, grads, &dP);
  nn::MaskedMeanPoolBackward<T>(dP, B, M, none, &dZ2);
  score_head_.Backward(p, c.score_head, dS, grads, &dEmb);
  switch (arch_) {
    case ScorerArch::kAgentFeatures: dA0 += dEmb; break;
    case ScorerArch::kAgentEncoder: dA1 += dEmb; break;
    case ScorerArch::kFullScene: {
      Mat<T> dA1c, dZ2c;
      reproject_.Backward(p, c.reproject, dEmb, grads, &dA1c, &dZ2c);
      dA1 += dA1c;
      dZ2 += dZ2c;
      break;
    }
  }
  scene_self_.Backward(p, c.scene_self, dZ2, grads, &dZ1);
  scene_cross_.Backward(p, c.scene_cross, dZ1, grads, &dZ0, &dctx);
  latents_.Backward<T>(B, dZ0, grads);
  nn::SplitTokens<T>(dctx, B, {1, N, L, 1}, {&dE1, &dA1s, &dR, &dRt});
  road_proj_.Backward(p, c.road_proj, dR, grads, static_cast<Mat<T>*>(nullptr));
  route_proj_.Backward(p, c.route_proj, dRt, grads, static_cast<Mat<T>*>(nullptr));
  dA1 += dA1s;
  nn::ConcatTokens<T>({&dE1, &dA1}, B, &dH);
  agent_enc_.Backward(p, c.agent_enc, dH, grads, &dX);
  nn::SplitTokens<T>(dX, B, {1, N}, {&dE, &dA0x});
  dA0 += dA0x;
  agent_proj_.Backward(p, c.agent_proj, dA0, grads, static_cast<Mat<T>*>(nullptr));
  ego_proj_.Backward(p, c.ego_proj, dE, grads, static_cast<Mat<T>*>(nullptr));
}

double RdarModel::ForwardFlopsPerScene(bool scores_only) const {
  const double d = options_.d_model, h = options_.mlp_hidden, hh = options_.head_hidden, M = options_.latent_tokens;
  const double N = spec_.max_agents, L = spec_.max_road;
  auto mlp2 = [&](double rows, double in, double mid, double out) { return 2 * rows * (in * mid + mid * out); };
  auto self_block = [&](double n) { return 8 * n * d * d + 4 * n * n * d + 4 * n * d * h; };
  auto cross_block = [&](double tq, double tk) { return 4 * tq * d * d + 4 * tk * d * d + 4 * tq * tk * d + 4 * tq * d * h; };
  const double agent = mlp2(N, kAgentInputs, d, d);
  const double score = mlp2(N, d, hh, 1);
  const double enc = mlp2(1, spec_.ego_dim(), d, d) + self_block(N + 1);
  const double scene = mlp2(L, spec_.road_dim(), d, d) + mlp2(1, 3.0 * spec_.route_points, d, d) +
                       cross_block(M, N + L + 2) + self_block(M);
  const double rep = arch_ == ScorerArch::kFullScene ? cross_block(N, M) : 0.0;
  const double value = mlp2(1, d, hh, 1);
  if (scores_only) {
    switch (arch_) {
      case ScorerArch::kAgentFeatures: return agent + score;
      case ScorerArch::kAgentEncoder: return agent + enc + score;
      case ScorerArch::kFullScene: return agent + enc + scene + rep + score;
    }
  }
  return agent + enc + scene + rep + score + value;
}

#define RDAR_MODEL_INSTANTIATE(T)                                                                                  \
  template SceneBatch<T> PackScenes<T>(const scene::SceneSpec&, const std::vector<const scene::Scene*>&);          \
  template void RdarModel::Forward<T>(const nn::Params<T>&, const SceneBatch<T>&, Mat<T>*, Mat<T>*, Cache<T>*,     \
                                      bool) const;                                                                 \
  template void RdarModel::Backward<T>(const nn::Params<T>&, const Cache<T>&, const Mat<T>&, const Mat<T>&,        \
                                       nn::Params<T>*) const;
RDAR_MODEL_INSTANTIATE(float)
RDAR_MODEL_INSTANTIATE(double)

}  // namespace rdar::rl
