#include "common/rl/distill.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>

#include <fmt/format.h>

#include "common/nn/adam.h"
#include "common/nn/threading.h"

namespace rdar::rl {

Status DistillOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("list_length", &list_length));
  RDAR_RETURN_IF_ERROR(s.Read("epochs", &epochs));
  RDAR_RETURN_IF_ERROR(s.Read("batch_size", &batch_size));
  RDAR_RETURN_IF_ERROR(s.Read("learning_rate", &learning_rate));
  RDAR_RETURN_IF_ERROR(s.Read("max_grad_norm", &max_grad_norm));
  RDAR_RETURN_IF_ERROR(s.Read("val_fraction", &val_fraction));
  RDAR_RETURN_IF_ERROR(s.Read("eval_k", &eval_k));
  RDAR_RETURN_IF_ERROR(s.Read("threads", &threads));
  RDAR_RETURN_IF_ERROR(s.Read("seed", &seed));
  return s.Finish();
}

Status DistillOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("distill.list_length", list_length, 1, 4096));
  RDAR_RETURN_IF_ERROR(CheckRange("distill.epochs", epochs, 1, 100000));
  RDAR_RETURN_IF_ERROR(CheckRange("distill.batch_size", batch_size, 1, 65536));
  RDAR_RETURN_IF_ERROR(CheckRange("distill.learning_rate", learning_rate, 1e-9, 1));
  RDAR_RETURN_IF_ERROR(CheckRange("distill.max_grad_norm", max_grad_norm, 0, 1e9));
  RDAR_RETURN_IF_ERROR(CheckRange("distill.val_fraction", val_fraction, 0, 0.9));
  RDAR_RETURN_IF_ERROR(CheckRange("distill.eval_k", eval_k, 1, 4096));
  RDAR_RETURN_IF_ERROR(CheckRange("distill.threads", threads, 1, 256));
  return Status::Ok();
}

double PlackettLuceNll(const float* logits, const uint8_t* mask, int n, const std::vector<int>& order, float* dlogits,
                       size_t length) {
  // Stage j draws order[j] from the present slots not drawn yet: −log p_j = logsumexp(rest) − s.
  std::vector<uint8_t> left(mask, mask + n);
  double m = -std::numeric_limits<double>::infinity();
  for (int i = 0; i < n; ++i)
    if (left[i]) m = std::max(m, static_cast<double>(logits[i]));
  std::vector<double> e(n, 0.0);
  double z = 0;
  for (int i = 0; i < n; ++i)
    if (left[i]) z += (e[i] = std::exp(static_cast<double>(logits[i]) - m));
  double nll = 0;
  for (size_t j = 0; j < std::min(length, order.size()); ++j) {
    const int c = order[j];
    if (z <= 0) break;
    nll += std::log(z) + m - static_cast<double>(logits[c]);
    if (dlogits) {
      for (int i = 0; i < n; ++i)
        if (left[i]) dlogits[i] += static_cast<float>(e[i] / z);
      dlogits[c] -= 1.f;
    }
    left[c] = 0;
    z -= e[c];
    // Guard the running sum against cancellation when a dominant slot leaves.
    if (z < 1e-12) {
      z = 0;
      for (int i = 0; i < n; ++i)
        if (left[i]) z += e[i];
    }
  }
  return nll;
}

double TopKOverlap(const float* logits, const uint8_t* mask, int n, const std::vector<int>& order, int k) {
  std::vector<int> present;
  for (int i = 0; i < n; ++i)
    if (mask[i]) present.push_back(i);
  const int kk = std::min<int>(k, static_cast<int>(present.size()));
  if (kk == 0) return 1.0;
  std::stable_sort(present.begin(), present.end(), [&](int a, int b) { return logits[a] > logits[b]; });
  int hit = 0;
  const int teacher_k = std::min<int>(kk, static_cast<int>(order.size()));
  for (int j = 0; j < kk; ++j)
    hit += std::find(order.begin(), order.begin() + teacher_k, present[j]) != order.begin() + teacher_k;
  return static_cast<double>(hit) / kk;
}

