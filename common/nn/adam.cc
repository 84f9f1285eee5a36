#include "common/nn/adam.h"

#include <cmath>
#include <cstring>

#include <xxhash.h>

#include "common/core/files.h"

namespace rdar::nn {
namespace {

constexpr char kAdamMagic[8] = {'R', 'D', 'A', 'R', 'A', 'D', 'M', '1'};

void Put(std::vector<uint8_t>* out, const void* data, size_t n) {
  const auto* p = static_cast<const uint8_t*>(data);
  out->insert(out->end(), p, p + n);
}

}  // namespace

Status AdamOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("lr", &lr));
  RDAR_RETURN_IF_ERROR(s.Read("beta1", &beta1));
  RDAR_RETURN_IF_ERROR(s.Read("beta2", &beta2));
  RDAR_RETURN_IF_ERROR(s.Read("eps", &eps));
  RDAR_RETURN_IF_ERROR(s.Read("weight_decay", &weight_decay));
  RDAR_RETURN_IF_ERROR(s.Read("clip_grad_norm", &clip_grad_norm));
  return Status::Ok();
}

Status AdamOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("lr", lr, 0.0, 10.0));
  RDAR_RETURN_IF_ERROR(CheckRange("beta1", beta1, 0.0, 0.999999));
  RDAR_RETURN_IF_ERROR(CheckRange("beta2", beta2, 0.0, 0.99999999));
  RDAR_RETURN_IF_ERROR(CheckPositive("eps", eps));
  RDAR_RETURN_IF_ERROR(CheckRange("weight_decay", weight_decay, 0.0, 1.0));
  RDAR_RETURN_IF_ERROR(CheckRange("clip_grad_norm", clip_grad_norm, 0.0, 1e9));
  return Status::Ok();
}

LrSchedule ConstantLr() {
  return [](int64_t, double base) { return base; };
}

LrSchedule WarmupCosineLr(int64_t warmup, int64_t total, double min_ratio) {
  return [=](int64_t step, double base) {
    if (warmup > 0 && step < warmup) return base * static_cast<double>(step + 1) / static_cast<double>(warmup);
    if (total <= warmup) return base;
    const double t = std::min(1.0, static_cast<double>(step - warmup) / static_cast<double>(total - warmup));
    return base * (min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + std::cos(3.141592653589793 * t)));
  };
}

Adam::Adam(const AdamOptions& options, std::shared_ptr<const ParamLayout> layout)
    : options_(options), layout_(std::move(layout)), schedule_(ConstantLr()),
      m_(layout_->size(), 0.f), v_(layout_->size(), 0.f), decay_(layout_->size(), 0) {
  for (const TensorInfo& t : layout_->tensors())
    std::fill(decay_.begin() + static_cast<std::ptrdiff_t>(t.offset),
              decay_.begin() + static_cast<std::ptrdiff_t>(t.offset + t.size()), t.decay ? 1 : 0);
}

double Adam::Step(const Params<float>& grads, Params<float>* params) {
  const size_t n = m_.size();
  assert(grads.size() == n && params->size() == n);
  const double norm = std::sqrt(static_cast<double>(grads.SquaredNorm()));
  last_grad_norm_ = norm;
  const double clip = (options_.clip_grad_norm > 0 && norm > options_.clip_grad_norm)
                          ? options_.clip_grad_norm / (norm + 1e-12) : 1.0;
  const double lr = schedule_(step_, options_.lr);
  ++step_;
  const double bc1 = 1.0 - std::pow(options_.beta1, static_cast<double>(step_));
  const double bc2 = 1.0 - std::pow(options_.beta2, static_cast<double>(step_));
  const float b1 = static_cast<float>(options_.beta1), b2 = static_cast<float>(options_.beta2);
  const float g_scale = static_cast<float>(clip);
  const float step_size = static_cast<float>(lr / bc1);
  const float inv_sqrt_bc2 = static_cast<float>(1.0 / std::sqrt(bc2));
  const float eps = static_cast<float>(options_.eps);
  const float wd = static_cast<float>(lr * options_.weight_decay);
  const float* g = grads.data();
  float* p = params->data();
  for (size_t i = 0; i < n; ++i) {
    const float gi = g[i] * g_scale;
    m_[i] = b1 * m_[i] + (1.f - b1) * gi;
    v_[i] = b2 * v_[i] + (1.f - b2) * gi * gi;
    if (wd != 0.f && decay_[i]) p[i] -= wd * p[i];
    p[i] -= step_size * m_[i] / (std::sqrt(v_[i]) * inv_sqrt_bc2 + eps);
  }
  return lr;
}

