// Throughput of the nn core's pre-norm transformer block over 128 agent tokens (width 64 and 128,
// batch 1 and 64), forward and forward+backward, as achieved GFLOP/s next to Eigen's own float
// GEMM measured in the same run (ratios measured in one run: the machine is shared and noisy).
// FLOPs count the matrix products only: forward 24·N·D² (q,k,v,o projections and a 4D MLP) +
// 4·B·T²·D (scores and weighted values), N = B·T; forward+backward is 3× that.
// Inference (forward without a cache) and training (forward with cache + backward) are timed with
// the allocator tuned as a service would (TuneAllocatorForLargeTensors).
// Usage: nn_bench [--quick]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <functional>
#include <memory>
#include <random>
#include <vector>

#include "common/nn/nn.h"

namespace {

using rdar::nn::Mat;
using rdar::nn::MatF;
using Clock = std::chrono::steady_clock;

double g_min_seconds = 0.4;  // per measurement

// Best (minimum) seconds per call of fn over repeated runs lasting >= g_min_seconds in total.
double TimeIt(const std::function<void()>& fn) {
  fn();  // warm-up (allocations, caches)
  double best = 1e30, total = 0;
  int runs = 0;
  while (total < g_min_seconds || runs < 5) {
    const auto t0 = Clock::now();
    fn();
    const double s = std::chrono::duration<double>(Clock::now() - t0).count();
    best = std::min(best, s);
    total += s;
    ++runs;
  }
  return best;
}

MatF Rand(int r, int c, std::mt19937* rng) {
  std::normal_distribution<float> n(0.f, 1.f);
  MatF m(r, c);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = n(*rng);
  return m;
}

// Eigen float GEMM C = A·B of m×k by k×n, GFLOP/s.
double GemmGflops(int m, int k, int n, std::mt19937* rng) {
  const MatF a = Rand(m, k, rng), b = Rand(k, n, rng);
  MatF c(m, n);
  const double s = TimeIt([&] { c.noalias() = a * b; });
  return 2.0 * m * k * n / s / 1e9;
}

struct Row {
  int d, batch, threads;
  double fwd_ms, fwd_gf, fb_ms, fb_gf;
};

Row RunBlock(int d, int batch, int threads, std::mt19937* rng) {
  const int tokens = 128, heads = 4;
  auto layout = std::make_shared<rdar::nn::ParamLayout>("bench_block");
  rdar::nn::TransformerBlock block(layout.get(), "block", d, heads, 4 * d, rdar::nn::Activation::kGELU);
  rdar::nn::Params<float> p(layout);
  p.InitFromSeed(1);
  const MatF x = Rand(batch * tokens, d, rng);
  // Realistic masks: about 3/4 of the agent slots present.
  rdar::nn::Mask mask(batch, tokens);
  for (int b = 0; b < batch; ++b)
    for (int t = 0; t < tokens; ++t) mask(b, t) = (t * 7 + b) % 4 != 0;
  const double n = static_cast<double>(batch) * tokens;
  const double fwd_flops = 24.0 * n * d * d + 4.0 * batch * tokens * tokens * d;

  rdar::nn::ThreadPool pool(threads);
  const int workers = pool.size();
  std::vector<rdar::nn::Params<float>> grads(workers, rdar::nn::Params<float>(layout));
  std::vector<rdar::nn::TransformerBlock::Cache<float>> caches(workers);
  std::vector<MatF> ys(workers), dxs(workers), xs(workers), dys(workers);
  std::vector<rdar::nn::Mask> masks(workers);
  // Pre-split the batch per worker (as a learner would), so the timing is the block alone.
  pool.ParallelFor(batch, [&](int w, int b0, int b1) {
    xs[w] = x.middleRows(static_cast<Eigen::Index>(b0) * tokens, static_cast<Eigen::Index>(b1 - b0) * tokens);
    masks[w] = mask.middleRows(b0, b1 - b0);
    dys[w] = MatF::Constant(xs[w].rows(), d, 1e-3f);
  });
  auto forward = [&] {
    pool.ParallelFor(batch, [&](int w, int b0, int b1) {
      block.Forward(p, b1 - b0, xs[w], masks[w], &ys[w], nullptr);  // inference: no cache
    });
  };
  auto forward_backward = [&] {
    pool.ParallelFor(batch, [&](int w, int b0, int b1) {
      block.Forward(p, b1 - b0, xs[w], masks[w], &ys[w], &caches[w]);
      grads[w].SetZero();
      block.Backward(p, caches[w], dys[w], &grads[w], &dxs[w]);
    });
    for (int w = 1; w < workers; ++w) grads[0].AddFrom(grads[w]);
  };
  Row r{d, batch, threads, 0, 0, 0, 0};
  const double sf = TimeIt(forward);
  const double sb = TimeIt(forward_backward);
  r.fwd_ms = sf * 1e3;
  r.fwd_gf = fwd_flops / sf / 1e9;
  r.fb_ms = sb * 1e3;
  r.fb_gf = 3.0 * fwd_flops / sb / 1e9;
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  for (int i = 1; i < argc; ++i)
    if (std::strcmp(argv[i], "--quick") == 0) g_min_seconds = 0.1;
  rdar::nn::TuneAllocatorForLargeTensors();
  std::mt19937 rng(7);
  std::printf("nn_bench: Eigen %d.%d.%d, SIMD: %s, float32, 1 thread per GEMM\n", EIGEN_WORLD_VERSION,
              EIGEN_MAJOR_VERSION, EIGEN_MINOR_VERSION, Eigen::SimdInstructionSetsInUse());
  const double peak_before = GemmGflops(512, 512, 512, &rng);
  std::vector<Row> rows;
  for (int d : {64, 128})
    for (int batch : {1, 64}) rows.push_back(RunBlock(d, batch, 1, &rng));
  for (int d : {64, 128}) rows.push_back(RunBlock(d, 64, 2, &rng));
  const double peak_after = GemmGflops(512, 512, 512, &rng);
  const double peak = std::max(peak_before, peak_after);
  // GEMM at the shape of the block's projections (B·T × D by D × D), the best case for its layers.
  const double shape64 = GemmGflops(64 * 128, 64, 64, &rng);
  const double shape128 = GemmGflops(64 * 128, 128, 128, &rng);

  std::printf("\nEigen GEMM peak (512^3 float, 1 thread): %.1f GFLOP/s (before %.1f, after %.1f)\n", peak,
              peak_before, peak_after);
  std::printf("Eigen GEMM at projection shape 8192x64x64: %.1f GFLOP/s, 8192x128x128: %.1f GFLOP/s\n\n",
              shape64, shape128);
  std::printf("| width | batch | threads | fwd ms | fwd GFLOP/s | fwd / peak | fwd+bwd ms | fwd+bwd GFLOP/s | fwd+bwd / peak |\n");
  std::printf("|------:|------:|--------:|-------:|------------:|-----------:|-----------:|----------------:|---------------:|\n");
  for (const Row& r : rows)
    std::printf("| %5d | %5d | %7d | %6.3f | %11.1f | %10.2f | %10.3f | %15.1f | %14.2f |\n", r.d, r.batch, r.threads,
                r.fwd_ms, r.fwd_gf, r.fwd_gf / peak, r.fb_ms, r.fb_gf, r.fb_gf / peak);
  std::printf("\n(ratios are against the 1-thread GEMM peak; threads=2 rows split the batch over a ThreadPool)\n");
  return 0;
}
