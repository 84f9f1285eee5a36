// driving_bench: π^D forward time per scene against the number of visible agents (1..128), at
// batch 1 and batched (64 scenes per call), with the implied cost of the attribution baseline
// (N + 1 passes per step, run as one call, chunked by 64) — all measured in the same run. Default model options.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <functional>
#include <random>
#include <vector>

#include "common/driving/policy_model.h"
#include "common/nn/threading.h"
#include "common/sim/fake_simulator.h"

using namespace rdar;
using namespace rdar::driving;

namespace {
double Seconds(const std::function<void()>& f, int reps) {
  std::vector<double> t;
  for (int r = 0; r < reps; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    f();
    t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];  // median
}
}  // namespace

int main() {
  nn::TuneAllocatorForLargeTensors();
  sim::SimOptions so;
  auto sim = sim::FakeSimulator::Create(so).value();
  const scene::Scene base = sim->Reset({"fake", 1}).value().scene;  // real road and route tokens
  auto model = DrivingModel::Create(DrivingModelOptions{}, so.scene).value();
  auto pol = NeuralDrivingPolicy::Create(model, model->InitParams()).value();
  const int ad = so.scene.agent_dim();
  int roads = 0;
  for (auto m : base.road_mask) roads += m;
  std::printf("pi^D forward (%s), road tokens %d, median of repeats, 1 thread\n", model->layout()->Summary().c_str(), roads);
  std::printf("| visible agents N | batch 1 [us/scene] | batch 8 [us/scene] | batch 64 [us/scene] | best batched speed-up | attribution N+1 passes [ms/step] |\n");
  std::printf("|---|---|---|---|---|---|\n");
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<float> U(-1, 1);
  for (int n : {1, 2, 4, 8, 16, 32, 64, 128}) {
    scene::Scene s = base;
    std::fill(s.agents.begin(), s.agents.end(), 0.f);
    std::fill(s.agent_mask.begin(), s.agent_mask.end(), 0);
    std::fill(s.agent_ids.begin(), s.agent_ids.end(), -1);
    for (int i = 0; i < n; ++i) {
      float* f = s.agent(i, ad);
      f[scene::kAgX] = 50 * U(rng);
      f[scene::kAgY] = 50 * U(rng);
      const float h = 3.14f * U(rng);
      f[scene::kAgCosH] = std::cos(h);
      f[scene::kAgSinH] = std::sin(h);
      f[scene::kAgVx] = 10 * U(rng);
      f[scene::kAgLength] = 4.5f;
      f[scene::kAgWidth] = 1.8f;
      f[scene::kAgType0] = 1.f;
      s.agent_mask[i] = 1;
      s.agent_ids[i] = i;
    }
    std::vector<ActionProbs> out;
    const scene::Scene* one = &s;
    const int reps1 = 200;
    const double t1 = Seconds([&] { (void)pol->Distribution({one}, &out); }, reps1);
    std::vector<const scene::Scene*> batch8(8, &s), batch(64, &s);
    const double t8 = Seconds([&] { (void)pol->Distribution(batch8, &out); }, 40) / 8;
    const double t64 = Seconds([&] { (void)pol->Distribution(batch, &out); }, 15) / 64;
    // Attribution: the full scene plus N leave-one-out scenes, one batched call.
    std::vector<scene::Scene> loo;
    loo.reserve(n);
    std::vector<int> vis;
    for (int i = 0; i < n; ++i) {
      vis.clear();
      for (int j = 0; j < n; ++j)
        if (j != i) vis.push_back(j);
      loo.push_back(ApplyVisibility(s, vis));
    }
    std::vector<const scene::Scene*> attr = {&s};
    for (auto& l : loo) attr.push_back(&l);
    const double ta = Seconds([&] { (void)pol->Distribution(attr, &out); }, 7);
    std::printf("| %d | %.1f | %.1f | %.1f | %.2fx | %.2f |\n", n, 1e6 * t1, 1e6 * t8, 1e6 * t64, t1 / std::min(t8, t64), 1e3 * ta);
  }
  return 0;
}
