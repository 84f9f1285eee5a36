#include "common/driving/trainer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>

#include <fmt/format.h>

#include "common/core/checksum.h"
#include "common/nn/threading.h"
#include "common/plot/plot.h"

namespace rdar::driving {

using nn::Mat;

Status TrainOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("epochs", &epochs));
  RDAR_RETURN_IF_ERROR(s.Read("batch_size", &batch_size));
  RDAR_RETURN_IF_ERROR(s.Read("val_fraction", &val_fraction));
  RDAR_RETURN_IF_ERROR(s.Read("mask_prob", &mask_prob));
  RDAR_RETURN_IF_ERROR(s.Read("mask_max_keep", &mask_max_keep));
  RDAR_RETURN_IF_ERROR(s.Read("label_smoothing", &label_smoothing));
  RDAR_RETURN_IF_ERROR(s.Read("label", &label));
  RDAR_RETURN_IF_ERROR(s.Read("brake_weight", &brake_weight));
  RDAR_RETURN_IF_ERROR(s.Read("brake_below_mps2", &brake_below_mps2));
  RDAR_RETURN_IF_ERROR(s.Read("mask_relabel", &mask_relabel));
  RDAR_RETURN_IF_ERROR(s.Read("warmup_fraction", &warmup_fraction));
  RDAR_RETURN_IF_ERROR(s.Read("min_lr_ratio", &min_lr_ratio));
  RDAR_RETURN_IF_ERROR(s.Read("threads", &threads));
  RDAR_RETURN_IF_ERROR(s.Read("seed", &seed));
  RDAR_RETURN_IF_ERROR(s.Read("max_val_samples", &max_val_samples));
  RDAR_ASSIGN_OR_RETURN(ConfigSection a, s.Section("adam"));
  RDAR_RETURN_IF_ERROR(adam.LoadFrom(a));
  RDAR_RETURN_IF_ERROR(a.Finish());
  return Status::Ok();
}

Status TrainOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("epochs", epochs, 1, 100000));
  RDAR_RETURN_IF_ERROR(CheckRange("batch_size", batch_size, 1, 65536));
  RDAR_RETURN_IF_ERROR(CheckRange("val_fraction", val_fraction, 0, 0.9));
  RDAR_RETURN_IF_ERROR(CheckRange("mask_prob", mask_prob, 0, 1));
  RDAR_RETURN_IF_ERROR(CheckRange("mask_max_keep", mask_max_keep, 0, 4096));
  RDAR_RETURN_IF_ERROR(CheckRange("label_smoothing", label_smoothing, 0, 0.5));
  if (label != "auto" && label != "expert" && label != "applied" && label != "hybrid")
    return Status::InvalidArgument(fmt::format("key 'label' = '{}': expected auto | expert | applied | hybrid", label));
  RDAR_RETURN_IF_ERROR(CheckRange("brake_weight", brake_weight, 0.01, 100));
  RDAR_RETURN_IF_ERROR(CheckRange("brake_below_mps2", brake_below_mps2, -10, 6));
  if (mask_relabel != "none" && mask_relabel != "idm")
    return Status::InvalidArgument(fmt::format("key 'mask_relabel' = '{}': expected none | idm", mask_relabel));
  RDAR_RETURN_IF_ERROR(CheckRange("warmup_fraction", warmup_fraction, 0, 1));
  RDAR_RETURN_IF_ERROR(CheckRange("min_lr_ratio", min_lr_ratio, 0, 1));
  RDAR_RETURN_IF_ERROR(CheckRange("threads", threads, 1, 64));
  RDAR_RETURN_IF_ERROR(CheckRange("max_val_samples", max_val_samples, 1, 10000000));
  RDAR_RETURN_IF_ERROR(adam.Validate().WithContext("adam"));
  return Status::Ok();
}

std::vector<int> RandomVisibleSlots(const scene::Scene& s, int keep, std::mt19937_64* rng) {
  std::vector<int> present;
  for (size_t i = 0; i < s.agent_mask.size(); ++i)
    if (s.agent_mask[i]) present.push_back(static_cast<int>(i));
  if (keep >= static_cast<int>(present.size())) return present;
  std::shuffle(present.begin(), present.end(), *rng);
  present.resize(std::max(0, keep));
  std::sort(present.begin(), present.end());
  return present;
}

