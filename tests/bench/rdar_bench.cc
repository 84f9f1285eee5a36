// RDAR learning-core benchmark: learner samples/s (unroll steps per second) per scorer
// architecture at N = 128, unroll 32, batch 8–64, with achieved GFLOP/s against the Eigen float
// GEMM peak measured in the same run; and scorer inference time per scene against N (one forward
// pass per scene whatever N, vs N+1 driving-policy passes for attribution).
// Usage: rdar_bench [--quick] [--threads n]. Prints tables on stdout.
#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "common/rdar/learner.h"
#include "common/rdar/unroll_testing.h"

using namespace rdar;
using namespace rdar::rl;
using Clock = std::chrono::steady_clock;

static double Seconds(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

// Best GFLOP/s of float GEMMs over a few shapes (square, and the tall-skinny shapes the model runs).
static double GemmPeak(double seconds_per_shape = 0.3) {
  double best = 0;
  const int shapes[][3] = {{512, 512, 512}, {4224, 64, 64}, {4224, 64, 128}};
  for (const auto& s : shapes) {
    Eigen::MatrixXf a = Eigen::MatrixXf::Random(s[0], s[1]), b = Eigen::MatrixXf::Random(s[1], s[2]), c(s[0], s[2]);
    c.noalias() = a * b;  // warm-up
    int reps = 0;
    const auto t0 = Clock::now();
    double dt = 0;
    do {
      c.noalias() = a * b;
      ++reps;
      dt = Seconds(t0, Clock::now());
    } while (dt < seconds_per_shape);
    best = std::max(best, 2.0 * s[0] * s[1] * s[2] * reps / dt / 1e9);
  }
  return best;
}

int main(int argc, char** argv) {
  bool quick = false;
  int threads = 1;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--quick")) quick = true;
    else if (!std::strcmp(argv[i], "--threads") && i + 1 < argc) threads = std::atoi(argv[++i]);
  }
  const char* archs[] = {"agent_features", "agent_encoder", "full_scene"};
  const double peak0 = GemmPeak();
  std::printf("Eigen float GEMM peak (this run, %d Eigen thread(s)): %.2f GFLOP/s\n\n", Eigen::nbThreads(), peak0);

  // ---- Learner throughput ----
  scene::SceneSpec spec;  // N = 128 defaults
  const int T = 32;
  std::vector<int> batches = quick ? std::vector<int>{8} : std::vector<int>{8, 16, 32, 64};
  std::printf("Learner update, N=%d, unroll T=%d, default model (d=64, 4 heads, 8 latents), %d worker thread(s)\n",
              spec.max_agents, T, threads);
  std::printf("Executed FLOPs = scoring pass + recompute-with-cache pass + backward (~2x forward) per scene.\n");
  std::printf("The GEMM peak is re-measured right before and after each row (the machine is shared); the\n"
              "ratio is against their mean.\n");
  std::printf("%-15s %5s %10s %10s %10s %10s %10s %9s\n", "arch", "batch", "s/update", "samples/s", "updates/s", "GFLOP/s",
              "peak", "vs peak");
  for (const char* arch : archs) {
    ModelOptions mo;
    mo.arch = arch;
    LearnerOptions lo;
    lo.threads = threads;
    auto created = Learner::Create(lo, mo, spec);
    if (!created.ok()) {
      std::fprintf(stderr, "%s\n", created.status().ToString().c_str());
      return 1;
    }
    Learner& L = **created;
    std::vector<Unroll> pool;
    const int max_b = batches.back();
    for (int b = 0; b < max_b; ++b) {
      testing::RandomUnrollOptions o;
      o.T = T;
      o.k_max = 16;
      o.p_done = 0.02;
      o.arch_hash = L.model().arch_hash();
      pool.push_back(testing::MakeRandomUnroll(spec, o, 1000 + b));
    }
    for (int B : batches) {
      std::vector<const Unroll*> batch;
      for (int b = 0; b < B; ++b) batch.push_back(&pool[b]);
      const int reps = B <= 16 ? 2 : 1;
      const double peak_before = GemmPeak(0.1);
      double dt = 0;
      for (int r = 0; r < reps; ++r) {
        UpdateStats st = L.TrainOn(batch);
        dt += st.seconds;
      }
      dt /= reps;
      const double scenes = B * (T + 1.0);
      const bool recompute = (scenes > lo.max_scenes_per_chunk * lo.threads);
      const double flops = scenes * L.model().ForwardFlopsPerScene() * (recompute ? 4.0 : 3.0);
      const double gflops = flops / dt / 1e9;
      const double peak = 0.5 * (peak_before + GemmPeak(0.1));
      std::printf("%-15s %5d %10.3f %10.1f %10.3f %10.2f %10.2f %8.1f%%\n", arch, B, dt, B * T / dt, 1.0 / dt, gflops,
                  peak, 100.0 * gflops / peak);
      std::fflush(stdout);
    }
  }

  // ---- Scorer inference vs N ----
  std::printf("\nScorer inference (scores only, want_values = false), all N agents present\n");
  std::printf("%-15s %5s %14s %14s %12s %12s %10s\n", "arch", "N", "us/scene (B=1)", "us/scene (B=32)", "MFLOP/scene",
              "GFLOP/s B=32", "vs peak");
  std::vector<int> Ns = quick ? std::vector<int>{32, 128} : std::vector<int>{16, 32, 64, 128, 256};
  for (const char* arch : archs) {
    for (int N : Ns) {
      scene::SceneSpec s2;
      s2.max_agents = N;
      ModelOptions mo;
      mo.arch = arch;
      auto model = RdarModel::Create(mo, s2);
      if (!model.ok()) return 1;
      auto params = (*model)->InitParams();
      testing::RandomUnrollOptions o;
      o.T = 31;
      o.p_done = 0;
      auto u = testing::MakeRandomUnroll(s2, o, 7);
      for (auto& sc : u.scenes)
        for (int i = 0; i < N; ++i) {
          sc.agent_mask[i] = 1;
          sc.agent_ids[i] = i;
        }
      std::vector<const scene::Scene*> one = {&u.scenes[0]}, many;
      for (int i = 0; i < 32; ++i) many.push_back(&u.scenes[i]);
      nn::MatF logits;
      auto time_it = [&](const std::vector<const scene::Scene*>& sc) {
        auto in = PackScenes<float>(s2, sc);
        (*model)->Score(params, in, &logits);
        int reps = 0;
        const auto t0 = Clock::now();
        double dt = 0;
        do {
          auto in2 = PackScenes<float>(s2, sc);
          (*model)->Score(params, in2, &logits);
          ++reps;
          dt = Seconds(t0, Clock::now());
        } while (dt < (quick ? 0.1 : 0.25));
        return dt / reps / sc.size();
      };
      const double pk0 = GemmPeak(0.05);
      const double t1 = time_it(one), t32 = time_it(many);
      const double pk = 0.5 * (pk0 + GemmPeak(0.05));
      const double mf = (*model)->ForwardFlopsPerScene(true) / 1e6;
      std::printf("%-15s %5d %14.1f %14.1f %12.2f %12.2f %9.1f%%\n", arch, N, t1 * 1e6, t32 * 1e6, mf, mf / 1e3 / t32,
                  100.0 * mf / 1e3 / t32 / pk);
      std::fflush(stdout);
    }
  }
  const double peak1 = GemmPeak();
  std::printf("\nEigen float GEMM peak at the end of the run: %.2f GFLOP/s (start %.2f)\n", peak1, peak0);
  return 0;
}