namespace {

struct PassResult {
  double nll = 0, overlap = 0;
};

// Forward of the scenes idx[b..e) in the pool's chunks; sum of the per-scene NLL. Training pass
// (worker_grads non-null: one gradient buffer per pool worker, kept by the caller across batches):
// backward too, the batch's mean gradient into *grads. Evaluation pass: the overlap sum as well.
PassResult RunPass(const RdarModel& model, const nn::Params<float>& params, const std::vector<const scene::Scene*>& scenes,
                   const std::vector<std::vector<int>>& orders, const std::vector<int>& idx, size_t b, size_t e,
                   const DistillOptions& o, nn::ThreadPool* pool, std::vector<nn::Params<float>>* worker_grads,
                   nn::Params<float>* grads) {
  const int count = static_cast<int>(e - b);
  std::vector<PassResult> part(pool->size());
  if (grads)
    for (auto& g : *worker_grads) g.SetZero();
  pool->ParallelFor(count, [&](int w, int cb, int ce) {
    std::vector<const scene::Scene*> sc;
    for (int i = cb; i < ce; ++i) sc.push_back(scenes[idx[b + i]]);
    const SceneBatch<float> in = PackScenes<float>(model.spec(), sc);
    typename RdarModel::template Cache<float> cache;
    nn::Mat<float> logits, values;
    model.Forward(params, in, &logits, &values, grads ? &cache : nullptr, true);
    const int N = static_cast<int>(logits.cols());
    nn::Mat<float> dlogits = nn::Mat<float>::Zero(logits.rows(), N);
    for (int r = 0; r < static_cast<int>(sc.size()); ++r) {
      const std::vector<int>& ord = orders[idx[b + cb + r]];
      const uint8_t* mask = &in.agent_mask(r, 0);
      part[w].nll += PlackettLuceNll(&logits(r, 0), mask, N, ord, grads ? &dlogits(r, 0) : nullptr, o.list_length);
      if (!grads) part[w].overlap += TopKOverlap(&logits(r, 0), mask, N, ord, o.eval_k);
    }
    if (!grads) return;
    dlogits /= static_cast<float>(count);  // mean over the batch
    const nn::Mat<float> dvalues = nn::Mat<float>::Zero(logits.rows(), 1);
    model.Backward(params, cache, dlogits, dvalues, &(*worker_grads)[w]);
  });
  PassResult out;
  for (const auto& p : part) {
    out.nll += p.nll;
    out.overlap += p.overlap;
  }
  if (grads) {
    grads->SetZero();
    for (const auto& g : *worker_grads) grads->AddFrom(g);
  }
  return out;
}

}  // namespace

Result<std::vector<DistillEpoch>> Distill(const RdarModel& model, nn::Params<float>* params,
                                          const std::vector<const scene::Scene*>& scenes,
                                          const std::vector<std::vector<int>>& orders, const DistillOptions& o,
                                          const std::function<void(const DistillEpoch&)>& progress) {
  RDAR_RETURN_IF_ERROR(o.Validate());
  if (scenes.size() != orders.size())
    return Status::InvalidArgument(fmt::format("distill: {} scenes but {} teacher orders", scenes.size(), orders.size()));
  if (scenes.size() < 2) return Status::InvalidArgument("distill: needs at least two scenes");
  const int N = model.spec().max_agents;
  for (size_t i = 0; i < scenes.size(); ++i) {
    if (static_cast<int>(scenes[i]->agent_mask.size()) != N)
      return Status::InvalidArgument(fmt::format("distill: scene {} has {} agent slots, the model {}", i, scenes[i]->agent_mask.size(), N));
    for (const int c : orders[i])
      if (c < 0 || c >= N || !scenes[i]->agent_mask[c])
        return Status::InvalidArgument(fmt::format("distill: teacher order of scene {} names slot {}, not a present agent", i, c));
  }
  const size_t n_val = std::min(scenes.size() - 1, static_cast<size_t>(std::floor(o.val_fraction * scenes.size())));
  const size_t n_train = scenes.size() - n_val;
  std::vector<int> train(n_train), val(n_val);
  std::iota(train.begin(), train.end(), 0);
  std::iota(val.begin(), val.end(), static_cast<int>(n_train));
  nn::AdamOptions ao;
  ao.lr = o.learning_rate;
  ao.clip_grad_norm = o.max_grad_norm;
  nn::Adam adam(ao, params->layout_ptr());
  nn::ThreadPool pool(o.threads);
  nn::Params<float> grads(params->layout_ptr());
  std::vector<nn::Params<float>> worker_grads;
  for (int w = 0; w < pool.size(); ++w) worker_grads.emplace_back(params->layout_ptr());
  std::mt19937_64 rng(o.seed);
  std::vector<DistillEpoch> out;
  for (int ep = 1; ep <= o.epochs; ++ep) {
    const auto t0 = std::chrono::steady_clock::now();
    std::shuffle(train.begin(), train.end(), rng);
    double nll = 0;
    for (size_t b = 0; b < n_train; b += o.batch_size) {
      const size_t e = std::min(n_train, b + static_cast<size_t>(o.batch_size));
      nll += RunPass(model, *params, scenes, orders, train, b, e, o, &pool, &worker_grads, &grads).nll;
      if (!grads.AllFinite()) return Status::Internal(fmt::format("distill: non-finite gradient in epoch {}", ep));
      adam.Step(grads, params);
    }
    DistillEpoch d;
    d.epoch = ep;
    d.train_nll = nll / n_train;
    if (n_val > 0) {
      for (size_t b = 0; b < n_val; b += o.batch_size) {
        const PassResult r = RunPass(model, *params, scenes, orders, val, b, std::min(n_val, b + o.batch_size), o, &pool, nullptr, nullptr);
        d.val_nll += r.nll;
        d.val_overlap += r.overlap;
      }
      d.val_nll /= n_val;
      d.val_overlap /= n_val;
    }
    d.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    out.push_back(d);
    if (progress) progress(d);
  }
  return out;
}

}  // namespace rdar::rl