namespace {

// Soft cross-entropy of logits rows against targets; writes dlogits (scaled by `scale`) if given.
double SoftCe(const Mat<float>& logits, const Mat<float>& targets, Mat<float>* dlogits, float scale, int* correct,
              const std::vector<float>* weights = nullptr) {
  const int B = static_cast<int>(logits.rows()), A = static_cast<int>(logits.cols());
  if (dlogits) dlogits->resize(B, A);
  double loss = 0;
  for (int b = 0; b < B; ++b) {
    const float mx = logits.row(b).maxCoeff();
    double z = 0;
    for (int k = 0; k < A; ++k) z += std::exp(static_cast<double>(logits(b, k) - mx));
    const double lz = std::log(z) + mx;
    int arg = 0, targ = 0;
    const float w = weights ? (*weights)[b] : 1.f;
    for (int k = 0; k < A; ++k) {
      loss -= w * targets(b, k) * (logits(b, k) - lz);
      if (dlogits) (*dlogits)(b, k) = w * scale * static_cast<float>(std::exp(logits(b, k) - lz) - targets(b, k));
      if (logits(b, k) > logits(b, arg)) arg = k;
      if (targets(b, k) > targets(b, targ)) targ = k;
    }
    if (correct && arg == targ) ++*correct;
  }
  return loss;
}

sim::Action LabelOf(const DrivingSample& s, const std::string& mode) {
  if (mode == "expert") return s.expert;
  if (mode == "applied") return s.applied;
  if (mode == "hybrid") return s.source == SampleSource::kLog ? sim::Action{s.applied.accel, s.expert.curvature} : s.expert;
  return s.label();
}

void Targets(const DrivingModel& m, const std::vector<const scene::Scene*>& scenes, const std::vector<const DrivingSample*>& src,
             double smoothing, const std::string& label, Mat<float>* t, const std::vector<sim::Action>* labels = nullptr) {
  const int A = m.num_actions();
  t->resize(static_cast<Eigen::Index>(scenes.size()), A);
  for (size_t i = 0; i < scenes.size(); ++i) {
    m.EncodeTarget(*scenes[i], labels ? (*labels)[i] : LabelOf(*src[i], label), t->row(static_cast<Eigen::Index>(i)).data());
    for (int k = 0; k < A; ++k) (*t)(i, k) = static_cast<float>((1 - smoothing) * (*t)(i, k) + smoothing / A);
  }
}

}  // namespace

EvalLoss EvaluateLoss(const DrivingModel& model, const nn::Params<float>& params, const std::vector<const DrivingSample*>& samples,
                      int keep, uint64_t seed, double label_smoothing, const std::string& label) {
  EvalLoss r;
  if (samples.empty()) return r;
  std::mt19937_64 rng(seed);
  double loss = 0;
  int correct = 0;
  constexpr size_t kChunk = 64;
  for (size_t b0 = 0; b0 < samples.size(); b0 += kChunk) {
    const size_t b1 = std::min(samples.size(), b0 + kChunk);
    std::vector<scene::Scene> masked;
    std::vector<const scene::Scene*> scenes;
    std::vector<const DrivingSample*> src(samples.begin() + b0, samples.begin() + b1);
    masked.reserve(b1 - b0);
    for (const DrivingSample* s : src) {
      if (keep >= 0) {
        masked.push_back(ApplyVisibility(s->scene, RandomVisibleSlots(s->scene, keep, &rng)));
        scenes.push_back(&masked.back());
      } else {
        scenes.push_back(&s->scene);
      }
    }
    Mat<float> t, logits;
    Targets(model, scenes, src, label_smoothing, label, &t);
    model.Forward<float>(params, model.Pack<float>(scenes), &logits, nullptr);
    loss += SoftCe(logits, t, nullptr, 1.f, &correct);
  }
  r.loss = loss / samples.size();
  r.accuracy = static_cast<double>(correct) / samples.size();
  return r;
}

