#include "common/driving/rollout.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

namespace rdar::driving {

namespace {
std::vector<int> RandomK(const scene::Scene& s, int k, std::mt19937_64* rng) {
  std::vector<int> present;
  for (size_t i = 0; i < s.agent_mask.size(); ++i)
    if (s.agent_mask[i]) present.push_back(static_cast<int>(i));
  if (k >= static_cast<int>(present.size())) return present;
  std::shuffle(present.begin(), present.end(), *rng);
  present.resize(std::max(0, k));
  return present;
}
}  // namespace

Result<EpisodeOutcome> RunEpisode(sim::Simulator* sim, sim::EpisodeRequest request, const DrivingPolicy* policy,
                                  const RolloutOptions& o, const StepCallback& on_step) {
  if (o.driver == Driver::kPolicy && !policy) return Status::InvalidArgument("RunEpisode: driver 'policy' needs a policy");
  request.mode = o.driver == Driver::kLog ? sim::EgoMode::kLog : sim::EgoMode::kPolicy;
  RDAR_ASSIGN_OR_RETURN(sim::StepResult cur, sim->Reset(request));
  std::mt19937_64 rng(o.seed * 0x9E3779B97F4A7C15ull + 12345);
  std::normal_distribution<double> N01(0, 1);
  std::uniform_real_distribution<double> U(0, 1);
  sim::Action noise;
  int hold = 0;
  EpisodeOutcome out;
  double agents = 0;
  std::vector<ActionProbs> probs;
  while (!cur.done) {
    agents += cur.scene.num_agents();
    sim::Action act;
    switch (o.driver) {
      case Driver::kLog: break;
      case Driver::kExpert: {
        if (hold <= 0) {
          hold = 1 + static_cast<int>(U(rng) * 10);
          noise = U(rng) < o.noise_prob ? sim::Action{o.noise_accel_mps2 * N01(rng), o.noise_curvature * N01(rng)} : sim::Action{};
        }
        --hold;
        act = {cur.expert_action.accel + noise.accel, cur.expert_action.curvature + noise.curvature};
        break;
      }
      case Driver::kPolicy: {
        if (o.beta > 0 && U(rng) < o.beta) {
          act = cur.expert_action;
          break;
        }
        const scene::Scene* sc = &cur.scene;
        scene::Scene vis;
        if (o.visible_k >= 0) {
          vis = ApplyVisibility(cur.scene, RandomK(cur.scene, o.visible_k, &rng));
          sc = &vis;
        }
        RDAR_RETURN_IF_ERROR(policy->Distribution({sc}, &probs));
        act = DriveAction(*policy, *sc, probs[0], o.choice, &rng);
        break;
      }
    }
    act.accel = std::clamp(act.accel, o.clip_accel_min, o.clip_accel_max);
    act.curvature = std::clamp(act.curvature, -o.clip_curvature, o.clip_curvature);
    RDAR_ASSIGN_OR_RETURN(sim::StepResult next, sim->Step(act));
    ++out.steps;
    if (next.events.collision) {
      const int ad = static_cast<int>(cur.scene.agents.size() / std::max<size_t>(1, cur.scene.agent_mask.size()));
      double best = 1e18;
      for (size_t i = 0; i < cur.scene.agent_mask.size(); ++i) {
        if (!cur.scene.agent_mask[i]) continue;
        const float* f = cur.scene.agent(static_cast<int>(i), ad);
        const double d = std::hypot(f[scene::kAgX], f[scene::kAgY]);
        if (d < best) {
          best = d;
          out.hit_x = f[scene::kAgX];
          out.hit_y = f[scene::kAgY];
          out.hit_type = scene::AgentTypeOf(f);
        }
      }
      out.hit_ego_speed = cur.scene.ego[scene::kEgoSpeed];
    }
    if (on_step) RDAR_RETURN_IF_ERROR(on_step(cur, o.driver == Driver::kLog ? next.applied_action : act, next));
    cur = std::move(next);
  }
  out.summary = sim->Summary();
  out.mean_agents = agents / std::max(1, out.steps);
  return out;
}

Rate WilsonRate(int hits, int n) {
  Rate r;
  r.hits = hits;
  r.n = n;
  if (n == 0) return r;
  const double z = 1.959964, p = static_cast<double>(hits) / n, z2 = z * z;
  const double c = (p + z2 / (2 * n)) / (1 + z2 / n);
  const double h = z * std::sqrt(p * (1 - p) / n + z2 / (4.0 * n * n)) / (1 + z2 / n);
  r.lo = std::max(0.0, c - h);
  r.hi = std::min(1.0, c + h);
  return r;
}

MeanCi MeanInterval(const std::vector<double>& v) {
  MeanCi m;
  m.n = static_cast<int>(v.size());
  if (v.empty()) return m;
  double s = 0, s2 = 0;
  for (double x : v) s += x;
  m.mean = s / v.size();
  for (double x : v) s2 += (x - m.mean) * (x - m.mean);
  const double sd = v.size() > 1 ? std::sqrt(s2 / (v.size() - 1)) : 0.0;
  const double h = 1.959964 * sd / std::sqrt(static_cast<double>(v.size()));
  m.lo = m.mean - h;
  m.hi = m.mean + h;
  return m;
}

ConditionMetrics Summarize(const std::vector<EvalEpisode>& eps, double min_log_progress_m) {
  ConditionMetrics m;
  m.episodes = static_cast<int>(eps.size());
  int c = 0, off = 0, red = 0, stop = 0;
  std::vector<double> comfort, ratio, prog;
  for (const EvalEpisode& e : eps) {
    c += e.summary.collision;
    off += e.summary.off_road;
    red += e.summary.red_light;
    stop += e.summary.stop_line;
    comfort.push_back(e.summary.comfort_mean);
    prog.push_back(e.summary.progress_m);
    if (e.log_ran_out && e.log_progress_m >= min_log_progress_m) ratio.push_back(e.summary.progress_m / e.log_progress_m);
  }
  const int n = m.episodes;
  m.collision = WilsonRate(c, n);
  m.off_road = WilsonRate(off, n);
  m.red_light = WilsonRate(red, n);
  m.stop_line = WilsonRate(stop, n);
  m.comfort = MeanInterval(comfort);
  m.progress_ratio = MeanInterval(ratio);
  m.progress_m = MeanInterval(prog);
  return m;
}

}  // namespace rdar::driving
