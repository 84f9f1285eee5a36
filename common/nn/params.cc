#include "common/nn/params.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <stdexcept>

#include "common/core/checksum.h"
#include "common/core/hash.h"

namespace rdar::nn {
namespace {

uint64_t SplitMix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}
// Uniform in (0, 1) from a 64-bit word (53 bits, never exactly 0).
double Unit(uint64_t bits) { return (static_cast<double>(bits >> 11) + 0.5) * (1.0 / 9007199254740992.0); }

std::string Hex(uint64_t v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "0x%016llx", static_cast<unsigned long long>(v));
  return buf;
}

}  // namespace

ParamLayout::ParamLayout(std::string model_type) : model_type_(std::move(model_type)) {}

ParamId ParamLayout::Add(const std::string& name, int rows, int cols, Init init, float scale, bool decay) {
  if (name.empty()) throw std::invalid_argument("ParamLayout::Add: empty tensor name");
  if (rows <= 0 || cols <= 0)
    throw std::invalid_argument("ParamLayout::Add: tensor '" + name + "' has non-positive shape " +
                                std::to_string(rows) + "x" + std::to_string(cols));
  if (Find(name)) throw std::invalid_argument("ParamLayout::Add: duplicate tensor name '" + name + "'");
  TensorInfo t;
  t.name = name;
  t.rows = rows;
  t.cols = cols;
  t.offset = size_;
  t.init = init;
  t.scale = scale;
  t.decay = decay;
  size_ += t.size();
  tensors_.push_back(std::move(t));
  return ParamId{static_cast<int>(tensors_.size()) - 1};
}

std::optional<ParamId> ParamLayout::Find(const std::string& name) const {
  for (size_t i = 0; i < tensors_.size(); ++i)
    if (tensors_[i].name == name) return ParamId{static_cast<int>(i)};
  return std::nullopt;
}

uint64_t ParamLayout::ArchHash() const {
  uint64_t h = Fnv1aField("rdar::nn/1");
  h = Fnv1aField(model_type_, h);
  h = Fnv1aInt64(static_cast<int64_t>(tensors_.size()), h);
  for (const TensorInfo& t : tensors_) {
    h = Fnv1aField(t.name, h);
    h = Fnv1aInt64(t.rows, h);
    h = Fnv1aInt64(t.cols, h);
  }
  return h;
}

std::string ParamLayout::Summary() const {
  return model_type_ + ": " + std::to_string(tensors_.size()) + " tensors, " + std::to_string(size_) +
         " parameters, arch " + Hex(ArchHash());
}

template <typename T>
Params<T>::Params(std::shared_ptr<const ParamLayout> layout)
    : layout_(std::move(layout)), data_(layout_->size(), T(0)) {}

template <typename T>
void Params<T>::SetZero() {
  std::fill(data_.begin(), data_.end(), T(0));
}

template <typename T>
void Params<T>::InitFromSeed(uint64_t seed) {
  for (const TensorInfo& t : layout_->tensors()) {
    const uint64_t key = SplitMix64(Fnv1aField(t.name) ^ SplitMix64(seed));
    T* dst = data_.data() + t.offset;
    const size_t n = t.size();
    for (size_t i = 0; i < n; ++i) {
      double v = 0.0;
      switch (t.init) {
        case Init::kZeros: v = 0.0; break;
        case Init::kOnes: v = 1.0; break;
        case Init::kUniformFanIn: {
          const double a = t.scale / std::sqrt(static_cast<double>(t.rows));
          v = (2.0 * Unit(SplitMix64(key + i)) - 1.0) * a;
          break;
        }
        case Init::kXavier: {
          const double a = t.scale * std::sqrt(6.0 / (t.rows + t.cols));
          v = (2.0 * Unit(SplitMix64(key + i)) - 1.0) * a;
          break;
        }
        case Init::kNormal: {
          const double u1 = Unit(SplitMix64(key + 2 * i));
          const double u2 = Unit(SplitMix64(key + 2 * i + 1));
          v = t.scale * std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
          break;
        }
      }
      // Round through float so float and double models start from identical values.
      dst[i] = static_cast<T>(static_cast<float>(v));
    }
  }
}

template <typename T>
void Params<T>::AddFrom(const Params<T>& other) {
  if (other.data_.size() != data_.size())
    throw std::invalid_argument("Params::AddFrom: size " + std::to_string(other.data_.size()) +
                                " != " + std::to_string(data_.size()));
  Eigen::Map<Eigen::Matrix<T, Eigen::Dynamic, 1>>(data_.data(), data_.size()) +=
      Eigen::Map<const Eigen::Matrix<T, Eigen::Dynamic, 1>>(other.data_.data(), other.data_.size());
}

template <typename T>
void Params<T>::Scale(T factor) {
  Eigen::Map<Eigen::Matrix<T, Eigen::Dynamic, 1>>(data_.data(), data_.size()) *= factor;
}

template <typename T>
T Params<T>::SquaredNorm() const {
  // Accumulate in double: gradient norms of 1e6 floats should not lose digits.
  double s = 0.0;
  for (T v : data_) s += static_cast<double>(v) * static_cast<double>(v);
  return static_cast<T>(s);
}

template <typename T>
bool Params<T>::AllFinite() const {
  for (T v : data_)
    if (!std::isfinite(v)) return false;
  return true;
}

template <typename T>
T ClipGradNorm(Params<T>* grads, T max_norm) {
  const T norm = std::sqrt(grads->SquaredNorm());
  if (max_norm > T(0) && norm > max_norm) grads->Scale(max_norm / (norm + T(1e-12)));
  return norm;
}

template class Params<float>;
template class Params<double>;
template float ClipGradNorm<float>(Params<float>*, float);
template double ClipGradNorm<double>(Params<double>*, double);

uint64_t ParamsChecksum(const float* data, size_t n) { return Checksum64(data, n * sizeof(float)); }

WeightSnapshotData ExportSnapshot(const Params<float>& params, uint64_t version) {
  WeightSnapshotData s;
  s.model_name = params.layout().model_type();
  s.arch_hash = params.layout().ArchHash();
  s.version = version;
  s.params.assign(params.values().begin(), params.values().end());
  s.Seal();
  return s;
}

Status ImportSnapshot(const WeightSnapshotData& s, Params<float>* params, std::optional<uint64_t> at_least) {
  const ParamLayout& l = params->layout();
  SnapshotExpectation e;
  e.model_name = l.model_type();
  e.arch_hash = l.ArchHash();
  e.num_params = l.size();
  e.at_least = at_least;
  RDAR_RETURN_IF_ERROR(CheckSnapshot(s, e));
  std::memcpy(params->data(), s.params.data(), s.params.size() * sizeof(float));
  return Status::Ok();
}

Status SaveParams(const Params<float>& params, const std::string& path, Durability durability) {
  return WriteSnapshotFile(path, ExportSnapshot(params), durability).WithContext("saving parameters");
}

Status LoadParams(const std::string& path, Params<float>* params) {
  RDAR_ASSIGN_OR_RETURN(WeightSnapshotData s, ReadSnapshotFile(path));
  return ImportSnapshot(s, params).WithContext("parameter file '" + path + "'");
}

}  // namespace rdar::nn