Result<TrainResult> TrainDrivingPolicy(const DrivingModel& model, const std::vector<DrivingSample>& samples, const TrainOptions& o,
                                       const nn::Params<float>* init, const TrainProgress& progress,
                                       const std::function<void(const CurvePoint&)>& on_epoch) {
  RDAR_RETURN_IF_ERROR(o.Validate());
  const auto t0 = std::chrono::steady_clock::now();
  auto secs = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  // Split by episode: every round(1/val_fraction)-th distinct episode (in a seeded shuffled order)
  // is held out, so the validation share is as asked whatever the number of episodes.
  std::vector<const DrivingSample*> train, val;
  {
    std::vector<uint32_t> eps;
    for (const DrivingSample& s : samples) eps.push_back(s.episode);
    std::sort(eps.begin(), eps.end());
    eps.erase(std::unique(eps.begin(), eps.end()), eps.end());
    std::mt19937_64 split_rng(o.seed ^ 0x5EEDull);
    std::shuffle(eps.begin(), eps.end(), split_rng);
    std::vector<uint32_t> held;
    if (o.val_fraction > 0 && eps.size() >= 2) {
      const size_t n_val = std::max<size_t>(1, static_cast<size_t>(std::lround(o.val_fraction * eps.size())));
      held.assign(eps.begin(), eps.begin() + std::min(n_val, eps.size() - 1));
      std::sort(held.begin(), held.end());
    }
    for (const DrivingSample& s : samples) (std::binary_search(held.begin(), held.end(), s.episode) ? val : train).push_back(&s);
  }
  if (train.empty()) return Status::InvalidArgument("TrainDrivingPolicy: no training samples (all held out or none given)");
  std::mt19937_64 rng(o.seed);
  std::vector<const DrivingSample*> val_eval = val;
  if (static_cast<int>(val_eval.size()) > o.max_val_samples) {
    std::shuffle(val_eval.begin(), val_eval.end(), rng);
    val_eval.resize(o.max_val_samples);
  }
  TrainResult res;
  res.train_samples = static_cast<int>(train.size());
  res.val_samples = static_cast<int>(val.size());
  res.params = init ? *init : model.InitParams();
  if (res.params.size() != model.layout()->size()) return Status::Mismatch("TrainDrivingPolicy: initial parameters do not fit the model");
  const int batches = static_cast<int>((train.size() + o.batch_size - 1) / o.batch_size);
  const int64_t total = static_cast<int64_t>(batches) * o.epochs;
  nn::Adam adam(o.adam, model.layout());
  adam.SetSchedule(nn::WarmupCosineLr(static_cast<int64_t>(o.warmup_fraction * total), total, o.min_lr_ratio));
  nn::ThreadPool pool(o.threads);
  std::vector<nn::Params<float>> grads(pool.size(), nn::Params<float>(model.layout()));

  auto eval_point = [&](int epoch, double train_loss, double lr) {
    CurvePoint c;
    c.epoch = epoch;
    c.step = adam.step();
    c.train_loss = train_loss;
    const EvalLoss full = EvaluateLoss(model, res.params, val_eval, -1, o.seed + 7, o.label_smoothing, o.label);
    const EvalLoss m10 = EvaluateLoss(model, res.params, val_eval, 10, o.seed + 7, o.label_smoothing, o.label);
    c.val_loss = val_eval.empty() ? std::numeric_limits<double>::quiet_NaN() : full.loss;
    c.val_loss_masked = val_eval.empty() ? std::numeric_limits<double>::quiet_NaN() : m10.loss;
    c.val_accuracy = full.accuracy;
    c.lr = lr;
    c.seconds = secs();
    res.curve.push_back(c);
    if (on_epoch) on_epoch(c);
  };
  eval_point(0, std::numeric_limits<double>::quiet_NaN(), 0);

  // The IDM feature of a scene (interaction feature 5, /3) under the model's own driving rules.
  auto Idm = [&model](const scene::Scene& sc) { return ComputeInteractionFeatures(sc, model.options().corridor, model.options().idm).v[5]; };
  double lr = 0;
  for (int epoch = 1; epoch <= o.epochs; ++epoch) {
    std::shuffle(train.begin(), train.end(), rng);
    double sum = 0;
    int64_t count = 0;
    for (int bi = 0; bi < batches; ++bi) {
      const size_t b0 = static_cast<size_t>(bi) * o.batch_size, b1 = std::min(train.size(), b0 + o.batch_size);
      const int B = static_cast<int>(b1 - b0);
      // Masked copies (drawn on this thread for determinism).
      std::vector<scene::Scene> masked(B);
      std::vector<const scene::Scene*> scenes(B);
      std::vector<const DrivingSample*> src(train.begin() + b0, train.begin() + b1);
      std::uniform_real_distribution<double> U(0, 1);
      std::vector<sim::Action> labels(B);
      for (int i = 0; i < B; ++i) {
        const scene::Scene& s = src[i]->scene;
        labels[i] = LabelOf(*src[i], o.label);
        if (U(rng) < o.mask_prob) {
          std::vector<int> keep;
          if (U(rng) < 0.5) {
            keep = RandomVisibleSlots(s, static_cast<int>(U(rng) * (o.mask_max_keep + 1)), &rng);
          } else {
            const double q = U(rng);
            for (size_t k = 0; k < s.agent_mask.size(); ++k)
              if (s.agent_mask[k] && U(rng) < q) keep.push_back(static_cast<int>(k));
          }
          masked[i] = ApplyVisibility(s, keep);
          scenes[i] = &masked[i];
          if (o.mask_relabel == "idm") {
            const double d = 3.0 * (Idm(masked[i]) - Idm(s));
            if (d > 0) labels[i].accel = std::min(labels[i].accel + d, std::max(labels[i].accel, 2.0));
          }
        } else {
          scenes[i] = &s;
        }
      }
      std::vector<double> losses(pool.size(), 0.0);
      for (auto& g : grads) g.SetZero();
      pool.ParallelFor(B, [&](int w, int lo, int hi) {
        std::vector<const scene::Scene*> sc(scenes.begin() + lo, scenes.begin() + hi);
        std::vector<const DrivingSample*> sr(src.begin() + lo, src.begin() + hi);
        std::vector<sim::Action> lb(labels.begin() + lo, labels.begin() + hi);
        Mat<float> t, logits, dl;
        Targets(model, sc, sr, o.label_smoothing, o.label, &t, &lb);
        std::vector<float> wt(sr.size(), 1.f);
        for (size_t i = 0; i < sr.size(); ++i)
          if (lb[i].accel < o.brake_below_mps2) wt[i] = static_cast<float>(o.brake_weight);
        DrivingModel::Cache<float> cache;
        model.Forward<float>(res.params, model.Pack<float>(sc), &logits, &cache);
        losses[w] = SoftCe(logits, t, &dl, 1.f / B, nullptr, &wt);
        model.Backward<float>(res.params, cache, dl, &grads[w]);
      });
      for (int w = 1; w < pool.size(); ++w) grads[0].AddFrom(grads[w]);
      lr = adam.Step(grads[0], &res.params);
      const double bl = std::accumulate(losses.begin(), losses.end(), 0.0);
      sum += bl;
      count += B;
      if (progress) progress(epoch, bi + 1, batches, sum / count);
    }
    if (!res.params.AllFinite()) return Status::Internal(fmt::format("training diverged in epoch {} (non-finite parameters)", epoch));
    eval_point(epoch, sum / std::max<int64_t>(1, count), lr);
  }
  return res;
}