std::vector<uint8_t> Adam::SaveState() const {
  std::vector<uint8_t> out;
  Put(&out, kAdamMagic, sizeof(kAdamMagic));
  const uint64_t hash = layout_->ArchHash(), n = m_.size();
  const int64_t step = step_;
  Put(&out, &hash, sizeof(hash));
  Put(&out, &n, sizeof(n));
  Put(&out, &step, sizeof(step));
  Put(&out, m_.data(), m_.size() * sizeof(float));
  Put(&out, v_.data(), v_.size() * sizeof(float));
  const uint64_t sum = XXH3_64bits(out.data(), out.size());
  Put(&out, &sum, sizeof(sum));
  return out;
}

Status Adam::RestoreState(const std::vector<uint8_t>& s) {
  constexpr size_t kHeader = sizeof(kAdamMagic) + 3 * sizeof(uint64_t);
  if (s.size() < kHeader + sizeof(uint64_t) || std::memcmp(s.data(), kAdamMagic, sizeof(kAdamMagic)) != 0)
    return Status::Corruption("Adam state: not an RDAR optimizer state (bad magic or too short)");
  uint64_t sum;
  std::memcpy(&sum, s.data() + s.size() - sizeof(sum), sizeof(sum));
  if (XXH3_64bits(s.data(), s.size() - sizeof(sum)) != sum) return Status::Corruption("Adam state: checksum mismatch");
  uint64_t hash, n;
  int64_t step;
  size_t pos = sizeof(kAdamMagic);
  std::memcpy(&hash, s.data() + pos, sizeof(hash));
  pos += sizeof(hash);
  std::memcpy(&n, s.data() + pos, sizeof(n));
  pos += sizeof(n);
  std::memcpy(&step, s.data() + pos, sizeof(step));
  pos += sizeof(step);
  if (hash != layout_->ArchHash() || n != m_.size()) {
    char buf[160];
    std::snprintf(buf, sizeof(buf), "Adam state of architecture 0x%016llx (%llu parameters) does not fit model '%s' "
                  "(architecture 0x%016llx, %zu parameters)", static_cast<unsigned long long>(hash),
                  static_cast<unsigned long long>(n), layout_->model_type().c_str(),
                  static_cast<unsigned long long>(layout_->ArchHash()), m_.size());
    return Status::Mismatch(buf);
  }
  if (s.size() != kHeader + 2 * n * sizeof(float) + sizeof(uint64_t)) return Status::Corruption("Adam state: wrong length");
  std::memcpy(m_.data(), s.data() + pos, n * sizeof(float));
  pos += n * sizeof(float);
  std::memcpy(v_.data(), s.data() + pos, n * sizeof(float));
  step_ = step;
  return Status::Ok();
}

Status Adam::SaveToFile(const std::string& path) const {
  return WriteFileAtomic(path, SaveState(), Durability::kRenameOnly).WithContext("saving optimizer state");
}

Status Adam::LoadFromFile(const std::string& path) {
  RDAR_ASSIGN_OR_RETURN(std::vector<uint8_t> bytes, ReadFileBytes(path));
  return RestoreState(bytes).WithContext("optimizer file '" + path + "'");
}

}  // namespace rdar::nn
