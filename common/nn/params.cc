#include "common/nn/params.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <stdexcept>

#include <xxhash.h>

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

// Little byte writer/reader for the file formats (host byte order: files stay on one platform
// family; the magic and checksum catch anything else).
void Put(std::vector<uint8_t>* out, const void* data, size_t n) {
  const auto* p = static_cast<const uint8_t*>(data);
  out->insert(out->end(), p, p + n);
}
template <typename V>
void PutPod(std::vector<uint8_t>* out, V v) { Put(out, &v, sizeof(v)); }

constexpr char kParamMagic[8] = {'R', 'D', 'A', 'R', 'P', 'R', 'M', '1'};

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

uint64_t ParamsChecksum(const float* data, size_t n) { return XXH3_64bits(data, n * sizeof(float)); }

FlatParams ExportFlat(const Params<float>& params) {
  FlatParams f;
  f.model_name = params.layout().model_type();
  f.arch_hash = params.layout().ArchHash();
  f.params.assign(params.values().begin(), params.values().end());
  f.checksum = ParamsChecksum(f.params.data(), f.params.size());
  return f;
}

Status ImportFlat(uint64_t arch_hash, const float* data, size_t n, Params<float>* params) {
  const ParamLayout& l = params->layout();
  if (arch_hash != l.ArchHash() || n != l.size()) {
    return Status::Mismatch("weights of architecture " + Hex(arch_hash) + " with " + std::to_string(n) +
                            " parameters cannot load into model '" + l.model_type() + "' (architecture " +
                            Hex(l.ArchHash()) + ", " + std::to_string(l.size()) + " parameters)");
  }
  std::memcpy(params->data(), data, n * sizeof(float));
  return Status::Ok();
}

namespace {
Status ImportChecked(const std::string& model_name, uint64_t arch_hash, const std::vector<float>& values, uint64_t checksum,
                     Params<float>* params) {
  const ParamLayout& l = params->layout();
  if (model_name != l.model_type()) {
    return Status::Mismatch("weights of model '" + model_name + "' (architecture " + Hex(arch_hash) +
                            ") cannot load into model '" + l.model_type() + "' (architecture " +
                            Hex(l.ArchHash()) + ")");
  }
  const uint64_t sum = ParamsChecksum(values.data(), values.size());
  if (sum != checksum) {
    return Status::Corruption("weights of model '" + model_name + "': checksum " + Hex(sum) +
                              " != declared " + Hex(checksum));
  }
  return ImportFlat(arch_hash, values.data(), values.size(), params);
}
}  // namespace

Status ImportFlat(const FlatParams& flat, Params<float>* params) {
  return ImportChecked(flat.model_name, flat.arch_hash, flat.params, flat.checksum, params);
}

Status ImportSnapshot(const WeightSnapshotData& s, Params<float>* params) {
  return ImportChecked(s.model_name, s.arch_hash, s.params, s.checksum, params);
}

Status WriteFileAtomic(const std::string& path, const std::vector<uint8_t>& bytes) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) return Status::IoError("cannot open '" + tmp + "' for writing: " + std::strerror(errno));
    f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    f.flush();
    if (!f) return Status::IoError("write to '" + tmp + "' failed: " + std::strerror(errno));
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string err = std::strerror(errno);
    std::remove(tmp.c_str());
    return Status::IoError("cannot rename '" + tmp + "' to '" + path + "': " + err);
  }
  return Status::Ok();
}

Result<std::vector<uint8_t>> ReadFileBytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) {
    if (errno == ENOENT) return Status::NotFound("no file '" + path + "'");
    return Status::IoError("cannot open '" + path + "': " + std::strerror(errno));
  }
  // A directory opens but its read throws std::ios_failure from the stream buffer (found by
  // fuzz_learner_checkpoint: a checkpoint naming a folder aborted the learner): an IoError instead.
  try {
    std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    if (f.bad()) return Status::IoError("read of '" + path + "' failed");
    return bytes;
  } catch (const std::exception& e) {
    return Status::IoError("read of '" + path + "' failed: " + e.what());
  }
}

Status SaveParams(const Params<float>& params, const std::string& path) {
  std::vector<uint8_t> out;
  Put(&out, kParamMagic, sizeof(kParamMagic));
  const std::string& name = params.layout().model_type();
  PutPod<uint64_t>(&out, name.size());
  Put(&out, name.data(), name.size());
  PutPod<uint64_t>(&out, params.layout().ArchHash());
  PutPod<uint64_t>(&out, params.size());
  Put(&out, params.data(), params.size() * sizeof(float));
  PutPod<uint64_t>(&out, XXH3_64bits(out.data(), out.size()));
  return WriteFileAtomic(path, out).WithContext("saving parameters");
}

Status LoadParams(const std::string& path, Params<float>* params) {
  RDAR_ASSIGN_OR_RETURN(std::vector<uint8_t> b, ReadFileBytes(path));
  auto corrupt = [&](const std::string& what) { return Status::Corruption("parameter file '" + path + "': " + what); };
  if (b.size() < sizeof(kParamMagic) + 4 * sizeof(uint64_t) || std::memcmp(b.data(), kParamMagic, sizeof(kParamMagic)) != 0)
    return corrupt("not an RDAR parameter file (bad magic or too short)");
  uint64_t stored_sum;
  std::memcpy(&stored_sum, b.data() + b.size() - sizeof(uint64_t), sizeof(uint64_t));
  if (XXH3_64bits(b.data(), b.size() - sizeof(uint64_t)) != stored_sum) return corrupt("checksum mismatch");
  size_t pos = sizeof(kParamMagic);
  auto get = [&](void* dst, size_t n) {
    if (pos + n > b.size() - sizeof(uint64_t)) return false;
    std::memcpy(dst, b.data() + pos, n);
    pos += n;
    return true;
  };
  uint64_t name_len = 0, hash = 0, count = 0;
  if (!get(&name_len, sizeof(name_len)) || name_len > b.size()) return corrupt("truncated header");
  std::string name(name_len, '\0');
  if (!get(name.data(), name_len) || !get(&hash, sizeof(hash)) || !get(&count, sizeof(count)))
    return corrupt("truncated header");
  if (count > (b.size() - pos) / sizeof(float)) return corrupt("truncated parameters");
  std::vector<float> values(count);
  if (!get(values.data(), count * sizeof(float))) return corrupt("truncated parameters");
  if (pos != b.size() - sizeof(uint64_t)) return corrupt("trailing bytes");
  if (name != params->layout().model_type())
    return Status::Mismatch("parameter file '" + path + "' holds model '" + name + "' (architecture " + Hex(hash) +
                            "), expected '" + params->layout().model_type() + "' (architecture " +
                            Hex(params->layout().ArchHash()) + ")");
  return ImportFlat(hash, values.data(), values.size(), params).WithContext("parameter file '" + path + "'");
}

}  // namespace rdar::nn