Status WriteCurveCsv(const std::vector<CurvePoint>& curve, const std::string& path) {
  FILE* f = std::fopen(path.c_str(), "w");
  if (!f) return Status::IoError(fmt::format("cannot write '{}'", path));
  std::fprintf(f, "epoch,step,train_loss,val_loss,val_loss_masked10,val_accuracy,lr,seconds\n");
  for (const CurvePoint& c : curve)
    std::fprintf(f, "%d,%lld,%.6f,%.6f,%.6f,%.4f,%.3g,%.1f\n", c.epoch, static_cast<long long>(c.step), c.train_loss, c.val_loss,
                 c.val_loss_masked, c.val_accuracy, c.lr, c.seconds);
  return std::fclose(f) == 0 ? Status::Ok() : Status::IoError(fmt::format("writing '{}' failed", path));
}

Status WriteCurvePng(const std::vector<CurvePoint>& curve, const std::string& path) {
  plot::Figure fig;
  fig.title = "pi^D behaviour cloning";
  plot::Panel loss{"soft cross-entropy", "epoch", "loss", {}, false};
  plot::Series tr{"train (random masking)", {}, {}, {}, {}}, va{"validation, all visible", {}, {}, {}, {}},
      vm{"validation, random 10 visible", {}, {}, {}, {}};
  plot::Panel acc{"validation accuracy (mode = target bin)", "epoch", "accuracy", {}, false};
  plot::Series ac{"all visible", {}, {}, {}, {}};
  for (const CurvePoint& c : curve) {
    if (std::isfinite(c.train_loss)) {
      tr.x.push_back(c.epoch);
      tr.y.push_back(c.train_loss);
    }
    if (std::isfinite(c.val_loss)) {
      va.x.push_back(c.epoch);
      va.y.push_back(c.val_loss);
      vm.x.push_back(c.epoch);
      vm.y.push_back(c.val_loss_masked);
      ac.x.push_back(c.epoch);
      ac.y.push_back(c.val_accuracy);
    }
  }
  for (auto* s : {&tr, &va, &vm})
    if (!s->x.empty()) loss.series.push_back(*s);
  if (!ac.x.empty()) acc.series.push_back(ac);
  if (!loss.series.empty()) fig.panels.push_back(loss);
  if (!acc.series.empty()) fig.panels.push_back(acc);
  return plot::WritePng(fig, path);
}

}  // namespace rdar::driving
