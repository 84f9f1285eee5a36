// RDAR learning-core benchmark: learner samples/s (unroll steps per second) per scorer
// architecture at N = 128, unroll 32, batch 8–64, with achieved GFLOP/s against the Eigen float
// GEMM peak measured in the same run, on the same number of threads; and scorer inference time
// per scene against N (one forward pass per scene whatever N, vs N+1 driving-policy passes for
// attribution).
// FLOPs are counted from the shapes of the products the update executes (forward and backward:
// every Linear's x·W, dW = xᵀ·dy and dx = dy·Wᵀ where an input gradient is needed, and the
// attention products Q·Kᵀ, A·V and their four backward products; element-wise work is not
// counted), over every token slot of every scene of the batch (final scenes of truncated episodes
// included), i.e. what the learner computes, not a multiple of a forward estimate.
// Usage: rdar_bench [--quick] [--threads n] [--arch a,b,...] [--batches 8,16,...] [--repeats r]
//                   [--no-inference]. Prints tables on stdout.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "common/rl/learner.h"
#include "common/rl/unroll_testing.h"

using namespace rdar;
using namespace rdar::rl;
using Clock = std::chrono::steady_clock;

static double Seconds(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

static double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n == 0 ? 0.0 : (n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]));
}

// Best GFLOP/s of float GEMMs (C = A·B, row-major as the model's matrices) over shapes where
// Eigen is at its best (large square) and the tall-skinny shapes the model runs, on the calling
// thread with Eigen's own thread count (1 without OpenMP).
static double GemmPeak(double seconds_per_shape = 0.3) {
  using M = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  double best = 0;
  const int shapes[][3] = {{512, 512, 512}, {1024, 1024, 256}, {4224, 64, 64}, {4224, 64, 128}, {4224, 128, 64}};
  for (const auto& s : shapes) {
    M a = M::Random(s[0], s[1]), b = M::Random(s[1], s[2]), c(s[0], s[2]);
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

// Executed FLOPs of one scene's forward + backward in the learner (see the header comment).
static double TrainFlopsPerScene(const ModelOptions& o, const scene::SceneSpec& spec) {
  const double d = o.d_model, h = o.mlp_hidden, hh = o.head_hidden, M = o.latent_tokens;
  const double N = spec.max_agents, L = spec.max_road;
  // Linear of `rows` × in → out: forward, dW, and dx if needed.
  auto lin = [](double rows, double in, double out, bool dx) { return 2 * rows * in * out * (dx ? 3 : 2); };
  auto mlp2 = [&](double rows, double in, double mid, double out, bool dx) {
    return lin(rows, in, mid, dx) + lin(rows, mid, out, true);
  };
  auto attn = [&](double tq, double tk) { return 12 * tq * tk * d; };  // QKᵀ, AV; dV, dA, dQ, dK
  auto block = [&](double tq, double tk) {  // q, o on queries; k, v on keys; MLP on queries
    return 2 * lin(tq, d, d, true) + 2 * lin(tk, d, d, true) + attn(tq, tk) + mlp2(tq, d, h, d, true);
  };
  double f = 0;
  f += mlp2(N, kAgentInputs, d, d, false) + mlp2(1, spec.ego_dim(), d, d, false);
  f += block(N + 1, N + 1);                                                         // agent encoder
  f += mlp2(L, spec.road_dim(), d, d, false) + mlp2(1, 3.0 * spec.route_points, d, d, false);
  f += block(M, N + L + 2) + block(M, M);                                           // scene encoder
  if (o.arch == "full_scene" || o.arch == "c") f += block(N, M);                   // reprojection
  f += mlp2(N, d, hh, 1, true) + mlp2(1, d, hh, 1, true);                          // score, value heads
  return f;
}

static std::vector<std::string> SplitList(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) out.push_back(item);
  return out;
}

int main(int argc, char** argv) {
  bool quick = false, inference = true;
  int threads = 1, repeats = 3;
  std::vector<std::string> archs = {"agent_features", "agent_encoder", "full_scene"};
  std::vector<int> batches = {8, 16, 32, 64};
  bool batches_given = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s needs a value (see --help)\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--help" || a == "-h") {
      std::printf(
          "rdar_bench: RDAR learner throughput (samples/s, GFLOP/s, fraction of the same run's Eigen GEMM peak)\n"
          "per scorer architecture and batch, and scorer inference time against N.\n"
          "  --quick            batch 8 only, one repeat, shorter inference timing\n"
          "  --threads n        learner worker threads (learner.threads; default 1). The GEMM peak is\n"
          "                     always single-thread; with n > 1 the ratio is against n x that peak\n"
          "  --arch a,b,...     architectures (default agent_features,agent_encoder,full_scene)\n"
          "  --batches 8,16,..  unrolls per update (default 8,16,32,64)\n"
          "  --repeats r        timed updates per row; the median is reported (default 3)\n"
          "  --no-inference     skip the inference table\n");
      return 0;
    } else if (a == "--quick") {
      quick = true;
    } else if (a == "--threads") {
      threads = std::atoi(next().c_str());
    } else if (a == "--arch") {
      archs = SplitList(next());
    } else if (a == "--batches") {
      batches.clear();
      for (const auto& b : SplitList(next())) batches.push_back(std::atoi(b.c_str()));
      batches_given = true;
    } else if (a == "--repeats") {
      repeats = std::max(1, std::atoi(next().c_str()));
    } else if (a == "--no-inference") {
      inference = false;
    } else {
      std::fprintf(stderr, "unknown argument '%s' (see --help)\n", a.c_str());
      return 2;
    }
  }
  if (quick) {
    if (!batches_given) batches = {8};
    repeats = 1;
  }
  if (threads < 1 || batches.empty()) {
    std::fprintf(stderr, "--threads must be >= 1 and --batches non-empty\n");
    return 2;
  }
  const double peak0 = GemmPeak();
  std::printf("Eigen float GEMM peak (this run, single thread: %d Eigen thread(s), best of 512^3, 1024x1024x256 and\n"
              "the model's tall shapes 4224x64x64|128, 4224x128x64): %.2f GFLOP/s\n\n",
              Eigen::nbThreads(), peak0);

  // ---- Learner throughput ----
  scene::SceneSpec spec;  // N = 128 defaults
  const int T = 32;
  std::printf("Learner update (forward + loss + backward + Adam), N=%d, unroll T=%d, default model (d=64, 4 heads,\n"
              "8 latents), %d learner thread(s); median of %d update(s) per row.\n",
              spec.max_agents, T, threads, repeats);
  std::printf("FLOPs: the executed products of forward + backward over every token slot (see the source header).\n"
              "The GEMM peak is re-measured right before and after each row (the machine is shared); 'vs peak' is\n"
              "achieved GFLOP/s / (threads x mean single-thread peak of those two measurements).\n");
  std::printf("%-15s %5s %10s %10s %10s %10s %10s %9s\n", "arch", "batch", "s/update", "samples/s", "GFLOP/upd",
              "GFLOP/s", "peak", "vs peak");
  for (const std::string& arch : archs) {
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
    const int max_b = *std::max_element(batches.begin(), batches.end());
    for (int b = 0; b < max_b; ++b) {
      testing::RandomUnrollOptions o;
      o.T = T;
      o.k_max = 16;
      o.p_done = 0.02;
      o.arch_hash = L.model().arch_hash();
      pool.push_back(testing::MakeRandomUnroll(spec, o, 1000 + b));
    }
    const double flops_per_scene = TrainFlopsPerScene(mo, spec);
    for (int B : batches) {
      std::vector<const Unroll*> batch;
      double scenes = 0;
      for (int b = 0; b < B; ++b) {
        batch.push_back(&pool[b]);
        scenes += static_cast<double>(pool[b].scenes.size() + pool[b].final_scenes.size());
      }
      L.TrainOn(batch);  // warm-up (allocator, caches)
      const double peak_before = GemmPeak(0.1);
      std::vector<double> dts;
      for (int r = 0; r < repeats; ++r) dts.push_back(L.TrainOn(batch).seconds);
      const double dt = Median(dts);
      const double flops = scenes * flops_per_scene;
      const double gflops = flops / dt / 1e9;
      const double peak = 0.5 * (peak_before + GemmPeak(0.1));
      std::printf("%-15s %5d %10.3f %10.1f %10.2f %10.2f %10.2f %8.1f%%\n", arch.c_str(), B, dt, B * T / dt,
                  flops / 1e9, gflops, peak, 100.0 * gflops / (threads * peak));
      std::fflush(stdout);
    }
  }
  if (!inference) return 0;

  // ---- Scorer inference vs N ----
  std::printf("\nScorer inference (scores only, want_values = false), all N agents present\n");
  std::printf("%-15s %5s %14s %14s %12s %12s %10s\n", "arch", "N", "us/scene (B=1)", "us/scene (B=32)", "MFLOP/scene",
              "GFLOP/s B=32", "vs peak");
  std::vector<int> Ns = quick ? std::vector<int>{32, 128} : std::vector<int>{16, 32, 64, 128, 256};
  for (const std::string& arch : archs) {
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
      std::printf("%-15s %5d %14.1f %14.1f %12.2f %12.2f %9.1f%%\n", arch.c_str(), N, t1 * 1e6, t32 * 1e6, mf,
                  mf / 1e3 / t32, 100.0 * mf / 1e3 / t32 / pk);
      std::fflush(stdout);
    }
  }
  const double peak1 = GemmPeak();
  std::printf("\nEigen float GEMM peak at the end of the run: %.2f GFLOP/s (start %.2f)\n", peak1, peak0);
  return 0;
}
